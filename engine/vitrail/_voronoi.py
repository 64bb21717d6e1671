"""Discrete Voronoi images (section 3.1) behind a small backend interface.

A discrete Voronoi image gives every pixel the index of its nearest site.  Sites sit at
pixel centres, so squared distances are integers and ties are exact; the tie rule, which
every backend follows, is: among equidistant sites the lowest index wins.  Sites are kept
in ID order, so this is also the lowest ID.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from . import _kernels

# scipy's submodules are imported where they are used (scipy.ndimage alone takes about
# 0.2 s): with numba, a still image's labels need neither the distance transform nor the
# k-d tree.

__all__ = ["VoronoiBackend", "CpuBackend", "tie_key", "KEY_SHIFT"]

# Distances and indices are combined into one int64 key, d^2 * 2^KEY_SHIFT + index,
# so one integer comparison applies "nearest, then lowest index".
KEY_SHIFT = 31


def tie_key(d2: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Combined ordering key of (squared distance, site index)."""
    return (d2.astype(np.int64) << KEY_SHIFT) | index.astype(np.int64)


class VoronoiBackend(Protocol):
    """What the optimiser needs from a backend."""

    name: str

    def labels(self, xy: np.ndarray, shape: tuple[int, int], exact_ties: bool = True) -> np.ndarray:
        """``(H, W) int32`` index of the nearest site of ``xy`` ``(N, 2)`` (x, y) per pixel.

        With ``exact_ties`` False, ties may go to any of the nearest sites (faster; the
        global step, being approximate anyway, uses that).
        """
        ...


class CpuBackend:
    """Exact labels on the CPU.

    With numba, :func:`compiled_labels` (a grid of sites; the tie rule costs nothing).
    Without it, scipy's Euclidean distance transform, then the tie rule.  Both honour the
    tie rule always, ``exact_ties`` False included, so both give the same labels.
    """

    name = "cpu"
    #: Labels with ``exact_ties`` False are the exact ones (the global step keeps them).
    exact_ties_always = True

    def labels(self, xy: np.ndarray, shape: tuple[int, int], exact_ties: bool = True) -> np.ndarray:
        h, w = shape
        xy = np.asarray(xy, np.int64)
        if _kernels.AVAILABLE and len(xy):
            return compiled_labels(xy, (h, w))
        # Site pixel -> lowest index sitting on it (reverse order, so the lowest writes last).
        owner = np.full((h, w), -1, np.int32)
        owner[xy[::-1, 1], xy[::-1, 0]] = np.arange(len(xy) - 1, -1, -1, dtype=np.int32)
        if len(xy) == 1:
            return np.zeros((h, w), np.int32)
        from scipy import ndimage

        nearest = ndimage.distance_transform_edt(
            owner < 0, return_distances=False, return_indices=True
        )
        labels = owner[nearest[0], nearest[1]]
        del nearest
        # Ties follow the rule even where ``exact_ties`` is False: the compiled labels
        # do (at no cost), and the same sites must give the same mosaic either way.
        return apply_tie_rule(labels, xy)


def compiled_labels(xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Exact labels with the tie rule by :func:`vitrail._kernels.nearest_labels`."""
    h, w = shape
    xy = np.ascontiguousarray(xy, np.int64)
    # Buckets of about the site spacing: some ten candidates per pixel, each a branch-free
    # step, and few buckets to set up (half the spacing was slower).
    grid = _kernels.Grid(xy, (h, w), np.sqrt(h * w / len(xy)))
    out = np.empty(h * w, np.int32)
    _kernels.nearest_labels(xy, h, w, grid.head, grid.nxt, grid.size, grid.gw, grid.gh, out)
    return out.reshape(h, w)


def _boundary(labels: np.ndarray) -> np.ndarray:
    """Pixels with a different label among their 8 neighbours."""
    b = np.zeros(labels.shape, bool)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = labels[max(dy, 0) :, max(dx, 0) : labels.shape[1] + min(dx, 0)]
        c = labels[: labels.shape[0] - dy, max(-dx, 0) : labels.shape[1] - max(dx, 0)]
        diff = a != c
        b[max(dy, 0) :, max(dx, 0) : labels.shape[1] + min(dx, 0)] |= diff
        b[: labels.shape[0] - dy, max(-dx, 0) : labels.shape[1] - max(dx, 0)] |= diff
    return b


def triangulate(points: np.ndarray):
    """scipy's Delaunay triangulation of distinct (N, 2) float64 ``points``.

    qhull's default options (``Qt``: cocircular sites are triangulated) take about half
    the time of the ``QJ`` joggle (30,000 sites: 0.24 against 0.41 s); sets those refuse,
    such as sites all on one line, are joggled.  Either way every pair of sites whose
    Voronoi cells share an edge is an edge of the triangulation.
    """
    from scipy.spatial import Delaunay, QhullError

    try:
        return Delaunay(points)
    except (QhullError, ValueError):
        return Delaunay(points, qhull_options="QJ")


def site_neighbours(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Delaunay neighbours of every site, as CSR ``(indptr (N+1,), indices)``.

    Two sites whose Voronoi cells share an edge are Delaunay neighbours.  Small or
    degenerate sets make every site a neighbour of every other.  A duplicate site gets the
    neighbours of the lowest index at its position (it owns no pixels itself).
    """
    xy = np.asarray(xy, np.int64)
    n = len(xy)
    _, first, inverse = np.unique(
        xy[:, 0] + (xy[:, 1] << 32), return_index=True, return_inverse=True
    )
    inverse = inverse.ravel()
    m = len(first)
    tri = None
    if m > 8:
        try:
            tri = triangulate(xy[first].astype(np.float64))
        except Exception:  # qhull refuses some inputs; fall back to "everyone"
            if n > 4000:
                raise
    if tri is None:
        return np.arange(0, n * n + 1, n), np.tile(np.arange(n), n)
    u_ptr, u_idx = tri.vertex_neighbor_vertices
    deg = np.diff(u_ptr)[inverse]
    indptr = np.concatenate([[0], np.cumsum(deg)])
    starts = np.repeat(u_ptr[:-1][inverse], deg)
    within = np.arange(indptr[-1]) - np.repeat(indptr[:-1], deg)
    return indptr, first[u_idx[starts + within]]


def _expand(indptr: np.ndarray, indices: np.ndarray, rows: np.ndarray):
    """For each entry of ``rows``, its CSR neighbours: (position in rows, neighbour)."""
    deg = indptr[rows + 1] - indptr[rows]
    owner = np.repeat(np.arange(len(rows)), deg)
    within = np.arange(len(owner)) - np.repeat(np.cumsum(deg) - deg, deg)
    return owner, indices[indptr[rows][owner] + within]


def _min_over(ys, xs, start, owner, cand, xy):
    """Per pixel, the minimum tie key over ``start`` and the candidates ``cand[owner == i]``."""
    best = tie_key((xy[start, 0] - xs) ** 2 + (xy[start, 1] - ys) ** 2, start)
    key = tie_key((xy[cand, 0] - xs[owner]) ** 2 + (xy[cand, 1] - ys[owner]) ** 2, cand)
    # owner is sorted and every pixel has candidates, so groups are contiguous runs.
    group_start = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
    best = np.minimum(best, np.minimum.reduceat(key, group_start))
    label = (best & ((1 << KEY_SHIFT) - 1)).astype(np.int32)
    d2 = best >> KEY_SHIFT
    tied = np.zeros(len(ys), bool)
    tied[owner[((key >> KEY_SHIFT) == d2[owner]) & (cand != label[owner])]] = True
    return label, tied


def apply_tie_rule(labels: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Make boundary pixels follow the tie rule (nearest, then lowest index), in place.

    The distance transform picks *some* nearest site.  A pixel whose eight neighbours all
    share its label has a unique nearest site, so only boundary pixels are checked, first
    against the Delaunay neighbours of their site.  Where that finds a tie, every site at
    the same distance is found with a k-d tree (cocircular sites need not be Delaunay
    neighbours of each other) and the lowest index wins.
    """
    ys, xs = np.nonzero(_boundary(labels))
    if len(ys) == 0:
        return labels
    xy = np.asarray(xy, np.int64)
    indptr, indices = site_neighbours(xy)
    ys = ys.astype(np.int64)
    xs = xs.astype(np.int64)
    own = labels[ys, xs]
    owner, cand = _expand(indptr, indices, own)
    best, tied = _min_over(ys, xs, own, owner, cand, xy)
    if tied.any():
        t = np.nonzero(tied)[0]
        best[t] = _lowest_equidistant(xs[t], ys[t], best[t], xy)
    labels[ys, xs] = best
    return labels


def _lowest_equidistant(xs, ys, nearest, xy):
    """Lowest index among all sites exactly as near to each pixel as ``nearest``."""
    n = len(xy)
    from scipy.spatial import cKDTree

    d2 = (xy[nearest, 0] - xs) ** 2 + (xy[nearest, 1] - ys) ** 2
    tree = cKDTree(xy.astype(np.float64))
    pts = np.stack([xs, ys], axis=1).astype(np.float64)
    k = min(8, n)
    _, idx = tree.query(pts, k=k, distance_upper_bound=np.inf)
    idx = idx.reshape(len(xs), k)
    cand_d2 = (xy[idx, 0] - xs[:, None]) ** 2 + (xy[idx, 1] - ys[:, None]) ** 2
    same = cand_d2 == d2[:, None]
    out = np.where(same, idx, n).min(axis=1)
    out = np.minimum(out, nearest)
    # More than k sites at the same distance (or k is all of them): ask for every one.
    crowded = np.nonzero(same.all(axis=1) & (k < n))[0]
    for i in crowded:
        ball = tree.query_ball_point(pts[i], np.sqrt(d2[i]) + 1e-6)
        ball = np.asarray(ball, np.int64)
        ball_d2 = (xy[ball, 0] - xs[i]) ** 2 + (xy[ball, 1] - ys[i]) ** 2
        out[i] = ball[ball_d2 == d2[i]].min()
    return out.astype(np.int32)


def brute_force_labels(xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Reference labels by comparing every pixel with every site (tests, tiny images)."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    xy = np.asarray(xy, np.int64)
    d2 = (xx[..., None] - xy[:, 0]) ** 2 + (yy[..., None] - xy[:, 1]) ** 2
    key = tie_key(d2, np.arange(len(xy))[None, None, :])
    return np.argmin(key, axis=2).astype(np.int32)
