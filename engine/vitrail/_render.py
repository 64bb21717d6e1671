"""Rendering the mosaic with the effects of section 5.2: lead lines and glass.

Everything is drawn from the analytic diagram (section 5.1), so the mosaic can be rendered
at any output scale without re-optimising.  Output pixel (row i, column j) has its centre
at ((j + 0.5) / sx, (i + 0.5) / sy) in input image coordinates, sx = W_out / W and
sy = H_out / H; at scale 1 the mosaic lines up pixel for pixel with the input.

How a frame is drawn:

1. *Cells* (section 5.1).  Each cell polygon is scan-converted row by row into spans; the
   spans of a row, sorted, tile it.  Where two spans meet, the pixel on the seam is given
   by comparing its exact distances to the two sites, ties to the lower site index, and
   rows or points where three or more cells meet exactly on a pixel centre get the same
   rule.  So at scale 1 the labels equal the discrete Voronoi image of sections 3-4 (the
   tie rule of :mod:`vitrail._voronoi`), and the flat mosaic is reproduced exactly.
2. *Glass* (section 5.2).  Each corner of each cell gets the cell colour plus a seeded
   random brightness offset in [-glass_variation, glass_variation]; the cell is Gouraud
   shaded from its corners (interpolated down the polygon's left and right edges, then
   across each span).  The offset of a corner is a hash of the seed, the cell's site ID
   and the IDs of the two cells across its two edges, so it does not change when other
   sites move, and animation frames keep their glass.
3. *Lead* (section 5.2, equation 2).  The edge between cells i and j is lead of width
   ``lead_width + lead_contrast * D_color``, D_color being the Euclidean distance of the
   two cell colours in [0, 1] units (the absolute difference for grey), centred on the
   edge: each cell draws the half on its side.  A pixel's lead coverage is the largest
   over its cell's edges of the exact overlap of a one-pixel box with the band, so lines
   are anti-aliased, the two halves of each corner meet in a mitre with no gap, and no
   lead leaves the cells on either side of its edge (no overshoot past the corners).
   The image border, with ``border_lead``, gets lead of width ``lead_width`` inside the
   image.  Only pixels near an edge are evaluated per pixel: the rest of each span lies
   in the cell polygon inset by each edge's half-width plus half a pixel, which is pure
   glass.

Widths are in input pixels and scale with the output.  Lead takes the opacity of the cell
it lies in, so transparent parts of the image stay transparent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels
from ._diagram import Diagram, clip_convex, voronoi_diagram
from ._pattern import Pattern
from ._pixels import ImageError
from ._schema import Params, color_to_rgb

__all__ = [
    "color_difference",
    "lead_color_value",
    "lead_widths",
    "output_shape",
    "render_labels",
    "render_mosaic",
]

# Rec. 601 luma, for the lead colour of grey images.
_LUMA = np.array([0.299, 0.587, 0.114])
# About a megapixel per band of rows keeps the per-pixel temporaries small.
_BAND_PIXELS = 1 << 20
# A vertex this close (output px) to a pixel centre, or a horizontal edge this close to a
# row of centres, may be an exact tie; those pixels are settled with exact distances.
_TIE = 1e-7


def output_shape(shape: tuple[int, int], scale: float) -> tuple[int, int]:
    """``(H_out, W_out)`` of a mosaic of an image of ``shape`` rendered at ``scale``."""
    h, w = shape
    return max(1, int(round(h * scale))), max(1, int(round(w * scale)))


def color_difference(colors: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """D_color of equation 2 for cell ``pairs`` ``(E, 2)``: ``(E,) float64``.

    The Euclidean distance of the two cells' colours in [0, 1] units: at most sqrt 3 for
    RGB, 1 for grey, whatever the input's bit depth.
    """
    c = np.asarray(colors, np.float64)
    if len(pairs) == 0:
        return np.zeros(0)
    return np.sqrt(((c[pairs[:, 0]] - c[pairs[:, 1]]) ** 2).sum(axis=1))


def lead_widths(diagram: Diagram, colors: np.ndarray, params: Params) -> np.ndarray:
    """Width of the lead on each shared edge of ``diagram`` (equation 2), in input pixels.

    ``width = lead_width + lead_contrast * D_color``; see :func:`color_difference`.
    """
    d = color_difference(colors, diagram.edges)
    return params.lead_width + params.lead_contrast * d


def lead_color_value(params: Params, channels: int) -> np.ndarray:
    """``(C,) float64`` lead colour in [0, 1]; grey images get the luma of ``lead_color``."""
    rgb = np.array(color_to_rgb(params.lead_color))
    return np.array([rgb @ _LUMA]) if channels == 1 else rgb


def check_glass_shows(shape: tuple[int, int], params: Params) -> None:
    """Raise :class:`~vitrail.ImageError` when the border lead would cover the whole image.

    With ``border_lead``, lead ``lead_width`` px wide lines the image inside its border, so
    an image no wider or taller than twice that comes out all lead (a 3x3 icon, a 1-pixel
    line): a picture with no glass is refused, not drawn.
    """
    h, w = int(shape[0]), int(shape[1])
    if params.border_lead and params.lead_width > 0 and min(h, w) <= 2 * params.lead_width:
        raise ImageError(
            f"the image is {w}x{h} pixels, and the border lead ({params.lead_width:g} px on "
            "each side) would cover all of it; turn border_lead off (--no-border-lead), "
            "make lead_width smaller, or use a larger image"
        )


def render_mosaic(
    pattern: Pattern,
    params: Params | None = None,
    scale: float | None = None,
    *,
    diagram: Diagram | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Render ``pattern`` with lead lines and glass (section 5.2) at ``scale``.

    Parameters
    ----------
    pattern : Pattern
        Sites and cell colours.
    params : Params, optional
        Effect parameters (``lead_width``, ``lead_contrast``, ``lead_color``,
        ``border_lead``, ``glass_variation``, ``seed``); default ``pattern.params``.
    scale : float, optional
        Output size over input size; default ``params.output_scale``.
    diagram : Diagram, optional
        The analytic diagram of ``pattern``, if already computed.

    Returns
    -------
    color : (H_out, W_out, C) float32
        In [0, 1]; C is the pattern's channel count (1 or 3).
    alpha : (H_out, W_out) float32 or None
        None when ``pattern.alpha`` is None.

    Raises
    ------
    ValueError
        If ``scale`` is not a positive finite number.
    Examples
    --------
    >>> import numpy as np, vitrail
    >>> p = vitrail.Pattern((8, 8), np.arange(2), np.array([[1, 4], [6, 4]]),
    ...                     np.array([[1, 0, 0], [0, 0, 1]], np.float32), None,
    ...                     vitrail.Params())
    >>> color, alpha = render_mosaic(p, scale=2)
    >>> color.shape, alpha is None
    ((16, 16, 3), True)
    """
    p = pattern.params if params is None else params
    s = float(p.output_scale if scale is None else scale)
    if not np.isfinite(s) or s <= 0:
        raise ValueError(f"scale must be a positive number, not {scale!r}")
    d = voronoi_diagram(pattern.centres, pattern.shape) if diagram is None else diagram
    frame = _Frame(pattern, d, s)
    colors = pattern.colors.astype(np.float64)
    corner = None
    if p.glass_variation > 0:
        noise = _corner_noise(d, pattern.ids, p.seed)
        corner = np.clip(colors[:, None, :] + p.glass_variation * noise[..., None], 0.0, 1.0)
    spans = frame.spans(corner)
    half = _half_widths(d, colors, p, frame.mean_scale)
    plan = _Plan(
        spans=spans,
        ties=frame.ties(spans, corner, colors),
        shaded=corner is not None,
        half=half,
        glass_runs=frame.glass_runs(spans, half) if np.any(half > 0) else None,
        lead=lead_color_value(p, colors.shape[1]).astype(np.float32),
    )
    h_out, w_out = frame.out_shape
    out = np.empty((h_out, w_out, colors.shape[1]), np.float32)
    alpha_out = None if pattern.alpha is None else np.empty((h_out, w_out), np.float32)
    band = max(1, _BAND_PIXELS // w_out)
    for r0 in range(0, h_out, band):
        frame.draw_band(r0, min(r0 + band, h_out), plan, out, alpha_out)
    return out, alpha_out


def render_labels(
    pattern: Pattern, scale: float = 1.0, *, diagram: Diagram | None = None
) -> np.ndarray:
    """``(H_out, W_out) int32`` index of the cell under each output pixel at ``scale``.

    At scale 1 this equals the discrete Voronoi image of the pattern's sites (nearest site,
    ties to the lower index); at other scales it samples the analytic diagram.
    """
    d = voronoi_diagram(pattern.centres, pattern.shape) if diagram is None else diagram
    frame = _Frame(pattern, d, float(scale))
    spans = frame.spans(None)
    ties = frame.ties(spans, None, pattern.colors.astype(np.float64))
    labels = np.repeat(spans.cell, spans.count).astype(np.int32)
    labels[ties.pixel] = ties.cell
    return labels.reshape(frame.out_shape)


# --- the per-frame machinery -------------------------------------------------------------


@dataclass
class _Spans:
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
class _Ties:
    """Pixels settled by the tie rule: flat index, cell, and glass colour there."""

    pixel: np.ndarray
    cell: np.ndarray
    color: np.ndarray


@dataclass
class _Plan:
    """What a frame's bands are drawn from."""

    spans: _Spans
    ties: _Ties
    shaded: bool  # Gouraud glass (spans.a, spans.b) rather than flat cell colours
    half: np.ndarray  # (N, V) lead half-width of each cell edge, output px
    glass_runs: tuple[np.ndarray, np.ndarray] | None  # per span, no-lead columns [g0, g1)
    lead: np.ndarray  # (C,) float32 lead colour


class _Frame:
    """The diagram mapped to the output raster."""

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
        snap = np.abs(vy - centre) < _TIE
        vy[snap] = centre[snap]
        self.counts = diagram.counts
        cap = self.vertices.shape[1]
        t = np.arange(cap)[None, :]
        self.valid = t < self.counts[:, None]
        self.nxt = np.where(t + 1 < self.counts[:, None], t + 1, 0)

    # -- cells -------------------------------------------------------------------------
    def spans(self, corner: np.ndarray | None) -> _Spans:
        h_out, w_out = self.out_shape
        scan = _scan_convert(self.vertices, self.counts, self.nxt, h_out, corner)
        offset, r0, rows, xl, xr, al, ar = scan
        n = len(self.counts)
        cell = np.repeat(np.arange(n), rows)
        slot = np.arange(len(cell))
        row = r0[cell] + slot - offset[cell]
        # A span of zero length holds no pixel centre (exact hits are settled as ties) and
        # could sort on either side of its neighbour.
        keep = xr - xl > 1e-9
        cell, row, slot, xl, xr = cell[keep], row[keep], slot[keep], xl[keep], xr[keep]
        order = np.lexsort((0.5 * (xl + xr), row))
        cell, row, slot, xl, xr = cell[order], row[order], slot[order], xl[order], xr[order]
        first, count = self._pixel_runs(cell, row, xl)
        a = b = None
        if corner is not None:
            cl, cr = al[slot], ar[slot]
            length = xr - xl
            b64 = (cr - cl) / np.where(length > 0, length, 1.0)[:, None]
            a = (cl - b64 * xl[:, None]).astype(np.float32)
            b = b64.astype(np.float32)
        return _Spans(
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

    def _pixel_runs(self, cell, row, xl):
        """First pixel and pixel count of each sorted span; each row's counts sum to W_out."""
        w_out = self.out_shape[1]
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
                fwd = (j < w_out) & ~self._owns(right, left, rk, j)
                back = ~fwd & (j > 0) & self._owns(right, left, rk, j - 1)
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

    def _owns(self, a, b, row, col):
        """Whether site ``a`` wins output pixel (row, col) over site ``b``."""
        c = self.pattern.centres
        x = (np.asarray(col) + 0.5) / self.sx
        y = (np.asarray(row) + 0.5) / self.sy
        da = (x - c[a, 0]) ** 2 + (y - c[a, 1]) ** 2
        db = (x - c[b, 0]) ** 2 + (y - c[b, 1]) ** 2
        return (da < db) | ((da == db) & (a < b))

    def ties(self, spans: _Spans, corner, colors) -> _Ties:
        """Pixels where cells meet exactly on a pixel centre that the seams do not settle.

        A pixel centre on a horizontal edge belongs, by scan conversion, to the cell below;
        a centre on a vertex to whichever span holds it.  Both get the tie rule here.
        """
        h_out, w_out = self.out_shape
        v, valid, nxt = self.vertices, self.valid, self.nxt
        across = self.diagram.across
        pix_list, cand_list = [], []
        # Vertices on pixel centres: every cell that has the vertex is a candidate.
        px = v[..., 0] - 0.5
        py = v[..., 1] - 0.5
        on = valid & (np.abs(px - np.round(px)) < _TIE) & (np.abs(py - np.round(py)) < _TIE)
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
        flat = (np.abs(a[:, 1] - b[:, 1]) < _TIE) & (np.abs(yr - np.round(yr)) < _TIE)
        flat &= b[:, 0] < a[:, 0]  # runs right to left: the cell lies above the edge
        if flat.any():
            i, t, a, b = i[flat], t[flat], a[flat], b[flat]
            r = np.round(a[:, 1] - 0.5).astype(np.int64)
            c0 = np.ceil(b[:, 0] - 0.5 + _TIE).astype(np.int64)
            c1 = np.floor(a[:, 0] - 0.5 - _TIE).astype(np.int64) + 1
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
        if len(pix) == 0:
            return _Ties(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 1)))
        # Nearest candidate, ties to the lowest index, from exact distances.
        c = self.pattern.centres
        x = (pix % w_out + 0.5) / self.sx
        y = (pix // w_out + 0.5) / self.sy
        d2 = (x - c[cand, 0]) ** 2 + (y - c[cand, 1]) ** 2
        order = np.lexsort((cand, d2, pix))
        pix, cand = pix[order], cand[order]
        first = np.ones(len(pix), bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, cand = pix[first], cand[first]
        color = self._color_at(cand, pix, corner, colors)
        return _Ties(pix, cand, color)

    def _color_at(self, cell, pix, corner, colors):
        """Glass colour of ``cell`` at output pixel centres ``pix`` (Gouraud, section 5.2)."""
        if corner is None:
            return colors[cell].astype(np.float32)
        w_out = self.out_shape[1]
        p = np.stack([pix % w_out + 0.5, pix // w_out + 0.5], axis=1)
        # The pixel lies on the cell's boundary: interpolate along the nearest edge.
        v = self.vertices[cell]
        vn = np.take_along_axis(v, self.nxt[cell][..., None], axis=1)
        e = vn - v
        length2 = np.maximum((e**2).sum(axis=2), 1e-300)
        u = np.clip(((p[:, None, :] - v) * e).sum(axis=2) / length2, 0.0, 1.0)
        q = v + e * u[..., None]
        dist = ((q - p[:, None, :]) ** 2).sum(axis=2)
        dist[~self.valid[cell]] = np.inf
        t = np.argmin(dist, axis=1)
        rows = np.arange(len(cell))
        c0 = corner[cell, t]
        c1 = corner[cell, self.nxt[cell, t]]
        return (c0 + (c1 - c0) * u[rows, t][:, None]).astype(np.float32)

    # -- lead ----------------------------------------------------------------------------
    def edge_lines(self) -> tuple[np.ndarray, np.ndarray]:
        """Inward unit normals ``(N, V, 2)`` and offsets ``(N, V)`` of the cell edges.

        The distance of a point p from edge t of cell i, positive inside, is
        ``normal[i, t] . p - offset[i, t]`` (output pixels).
        """
        v = self.vertices
        e = np.take_along_axis(v, self.nxt[..., None], axis=1) - v
        length = np.hypot(e[..., 0], e[..., 1])
        # Positive orientation: the inside is on the left of each edge.
        inward = np.stack([-e[..., 1], e[..., 0]], axis=2)
        inward /= np.where(length > 0, length, 1.0)[..., None]
        return inward, (inward * v).sum(axis=2)

    def glass_runs(self, spans: _Spans, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per span, the columns [g0, g1) that no lead reaches (pure glass)."""
        v, valid = self.vertices, self.valid
        inward, line_offset = self.edge_lines()
        # Inset each edge by its half-width plus half a pixel (the anti-aliasing margin).
        inset = np.where(half > 0, half + 0.5, 0.0)
        inset_v, inset_a, inset_c = v, self.diagram.across, self.counts.copy()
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
        cap = inset_v.shape[1]
        t = np.arange(cap)[None, :]
        inset_nxt = np.where(t + 1 < inset_c[:, None], t + 1, 0)
        offset, r0, rows, gl, gr, _, _ = _scan_convert(
            inset_v, inset_c, inset_nxt, self.out_shape[0], None
        )
        n = len(self.counts)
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

    def draw_band(self, r0: int, r1: int, plan: _Plan, out, alpha_out) -> None:
        """Draw output rows [r0, r1) into ``out`` and ``alpha_out``."""
        pattern, spans, ties = self.pattern, plan.spans, plan.ties
        w_out = self.out_shape[1]
        s0, s1 = np.searchsorted(spans.row, [r0, r1])
        cell = spans.cell[s0:s1]
        count = spans.count[s0:s1]
        rows = r1 - r0
        c = pattern.colors.shape[1]
        if plan.shaded:
            glass = np.repeat(spans.a[s0:s1], count, axis=0).reshape(rows, w_out, c)
            slope = np.repeat(spans.b[s0:s1], count, axis=0).reshape(rows, w_out, c)
            xs = (np.arange(w_out, dtype=np.float32) + np.float32(0.5))[None, :, None]
            glass += slope * xs
            del slope
            np.clip(glass, 0.0, 1.0, out=glass)
            glass = glass.reshape(rows * w_out, c)
        else:
            glass = np.repeat(pattern.colors[cell], count, axis=0)
        base = r0 * w_out
        t0, t1 = np.searchsorted(ties.pixel, [base, r1 * w_out])
        tie_pix = ties.pixel[t0:t1] - base
        if len(tie_pix):
            glass[tie_pix] = ties.color[t0:t1]
        if plan.glass_runs is not None:
            self._draw_lead(s0, s1, r0, plan, glass)
        out[r0:r1] = glass.reshape(rows, w_out, c)
        if alpha_out is not None:
            alpha = np.repeat(pattern.alpha[cell], count)
            if len(tie_pix):
                alpha[tie_pix] = pattern.alpha[ties.cell[t0:t1]]
            alpha_out[r0:r1] = alpha.reshape(rows, w_out)

    def _draw_lead(self, s0: int, s1: int, r0: int, plan: _Plan, glass: np.ndarray) -> None:
        """Blend the lead into ``glass`` (band rows from r0, spans [s0, s1)), in place."""
        spans, half, lead = plan.spans, plan.half, plan.lead
        w_out = self.out_shape[1]
        g0, g1 = plan.glass_runs[0][s0:s1], plan.glass_runs[1][s0:s1]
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
        inward, cc = self.edge_lines()
        nx, ny = inward[..., 0], inward[..., 1]
        if _kernels.AVAILABLE:
            _kernels.lead_blend(
                start, length, pcell, prow, w_out, self.counts, np.ascontiguousarray(nx),
                np.ascontiguousarray(ny), cc, half, lead, glass,
            )  # fmt: skip
            return
        k_all = self.counts[pcell]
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


def _scan_convert(vertices, counts, nxt, height, corner):
    """Rows and x-extent of convex polygons at the pixel-centre rows y = r + 0.5.

    A polygon covers the rows whose centre is in [y_min, y_max); each such row meets one
    edge of its left chain (edges running up, y decreasing) and one of its right chain,
    each edge taking the rows in [its y_min, its y_max).  Returns, per polygon, the slot
    ``offset`` of its first row, first row ``r0`` and row count, and per slot the span
    ends ``xl``, ``xr`` and, with ``corner`` colours, the colours at those ends.
    """
    cap = vertices.shape[1]
    valid = np.arange(cap)[None, :] < counts[:, None]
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


def _half_widths(diagram: Diagram, colors: np.ndarray, params: Params, scale: float):
    """``(N, V)`` half-width of the lead on each cell edge, in output pixels."""
    across = diagram.across
    cap = across.shape[1]
    valid = np.arange(cap)[None, :] < diagram.counts[:, None]
    half = np.zeros(across.shape)
    i, t = np.nonzero(valid & (across >= 0))
    j = across[i, t]
    dc = np.sqrt(((colors[i] - colors[j]) ** 2).sum(axis=1))
    half[i, t] = 0.5 * scale * (params.lead_width + params.lead_contrast * dc)
    if params.border_lead:
        # The border has glass on one side only: its lead lies wholly inside the image.
        half[valid & (across < 0)] = scale * params.lead_width
    return half


_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser: a well-spread 64-bit hash of ``z`` (uint64, wraps)."""
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def _corner_noise(diagram: Diagram, ids: np.ndarray, seed: int) -> np.ndarray:
    """``(N, V)`` seeded random values in [-1, 1], one per cell corner.

    Corner t of cell i lies between its edges t - 1 and t; its value hashes the seed, the
    site ID of i and the IDs of the cells (or border sides) across those two edges.
    Corners much closer together than the cell is wide (the ends of a very short edge)
    are pulled towards a common value, so Gouraud shading has no steep ramp between them;
    the weights change smoothly with the geometry, so moving sites never makes glass
    flicker.
    """
    across, counts = diagram.across, diagram.counts
    n, cap = across.shape
    t = np.arange(cap)[None, :]
    valid = t < counts[:, None]
    prev = np.where(t == 0, counts[:, None] - 1, t - 1)
    before = np.take_along_axis(across, prev, axis=1)

    def identity(code):
        # Cells by their stable site ID; border sides (negative codes) apart from any ID.
        safe = np.where(code >= 0, code, 0)
        return np.where(code >= 0, ids[safe], (1 << 62) - code).astype(np.uint64)

    with np.errstate(over="ignore"):
        z = _mix(np.full((n, cap), seed, np.uint64) + _GOLDEN)
        z = _mix(z ^ ids.astype(np.uint64)[:, None])
        z = _mix(z ^ identity(before))
        z = _mix(z ^ identity(across))
    u = 2.0 * ((z >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))) - 1.0
    # Gaussian weights over the corner distances, on a quarter of the cell's size.
    v = diagram.vertices
    scale2 = (0.25**2) * np.maximum(diagram.areas(), 1e-12)
    d2 = ((v[:, :, None, :] - v[:, None, :, :]) ** 2).sum(axis=3)
    weight = np.exp(-d2 / scale2[:, None, None]) * valid[:, None, :]
    return (weight * u[:, None, :]).sum(axis=2) / weight.sum(axis=2)
