from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

import vitrail
from vitrail import _kernels
from vitrail import _optimize as opt
from vitrail._energy import Reference, direct_energy
from vitrail._lattice import hex_lattice_sites
from vitrail._progress import Reporter
from vitrail._voronoi import CpuBackend

BACKEND = CpuBackend()

# Both local steps: compiled (numba, site by site) and numpy (groups of sites).
LOCAL = pytest.mark.parametrize(
    "local",
    [
        pytest.param(opt._local_numpy, id="numpy"),
        pytest.param(
            opt._local_compiled,
            id="compiled",
            marks=pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed"),
        ),
    ],
)


@pytest.fixture(autouse=True)
def _both_paths(engine_path):
    """Every test here runs on the compiled and on the numpy inner loops."""


def fresh_state(img, xy, rule, alpha=None):
    ref = Reference.from_image(img, alpha)
    return opt.State(ref, np.asarray(xy, np.int64), BACKEND.labels(xy, ref.shape), rule)


def recomputed(state):
    """E_color from scratch: exact labels of the current sites, pixel by pixel."""
    labels = BACKEND.labels(state.xy, state.labels.shape)
    scratch = opt.State(state.ref, state.xy.copy(), labels, state.rule)
    return labels, direct_energy(state.ref, labels, scratch.colors)


@LOCAL
@pytest.mark.parametrize("rule", ["mean", "paper"])
def test_local_step_prediction_equals_recomputed_energy(shapes, rule, local):
    xy = hex_lattice_sites(shapes.shape[:2], interval=8, jitter=0.4, seed=2)
    state = fresh_state(shapes, xy, rule)
    before = state.energy
    state, record = local(state, 6, 0.0, 0, Reporter(None))
    labels, energy = recomputed(state)
    assert record["moves"] > 0
    np.testing.assert_array_equal(state.labels, labels)
    assert record["predicted_energy"] == pytest.approx(energy, rel=1e-9, abs=1e-9)
    assert energy <= before


@LOCAL
@pytest.mark.parametrize("rule", ["mean", "paper"])
def test_local_step_never_increases_energy(shapes, rule, local):
    xy = hex_lattice_sites(shapes.shape[:2], interval=7, jitter=0.5, seed=5)
    state = fresh_state(shapes, xy, rule)
    energies = [recomputed(state)[1]]
    for _ in range(4):
        state, _ = local(state, 1, 0.0, 0, Reporter(None))
        energies.append(recomputed(state)[1])
    assert all(b <= a + 1e-9 for a, b in zip(energies, energies[1:], strict=False))
    assert energies[-1] < energies[0]


@LOCAL
@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    h=st.integers(6, 30),
    w=st.integers(6, 30),
    n=st.integers(2, 25),
    rule=st.sampled_from(["mean", "paper"]),
    with_alpha=st.booleans(),
)
def test_exactness_on_random_images_and_sites(local, seed, h, w, n, rule, with_alpha):
    rng = np.random.default_rng(seed)
    img = rng.random((h, w, 3)).astype(np.float32)
    alpha = rng.random((h, w)).astype(np.float32) if with_alpha else None
    flat = rng.choice(h * w, size=min(n, h * w), replace=False)
    xy = np.stack([flat % w, flat // w], axis=1)
    state = fresh_state(img, xy, rule, alpha)
    state, record = local(state, 3, 0.0, seed, Reporter(None))
    labels, energy = recomputed(state)
    np.testing.assert_array_equal(state.labels, labels)
    assert record["predicted_energy"] == pytest.approx(energy, rel=1e-7, abs=1e-7)


@pytest.mark.parametrize("rule", ["mean", "paper"])
def test_global_and_local_halve_the_error_on_flat_shapes(shapes, rule):
    # The paper's steps alone (the additions beyond it off).
    pattern = vitrail.optimize(shapes, cell_size=8, color_rule=rule, detail=0, relocation=0)
    h = pattern.history
    assert h["global"] < h["initial"]
    assert h["local"] <= h["global"]
    assert h["local"] < 0.5 * h["initial"]
    assert pattern.energy == pytest.approx(h["predicted"], rel=1e-9)


def test_four_quadrants_need_four_cells_worth_of_error_to_vanish(quadrants):
    # With cells aligned to the quadrants the error vanishes; the optimiser gets close.
    pattern = vitrail.optimize(quadrants, cell_size=10, jitter=0.3)
    assert pattern.energy < 0.25 * pattern.history["initial"]


def test_same_seed_same_output(shapes):
    a = vitrail.optimize(shapes, cell_size=7, seed=4)
    b = vitrail.optimize(shapes, cell_size=7, seed=4)
    c = vitrail.optimize(shapes, cell_size=7, seed=5)
    np.testing.assert_array_equal(a.xy, b.xy)
    np.testing.assert_array_equal(vitrail.render(a), vitrail.render(b))
    assert not np.array_equal(a.xy, c.xy)


def test_mean_rule_beats_paper_rule(shapes):
    mean = vitrail.optimize(shapes, cell_size=8, color_rule="mean")
    paper = vitrail.optimize(shapes, cell_size=8, color_rule="paper")
    assert mean.energy < paper.energy


def test_global_step_keeps_sites_apart_and_inside():
    rng = np.random.default_rng(0)
    img = rng.random((30, 30, 3)).astype(np.float32)
    pattern = vitrail.optimize(img, cell_size=3, jitter=1.0, local_sweeps=0)
    assert len(np.unique(pattern.xy, axis=0)) == len(pattern)
    assert pattern.xy.min() >= 0 and pattern.xy[:, 0].max() < 30 and pattern.xy[:, 1].max() < 30


def test_single_site_and_tiny_images():
    one = vitrail.optimize(np.full((5, 7, 3), 0.3, np.float32), cell_size=100)
    assert len(one) == 1
    np.testing.assert_allclose(one.colors[0], 0.3, atol=1e-6)
    pixel = vitrail.optimize(np.ones((1, 1), np.uint8))
    assert len(pixel) == 1


# --- steadiness (animation key frames) ---------------------------------------------------


@LOCAL
@pytest.mark.parametrize("rule", ["mean", "paper"])
def test_steady_local_step_moves_a_site_only_for_the_floor(shapes, rule, local):
    # One sweep: every move gains more than the floor (steadiness times the mean cell
    # energy), so E falls by more than that per move; fewer sites move than without it,
    # and the step stays exact.
    xy = hex_lattice_sites(shapes.shape[:2], interval=8, jitter=0.4, seed=2)
    _, free = local(fresh_state(shapes, xy, rule), 1, 0.0, 0, Reporter(None))
    state = fresh_state(shapes, xy, rule)
    before = state.energy
    floor = opt.move_floor(before, len(xy), 0.02)
    state, record = local(state, 1, 0.0, 0, Reporter(None), 0.02)
    assert 0 < record["moves"] < free["moves"]
    assert before - record["predicted_energy"] > record["moves"] * floor
    labels, energy = recomputed(state)
    np.testing.assert_array_equal(state.labels, labels)
    assert record["predicted_energy"] == pytest.approx(energy, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("rule", ["mean", "paper"])
def test_steady_global_step_moves_only_where_the_estimate_clears_its_floor(shapes, rule):
    xy = hex_lattice_sites(shapes.shape[:2], interval=8, jitter=0.4, seed=2)
    start = fresh_state(shapes, xy, rule)
    n = len(xy)
    j, gain = opt.best_moves(opt._estimate_moves(start), opt.tie_tolerance(start.ref, n))
    # A steadiness whose floor lies halfway between two of the estimated gains.
    gains = np.unique(-gain[gain < 0])
    middle = len(gains) // 2
    s = (gains[middle - 1] + gains[middle]) / 2 / (opt.GLOBAL_STEADINESS * start.energy / n)
    floor = opt.GLOBAL_STEADINESS * opt.move_floor(start.energy, n, s)
    move = gain < -floor
    assert 0 < move.sum() < (gain < 0).sum()
    moved = xy + np.where(move[:, None], opt.MOVES[j], 0)
    expected = opt._unique_positions(xy, moved, shapes.shape[1])
    state, iterations = opt.global_step(start, BACKEND, 1, 0.0, Reporter(None), s)
    assert iterations == 1
    np.testing.assert_array_equal(state.xy, expected)
    # A floor no move reaches: nothing moves in either step.
    state, iterations = opt.global_step(fresh_state(shapes, xy, rule), BACKEND, 5, 0.0,
                                        Reporter(None), 1e9)  # fmt: skip
    assert iterations == 0 and np.array_equal(state.xy, xy)
    state, record = opt.local_step(state, 5, 0.0, 0, Reporter(None), 1e9)
    assert record["moves"] == 0 and np.array_equal(state.xy, xy)


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("rule", ["mean", "paper"])
def test_local_step_is_the_same_on_any_number_of_threads(rule, engine_path):
    if engine_path == "numpy":
        pytest.skip("the threads evaluate the compiled loops")
    # A group's sites are evaluated at once on several threads, then applied in order:
    # the result is the one-by-one sweep's (the canonical order), whatever the threads.
    img = np.random.default_rng(3).random((150, 170, 3)).astype(np.float32)
    xy = hex_lattice_sites(img.shape[:2], interval=4, jitter=0.5, seed=1)
    results = []
    try:
        for threads in (1, 2, 4):
            _kernels.set_threads(threads)
            state, record = opt._local_compiled(
                fresh_state(img, xy.copy(), rule), 3, 0.0, 5, Reporter(None)
            )
            results.append((state.xy.copy(), state.labels.copy(), record))
    finally:
        _kernels.set_threads(None)
    # The groups are big enough for several threads to share them; some evaluations stood
    # although a site they read had moved (too far away to change them).
    assert len(xy) > 1000 and results[0][2]["moves"] > 0
    assert results[0][2]["kept_moved"] > 0
    for xy_t, labels_t, record_t in results[1:]:
        np.testing.assert_array_equal(xy_t, results[0][0])
        np.testing.assert_array_equal(labels_t, results[0][1])
        assert record_t["predicted_energy"] == results[0][2]["predicted_energy"]
    # The same as one sweep at a time, site by site, in the groups' order.
    expected = _one_by_one(fresh_state(img, xy.copy(), rule), 3, 5)
    np.testing.assert_array_equal(results[0][0], expected)


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
def test_local_step_gives_the_same_sites_when_its_stamps_come_round_again(monkeypatch, engine_path):
    if engine_path == "numpy":
        pytest.skip("the stamps are the compiled walk's")
    # The walk marks what each group changed with the group's stamp (16-bit maps); a stamp
    # used again can only make an evaluation look stale and run again, never keep a
    # stale one: with 3 stamps in turn, the sites are those of the canonical order.
    img = np.random.default_rng(4).random((120, 140, 3)).astype(np.float32)
    xy = hex_lattice_sites(img.shape[:2], interval=4, jitter=0.5, seed=2)
    _, record = opt._local_compiled(fresh_state(img, xy.copy(), "mean"), 3, 0.0, 5,
                                    Reporter(None))  # fmt: skip
    monkeypatch.setattr(_kernels, "STAMPS", 3)
    state, few = opt._local_compiled(fresh_state(img, xy.copy(), "mean"), 3, 0.0, 5,
                                     Reporter(None))  # fmt: skip
    assert few["moves"] == record["moves"] > 0
    assert few["predicted_energy"] == record["predicted_energy"]
    assert few["retried_stale"] > record["retried_stale"]  # the stamps did come round
    np.testing.assert_array_equal(state.xy, _one_by_one(fresh_state(img, xy.copy(), "mean"), 3, 5))


def _one_by_one(state, sweeps, seed):
    """The local step's canonical order run by :func:`_kernels.local_sweep` itself."""
    h, w = state.labels.shape
    xy, n, ref, st = state.xy, len(state.xy), state.ref, state.stats
    occ = np.full(h * w, -1, np.int32)
    occ[xy[:, 1] * w + xy[:, 0]] = np.arange(n, dtype=np.int32)
    box = opt._cell_boxes(state.labels, xy)
    grid = _kernels.Grid(xy, (h, w), np.sqrt(h * w / n))
    rng = np.random.default_rng(seed)
    active, energy = np.ones(n, bool), state.energy
    grouping = opt.Grouping(state.labels, n)
    for _ in range(sweeps):
        order = np.concatenate(grouping.batches(active, rng))
        touched = np.zeros(n, bool)
        energy = _kernels.local_sweep(
            order, state.labels.reshape(-1), w, xy, occ, box, grid.head, grid.nxt, grid.size,
            grid.gw, grid.gh, ref.color, ref.w, ref.wc, ref.q, st.W, st.S, st.Q,
            state.colors, state.cell_e, state.rule == "paper", energy,
            opt.tie_tolerance(ref, n), touched, 0.0,
        )[0]  # fmt: skip
        active = touched
    return xy


PHOTOS = Path(__file__).resolve().parent.parent / "bench" / "photos"


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("photo", ["coffee", "astronaut"])
@pytest.mark.parametrize(
    "overrides",
    [
        pytest.param({}, id="defaults"),
        pytest.param({"color_rule": "paper", "detail": 0.0, "relocation": 0}, id="paper"),
    ],
)
def test_numpy_and_compiled_give_the_same_sites(photo, overrides, monkeypatch, engine_path):
    if engine_path == "numpy":
        pytest.skip("runs both paths itself")
    # Without numba (GIMP's Python, VITRAIL_NUMBA=0) the very same mosaic: the same
    # labels, global step, local step order and relocation.
    img = np.asarray(Image.open(PHOTOS / f"{photo}.png").convert("RGB"))[60:220, 90:290]
    params = vitrail.Params(cell_size=9, seed=2, **overrides)
    compiled = vitrail.optimize(img, params)
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    numpy_path = vitrail.optimize(img, params)
    assert len(compiled) > 300
    np.testing.assert_array_equal(numpy_path.xy, compiled.xy)
    assert numpy_path.energy == pytest.approx(compiled.energy, rel=1e-9)


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
def test_numpy_and_compiled_steadied_key_frames_agree(monkeypatch, engine_path):
    if engine_path == "numpy":
        pytest.skip("runs both paths itself")
    img = np.asarray(Image.open(PHOTOS / "coffee.png").convert("RGB"))[60:200, 90:260]
    params = vitrail.Params(cell_size=8, seed=1)
    color = img.astype(np.float32) / 255
    xy = opt.initial_sites(color, params)
    runs = []
    for available in (True, False):
        monkeypatch.setattr(_kernels, "AVAILABLE", available)
        runs.append(
            opt.generate_from(color, None, xy, params, BACKEND, Reporter(None), steadiness=0.05)
        )
    np.testing.assert_array_equal(runs[0].xy, runs[1].xy)


def test_two_host_threads_optimising_at_once_get_their_own_results(engine_path):
    # A host may optimise in two threads at once (GIMP's preview beside a run): each gets
    # what it gets alone, the compiled loops' threads and locks shared between them.
    import threading

    images = [np.random.default_rng(k).random((120, 160, 3)).astype(np.float32) for k in (1, 2)]
    alone = [vitrail.optimize(img, cell_size=5, seed=3).xy for img in images]
    together: list = [None, None]

    def run(k):
        together[k] = vitrail.optimize(images[k], cell_size=5, seed=3).xy

    workers = [threading.Thread(target=run, args=(k,)) for k in (0, 1)]
    for t in workers:
        t.start()
    for t in workers:
        t.join()
    for a, b in zip(alone, together, strict=True):
        np.testing.assert_array_equal(a, b)
