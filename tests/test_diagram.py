"""The analytic Voronoi diagram (section 5.1) and the cell labels drawn from it."""

from __future__ import annotations

import numpy as np
import pytest

import vitrail
from vitrail._diagram import BORDER_TOP, voronoi_diagram
from vitrail._lattice import hex_lattice_sites
from vitrail._render import render_labels
from vitrail._voronoi import CpuBackend, brute_force_labels


def random_xy(shape, n, seed):
    h, w = shape
    idx = np.random.default_rng(seed).choice(h * w, n, replace=False)
    return np.stack([idx % w, idx // w], axis=1)


def grid_xy(shape, step_x, step_y, offset=(0, 0)):
    h, w = shape
    xs, ys = np.meshgrid(np.arange(offset[0], w, step_x), np.arange(offset[1], h, step_y))
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


# (name, shape, integer pixel sites): random sets and the degenerate layouts.
SITE_SETS = [
    ("random-10", (30, 40), random_xy((30, 40), 10, 0)),
    ("random-60", (33, 47), random_xy((33, 47), 60, 1)),
    ("random-400", (50, 60), random_xy((50, 60), 400, 2)),
    ("dense", (20, 25), random_xy((20, 25), 250, 3)),
    ("every-pixel", (6, 7), grid_xy((6, 7), 1, 1)),
    ("one", (10, 12), np.array([[3, 7]])),
    ("one-corner", (10, 12), np.array([[0, 0]])),
    ("two-row", (10, 12), np.array([[1, 4], [10, 4]])),
    ("two-column", (10, 12), np.array([[5, 0], [5, 9]])),
    ("two-diagonal", (10, 12), np.array([[0, 0], [11, 9]])),
    ("collinear-short", (10, 40), np.stack([np.arange(0, 40, 4), np.full(10, 3)], axis=1)),
    ("collinear-row", (10, 90), np.stack([np.arange(0, 90, 3), np.full(30, 9)], axis=1)),
    ("collinear-column", (80, 9), np.stack([np.full(40, 0), np.arange(0, 80, 2)], axis=1)),
    ("collinear-diagonal", (60, 60), np.stack([np.arange(0, 60, 2), np.arange(0, 60, 2)], 1)),
    ("one-pixel-strip", (1, 50), np.stack([np.arange(0, 50, 2), np.zeros(25, int)], axis=1)),
    ("border", (20, 30), np.r_[grid_xy((1, 30), 3, 1), grid_xy((1, 30), 4, 1) + [1, 19]]),
    ("corners", (20, 30), np.array([[0, 0], [29, 0], [0, 19], [29, 19]])),
    ("square-lattice", (40, 48), grid_xy((40, 48), 4, 4)),
    ("cocircular", (40, 48), grid_xy((40, 48), 2, 2)[::3]),
    ("hex", (45, 64), hex_lattice_sites((45, 64), interval=6.0, jitter=0.5, seed=4)),
]
IDS = [s[0] for s in SITE_SETS]


def signed_distances(polygon: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(P, k)`` distance of each point from each edge line, positive inside."""
    e = np.roll(polygon, -1, axis=0) - polygon
    inward = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.hypot(e[:, 0], e[:, 1])[:, None]
    return ((points[:, None, :] - polygon[None, :, :]) * inward[None]).sum(axis=2)


@pytest.fixture(params=SITE_SETS, ids=IDS)
def case(request):
    name, shape, xy = request.param
    return shape, np.asarray(xy, np.int64)


def test_polygons_tile_the_rectangle(case):
    shape, xy = case
    h, w = shape
    d = voronoi_diagram(xy + 0.5, shape)
    areas = d.areas()
    assert areas.min() > 0
    assert areas.sum() == pytest.approx(w * h, rel=1e-12)
    # No overlaps and no holes: every sample point lies inside exactly one cell, unless it
    # is on a boundary.
    rng = np.random.default_rng(7)
    points = rng.uniform([0, 0], [w, h], (2000, 2))
    inside = np.zeros(len(points), np.int64)
    boundary = np.zeros(len(points), bool)
    for poly in d.polygons():
        sd = signed_distances(poly, points).min(axis=1)
        inside += sd > 1e-9
        boundary |= np.abs(sd) <= 1e-9
    assert np.all(inside[~boundary] == 1)


def test_polygons_are_convex_and_contain_their_site(case):
    shape, xy = case
    d = voronoi_diagram(xy + 0.5, shape)
    for i, poly in enumerate(d.polygons()):
        assert len(poly) >= 3
        e = np.roll(poly, -1, axis=0) - poly
        turn = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
        assert np.all(turn > -1e-9), "polygon must be convex and positively oriented"
        assert signed_distances(poly, d.sites[i : i + 1]).min() > 0


def test_shared_edges_are_bisectors_and_listed_by_both_cells(case):
    shape, xy = case
    d = voronoi_diagram(xy + 0.5, shape)
    assert np.all(d.edges[:, 0] < d.edges[:, 1])
    assert len(np.unique(d.edges, axis=0)) == len(d.edges)
    for (i, j), pts in zip(d.edges, d.edge_points, strict=True):
        for p in (pts[0], pts[1], pts.mean(axis=0)):
            di = np.hypot(*(p - d.sites[i]))
            dj = np.hypot(*(p - d.sites[j]))
            assert di == pytest.approx(dj, abs=1e-7)
            # No other site is nearer: the edge is on the diagram.
            assert np.hypot(*(p - d.sites).T).min() >= di - 1e-7
        for a, b in ((i, j), (j, i)):
            slots = np.nonzero(d.across[a, : d.counts[a]] == b)[0]
            assert len(slots) == 1
    indptr, indices = d.neighbours()
    for i in range(len(d)):
        for j in indices[indptr[i] : indptr[i + 1]]:
            assert i in indices[indptr[j] : indptr[j + 1]]


def test_rasterised_diagram_agrees_with_discrete_labels(case):
    shape, xy = case
    h, w = shape
    d = voronoi_diagram(xy + 0.5, shape)
    ys, xs = np.mgrid[0:h, 0:w]
    centres = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], axis=1)
    label = np.full(h * w, -1)
    on_boundary = np.zeros(h * w, bool)
    for i, poly in enumerate(d.polygons()):
        sd = signed_distances(poly, centres).min(axis=1)
        label[sd > 1e-9] = i
        on_boundary |= np.abs(sd) <= 1e-9
    discrete = CpuBackend().labels(xy, shape).ravel()
    assert np.all(label[~on_boundary] == discrete[~on_boundary])


def test_render_labels_follow_the_tie_rule_exactly(case):
    shape, xy = case
    pattern = make_pattern(shape, xy)
    np.testing.assert_array_equal(render_labels(pattern), brute_force_labels(xy, shape))


@pytest.mark.parametrize("scale", [2.0, 0.5, 3.0, 1.7])
def test_render_labels_at_other_scales_sample_the_diagram(case, scale):
    shape, xy = case
    h, w = shape
    pattern = make_pattern(shape, xy)
    labels = render_labels(pattern, scale)
    ho, wo = labels.shape
    assert (ho, wo) == (max(1, round(h * scale)), max(1, round(w * scale)))
    # Output pixel centres in input coordinates, as the renderer maps them.
    x = (np.arange(wo) + 0.5) / (wo / w)
    y = (np.arange(ho) + 0.5) / (ho / h)
    c = pattern.centres
    d2 = (x[None, :, None] - c[:, 0]) ** 2 + (y[:, None, None] - c[:, 1]) ** 2
    # argmin keeps the first (lowest index) of equal distances: the same tie rule.
    np.testing.assert_array_equal(labels, np.argmin(d2, axis=2))


def test_labels_match_the_cpu_backend_on_lattices():
    for seed in range(3):
        xy = hex_lattice_sites((60, 80), interval=7.0, jitter=0.7, seed=seed)
        pattern = make_pattern((60, 80), xy)
        np.testing.assert_array_equal(render_labels(pattern), CpuBackend().labels(xy, (60, 80)))


def test_single_site_is_the_whole_rectangle():
    d = voronoi_diagram(np.array([[3.5, 2.5]]), (5, 8))
    assert d.polygon(0).tolist() == [[0, 0], [8, 0], [8, 5], [0, 5]]
    assert len(d.edges) == 0
    assert d.across[0, 0] == BORDER_TOP


def test_bad_sites_are_refused():
    with pytest.raises(ValueError, match="non-empty"):
        voronoi_diagram(np.zeros((0, 2)), (4, 4))
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        voronoi_diagram(np.zeros((3, 3)), (4, 4))


def make_pattern(shape, xy, colors=None, alpha=None, **params):
    n = len(xy)
    if colors is None:
        colors = np.random.default_rng(n).random((n, 3)).astype(np.float32)
    return vitrail.Pattern(
        tuple(shape), np.arange(n), np.asarray(xy), colors, alpha, vitrail.Params(**params)
    )
