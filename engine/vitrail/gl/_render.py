"""The mosaic's effects (section 5.2) on the GPU: Gouraud glass and multisampled lead."""

from __future__ import annotations

import numpy as np

from .._diagram import edge_lines, voronoi_diagram
from .._lead import half_widths
from .._pattern import Pattern
from .._render import glass_corners, lead_color_value, output_shape
from ..schema import Params
from ._context import Resources
from ._device import Device, device

__all__ = ["render_mosaic"]


def render_mosaic(
    pattern: Pattern,
    params: Params | None = None,
    scale: float | None = None,
    *,
    dev: Device | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`vitrail._render.render_mosaic` drawn with OpenGL.

    The same cells, glass and lead as the CPU renderer, from the same analytic diagram
    and the same corner colours and lead widths; only the anti-aliasing differs (the
    GPU averages up to 8 samples a pixel where the CPU integrates a box exactly, and
    cell edges without lead are anti-aliased rather than settled by the tie rule).

    Returns
    -------
    color : (H_out, W_out, C) float32
    alpha : (H_out, W_out) float32 or None
    """
    p = pattern.params if params is None else params
    s = float(p.output_scale if scale is None else scale)
    if not np.isfinite(s) or s <= 0:
        raise ValueError(f"scale must be a positive number, not {scale!r}")
    dev = device() if dev is None else dev
    ctx = dev.ctx
    d = voronoi_diagram(pattern.centres, pattern.shape)
    h, w = pattern.shape
    h_out, w_out = output_shape((h, w), s)
    sx, sy = w_out / w, h_out / h
    mean_scale = float(np.sqrt(sx * sy))
    colors = pattern.colors.astype(np.float64)
    n, cap = d.counts.shape[0], d.vertices.shape[1]
    c = colors.shape[1]
    corner = glass_corners(d, pattern, p, colors)
    if corner is None:  # flat glass: every corner has its cell's colour
        corner = np.broadcast_to(colors[:, None, :], (n, cap, c))
    # Unlike the CPU raster, no vertex is snapped to a row of pixel centres: the GPU
    # anti-aliases cell edges instead of settling them by the tie rule.
    v = d.vertices * np.array([sx, sy])
    half = half_widths(d, colors, p, mean_scale)
    inward, offset = edge_lines(v, d.counts)
    corners = np.zeros((n, cap, 4), np.float32)
    corners[..., :c] = corner
    edges = np.concatenate([inward, offset[..., None], half[..., None]], axis=2)
    cells = np.stack([d.counts, np.ones(n) if pattern.alpha is None else pattern.alpha], 1)
    lead = np.zeros(4, np.float32)
    lead[:c] = lead_color_value(p, c)
    if max(h_out, w_out) > dev.max_size:
        raise ValueError(
            f"a {w_out}x{h_out} mosaic is larger than this GPU's {dev.max_size} px targets; "
            "render it with backend='cpu'"
        )
    samples = min(8, ctx.max_samples)
    with Resources(ctx) as res:
        buffers = [
            res.buffer(np.ascontiguousarray(a, np.float32).tobytes())
            for a in (v, corners, edges, cells)
        ]
        target = res.renderbuffer((w_out, h_out), 4, samples=samples, dtype="f4")
        resolved = res.texture((w_out, h_out), 4, dtype="f4")
        fbo = res.framebuffer([target])
        fbo_resolved = res.framebuffer([resolved])
        prog = dev.program("glass")
        prog["cap"].value = cap
        prog["out_size"].value = (float(w_out), float(h_out))
        prog["lead"].value = tuple(float(x) for x in lead)
        vao = res.vertex_array(prog, [])
        for k, buf in enumerate(buffers):
            buf.bind_to_storage_buffer(k)
        previous = ctx.fbo if ctx.fbo is not None else dev.rest
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        try:
            vao.render(ctx.TRIANGLES, vertices=3 * max(cap - 2, 1), instances=n)
            ctx.copy_framebuffer(fbo_resolved, fbo)
        finally:
            previous.use()
        rgba = np.frombuffer(resolved.read(), np.float32).reshape(h_out, w_out, 4)
        dev.check("rendering the mosaic")
    color = np.ascontiguousarray(rgba[..., :c])
    alpha = None if pattern.alpha is None else np.ascontiguousarray(rgba[..., 3])
    return color, alpha
