"""Rendering the mosaic with the effects of section 5.2: lead lines and glass.

Everything is drawn from the analytic diagram (section 5.1), so the mosaic can be rendered
at any output scale without re-optimising: the diagram is mapped to the output pixels
(:class:`vitrail._raster.Raster`; at scale 1 the mosaic lines up pixel for pixel with the
input), then drawn in bands of rows by three passes:

1. *Cells* (section 5.1, :mod:`vitrail._cells`).  Each cell polygon is scan-converted row
   by row into spans that tile the row; seam pixels and pixel centres where cells meet
   exactly get the tie rule of :mod:`vitrail._voronoi` (nearer site, then lower index),
   so at scale 1 the labels equal the discrete Voronoi image of sections 3-4 and the flat
   mosaic is reproduced exactly.
2. *Glass* (section 5.2, here).  Each corner of each cell gets the cell colour plus a
   seeded random brightness offset in [-glass_variation, glass_variation]; the cell is
   Gouraud shaded from its corners (interpolated down the polygon's left and right edges,
   then across each span).  The offset of a corner is a hash of the seed, the cell's site
   ID and the IDs of the two cells across its two edges, so it does not change when other
   sites move, and animation frames keep their glass.
3. *Lead* (section 5.2, equation 2, :mod:`vitrail._lead`).  Each shared edge is lead of
   width ``lead_width + lead_contrast * D_color`` centred on it, each cell drawing the
   half on its side, anti-aliased by the exact overlap of a one-pixel box with the band;
   with ``border_lead`` the image border gets lead of width ``lead_width`` inside the
   image.

Widths are in input pixels and scale with the output.  Lead takes the opacity of the cell
it lies in, so transparent parts of the image stay transparent.

With numba (:mod:`vitrail._kernels`) the passes are compiled loops over the cells and
rows, with the numpy code's very operations, so the pixels are the same bit for bit; the
rows are then drawn all at once, in place, pieces of rows on several threads
(:func:`vitrail._kernels.in_parallel`; each pixel is drawn by one, so the thread count
changes nothing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels
from ._cells import Spans, Ties, cell_spans, tie_pixels
from ._diagram import Diagram, voronoi_diagram
from ._lead import draw_lead, glass_runs, half_widths
from ._pattern import Pattern
from ._pixels import ImageError
from ._raster import Raster, output_shape
from .schema import Params, color_to_rgb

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
    raster = Raster(pattern, d, s)
    colors = pattern.colors.astype(np.float64)
    corner = glass_corners(d, pattern, p, colors)
    spans = cell_spans(raster, corner)
    half = half_widths(d, colors, p, raster.mean_scale)
    plan = _Plan(
        spans=spans,
        ties=tie_pixels(raster, spans, corner, colors),
        shaded=corner is not None,
        half=half,
        glass_runs=glass_runs(raster, spans, half) if np.any(half > 0) else None,
        lead=lead_color_value(p, colors.shape[1]).astype(np.float32),
    )
    h_out, w_out = raster.out_shape
    out = np.empty((h_out, w_out, colors.shape[1]), np.float32)
    alpha_out = None if pattern.alpha is None else np.empty((h_out, w_out), np.float32)
    if _kernels.AVAILABLE:  # no temporaries: every row at once, in place
        _draw_rows(raster, plan, out, alpha_out)
        return out, alpha_out
    band = max(1, _BAND_PIXELS // w_out)
    for r0 in range(0, h_out, band):
        _draw_band(raster, plan, r0, min(r0 + band, h_out), out, alpha_out)
    return out, alpha_out


def render_labels(
    pattern: Pattern, scale: float = 1.0, *, diagram: Diagram | None = None
) -> np.ndarray:
    """``(H_out, W_out) int32`` index of the cell under each output pixel at ``scale``.

    At scale 1 this equals the discrete Voronoi image of the pattern's sites (nearest site,
    ties to the lower index); at other scales it samples the analytic diagram.
    """
    d = voronoi_diagram(pattern.centres, pattern.shape) if diagram is None else diagram
    raster = Raster(pattern, d, float(scale))
    spans = cell_spans(raster, None)
    ties = tie_pixels(raster, spans, None, pattern.colors.astype(np.float64))
    labels = np.repeat(spans.cell, spans.count).astype(np.int32)
    labels[ties.pixel] = ties.cell
    return labels.reshape(raster.out_shape)


# --- drawing the bands -------------------------------------------------------------------


@dataclass
class _Plan:
    """What a mosaic's bands are drawn from."""

    spans: Spans
    ties: Ties
    shaded: bool  # Gouraud glass (spans.a, spans.b) rather than flat cell colours
    half: np.ndarray  # (N, V) lead half-width of each cell edge, output px
    glass_runs: tuple[np.ndarray, np.ndarray] | None  # per span, no-lead columns [g0, g1)
    lead: np.ndarray  # (C,) float32 lead colour


def _draw_rows(raster: Raster, plan: _Plan, out, alpha_out) -> None:
    """:func:`_draw_band` for all rows at once, compiled (:func:`_kernels.draw_rows`),
    pieces of rows on :func:`vitrail._kernels.threads` threads."""
    pattern, spans, ties = raster.pattern, plan.spans, plan.ties
    h_out, w_out = raster.out_shape
    c = pattern.colors.shape[1]
    row_start = np.searchsorted(spans.row, np.arange(h_out + 1))
    none = np.zeros((0, c), np.float32)
    no_run = np.zeros(0, np.int64)
    g0, g1 = plan.glass_runs if plan.glass_runs is not None else (no_run, no_run)
    nx, ny, cc = raster.lead_lines()
    tie_color = np.asarray(ties.color, np.float32)
    alpha = np.zeros(0, np.float32) if alpha_out is None else pattern.alpha
    alpha_flat = np.zeros(0, np.float32) if alpha_out is None else alpha_out.reshape(-1)
    glass = out.reshape(h_out * w_out, c)

    def draw(lo: int, hi: int) -> None:
        _kernels.draw_rows(
            lo, hi, row_start, spans.first, spans.count, spans.cell,
            spans.a if plan.shaded else none, spans.b if plan.shaded else none,
            pattern.colors, ties.pixel, tie_color, ties.cell, alpha, g0, g1, raster.counts,
            nx, ny, cc, plan.half, plan.lead, glass, alpha_flat,
        )  # fmt: skip

    _kernels.in_parallel(draw, h_out)


def _draw_band(raster: Raster, plan: _Plan, r0: int, r1: int, out, alpha_out) -> None:
    """Draw output rows [r0, r1) into ``out`` and ``alpha_out`` (the numpy code)."""
    pattern, spans, ties = raster.pattern, plan.spans, plan.ties
    w_out = raster.out_shape[1]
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
        draw_lead(raster, spans, s0, s1, r0, plan.half, plan.glass_runs, plan.lead, glass)
    out[r0:r1] = glass.reshape(rows, w_out, c)
    if alpha_out is not None:
        alpha = np.repeat(pattern.alpha[cell], count)
        if len(tie_pix):
            alpha[tie_pix] = pattern.alpha[ties.cell[t0:t1]]
        alpha_out[r0:r1] = alpha.reshape(rows, w_out)


# --- glass (section 5.2) -----------------------------------------------------------------


def glass_corners(
    diagram: Diagram, pattern: Pattern, params: Params, colors: np.ndarray
) -> np.ndarray | None:
    """``(N, V, C) float64`` glass colour at each cell corner, or None for flat glass.

    The cell colour plus ``glass_variation`` times the corner's seeded noise
    (:func:`_corner_noise`), clipped to [0, 1]; the CPU and GL renderers shade from it.
    """
    if params.glass_variation <= 0:
        return None
    noise = _corner_noise(diagram, pattern.ids, params.seed)
    return np.clip(colors[:, None, :] + params.glass_variation * noise[..., None], 0.0, 1.0)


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
    if _kernels.AVAILABLE and cap <= 128:  # the same steps, cell by cell (numba)
        with np.errstate(over="ignore"):
            z0 = _mix(np.full(1, seed, np.uint64) + _GOLDEN)[0]
        v = np.ascontiguousarray(diagram.vertices, np.float64)
        c = np.asarray(counts, np.int64)
        u = np.empty((n, cap))
        arg = _kernels.corner_exponents(
            v, c, np.ascontiguousarray(across, np.int64), np.asarray(ids, np.int64), z0, u
        )
        noise = np.empty((n, cap))
        _kernels.corner_weights(v, c, u, np.exp(arg), noise)  # numpy's exp, as below
        return noise
    t = np.arange(cap)[None, :]
    valid, _ = diagram.slots()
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
