"""Beyond the paper: the automatic detail density, exact cell counts and relocation rounds.

Relocation is exact: each deletion's and insertion's predicted change of E_color is the one
recomputed from fresh labels, and so is a whole round's; on both the compiled and the
numpy path, which plan the very same rounds."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import flat_shapes

import vitrail
from vitrail import _kernels, _relocate
from vitrail import _optimize as opt
from vitrail._detail import detail_density
from vitrail._energy import Reference, direct_energy
from vitrail._lattice import hex_lattice_sites
from vitrail._progress import Reporter
from vitrail._voronoi import CpuBackend, brute_force_labels

BACKEND = CpuBackend()
PATHS = [
    pytest.param(False, id="numpy"),
    pytest.param(
        True,
        id="compiled",
        marks=pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed"),
    ),
]


@pytest.fixture
def path(request, monkeypatch):
    monkeypatch.setattr(_kernels, "AVAILABLE", request.param)
    return request.param


def _image(h, w, seed, channels=3):
    rng = np.random.default_rng(seed)
    base = flat_shapes(h, w)
    noisy = np.clip(base + rng.normal(0, 0.05, base.shape), 0, 1).astype(np.float32)
    return noisy if channels == 3 else noisy.mean(axis=2, keepdims=True)


def _optimised_state(h=48, w=64, seed=0, rule="mean", alpha=None, channels=3):
    color = _image(h, w, seed, channels)
    ref = Reference.from_image(color, alpha)
    xy = hex_lattice_sites((h, w), interval=7, jitter=0.5, seed=seed)
    state = opt.State(ref, xy, BACKEND.labels(xy, (h, w)), rule)
    state, _ = opt.local_step(state, 4, 0.0, seed, Reporter(None))
    state.refresh()
    return state


def _energy_with(state, xy):
    labels = brute_force_labels(xy, state.ref.shape)
    fresh = opt.State(state.ref, xy, labels, state.rule)
    assert fresh.energy == pytest.approx(direct_energy(state.ref, labels, fresh.colors), rel=1e-9)
    return fresh.energy


@pytest.mark.parametrize("path", PATHS, indirect=True)
@pytest.mark.parametrize("rule", ["mean", "paper"])
def test_each_deletion_cost_is_exact(path, rule):
    state = _optimised_state(rule=rule, seed=2)
    deletions = _relocate.deletion_costs(state, _relocate._neighbour_table(state.xy))
    for i in (0, 5, len(state.xy) // 2, len(state.xy) - 1):
        kept = np.delete(state.xy, i, axis=0)
        # Deleting a site shifts the indices after it: ties between sites both above or
        # both below keep their order, so the labels are those of the tie rule.
        change = _energy_with(state, kept) - state.energy
        assert deletions.cost[i] == pytest.approx(change, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("path", PATHS, indirect=True)
@pytest.mark.parametrize("rule", ["mean", "paper"])
def test_each_insertion_change_is_exact(path, rule):
    state = _optimised_state(rule=rule, seed=3)
    n = len(state.xy)
    points, cells = _relocate._candidates(state, np.random.default_rng(0))
    assert len(points) > 3
    labels = state.labels.reshape(-1)
    assert np.array_equal(labels[points[:, 1] * state.ref.shape[1] + points[:, 0]], cells)
    pix = np.arange(labels.size)
    reach = (pix % state.ref.shape[1] - state.xy[labels, 0]) ** 2
    reach += (pix // state.ref.shape[1] - state.xy[labels, 1]) ** 2
    found = _relocate.insertion_changes(state, points, np.full(len(points), n), int(reach.max()))
    for m in range(0, len(points), max(1, len(points) // 6)):
        grown = np.vstack([state.xy, points[m]])  # index n: it loses every tie
        change = _energy_with(state, grown) - state.energy
        assert found.gain[m] == pytest.approx(change, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("path", PATHS, indirect=True)
@pytest.mark.parametrize(
    ("rule", "channels", "with_alpha", "seed"),
    [("mean", 3, False, 0), ("paper", 3, False, 1), ("mean", 1, True, 2), ("paper", 3, True, 3)],
)
def test_a_rounds_predicted_energy_is_the_recomputed_one(path, rule, channels, with_alpha, seed):
    h, w = 56, 72
    alpha = None
    if with_alpha:
        alpha = np.random.default_rng(seed).random((h, w)).astype(np.float32)
        alpha[:, :8] = 0.0
    state = _optimised_state(h, w, seed, rule, alpha, channels)
    before = state.energy
    n = len(state.xy)
    plan = _relocate.relocation_round(state, BACKEND, np.random.default_rng(seed))
    assert len(plan.sites) > 0, "nothing to relocate: the test would prove nothing"
    assert len(state.xy) == n and len(np.unique(state.xy[:, 1] * w + state.xy[:, 0])) == n
    assert before + plan.predicted == pytest.approx(state.energy, rel=1e-9)
    assert state.energy < before
    assert state.energy == pytest.approx(_energy_with(state, state.xy.copy()), rel=1e-9)


def test_both_paths_plan_the_same_round():
    if not _kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    plans = []
    for compiled in (True, False):
        state = _optimised_state(seed=4)
        _kernels.AVAILABLE = compiled
        try:
            plans.append(_relocate.relocation_round(state, BACKEND, np.random.default_rng(9)))
        finally:
            _kernels.AVAILABLE = True
    assert np.array_equal(plans[0].sites, plans[1].sites)
    assert np.array_equal(plans[0].points, plans[1].points)
    assert plans[0].predicted == pytest.approx(plans[1].predicted, rel=1e-12)


def test_relocation_lowers_the_error_and_keeps_the_count():
    img = (np.clip(_image(96, 128, 5), 0, 1) * 255).astype(np.uint8)
    # Over a few seeds: on one, a lucky run without relocation can end a little lower.
    off = [vitrail.optimize(img, cells=150, relocation=0, seed=seed) for seed in range(3)]
    ons = [vitrail.optimize(img, cells=150, relocation=3, seed=seed) for seed in range(3)]
    assert all(len(p) == 150 for p in off + ons)
    assert sum(p.energy for p in ons) < 0.97 * sum(p.energy for p in off)
    on = ons[0]
    rounds = on.history["relocation"]
    assert rounds and all(r["predicted"] == pytest.approx(r["recomputed"]) for r in rounds)
    again = vitrail.optimize(img, cells=150, relocation=3)
    assert np.array_equal(on.xy, again.xy)  # the same seed, the same sites


@pytest.mark.parametrize("cells", [1, 7, 150, 401, 1999])
@pytest.mark.parametrize("kw", [{}, {"detail": 0.0}, {"jitter": 1.0}, {"density_strength": 4.0}])
def test_cells_gives_exactly_that_many_sites(cells, kw):
    h, w = 60, 80
    density = np.zeros((h, w), np.float32)
    density[:, :20] = 1.0
    xy = hex_lattice_sites(
        (h, w),
        interval=10,
        cells=cells,
        jitter=kw.get("jitter", 0.25),
        seed=3,
        density=density if "density_strength" in kw else None,
        density_strength=kw.get("density_strength", 1.0),
        detail=None if kw.get("detail") == 0.0 else detail_density(_image(h, w, 0), cells),
        detail_strength=5.0,
    )
    assert len(xy) == cells
    assert len(np.unique(xy[:, 1] * w + xy[:, 0])) == cells


def test_more_cells_than_pixels_is_a_clear_error():
    with pytest.raises(vitrail.ImageError, match="cells=500 is more than the 400 pixels"):
        vitrail.optimize(np.zeros((20, 20, 3), np.uint8), cells=500)


def test_the_detail_map_finds_edges_and_nothing_in_flat_pictures():
    assert not detail_density(np.full((40, 50, 3), 0.3, np.float32), 20).any()
    img = np.zeros((64, 64, 3), np.float32)
    img[:, 32:] = 1.0  # one vertical edge
    d = detail_density(img, 64)
    assert d.shape == (64, 64) and d.dtype == np.float32
    assert 0.0 <= d.min() and d.max() <= 1.0
    assert d[:, 30:34].mean() > 0.9 and d[:, :8].mean() < 0.2
    big = detail_density(np.tile(img, (8, 8, 1)), 64 * 64)  # the blocked blur, same map
    assert big.shape == (512, 512) and big[:, 286:290].mean() > 0.8


def test_detail_moves_cells_to_detail_without_adding_any():
    img = np.zeros((120, 160, 3), np.float32)
    img[:, 80:] = np.random.default_rng(0).random((120, 80, 3))  # texture on the right
    plain = hex_lattice_sites((120, 160), interval=8, jitter=0.25, seed=1)
    d = detail_density(img, len(plain))
    detailed = hex_lattice_sites(
        (120, 160), interval=8, jitter=0.25, seed=1, detail=d, detail_strength=5.0
    )
    assert abs(len(detailed) - len(plain)) <= 0.05 * len(plain)
    right = (detailed[:, 0] >= 80).mean()
    assert right > 0.6 and (plain[:, 0] >= 80).mean() < 0.55


def test_relocation_reports_its_own_stage_and_can_be_cancelled():
    img = (np.clip(_image(96, 128, 6), 0, 1) * 255).astype(np.uint8)
    seen = []
    vitrail.optimize(img, cells=120, progress=lambda s, f: seen.append(s))
    assert "relocation" in seen
    assert seen.index("relocation") > seen.index("global step")
    with pytest.raises(vitrail.Cancelled):
        vitrail.optimize(img, cells=120, progress=lambda s, f: s != "relocation")


def test_key_frames_do_not_take_the_additions():
    """Animations keep the shared uniform lattice and no relocation: a detail map would
    depend on the frame a render-farm range starts at, and relocated sites jump."""
    from vitrail._animate import initial_sites, optimize_key_frame

    img = (np.clip(_image(64, 80, 7), 0, 1) * 255).astype(np.uint8)
    params = vitrail.Params(cell_size=9)
    paper = params.replace(detail=0.0, relocation=0)
    assert np.array_equal(initial_sites((64, 80), params), initial_sites((64, 80), paper))
    sites = initial_sites((64, 80), params)
    a, b = optimize_key_frame(img, sites, params), optimize_key_frame(img, sites, paper)
    assert np.array_equal(a.xy, b.xy)


@pytest.mark.parametrize(("cell_size", "coarse"), [(3.0, False), (20.0, True)])
def test_small_cells_are_relocated_at_full_size(cell_size, coarse):
    """Halving the picture needs cells of a few pixels at least: cell size 3 (under the
    schema's minimum of 2 once halved) relocates at full size instead of failing."""
    img = (np.clip(_image(96, 128, 8), 0, 1) * 255).astype(np.uint8)
    pattern = vitrail.optimize(img, cell_size=cell_size, global_iterations=2, local_sweeps=2)
    assert ("coarse" in pattern.history) is coarse
    assert pattern.history["relocation"]


@pytest.mark.parametrize("layout", ["grey", "grey+alpha", "rgba", "uint16"])
def test_the_halved_optimisation_takes_every_pixel_layout(layout):
    """The default (relocation on the halved picture, then full size) on every layout the
    engine takes, an odd size and a density map included."""
    rgb = np.clip(_image(101, 131, 9), 0, 1)
    alpha = np.linspace(0, 1, 131, dtype=np.float32)[None, :].repeat(101, axis=0)
    img = {
        "grey": rgb.mean(axis=2),
        "grey+alpha": np.dstack([rgb.mean(axis=2), alpha]),
        "rgba": np.dstack([rgb, alpha]),
        "uint16": (rgb * 65535).astype(np.uint16),
    }[layout]
    density = (np.arange(131)[None, :].repeat(101, axis=0) > 65).astype(np.uint8) * 255
    pattern = vitrail.optimize(img, cells=60, density=density, density_strength=3.0)
    assert "coarse" in pattern.history and len(pattern) == 60
    assert pattern.xy[:, 0].max() < 131 and pattern.xy[:, 1].max() < 101
    out = vitrail.render(pattern, like=img)
    assert out.shape == img.shape and out.dtype == img.dtype
    assert (pattern.xy[:, 0] > 65).sum() > 30  # denser where the map is white


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("seed, tries", [(0, 24), (4, 24), (7, 2), (11, 1)])
def test_the_compiled_pairing_is_the_numpy_one(monkeypatch, seed, tries):
    compiled = _kernels.relocation_pairs
    counts = []

    def both(*args):
        *inputs, used, sites, cands = args
        twin = used.copy(), sites.copy(), cands.copy()
        count = compiled(*args)
        assert _relocate._relocation_pairs_numpy(*inputs, *twin) == count
        np.testing.assert_array_equal(twin[0], used)
        np.testing.assert_array_equal(twin[1][:count], sites[:count])
        np.testing.assert_array_equal(twin[2][:count], cands[:count])
        counts.append(count)
        return count

    monkeypatch.setattr(_kernels, "relocation_pairs", both)
    monkeypatch.setattr(_relocate, "TRIES", tries)
    _relocate.plan_round(_optimised_state(56, 72, seed), np.random.default_rng(seed))
    assert counts and counts[0] > 0, "no pairs: the test would prove nothing"


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("rule, channels", [("mean", 3), ("paper", 1)])
def test_deletion_costs_are_the_same_on_both_paths(monkeypatch, rule, channels):
    state = _optimised_state(56, 72, 3, rule, channels=channels)
    table = _relocate._neighbour_table(state.xy)
    fast = _relocate.deletion_costs(state, table)
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    slow = _relocate.deletion_costs(state, table)
    for name in ("cost", "receives", "slot", "d2"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("rule, channels, with_alpha", [("mean", 3, False), ("paper", 1, True)])
def test_candidates_are_the_same_on_both_paths(monkeypatch, rule, channels, with_alpha):
    alpha = np.random.default_rng(2).random((56, 72)).astype(np.float32) if with_alpha else None
    state = _optimised_state(56, 72, 5, rule, alpha, channels)
    fast = _relocate._candidates(state, np.random.default_rng(1))
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    slow = _relocate._candidates(state, np.random.default_rng(1))
    np.testing.assert_array_equal(fast[0], slow[0])
    np.testing.assert_array_equal(fast[1], slow[1])


def _relocation_case(seed, alpha_zero=False, channels=3):
    h, w = 56, 72
    alpha = None
    if alpha_zero:  # transparent pixels: zero error, so an infinite race value
        alpha = np.random.default_rng(seed).random((h, w)).astype(np.float32)
        alpha[:, :9] = 0.0
    return _optimised_state(h, w, seed, "mean", alpha, channels)


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("seed", [0, 3])
def test_the_compiled_reach_and_boxes_are_the_numpy_ones(monkeypatch, seed):
    state = _relocation_case(seed)
    state.labels[5, 5:40] = 7  # a cell in pieces, far from its site
    fast = _relocate._reach(state)
    py = (np.zeros(len(state.xy), np.int64), np.zeros((len(state.xy), 4), np.int64))
    top = _kernels.cell_reach.py_func(state.labels, state.xy, *py)
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    slow = _relocate._reach(state)
    assert fast[1] == slow[1] == top
    for a, b, c in zip(fast[::2], slow[::2], py, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    np.testing.assert_array_equal(fast[2], opt._cell_boxes(state.labels, state.xy))


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("seed, channels", [(3, 3), (2, 1)])
def test_candidates_with_errorless_pixels_are_the_same_on_both_paths(monkeypatch, seed, channels):
    state = _relocation_case(seed, alpha_zero=True, channels=channels)
    chosen = np.argsort(-state.cell_e, kind="stable")[: int(np.ceil(len(state.xy) / 3))]
    assert (state.ref.w[np.isin(state.labels.reshape(-1), chosen)] == 0).any()
    fast = _relocate._candidates(state, np.random.default_rng(seed))
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    slow = _relocate._candidates(state, np.random.default_rng(seed))
    np.testing.assert_array_equal(fast[0], slow[0])
    np.testing.assert_array_equal(fast[1], slow[1])


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("seed", [0, 5])
def test_the_deletion_passes_are_their_source_on_any_threads(seed):
    state = _relocation_case(seed, alpha_zero=seed == 5)
    ref, n = state.ref, len(state.xy)
    table = _relocate._neighbour_table(state.xy)
    table[3] = -1  # a cell without neighbours: slot -1, in no sum
    boxes = _relocate._reach(state)[2]
    k = table.shape[1]
    results = []
    for run, parts in ((_kernels.deletion_slots, 2), (_kernels.deletion_slots.py_func, 1)):
        slot = np.empty(state.labels.size, np.int8)
        d2 = np.empty(state.labels.size, np.int32)
        run(state.labels, state.xy, table, boxes, slot, d2)
        sums = [np.zeros((n, k), np.int64), np.zeros((n, k)), np.zeros((n, k, ref.channels))]
        sums.append(np.zeros((n, k)))
        flat = state.labels.reshape(-1)
        _kernels.deletion_sums(flat, slot, ref.w, ref.wc, ref.q, parts, *sums)
        results.append([slot, d2, *sums])
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)
    slot, d2 = results[0][:2]
    assert (slot[state.labels.reshape(-1) == 3] == -1).all()
    # The slots are the numpy code's (its cells with neighbours: the tie rule's).
    want_slot, want_d2 = _relocate._second(
        state.labels.reshape(-1).astype(np.int64), state.xy, table, state.ref.shape[1]
    )
    ok = state.labels.reshape(-1) != 3
    np.testing.assert_array_equal(slot[ok], want_slot[ok])
    np.testing.assert_array_equal(d2[ok], want_d2[ok])


def _ring_state():
    """A site in the middle of a ring of 48 (every whole point at squared distance 5525):
    inserted there, a site takes pixels from more cells than the compiled sums hold (the
    numpy code then values it)."""
    h = w = 151
    r = np.arange(-75, 76)
    x, y = np.meshgrid(r, r)
    ring = np.stack([x[x * x + y * y == 5525], y[x * x + y * y == 5525]], axis=1) + 75
    xy = np.vstack([ring, [[0, 0], [150, 0], [0, 150], [150, 150]]]).astype(np.int64)
    color = _image(h, w, 6)
    ref = Reference.from_image(color, None)
    return opt.State(ref, xy, BACKEND.labels(xy, (h, w)), "mean")


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("case", ["optimised", "ring"])
def test_insertion_changes_are_the_same_on_both_paths(monkeypatch, case):
    state = _relocation_case(4) if case == "optimised" else _ring_state()
    n = len(state.xy)
    points, _ = _relocate._candidates(state, np.random.default_rng(2))
    if case == "ring":
        points = np.vstack([[[75, 75], [76, 74]], points])
    index = np.arange(len(points)) % (n + 1)  # some win ties, some lose them
    radius2 = _relocate._reach(state)[1]
    runs = [
        _relocate.insertion_changes(state, points, index, radius2),
        _relocate.insertion_changes(state, points, index, radius2, parallel=False),
    ]
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    runs.append(_relocate.insertion_changes(state, points, index, radius2))
    for run in runs[1:]:
        np.testing.assert_array_equal(runs[0].gain, run.gain)
        np.testing.assert_array_equal(runs[0].loser_ptr, run.loser_ptr)
        np.testing.assert_array_equal(runs[0].loser_idx, run.loser_idx)
    if case == "ring":
        assert len(runs[0].losers(0)) > 32  # the numpy fallback was taken


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_keeping_is_the_numpy_one(seed):
    rng = np.random.default_rng(seed)
    n, k, count = 60, 5, 40
    sites = rng.choice(n, count, replace=False)
    cost = rng.normal(0, 1, n)
    gain = rng.normal(-0.5, 1, count)
    table = rng.integers(-1, n, (n, k))
    receives = (table >= 0) & (rng.random((n, k)) < 0.7)
    lengths = rng.integers(0, 4, count)
    ptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    idx = rng.integers(0, n, ptr[-1]).astype(np.int64)
    outs = []
    for keep_pairs in (_kernels.keep_pairs, _relocate._keep_pairs_numpy):
        used, keep = np.zeros(n, bool), np.zeros(count, np.int64)
        kept, predicted = keep_pairs(sites, cost, gain, table, receives, ptr, idx, used, keep)
        outs.append((kept, predicted, used, keep[:kept]))
    assert outs[0][0] == outs[1][0] > 0
    assert outs[0][1] == outs[1][1]
    np.testing.assert_array_equal(outs[0][2], outs[1][2])
    np.testing.assert_array_equal(outs[0][3], outs[1][3])
