"""The lead pass of the renderer (section 5.2, equation 2).

The edge between cells i and j is lead of width ``lead_width + lead_contrast * D_color``,
D_color being the Euclidean distance of the two cell colours in [0, 1] units (the absolute
difference for grey), centred on the edge: each cell draws the half on its side.  A
pixel's lead coverage is the largest over its cell's edges of the exact overlap of a
one-pixel box with the band, so lines are anti-aliased, the two halves of each corner meet
in a mitre with no gap, and no lead leaves the cells on either side of its edge (no
overshoot past the corners).  The image border, with ``border_lead``, gets lead of width
``lead_width`` inside the image.  Only pixels near an edge are evaluated per pixel
(:func:`glass_runs`): the rest of each span lies in the cell polygon inset by each edge's
half-width plus half a pixel, which is pure glass.
"""

from __future__ import annotations

import numpy as np

from . import _kernels
from ._cells import Spans
from ._diagram import _ON_LINE, Diagram, clip_convex
from ._raster import Raster, scan_convert
from .schema import Params

__all__ = ["draw_lead", "glass_runs", "half_widths"]


def half_widths(diagram: Diagram, colors: np.ndarray, params: Params, scale: float):
    """``(N, V)`` half-width of the lead on each cell edge, in output pixels."""
    across = diagram.across
    half = np.zeros(across.shape)
    if _kernels.AVAILABLE and colors.dtype == np.float64:  # the same, edge by edge (numba)
        _kernels.edge_half_widths(
            np.ascontiguousarray(across, np.int64), np.asarray(diagram.counts, np.int64),
            colors, 0.5 * scale, float(params.lead_width), float(params.lead_contrast),
            bool(params.border_lead), scale * params.lead_width, half,
        )  # fmt: skip
        return half
    valid, _ = diagram.slots()
    i, t = np.nonzero(valid & (across >= 0))
    j = across[i, t]
    dc = np.sqrt(((colors[i] - colors[j]) ** 2).sum(axis=1))
    half[i, t] = 0.5 * scale * (params.lead_width + params.lead_contrast * dc)
    if params.border_lead:
        # The border has glass on one side only: its lead lies wholly inside the image.
        half[valid & (across < 0)] = scale * params.lead_width
    return half


def glass_runs(raster: Raster, spans: Spans, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per span, the columns [g0, g1) that no lead reaches (pure glass)."""
    v, valid = raster.vertices, raster.valid
    inward, line_offset = raster.edge_lines()
    if _kernels.AVAILABLE:  # the same steps, cell by cell (numba), pieces on threads
        total = int(spans.rows.sum())
        glass_l = np.full(total, np.inf)
        glass_r = np.full(total, -np.inf)

        def inset(lo: int, hi: int) -> None:
            _kernels.inset_rows(
                lo, hi, v, raster.counts, inward, line_offset, half, raster.out_shape[0],
                _ON_LINE, spans.offset, spans.r0, spans.rows, glass_l, glass_r,
            )  # fmt: skip

        _kernels.in_parallel(inset, len(raster.counts))
        return _kernels.glass_columns(spans.slot, spans.first, spans.count, glass_l, glass_r)
    # Inset each edge by its half-width plus half a pixel (the anti-aliasing margin).
    inset = np.where(half > 0, half + 0.5, 0.0)
    inset_v, inset_a, inset_c = v, raster.diagram.across, raster.counts.copy()
    for t in range(v.shape[1]):
        rows = np.nonzero(valid[:, t] & (inset[:, t] > 0) & (inset_c >= 3))[0]
        if len(rows) == 0:
            continue
        nrm = inward[rows, t]
        off = line_offset[rows, t] + inset[rows, t]
        inset_v, inset_a, inset_c = clip_convex(
            inset_v, inset_a, inset_c, rows, -nrm, -off, np.zeros(len(rows), np.int64)
        )
    inset_c = np.where(inset_c >= 3, inset_c, 0)
    offset, r0, rows, gl, gr, _, _ = scan_convert(inset_v, inset_c, raster.out_shape[0], None)
    n = len(raster.counts)
    cell = np.repeat(np.arange(n), rows)
    row = r0[cell] + np.arange(len(cell)) - offset[cell]
    # The inset lies inside the cell, so its rows are a subset of the cell's rows.
    p_rel = row - spans.r0[cell]
    ok = (p_rel >= 0) & (p_rel < spans.rows[cell])
    slot_glass_l = np.full(int(spans.rows.sum()), np.inf)
    slot_glass_r = np.full(int(spans.rows.sum()), -np.inf)
    slot = spans.offset[cell[ok]] + p_rel[ok]
    slot_glass_l[slot] = gl[ok]
    slot_glass_r[slot] = gr[ok]
    f = spans.first
    end = f + spans.count
    gl_s = slot_glass_l[spans.slot]
    gr_s = slot_glass_r[spans.slot]
    has = gr_s > gl_s
    g0 = np.where(has, np.ceil(np.where(has, gl_s, 0) - 0.5), end)
    g1 = np.where(has, np.ceil(np.where(has, gr_s, 0) - 0.5), end)
    g0 = np.clip(g0, f, end).astype(np.int64)
    g1 = np.clip(g1, g0, end).astype(np.int64)
    return g0, g1


def draw_lead(
    raster: Raster,
    spans: Spans,
    s0: int,
    s1: int,
    r0: int,
    half: np.ndarray,
    runs: tuple[np.ndarray, np.ndarray],
    lead: np.ndarray,
    glass: np.ndarray,
) -> None:
    """Blend the lead into ``glass`` (band rows from r0, spans [s0, s1)), in place.

    ``half`` is :func:`half_widths` in output pixels, ``runs`` :func:`glass_runs` and
    ``lead`` the ``(C,) float32`` lead colour; ``glass`` is the band's
    ``(rows * W_out, C) float32`` glass.  This is the numpy code; with numba,
    :func:`vitrail._kernels.draw_rows` draws the lead with its very float32 operations.
    """
    w_out = raster.out_shape[1]
    g0, g1 = runs[0][s0:s1], runs[1][s0:s1]
    f = spans.first[s0:s1]
    end = f + spans.count[s0:s1]
    row = spans.row[s0:s1]
    cell = spans.cell[s0:s1]
    base = (row - r0) * w_out
    # The pixels that lead may reach: each span minus its pure-glass run.
    start = np.r_[base + f, base + g1]
    length = np.r_[g0 - f, end - g1]
    pcell = np.r_[cell, cell]
    prow = np.r_[row, row]
    keep = length > 0
    start, length, pcell, prow = start[keep], length[keep], pcell[keep], prow[keep]
    inward, cc = raster.edge_lines()
    nx, ny = inward[..., 0], inward[..., 1]
    k_all = raster.counts[pcell]
    for k in np.unique(k_all):
        sel = k_all == k
        st, ln, ce = start[sel], length[sel], pcell[sel]
        yc = prow[sel] + 0.5
        # Per piece and edge: d = nx * x + b along the row, and the half-width.
        table = np.stack(
            [
                nx[ce, :k],
                ny[ce, :k] * yc[:, None] - cc[ce, :k],
                half[ce, :k],
            ],
            axis=2,
        ).astype(np.float32)
        rep = np.repeat(table, ln, axis=0)
        total = int(ln.sum())
        pix = np.repeat(st - (np.cumsum(ln) - ln), ln) + np.arange(total)
        x = ((pix % w_out) + 0.5).astype(np.float32)[:, None]
        d = rep[..., 0] * x + rep[..., 1]
        hw = rep[..., 2]
        # Exact overlap of the pixel's box [d - 1/2, d + 1/2] with the band [-h, h].
        cov = np.minimum(d + np.float32(0.5), hw) - np.maximum(d - np.float32(0.5), -hw)
        cov = np.clip(cov.max(axis=1), 0.0, 1.0)[:, None]
        g = glass[pix]
        glass[pix] = g + (lead - g) * cov
