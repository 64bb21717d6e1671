import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vitrail._voronoi import CpuBackend, brute_force_labels


@pytest.fixture(autouse=True)
def _both_paths(engine_path):
    """Every test here runs on the compiled and on the numpy inner loops."""


@st.composite
def site_sets(draw, lattice=False):
    h = draw(st.integers(1, 40))
    w = draw(st.integers(1, 40))
    n = draw(st.integers(1, 40))
    step = draw(st.sampled_from([1, 2, 3, 4])) if lattice else 1
    xs = draw(st.lists(st.integers(0, (w - 1) // step), min_size=n, max_size=n))
    ys = draw(st.lists(st.integers(0, (h - 1) // step), min_size=n, max_size=n))
    return np.array([[x * step, y * step] for x, y in zip(xs, ys, strict=True)]), (h, w)


@settings(max_examples=300, deadline=None)
@given(site_sets())
def test_labels_equal_brute_force(case):
    xy, shape = case
    np.testing.assert_array_equal(CpuBackend().labels(xy, shape), brute_force_labels(xy, shape))


@settings(max_examples=200, deadline=None)
@given(site_sets(lattice=True))
def test_tie_rule_on_lattices_full_of_ties(case):
    # Sites on a coarse lattice make many pixels exactly equidistant to several sites:
    # the lowest index must win every tie, duplicates included.
    xy, shape = case
    np.testing.assert_array_equal(CpuBackend().labels(xy, shape), brute_force_labels(xy, shape))


def test_fast_labels_are_nearest_even_when_ties_differ():
    rng = np.random.default_rng(3)
    xy = rng.integers(0, 60, (50, 2))
    fast = CpuBackend().labels(xy, (60, 60), exact_ties=False)
    exact = brute_force_labels(xy, (60, 60))
    yy, xx = np.mgrid[0:60, 0:60]

    def d2(lab):
        return (xy[lab, 0] - xx) ** 2 + (xy[lab, 1] - yy) ** 2

    np.testing.assert_array_equal(d2(fast), d2(exact))


def test_tie_rule_with_many_cocircular_sites():
    # Up to 12 sites on one circle (integer points of radius 5) plus random ones: all are
    # equidistant from the centre pixel, and the lowest index must win there.
    ring = np.array(
        [
            (5, 0),
            (4, 3),
            (3, 4),
            (0, 5),
            (-3, 4),
            (-4, 3),
            (-5, 0),
            (-4, -3),
            (-3, -4),
            (0, -5),
            (3, -4),
            (4, -3),
        ]
    )
    rng = np.random.default_rng(0)
    for _ in range(100):
        centre = rng.integers(6, 25, 2)
        pts = ring[rng.permutation(12)[: rng.integers(3, 13)]] + centre
        extra = rng.integers(0, 31, (rng.integers(0, 10), 2))
        xy = np.unique(np.vstack([pts, extra]), axis=0)
        xy = xy[rng.permutation(len(xy))]
        np.testing.assert_array_equal(
            CpuBackend().labels(xy, (31, 31)), brute_force_labels(xy, (31, 31))
        )


@pytest.mark.parametrize("layout", ["grid", "line", "random"])
def test_site_neighbours_hold_every_cell_sharing_an_edge(layout):
    """Whatever qhull does with the set (a grid: cocircular; a line: refused without the
    joggle), every pair of sites whose Voronoi cells share an edge is listed."""
    from vitrail._voronoi import site_neighbours

    if layout == "grid":
        gy, gx = np.mgrid[0:60:6, 0:60:6]
        xy = np.stack([gx.ravel(), gy.ravel()], 1)
    elif layout == "line":
        xy = np.stack([np.arange(0, 120, 7), np.full(18, 4)], 1)
    else:
        xy = np.unique(np.random.default_rng(1).integers(0, 80, (60, 2)), axis=0)
    indptr, indices = site_neighbours(xy)
    listed = {(i, int(j)) for i in range(len(xy)) for j in indices[indptr[i] : indptr[i + 1]]}
    # Two cells owning neighbouring samples of a fine grid share an edge (the samples
    # are off the lines of sites, so never on a corner where four cells meet).
    ys, xs = np.mgrid[-3.9:130:0.25, -3.9:130:0.25]
    d = (xs[..., None] - xy[:, 0]) ** 2 + (ys[..., None] - xy[:, 1]) ** 2
    owner = d.argmin(axis=-1)
    pairs = set()
    for a, b in ((owner[:, 1:], owner[:, :-1]), (owner[1:], owner[:-1])):
        m = a != b
        pairs |= set(zip(a[m].tolist(), b[m].tolist(), strict=True))
    assert pairs <= listed
