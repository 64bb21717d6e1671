"""The analytic diagram on the output pixel grid, and the scan conversion of polygons.

Both passes of the renderer (:mod:`vitrail._cells`, :mod:`vitrail._lead`) work on this
raster.  Output pixel (row i, column j) has its centre at ((j + 0.5) / sx, (i + 0.5) / sy)
in input image coordinates, sx = W_out / W and sy = H_out / H; at scale 1 the raster lines
up pixel for pixel with the input.
"""

from __future__ import annotations

import numpy as np

from . import _kernels
from ._diagram import Diagram, edge_lines, polygon_slots
from ._pattern import Pattern

__all__ = ["TIE", "Raster", "output_shape", "scan_convert"]

# A vertex this close (output px) to a pixel centre, or a horizontal edge this close to a
# row of centres, may be an exact tie; those pixels are settled with exact distances.
TIE = 1e-7


def output_shape(shape: tuple[int, int], scale: float) -> tuple[int, int]:
    """``(H_out, W_out)`` of a mosaic of an image of ``shape`` rendered at ``scale``."""
    h, w = shape
    return max(1, int(round(h * scale))), max(1, int(round(w * scale)))


class Raster:
    """The diagram of ``pattern`` mapped to the output pixels at ``scale``.

    Attributes
    ----------
    pattern : Pattern
    diagram : Diagram
    out_shape : (H_out, W_out)
    sx, sy : float
        Output pixels per input pixel across and down; ``mean_scale`` is their geometric
        mean (lead widths scale by it).
    vertices : (N, V, 2) float64
        The cell polygons in output pixels, vertices on a row of pixel centres snapped to it.
    counts : (N,) int64
    valid, nxt : (N, V)
        The polygons' slots, as :func:`vitrail._diagram.polygon_slots` gives them.
    """

    def __init__(self, pattern: Pattern, diagram: Diagram, scale: float) -> None:
        self.pattern = pattern
        self.diagram = diagram
        self.out_shape = output_shape(pattern.shape, scale)
        h, w = pattern.shape
        self.sx = self.out_shape[1] / w
        self.sy = self.out_shape[0] / h
        self.mean_scale = float(np.sqrt(self.sx * self.sy))
        self.vertices = diagram.vertices * np.array([self.sx, self.sy])
        # Round-off may put a vertex that lies on a row of pixel centres just above it in
        # one cell and just below it in the next, and then both would claim the row: snap.
        vy = self.vertices[..., 1]
        centre = np.round(vy - 0.5) + 0.5
        snap = np.abs(vy - centre) < TIE
        vy[snap] = centre[snap]
        self.counts = diagram.counts
        self.valid, self.nxt = diagram.slots()
        self._lines: tuple[np.ndarray, np.ndarray] | None = None
        self._lead_lines: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def edge_lines(self) -> tuple[np.ndarray, np.ndarray]:
        """Inward unit normals ``(N, V, 2)`` and offsets ``(N, V)`` of the cell edges.

        The distance of a point p from edge t of cell i, positive inside, is
        ``normal[i, t] . p - offset[i, t]`` (output pixels).  Computed once (the lead of
        every band reads them); do not write to them.
        """
        if self._lines is None:
            self._lines = edge_lines(self.vertices, self.counts)
        return self._lines

    def lead_lines(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`edge_lines` as contiguous ``nx``, ``ny`` ``(N, V)`` and offsets."""
        if self._lead_lines is None:
            inward, offset = self.edge_lines()
            nx = np.ascontiguousarray(inward[..., 0])
            self._lead_lines = nx, np.ascontiguousarray(inward[..., 1]), offset
        return self._lead_lines


def scan_convert(vertices, counts, height, corner):
    """Rows and x-extent of convex polygons at the pixel-centre rows y = r + 0.5.

    A polygon covers the rows whose centre is in [y_min, y_max); each such row meets one
    edge of its left chain (edges running up, y decreasing) and one of its right chain,
    each edge taking the rows in [its y_min, its y_max).  Returns, per polygon, the slot
    ``offset`` of its first row, first row ``r0`` and row count, and per slot the span
    ends ``xl``, ``xr`` and, with ``corner`` colours, the colours at those ends.
    """
    if _kernels.AVAILABLE:
        counts = np.asarray(counts, np.int64)
        r0 = np.empty(len(counts), np.int64)
        rows = np.empty(len(counts), np.int64)
        _kernels.scan_rows(vertices, counts, height, r0, rows)
        offset = np.cumsum(rows) - rows
        total = int(rows.sum())
        shade = corner is not None
        xl = np.zeros(total)
        xr = np.zeros(total)
        al = np.zeros((total if shade else 0, corner.shape[2] if shade else 1))
        ar = np.zeros_like(al)
        none = np.zeros((0, vertices.shape[1], 1))
        _kernels.scan_edges(
            vertices, counts, height, offset, r0, corner if shade else none, xl, xr, al, ar
        )
        return offset, r0, rows, xl, xr, (al if shade else None), (ar if shade else None)
    valid, nxt = polygon_slots(counts, vertices.shape[1])
    y = vertices[..., 1]
    ymin = np.where(valid, y, np.inf).min(axis=1)
    ymax = np.where(valid, y, -np.inf).max(axis=1)
    empty = counts < 3
    ymin[empty], ymax[empty] = 0.0, 0.0
    r0 = np.clip(np.ceil(ymin - 0.5), 0, height).astype(np.int64)
    r1 = np.clip(np.ceil(ymax - 0.5), 0, height).astype(np.int64)
    rows = np.maximum(r1 - r0, 0)
    offset = np.cumsum(rows) - rows
    total = int(rows.sum())
    xl = np.zeros(total)
    xr = np.zeros(total)
    ci, ti = np.nonzero(valid & ~empty[:, None])
    tn = nxt[ci, ti]
    x0, y0 = vertices[ci, ti, 0], vertices[ci, ti, 1]
    x1, y1 = vertices[ci, tn, 0], vertices[ci, tn, 1]
    a = np.clip(np.ceil(np.minimum(y0, y1) - 0.5), 0, height).astype(np.int64)
    b = np.clip(np.ceil(np.maximum(y0, y1) - 0.5), 0, height).astype(np.int64)
    n = np.maximum(b - a, 0)
    e = np.repeat(np.arange(len(n)), n)
    r = a[e] + np.arange(len(e)) - np.repeat(np.cumsum(n) - n, n)
    ce = ci[e]
    u = (r + 0.5 - y0[e]) / (y1[e] - y0[e])
    x = np.clip(x0[e] + (x1[e] - x0[e]) * u, np.minimum(x0, x1)[e], np.maximum(x0, x1)[e])
    slot = offset[ce] + r - r0[ce]
    right = y1[e] > y0[e]
    xl[slot[~right]] = x[~right]
    xr[slot[right]] = x[right]
    al = ar = None
    if corner is not None:
        c0 = corner[ce, ti[e]]
        c1 = corner[ce, tn[e]]
        val = c0 + (c1 - c0) * u[:, None]
        al = np.zeros((total, corner.shape[2]))
        ar = np.zeros((total, corner.shape[2]))
        al[slot[~right]] = val[~right]
        ar[slot[right]] = val[right]
    return offset, r0, rows, xl, xr, al, ar
