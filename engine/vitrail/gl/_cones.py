"""Discrete Voronoi images drawn with cones (section 3.1) into integer attachments."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._context import Resources
from ._device import Device

__all__ = ["Cones", "TooFar", "MAX_REACH"]

# The cone shader drops fragments at d^2 >= 2^20 - 1 (its depth encoding); a pixel
# farther than this from every site cannot be labelled on the GPU.
MAX_REACH = math.sqrt((1 << 20) - 2)
_QUAD = np.array([[-1, -1], [1, -1], [-1, 1], [1, 1]], np.float32)


class TooFar(Exception):
    """Some pixel is farther than :data:`MAX_REACH` from every site, or the image is too big."""


class Cones:
    """Labels (nearest site) and second-nearest images of up to ``capacity`` sites.

    Everything lives on the GPU: the site buffer (instance attribute and storage buffer
    at once), the label textures and the depth texture they share.  ``labels`` and
    ``second`` hold id = index + 1 per pixel, 0 where no site was drawn.
    """

    def __init__(self, dev: Device, res: Resources, shape: tuple[int, int], capacity: int):
        h, w = shape
        if max(h, w) > dev.max_size:
            raise TooFar(f"{w}x{h} is larger than this GPU's {dev.max_size} px textures")
        self.dev, self.ctx, self.shape = dev, dev.ctx, (h, w)
        self.n = 0
        self.sites = res.buffer(reserve=max(capacity, 1) * 8, dynamic=True)
        self.quad = res.buffer(_QUAD.tobytes())
        self.depth = res.depth_texture((w, h))
        self.labels = res.texture((w, h), 1, dtype="i4")
        self.second = res.texture((w, h), 1, dtype="i4")
        for t in (self.labels, self.second):
            t.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        self.fbo = res.framebuffer([self.labels], self.depth)
        self.fbo_second = res.framebuffer([self.second], self.depth)
        self.reach_buf = res.buffer(reserve=8)
        first = dev.program("cones")
        other = dev.program("cones", SECOND_NEAREST=1)
        self.vao = res.vertex_array(
            first, [(self.quad, "2f", "corner"), (self.sites, "2i/i", "site")]
        )
        self.vao_second = res.vertex_array(
            other, [(self.quad, "2f", "corner"), (self.sites, "2i/i", "site")]
        )
        for prog in (first, other):
            prog["size"].value = (float(w), float(h))
        other["labels"].value = 0
        self.reach_prog = dev.compute("reach")
        self.reach_prog["size"].value = (w, h)
        self.half = 0.0  # quad half-size of the last label draw

    def set_sites(self, xy: np.ndarray) -> None:
        """Upload ``xy`` (N, 2) (x, y) pixel positions, in index order."""
        xy = np.ascontiguousarray(xy, np.int32)
        self.n = len(xy)
        self.sites.write(xy.tobytes())

    def _draw(self, vao: Any, fbo: Any, half: float) -> None:
        ctx = self.ctx
        previous = ctx.fbo if ctx.fbo is not None else self.dev.rest
        fbo.use()
        fbo.clear(depth=1.0)
        vao.program["half_size"].value = float(half)
        ctx.enable(ctx.DEPTH_TEST)
        ctx.depth_func = "<"
        try:
            vao.render(ctx.TRIANGLE_STRIP, vertices=4, instances=self.n)
        finally:
            ctx.disable(ctx.DEPTH_TEST)
            # Bind back what was bound: moderngl rebinds it when making framebuffers, and
            # ours are released when the job ends.
            previous.use()

    def draw_labels(self, half: float) -> None:
        """Labels with quads of half-size ``half``: exact where a pixel's site is within it."""
        self.half = half
        self._draw(self.vao, self.fbo, half)

    def draw_second(self, half: float) -> None:
        """The nearest site other than the pixel's own, where one is within ``half``."""
        self.labels.use(0)
        self._draw(self.vao_second, self.fbo_second, half)

    def reach(self) -> tuple[float, bool]:
        """(largest distance from a pixel to its site, whether some pixel has none)."""
        self.reach_buf.write(np.zeros(2, np.uint32).tobytes())
        self.labels.use(0)
        self.sites.bind_to_storage_buffer(0)
        self.reach_buf.bind_to_storage_buffer(1)
        h, w = self.shape
        self.reach_prog.run((w + 15) // 16, (h + 15) // 16)
        self.ctx.memory_barrier()
        max_d2, uncovered = np.frombuffer(self.reach_buf.read(), np.uint32)
        return math.sqrt(float(max_d2)), bool(uncovered)

    def nearest(self, guess: float) -> float:
        """Exact labels of the uploaded sites; returns the reach (see :meth:`reach`).

        Draws with quads of half-size ``guess``, then checks: when every pixel's site is
        within the quad, so was its nearest site (the nearest is no farther), and the
        labels are exact.  Otherwise it draws once more, big enough.
        """
        h, w = self.shape
        half = min(max(guess, 1.0), math.hypot(w, h))
        for _ in range(3):
            self.draw_labels(half)
            reach, uncovered = self.reach()
            if not uncovered and reach <= half:
                return reach
            if reach > MAX_REACH or half >= MAX_REACH:
                break
            half = min(math.hypot(w, h) if uncovered else math.ceil(reach), MAX_REACH)
        raise TooFar(f"a pixel is more than {MAX_REACH:.0f} px from every site")

    def read(self, texture: Any) -> np.ndarray:
        """``(H, W) int32`` site index per pixel (-1: none) of ``labels`` or ``second``."""
        h, w = self.shape
        return np.frombuffer(texture.read(), np.int32).reshape(h, w) - 1
