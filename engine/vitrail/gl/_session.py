"""The optimiser's state on the GPU: reference image, sites, labels and per-cell sums."""

from __future__ import annotations

import math

import numpy as np

from .._energy import Reference
from ._cones import Cones
from ._context import Resources
from ._device import Device

__all__ = ["Session"]


class Session:
    """Everything the global and local steps keep on the GPU for one run.

    Buffers follow ``shaders/common.glsl``: sites (binding 0), W, S, Q, colours and
    cell energies (bindings 1-5, doubles); the labels at texture unit 0 and the reference
    (colour, weight) at unit 1.
    """

    def __init__(self, dev: Device, res: Resources, ref: Reference, n: int, rule: str) -> None:
        h, w = ref.shape
        c = ref.channels
        self.dev, self.ctx, self.res = dev, dev.ctx, res
        self.shape, self.n, self.channels = (h, w), n, c
        self.defines = {"CHANNELS": c, "RULE_PAPER": int(rule == "paper")}
        self.cones = Cones(dev, res, (h, w), n)
        rgba = np.zeros((h * w, 4), np.float32)
        rgba[:, :c] = ref.color
        rgba[:, 3] = ref.w
        self.reference = res.texture((w, h), 4, rgba.tobytes(), dtype="f4")
        self.reference.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        self.W = res.buffer(reserve=8 * n)
        self.S = res.buffer(reserve=8 * n * c)
        self.Q = res.buffer(reserve=8 * n)
        self.colors = res.buffer(reserve=8 * n * c)
        self.cell_e = res.buffer(reserve=8 * n)
        self.radius = res.buffer(reserve=4 * n)  # each cell's farthest pixel (cell_sums)
        self.reach = 0.0

    def bind(self) -> None:
        """Bind the shared buffers and textures where ``common.glsl`` expects them."""
        self.cones.labels.use(0)
        self.reference.use(1)
        self.cones.sites.bind_to_storage_buffer(0)
        for k, buf in enumerate((self.W, self.S, self.Q, self.colors, self.cell_e), start=1):
            buf.bind_to_storage_buffer(k)
        self.radius.bind_to_storage_buffer(8)

    def program(self, name: str, **defines: int):
        """Compute program ``name`` for this run's channels and colour rule, size set."""
        prog = self.dev.compute(name, **self.defines, **defines)
        prog["size"].value = (self.shape[1], self.shape[0])
        return prog

    def draw(self, xy: np.ndarray, guess: float) -> float:
        """Upload sites ``xy`` and draw their exact labels; returns the reach."""
        self.cones.set_sites(xy)
        self.reach = self.cones.nearest(guess)
        return self.reach

    def cell_sums(self) -> None:
        """W, S, Q, colours and energies of every cell, from the labels (on the GPU)."""
        prog = self.program("cell_sums")
        prog["count"].value = self.n
        prog["radius"].value = int(math.floor(self.reach))
        self.bind()
        prog.run((self.n + 63) // 64)
        self.ctx.memory_barrier()

    def read(self, buf, dtype=np.float64, cols: int = 1) -> np.ndarray:
        """A storage buffer back as ``(N,)`` or ``(N, cols)`` numpy array."""
        a = np.frombuffer(buf.read(), dtype)
        return a.reshape(self.n, cols) if cols > 1 else a.copy()

    def energy(self) -> float:
        """E_color: the sum of the cell energies (read back: N doubles)."""
        return float(self.read(self.cell_e).sum())

    def upload_stats(self, W, S, Q, colors, cell_e) -> None:
        """Per-cell arrays from the CPU (float64) into the buffers."""
        for buf, a in ((self.W, W), (self.S, S), (self.Q, Q), (self.colors, colors)):
            buf.write(np.ascontiguousarray(a, np.float64).tobytes())
        self.cell_e.write(np.ascontiguousarray(cell_e, np.float64).tobytes())
