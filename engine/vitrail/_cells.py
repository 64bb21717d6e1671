"""The cell pass of the renderer: which cell each output pixel shows (section 5.1).

Each cell polygon of the :class:`~vitrail._raster.Raster` is scan-converted row by row
into spans; the spans of a row, sorted, tile it.  Where two spans meet, the pixel on the
seam is given by comparing its exact distances to the two sites, ties to the lower site
index, and rows or points where three or more cells meet exactly on a pixel centre get
the same rule (:func:`tie_pixels`).  So at scale 1 the labels equal the discrete Voronoi
image of sections 3-4 (the tie rule of :mod:`vitrail._voronoi`).  With ``corner``
colours, each span also carries its Gouraud glass colour (section 5.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels
from ._raster import TIE, Raster, scan_convert

__all__ = ["Spans", "Ties", "cell_spans", "tie_pixels"]


@dataclass
class Spans:
    """Scan-converted cell polygons: one span per (cell, row), sorted by row, then x."""

    cell: np.ndarray  # (S,) int64
    row: np.ndarray  # (S,) int64
    xl: np.ndarray  # (S,) float64: continuous ends of the span, output px
    xr: np.ndarray
    first: np.ndarray  # (S,) int64: first pixel column; the pixels of a row sum to W_out
    count: np.ndarray  # (S,) int64
    slot: np.ndarray  # (S,) int64: the span's (cell, row) slot in the scan conversion
    a: np.ndarray | None  # (S, C) float32: Gouraud colour a + b * x along the span
    b: np.ndarray | None
    offset: np.ndarray  # (N,) first slot of each cell
    r0: np.ndarray  # (N,) first row of each cell
    rows: np.ndarray  # (N,) rows of each cell


@dataclass
class Ties:
    """Pixels settled by the tie rule: flat index, cell, and glass colour there."""

    pixel: np.ndarray
    cell: np.ndarray
    color: np.ndarray


def cell_spans(raster: Raster, corner: np.ndarray | None) -> Spans:
    """The spans of every cell of ``raster``, sorted by row, then x.

    ``corner`` ``(N, V, C)``: the glass colour at each cell corner, for Gouraud shading
    (section 5.2); None for flat cells.
    """
    h_out, w_out = raster.out_shape
    scan = scan_convert(raster.vertices, raster.counts, h_out, corner)
    offset, r0, rows, xl, xr, al, ar = scan
    if _kernels.AVAILABLE:  # the same steps, row by row (numba), pieces of rows on threads
        return _sorted_spans(raster, scan, corner)
    n = len(raster.counts)
    cell = np.repeat(np.arange(n), rows)
    slot = np.arange(len(cell))
    row = r0[cell] + slot - offset[cell]
    # A span of zero length holds no pixel centre (exact hits are settled as ties) and
    # could sort on either side of its neighbour.
    keep = xr - xl > 1e-9
    cell, row, slot, xl, xr = cell[keep], row[keep], slot[keep], xl[keep], xr[keep]
    order = np.lexsort((0.5 * (xl + xr), row))
    cell, row, slot, xl, xr = cell[order], row[order], slot[order], xl[order], xr[order]
    first, count = _pixel_runs(raster, cell, row, xl)
    a = b = None
    if corner is not None:
        cl, cr = al[slot], ar[slot]
        length = xr - xl
        b64 = (cr - cl) / np.where(length > 0, length, 1.0)[:, None]
        a = (cl - b64 * xl[:, None]).astype(np.float32)
        b = b64.astype(np.float32)
    return Spans(
        cell=cell,
        row=row,
        xl=xl,
        xr=xr,
        first=first,
        count=count,
        slot=slot,
        a=a,
        b=b,
        offset=offset,
        r0=r0,
        rows=rows,
    )


def _sorted_spans(raster: Raster, scan, corner) -> Spans:
    """:func:`cell_spans` compiled: :func:`vitrail._kernels.bucket_spans`, then
    :func:`vitrail._kernels.sort_rows` on pieces of rows."""
    h_out, w_out = raster.out_shape
    offset, r0, rows, xl, xr, al, ar = scan
    start, slot, cell = _kernels.bucket_spans(offset, r0, rows, xl, xr, h_out)
    total = len(slot)
    shade = corner is not None
    channels = corner.shape[2] if shade else 1
    none = np.zeros((0, 1))
    row = np.empty(total, np.int64)
    first = np.empty(total, np.int64)
    count = np.empty(total, np.int64)
    s_xl = np.empty(total)
    s_xr = np.empty(total)
    a = np.empty((total if shade else 0, channels), np.float32)
    b = np.empty_like(a)
    centres = raster.pattern.centres

    def sort(lo: int, hi: int) -> None:
        _kernels.sort_rows(
            lo, hi, start, slot, cell, xl, xr, w_out, centres, raster.sx, raster.sy,
            al if shade else none, ar if shade else none, row, first, count, s_xl, s_xr, a, b,
        )  # fmt: skip

    _kernels.in_parallel(sort, h_out)
    a, b = (a, b) if shade else (None, None)
    return Spans(cell, row, s_xl, s_xr, first, count, slot, a, b, offset, r0, rows)


def _pixel_runs(raster: Raster, cell, row, xl):
    """First pixel and pixel count of each sorted span; each row's counts sum to W_out."""
    w_out = raster.out_shape[1]
    start = np.ones(len(row), bool)
    start[1:] = row[1:] != row[:-1]
    first = np.clip(np.ceil(xl - 0.5), 0, w_out).astype(np.int64)
    first[start] = 0
    # The seam pixel between two spans goes to the nearer site (ties: lower index),
    # from exact distances in input coordinates.
    k = np.nonzero(~start)[0]
    if len(k):
        left, right, rk = cell[k - 1], cell[k], row[k]
        j = first[k]
        for _ in range(2):
            fwd = (j < w_out) & ~_owns(raster, right, left, rk, j)
            back = ~fwd & (j > 0) & _owns(raster, right, left, rk, j - 1)
            j = j + fwd.astype(np.int64) - back.astype(np.int64)
        first[k] = np.clip(j, 0, w_out)
    # Never let a span start before the previous one (a sliver that got no pixel).
    key = row * (w_out + 1) + first
    first = np.maximum.accumulate(key) - row * (w_out + 1)
    end = np.empty_like(first)
    end[:-1] = first[1:]
    last = np.ones(len(row), bool)
    last[:-1] = start[1:]
    end[last] = w_out
    return first, end - first


def _owns(raster: Raster, a, b, row, col):
    """Whether site ``a`` wins output pixel (row, col) over site ``b``."""
    c = raster.pattern.centres
    x = (np.asarray(col) + 0.5) / raster.sx
    y = (np.asarray(row) + 0.5) / raster.sy
    da = (x - c[a, 0]) ** 2 + (y - c[a, 1]) ** 2
    db = (x - c[b, 0]) ** 2 + (y - c[b, 1]) ** 2
    return (da < db) | ((da == db) & (a < b))


def tie_pixels(raster: Raster, spans: Spans, corner, colors) -> Ties:
    """Pixels where cells meet exactly on a pixel centre that the seams do not settle.

    A pixel centre on a horizontal edge belongs, by scan conversion, to the cell below;
    a centre on a vertex to whichever span holds it.  Both get the tie rule here.
    """
    h_out, w_out = raster.out_shape
    v, valid, nxt = raster.vertices, raster.valid, raster.nxt
    across = raster.diagram.across
    if _kernels.AVAILABLE:  # the same pairs, cell by cell (numba)
        pix, cand = _kernels.tie_candidates(
            v, np.asarray(raster.counts, np.int64), np.ascontiguousarray(across, np.int64),
            h_out, w_out, TIE,
        )  # fmt: skip
        return _nearest_candidate(raster, pix, cand, corner, colors)
    pix_list, cand_list = [], []
    # Vertices on pixel centres: every cell that has the vertex is a candidate.
    px = v[..., 0] - 0.5
    py = v[..., 1] - 0.5
    on = valid & (np.abs(px - np.round(px)) < TIE) & (np.abs(py - np.round(py)) < TIE)
    ci, ti = np.nonzero(on)
    col = np.round(px[ci, ti]).astype(np.int64)
    row = np.round(py[ci, ti]).astype(np.int64)
    inside = (col >= 0) & (col < w_out) & (row >= 0) & (row < h_out)
    pix_list.append(row[inside] * w_out + col[inside])
    cand_list.append(ci[inside])
    # Horizontal edges on a row of centres: the cell above it against the one below.
    i, t = np.nonzero(valid & (across >= 0))
    a, b = v[i, t], v[i, nxt[i, t]]
    yr = a[:, 1] - 0.5
    flat = (np.abs(a[:, 1] - b[:, 1]) < TIE) & (np.abs(yr - np.round(yr)) < TIE)
    flat &= b[:, 0] < a[:, 0]  # runs right to left: the cell lies above the edge
    if flat.any():
        i, t, a, b = i[flat], t[flat], a[flat], b[flat]
        r = np.round(a[:, 1] - 0.5).astype(np.int64)
        c0 = np.ceil(b[:, 0] - 0.5 + TIE).astype(np.int64)
        c1 = np.floor(a[:, 0] - 0.5 - TIE).astype(np.int64) + 1
        n = np.maximum(c1 - c0, 0)
        e = np.repeat(np.arange(len(r)), n)
        cols = c0[e] + np.arange(len(e)) - np.repeat(np.cumsum(n) - n, n)
        ok = (r[e] >= 0) & (r[e] < h_out) & (cols >= 0) & (cols < w_out)
        pix = r[e] * w_out + cols
        for cells in (i[e], across[i, t][e]):
            pix_list.append(pix[ok])
            cand_list.append(cells[ok])
    pix = np.concatenate(pix_list)
    cand = np.concatenate(cand_list)
    return _nearest_candidate(raster, pix, cand, corner, colors)


def _nearest_candidate(raster: Raster, pix, cand, corner, colors) -> Ties:
    """The tie rule over candidate (pixel, cell) pairs: per pixel, the nearest cell."""
    w_out = raster.out_shape[1]
    if len(pix) == 0:
        return Ties(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 1)))
    # Nearest candidate, ties to the lowest index, from exact distances.
    c = raster.pattern.centres
    x = (pix % w_out + 0.5) / raster.sx
    y = (pix // w_out + 0.5) / raster.sy
    d2 = (x - c[cand, 0]) ** 2 + (y - c[cand, 1]) ** 2
    order = np.lexsort((cand, d2, pix))
    pix, cand = pix[order], cand[order]
    first = np.ones(len(pix), bool)
    first[1:] = pix[1:] != pix[:-1]
    pix, cand = pix[first], cand[first]
    color = _color_at(raster, cand, pix, corner, colors)
    return Ties(pix, cand, color)


def _color_at(raster: Raster, cell, pix, corner, colors):
    """Glass colour of ``cell`` at output pixel centres ``pix`` (Gouraud, section 5.2)."""
    if corner is None:
        return colors[cell].astype(np.float32)
    w_out = raster.out_shape[1]
    p = np.stack([pix % w_out + 0.5, pix // w_out + 0.5], axis=1)
    # The pixel lies on the cell's boundary: interpolate along the nearest edge.
    v = raster.vertices[cell]
    vn = np.take_along_axis(v, raster.nxt[cell][..., None], axis=1)
    e = vn - v
    length2 = np.maximum((e**2).sum(axis=2), 1e-300)
    u = np.clip(((p[:, None, :] - v) * e).sum(axis=2) / length2, 0.0, 1.0)
    q = v + e * u[..., None]
    dist = ((q - p[:, None, :]) ** 2).sum(axis=2)
    dist[~raster.valid[cell]] = np.inf
    t = np.argmin(dist, axis=1)
    rows = np.arange(len(cell))
    c0 = corner[cell, t]
    c1 = corner[cell, raster.nxt[cell, t]]
    return (c0 + (c1 - c0) * u[rows, t][:, None]).astype(np.float32)
