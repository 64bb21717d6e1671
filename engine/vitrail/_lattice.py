"""Initial positions of the sites (section 4.1): a jittered hexagonal lattice.

Without a density map the sites are the points of a hexagonal lattice of the given
interval, each moved by a seeded random jitter.  With a density map (bright = smaller
cells), a finer hexagonal lattice is thinned by a low-discrepancy threshold so that the
local interval follows the map, the paper's "partially change the densities".
"""

from __future__ import annotations

import math

import numpy as np

from ._pixels import ImageError

__all__ = ["cells_for_interval", "density_map", "hex_lattice_sites", "interval_for_cells"]

_HEX_AREA = math.sqrt(3.0) / 2.0  # area of a hexagonal cell of interval 1
# R2 low-discrepancy sequence constants (plastic number), for well-spread thinning.
_R2 = (0.7548776662466927, 0.5698402909980532)


def density_map(density, shape: tuple[int, int]) -> np.ndarray:
    """The user's density map as float32 ``(H, W)`` in [0, 1], checked against ``shape``."""
    d = np.asarray(density)
    if d.ndim == 3:
        d = d[..., :3].mean(axis=2) if d.shape[2] >= 3 else d[..., 0]
    if d.ndim != 2:
        raise ImageError(f"density map shape {np.shape(density)} is not (H, W) or (H, W, C)")
    if d.shape != tuple(shape):
        raise ImageError(
            f"density map is {d.shape[1]}x{d.shape[0]} but the image is {shape[1]}x{shape[0]}; "
            "give a density map of the same size as the image"
        )
    if d.dtype == np.uint8:
        return d.astype(np.float32) / 255.0
    if d.dtype == np.uint16:
        return d.astype(np.float32) / 65535.0
    d = d.astype(np.float32)
    if not np.isfinite(d).all():
        raise ImageError("density map contains NaN or infinite values")
    return np.clip(d, 0.0, 1.0)


def _spacing_factor(density: np.ndarray | None, shape: tuple[int, int], strength: float):
    """Per-pixel factor f in (0, 1]: the local interval is ``interval * f``."""
    if density is None or strength == 1.0:
        return None
    return 1.0 / (1.0 + (strength - 1.0) * density_map(density, shape))


def interval_for_cells(
    cells: int, shape: tuple[int, int], factor: np.ndarray | None = None
) -> float:
    """The lattice interval that gives about ``cells`` sites on an image of ``shape``."""
    h, w = shape
    if factor is None:
        area = float(h * w)
    else:  # sum of 1 / factor^2, in place in one float64 copy (the same numbers)
        a = factor.astype(np.float64)
        np.square(a, out=a)
        np.divide(1.0, a, out=a)
        area = float(a.sum())
    return math.sqrt(area / (_HEX_AREA * cells))


def cells_for_interval(interval: float, shape: tuple[int, int], factor=None) -> int:
    """About how many sites a lattice of ``interval`` puts on ``shape`` (the inverse of
    :func:`interval_for_cells`)."""
    area = float(shape[0] * shape[1]) if factor is None else float((factor**-2.0).sum())
    return max(1, int(round(area / (_HEX_AREA * interval**2))))


def _hex_points(interval: float, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Hexagonal lattice points covering the image, centred; returns (points, index pairs)."""
    h, w = shape
    dy = interval * _HEX_AREA
    rows = max(1, int(round(h / dy)))
    cols = max(1, int(round(w / interval)))
    y0 = (h - (rows - 1) * dy) / 2.0
    x0 = (w - (cols - 0.5) * interval) / 2.0 if rows > 1 else (w - (cols - 1) * interval) / 2.0
    j, i = np.meshgrid(np.arange(cols), np.arange(rows))
    x = x0 + j * interval + (i % 2) * (interval / 2.0 if rows > 1 else 0.0)
    y = y0 + i * dy
    pts = np.stack([x.ravel(), y.ravel()], axis=1)
    return pts, np.stack([i.ravel(), j.ravel()], axis=1)


def _lattice(
    interval: float, factor: np.ndarray | None, shape: tuple[int, int], jitter: float, seed: int
) -> np.ndarray:
    """One jittered lattice of ``interval`` (thinned by ``factor``), as unique pixels."""
    h, w = shape
    rng = np.random.default_rng(seed)
    if factor is None:
        pts, _ = _hex_points(interval, shape)
        local = np.full(len(pts), interval)
    else:
        fmin = float(factor.min())
        pts, ij = _hex_points(interval * fmin, shape)
        px = np.clip(pts[:, 0].astype(np.int64), 0, w - 1)
        py = np.clip(pts[:, 1].astype(np.int64), 0, h - 1)
        f = factor[py, px]
        keep_fraction = (fmin / f) ** 2
        u = np.mod(ij[:, 0] * _R2[0] + ij[:, 1] * _R2[1], 1.0)
        keep = u < keep_fraction
        pts = pts[keep]
        local = interval * f[keep]
    if jitter > 0:
        angle = rng.uniform(0.0, 2.0 * math.pi, len(pts))
        radius = np.sqrt(rng.uniform(0.0, 1.0, len(pts))) * jitter * local / 2.0
        pts = pts + np.stack([np.cos(angle), np.sin(angle)], axis=1) * radius[:, None]
    xy = np.empty((len(pts), 2), np.int64)
    xy[:, 0] = np.clip(np.floor(pts[:, 0]), 0, w - 1)
    xy[:, 1] = np.clip(np.floor(pts[:, 1]), 0, h - 1)
    _, first = np.unique(xy[:, 1] * w + xy[:, 0], return_index=True)
    return xy[np.sort(first)]


def _exactly(
    cells: int,
    interval: float,
    factor: np.ndarray | None,
    shape: tuple[int, int],
    jitter: float,
    seed: int,
) -> np.ndarray:
    """A lattice of exactly ``cells`` sites: the interval shrinks until the lattice has at
    least that many (jitter and rounding lose a few), then a seeded choice drops the
    extra ones, keeping the lattice order."""
    h, w = shape
    if cells > h * w:
        raise ImageError(
            f"cells={cells} is more than the {h * w} pixels of a {w}x{h} image; ask for at "
            f"most {h * w} cells"
        )
    xy = _lattice(interval, factor, shape, jitter, seed)
    for _ in range(12):
        if len(xy) >= cells:
            break
        interval *= math.sqrt(len(xy) / cells) * 0.99
        xy = _lattice(interval, factor, shape, jitter, seed)
    if len(xy) < cells:  # a lattice finer than the pixels: fill with free pixels
        free = np.setdiff1d(np.arange(h * w), xy[:, 1] * w + xy[:, 0])
        extra = np.random.default_rng([seed, 1]).choice(free, cells - len(xy), replace=False)
        xy = np.concatenate([xy, np.stack([extra % w, extra // w], axis=1)])
    if len(xy) > cells:
        drop = np.random.default_rng([seed, 2]).choice(len(xy), len(xy) - cells, replace=False)
        xy = np.delete(xy, drop, axis=0)
    return xy


def hex_lattice_sites(
    shape: tuple[int, int],
    *,
    interval: float,
    cells: int = 0,
    jitter: float = 0.0,
    seed: int = 0,
    density: np.ndarray | None = None,
    density_strength: float = 1.0,
    detail: np.ndarray | None = None,
    detail_strength: float = 0.0,
) -> np.ndarray:
    """Integer pixel positions ``(N, 2)`` (x = column, y = row) of the initial sites.

    ``cells`` > 0 overrides ``interval`` and gives exactly that many sites.  ``jitter`` is
    a fraction of the local interval: each site moves by up to ``jitter * interval / 2`` in
    a uniformly random direction.  Duplicate pixels are dropped (the first one is kept);
    the order is the lattice order, which becomes the site IDs.

    ``detail`` (an automatic detail map, :func:`vitrail._detail.detail_density`) divides the
    local spacing by ``1 + detail_strength * detail``, on top of the user's ``density``
    (their factors multiply).  It moves cells to the detail without adding any: with
    ``cells`` = 0 the count is the one ``interval`` and ``density`` alone would give.
    """
    factor = _spacing_factor(density, shape, density_strength)
    if detail is not None and detail_strength > 0:
        own = factor
        factor = 1.0 / (1.0 + detail_strength * detail.astype(np.float32))
        if own is not None:
            factor = factor * own
        if cells <= 0:  # the count of the lattice without the detail map
            cells = cells_for_interval(interval, shape, own)
            interval = interval_for_cells(cells, shape, factor)
            return _lattice(interval, factor, shape, jitter, seed)
    if cells > 0:
        interval = interval_for_cells(cells, shape, factor)
        return _exactly(cells, interval, factor, shape, jitter, seed)
    return _lattice(interval, factor, shape, jitter, seed)
