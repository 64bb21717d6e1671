"""Vector export of the mosaic: the window as SVG, and a cutting pattern for glaziers.

Both are drawn from the analytic diagram (section 5.1) in input pixel coordinates
(``viewBox="0 0 W H"``); ``output_scale`` only sets the nominal size.

* :func:`mosaic_svg`: one filled polygon per cell (the glass, in the cell colour), then one
  line per shared edge with its lead width from equation 2 and round caps, so lines meet
  at the junctions without gaps; the lead is clipped to the image, and with
  ``border_lead`` a frame of width ``lead_width`` runs inside the border, as in the raster
  render.  The glass is flat: SVG 1.1 has no Gouraud shading.
* :func:`cutting_pattern_svg`: what a glazier cuts from.  Cell outlines, in each piece the
  number of its glass colour, and a legend below the pattern of the colours quantised to
  ``palette_size`` (:func:`quantise_palette`), with the number of pieces of each.
"""

from __future__ import annotations

import os

import numpy as np

from ._diagram import Diagram, voronoi_diagram
from ._pattern import Pattern, write_atomic
from ._render import lead_color_value, lead_widths
from .schema import Params

__all__ = [
    "cutting_pattern_svg",
    "mosaic_svg",
    "quantise_palette",
    "save_cutting_pattern_svg",
    "save_mosaic_svg",
]

_HEADER = '<?xml version="1.0" encoding="UTF-8" standalone="no"?>\n'
_SVG_NS = "http://www.w3.org/2000/svg"


def _num(v: float) -> str:
    """A coordinate with at most 3 decimals and no trailing zeros."""
    s = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _points(polygon: np.ndarray) -> str:
    return " ".join(f"{_num(x)},{_num(y)}" for x, y in polygon)


def _hex(color: np.ndarray) -> str:
    """``#rrggbb`` of a grey (1,) or RGB (3,) colour in [0, 1]."""
    c = np.clip(np.asarray(color, np.float64), 0.0, 1.0)
    rgb = np.repeat(c, 3) if len(c) == 1 else c[:3]
    return "#" + "".join(f"{int(round(v * 255)):02x}" for v in rgb)


def _open_svg(width: float, height: float, view_w: float, view_h: float, title: str) -> list:
    from xml.sax.saxutils import escape  # here: it imports urllib and tempfile (some 10 ms)

    return [
        _HEADER,
        f'<svg xmlns="{_SVG_NS}" version="1.1" width="{_num(width)}" height="{_num(height)}" '
        f'viewBox="0 0 {_num(view_w)} {_num(view_h)}">\n',
        f"<title>{escape(title)}</title>\n",
    ]


def mosaic_svg(
    pattern: Pattern, params: Params | None = None, *, diagram: Diagram | None = None
) -> str:
    """The mosaic of ``pattern`` as an SVG document.

    Parameters
    ----------
    pattern : Pattern
        Sites and cell colours.
    params : Params, optional
        ``lead_width``, ``lead_contrast``, ``lead_color``, ``border_lead`` and
        ``output_scale``; default ``pattern.params``.
    diagram : Diagram, optional
        The analytic diagram of ``pattern``, if already computed.

    Returns
    -------
    str
        SVG 1.1: group ``glass`` holds one ``polygon`` per cell (``id="cell-<site id>"``),
        group ``lead`` one ``line`` per shared edge of non-zero width, with
        ``stroke-width`` from equation 2, and the border frame.

    Examples
    --------
    >>> import numpy as np, vitrail, xml.etree.ElementTree as ET
    >>> p = vitrail.Pattern((8, 8), np.arange(2), np.array([[1, 4], [6, 4]]),
    ...                     np.array([[1, 0, 0], [0, 0, 1]], np.float32), None,
    ...                     vitrail.Params())
    >>> root = ET.fromstring(mosaic_svg(p))
    >>> len(root.findall(".//{http://www.w3.org/2000/svg}polygon"))
    2
    """
    p = pattern.params if params is None else params
    d = voronoi_diagram(pattern.centres, pattern.shape) if diagram is None else diagram
    h, w = pattern.shape
    s = p.output_scale
    lead = _hex(lead_color_value(p, pattern.colors.shape[1]))
    out = _open_svg(w * s, h * s, w, h, "vitrail mosaic")
    out.append(
        f'<defs><clipPath id="frame"><rect x="0" y="0" width="{w}" height="{h}"/>'
        "</clipPath></defs>\n"
    )
    out.append('<g id="glass" stroke="none">\n')
    for i in range(len(d)):
        opacity = ""
        if pattern.alpha is not None:
            opacity = f' fill-opacity="{_num(float(pattern.alpha[i]))}"'
        out.append(
            f'<polygon id="cell-{int(pattern.ids[i])}" points="{_points(d.polygon(i))}" '
            f'fill="{_hex(pattern.colors[i])}"{opacity}/>\n'
        )
    out.append("</g>\n")
    widths = lead_widths(d, pattern.colors, p)
    out.append(
        f'<g id="lead" fill="none" stroke="{lead}" stroke-linecap="round" '
        'clip-path="url(#frame)">\n'
    )
    for (i, j), (a, b), width in zip(d.edges, d.edge_points, widths, strict=True):
        if width <= 0:
            continue
        out.append(
            f'<line x1="{_num(a[0])}" y1="{_num(a[1])}" x2="{_num(b[0])}" y2="{_num(b[1])}" '
            f'stroke-width="{_num(width)}" data-cells="{int(pattern.ids[i])} '
            f'{int(pattern.ids[j])}"/>\n'
        )
    if p.border_lead and p.lead_width > 0:
        # Centred on the border and clipped: lead_width of it shows inside the image.
        out.append(
            f'<rect id="border" x="0" y="0" width="{w}" height="{h}" '
            f'stroke-width="{_num(2 * p.lead_width)}" stroke-linejoin="miter"/>\n'
        )
    out.append("</g>\n</svg>\n")
    return "".join(out)


def quantise_palette(
    colors: np.ndarray,
    size: int,
    *,
    weights: np.ndarray | None = None,
    seed: int = 0,
    iterations: int = 50,
) -> tuple[np.ndarray, np.ndarray]:
    """Quantise cell colours to at most ``size`` glass colours (weighted k-means).

    Parameters
    ----------
    colors : (N, C) array
        Colours in [0, 1].
    size : int
        Largest number of palette colours, at least 1.
    weights : (N,) array, optional
        Weight of each colour, e.g. the cell areas, so large pieces pull harder.
    seed : int
        Seed of the k-means++ start; the same inputs give the same palette.
    iterations : int
        Most Lloyd iterations.

    Returns
    -------
    palette : (K, C) float64
        K <= size colours, darkest first (by Rec. 601 luma).
    index : (N,) int64
        The palette entry of each colour.

    Raises
    ------
    ValueError
        If ``size`` < 1 or ``colors`` is empty.
    """
    x = np.asarray(colors, np.float64)
    if x.ndim != 2 or len(x) == 0:
        raise ValueError(f"colors must be a non-empty (N, C) array, not shape {x.shape}")
    if size < 1:
        raise ValueError(f"size must be at least 1, not {size}")
    wt = np.ones(len(x)) if weights is None else np.asarray(weights, np.float64)
    unique, inverse = np.unique(x, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    if len(unique) <= size:
        centres, index = unique, inverse
    else:
        # k-means over the distinct colours, each weighted by the total weight it carries.
        from scipy.cluster.vq import vq  # only a palette pays scipy.cluster's import

        uw = np.bincount(inverse, wt, len(unique))
        centres = _kmeans_pp(unique, uw, size, np.random.default_rng(seed))
        label = np.zeros(len(unique), np.int64)
        for it in range(iterations):
            # scipy's vq finds each colour's nearest centre in C, one colour at a time, so
            # no (N, K, C) array of differences is made: 30k colours x 256 centres took
            # 16 s and 430 MB by broadcasting.  Ties go to the lowest centre, as argmin's.
            new, dist = vq(unique, centres, check_finite=False)
            new = new.astype(np.int64)
            if it > 0 and np.array_equal(new, label):
                break
            label = new
            mass = np.bincount(label, uw, size)
            for c in range(x.shape[1]):
                total = np.bincount(label, uw * unique[:, c], size)
                centres[:, c] = np.where(mass > 0, total / np.where(mass > 0, mass, 1), 0)
            empty = mass <= 0
            if empty.any():
                # Restart an empty cluster at the colour worst served by the others.
                far = np.argsort(-dist)[: int(empty.sum())]
                centres[empty] = unique[far]
        used = np.unique(label)
        remap = np.full(size, -1, np.int64)
        remap[used] = np.arange(len(used))
        centres, index = centres[used], remap[label][inverse]
    luma = centres @ np.array([0.299, 0.587, 0.114]) if centres.shape[1] == 3 else centres[:, 0]
    order = np.argsort(luma, kind="stable")
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    return centres[order], rank[index]


def _kmeans_pp(x: np.ndarray, weights: np.ndarray, k: int, rng: np.random.Generator):
    """k-means++ start: each new centre drawn with probability weight * distance^2."""
    centres = [x[rng.choice(len(x), p=weights / weights.sum())]]
    d2 = ((x - centres[0]) ** 2).sum(axis=1)
    for _ in range(1, k):
        p = weights * d2
        if p.sum() <= 0:
            break
        centres.append(x[rng.choice(len(x), p=p / p.sum())])
        d2 = np.minimum(d2, ((x - centres[-1]) ** 2).sum(axis=1))
    c = np.array(centres)
    if len(c) < k:
        c = np.vstack([c, np.repeat(c[-1:], k - len(c), axis=0)])
    return c


def _centroids(diagram: Diagram) -> tuple[np.ndarray, np.ndarray]:
    """Centroid ``(N, 2)`` and inradius estimate 2 * area / perimeter ``(N,)`` of the cells."""
    v = diagram.vertices
    valid, _ = diagram.slots()
    nxt = diagram.edge_ends()
    cross = np.where(valid, v[..., 0] * nxt[..., 1] - nxt[..., 0] * v[..., 1], 0.0)
    area = 0.5 * cross.sum(axis=1)
    cx = ((v[..., 0] + nxt[..., 0]) * cross).sum(axis=1) / (6 * area)
    cy = ((v[..., 1] + nxt[..., 1]) * cross).sum(axis=1) / (6 * area)
    perimeter = np.where(valid, np.hypot(*(nxt - v).transpose(2, 0, 1)), 0.0).sum(axis=1)
    return np.stack([cx, cy], axis=1), 2 * area / perimeter


def cutting_pattern_svg(
    pattern: Pattern, params: Params | None = None, *, diagram: Diagram | None = None
) -> str:
    """A cutting pattern of ``pattern``: numbered pieces and a legend of glass colours.

    Parameters
    ----------
    pattern : Pattern
        Sites and cell colours.
    params : Params, optional
        ``palette_size``, ``seed`` and ``output_scale``; default ``pattern.params``.
    diagram : Diagram, optional
        The analytic diagram of ``pattern``, if already computed.

    Returns
    -------
    str
        SVG 1.1: group ``pieces`` holds one outlined ``polygon`` per cell
        (``id="piece-<site id>"``, ``data-glass="<number>"``), group ``numbers`` the
        glass number of each piece at its centroid, and group ``legend`` one swatch per
        glass colour with its number, ``#rrggbb`` and piece count.
    """
    p = pattern.params if params is None else params
    d = voronoi_diagram(pattern.centres, pattern.shape) if diagram is None else diagram
    h, w = pattern.shape
    areas = d.areas()
    palette, index = quantise_palette(pattern.colors, p.palette_size, weights=areas, seed=p.seed)
    centre, inradius = _centroids(d)
    line = max(0.25, max(w, h) / 1500)
    # Legend rows below the pattern, sized for reading next to the whole window.
    unit = max(w, h) / 40
    column = 8 * unit
    per_row = max(1, int(w // column))
    rows = -(-len(palette) // per_row)
    legend_h = unit * (1.5 * rows + 1.5)
    s = p.output_scale
    out = _open_svg(w * s, (h + legend_h) * s, w, h + legend_h, "vitrail cutting pattern")
    out.append(
        f'<rect id="background" x="0" y="0" width="{w}" height="{_num(h + legend_h)}" '
        'fill="#ffffff"/>\n'
    )
    out.append(f'<g id="pieces" fill="#ffffff" stroke="#000000" stroke-width="{_num(line)}">\n')
    for i in range(len(d)):
        out.append(
            f'<polygon id="piece-{int(pattern.ids[i])}" data-glass="{int(index[i]) + 1}" '
            f'points="{_points(d.polygon(i))}"/>\n'
        )
    out.append("</g>\n")
    out.append('<g id="numbers" font-family="sans-serif" text-anchor="middle" fill="#000000">\n')
    for i in range(len(d)):
        label = str(int(index[i]) + 1)
        # Fit the number in the piece's inscribed circle.
        size = max(0.5, min(1.1 * inradius[i], 2.2 * inradius[i] / max(len(label), 1)))
        out.append(
            f'<text x="{_num(centre[i, 0])}" y="{_num(centre[i, 1] + 0.35 * size)}" '
            f'font-size="{_num(size)}">{label}</text>\n'
        )
    out.append("</g>\n")
    counts = np.bincount(index, minlength=len(palette))
    out.append(
        f'<g id="legend" font-family="sans-serif" font-size="{_num(0.6 * unit)}" fill="#000000">\n'
    )
    for k, color in enumerate(palette):
        x = (k % per_row) * column + 0.5 * unit
        y = h + unit * (0.75 + 1.5 * (k // per_row))
        hexc = _hex(color)
        out.append(
            f'<g id="glass-{k + 1}"><rect x="{_num(x)}" y="{_num(y)}" width="{_num(unit)}" '
            f'height="{_num(unit)}" fill="{hexc}" stroke="#000000" '
            f'stroke-width="{_num(line)}"/>'
            f'<text x="{_num(x + 1.3 * unit)}" y="{_num(y + 0.75 * unit)}">'
            f"{k + 1}: {hexc} ({int(counts[k])})</text></g>\n"
        )
    out.append("</g>\n</svg>\n")
    return "".join(out)


def save_mosaic_svg(
    path: str | os.PathLike, pattern: Pattern, params: Params | None = None
) -> None:
    """Write :func:`mosaic_svg` to ``path`` atomically (a failure leaves any old file)."""
    write_atomic(path, mosaic_svg(pattern, params).encode("utf-8"))


def save_cutting_pattern_svg(
    path: str | os.PathLike, pattern: Pattern, params: Params | None = None
) -> None:
    """Write :func:`cutting_pattern_svg` to ``path`` atomically."""
    write_atomic(path, cutting_pattern_svg(pattern, params).encode("utf-8"))
