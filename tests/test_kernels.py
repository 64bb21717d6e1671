"""The compiled inner loops (numba): the same results as the numpy code and as their source."""

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vitrail
from vitrail import _kernels
from vitrail import _optimize as opt
from vitrail._energy import CellStats, Reference
from vitrail._lattice import hex_lattice_sites
from vitrail._progress import Reporter
from vitrail._voronoi import brute_force_labels, compiled_labels

needs_numba = pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")


def _random_case(seed, h, w, n, channels=3, alpha=False):
    rng = np.random.default_rng(seed)
    img = rng.random((h, w, channels)).astype(np.float32)
    a = rng.random((h, w)).astype(np.float32) if alpha else None
    flat = rng.choice(h * w, size=min(n, h * w), replace=False)
    xy = np.stack([flat % w, flat // w], axis=1).astype(np.int64)
    return Reference.from_image(img, a), xy


@needs_numba
@settings(max_examples=60, deadline=None)
@given(
    h=st.integers(1, 50),
    w=st.integers(1, 50),
    n=st.integers(1, 60),
    step=st.sampled_from([1, 2, 3, 5]),
    seed=st.integers(0, 10_000),
)
def test_grid_labels_equal_brute_force(h, w, n, step, seed):
    # Lattices (step > 1) are full of ties; duplicates go to the lowest index too.
    rng = np.random.default_rng(seed)
    xy = np.stack(
        [rng.integers(0, (w - 1) // step + 1, n) * step, rng.integers(0, (h - 1) // step + 1, n)
         * step],
        axis=1,
    )  # fmt: skip
    np.testing.assert_array_equal(compiled_labels(xy, (h, w)), brute_force_labels(xy, (h, w)))


@needs_numba
@pytest.mark.parametrize("channels, alpha", [(3, False), (3, True), (1, True), (4, False)])
def test_reference_sums_equal_numpy_bit_for_bit(monkeypatch, channels, alpha):
    rng = np.random.default_rng(channels)
    color = rng.random((37, 53, channels)).astype(np.float32)
    a = rng.random((37, 53)).astype(np.float32) if alpha else None
    fast = Reference.from_image(color, a)
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    slow = Reference.from_image(color, a)
    # The whole-image formula, as written before the kernel: the same float64 numbers.
    flat = color.reshape(-1, channels)
    weight = np.ones(len(flat), np.float32) if a is None else a.reshape(-1)
    wc = (flat * weight[:, None].astype(np.float64)).T
    for ref in (fast, slow):
        np.testing.assert_array_equal(ref.w, weight)
        np.testing.assert_array_equal(ref.wc, wc)
        np.testing.assert_array_equal(ref.q, (wc.T * flat).sum(axis=1))
        assert ref.wc.flags.c_contiguous


@needs_numba
@pytest.mark.parametrize("step", [1, 4])
def test_labels_are_the_same_on_one_thread_or_two(step):
    """The labels' bucket rows run on numba's threads: each pixel is written by one."""
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has a single thread here")
    rng = np.random.default_rng(step)
    h, w = 203, 317
    xy = np.unique(rng.integers(0, [w // step, h // step], (900, 2)) * step, axis=0)
    xy = xy[rng.permutation(len(xy))]  # lattice sites (ties everywhere), in random order
    try:
        labels = []
        for threads in (1, 2):
            _kernels.set_threads(threads)
            labels.append(compiled_labels(xy, (h, w)))
    finally:
        _kernels.set_threads(None)
    np.testing.assert_array_equal(labels[0], labels[1])
    np.testing.assert_array_equal(labels[0], brute_force_labels(xy, (h, w)))


@needs_numba
@pytest.mark.parametrize("rule", ["mean", "paper"])
@pytest.mark.parametrize("channels, alpha", [(3, False), (3, True), (1, True)])
def test_estimate_and_sums_equal_numpy_bit_for_bit(monkeypatch, rule, channels, alpha):
    ref, xy = _random_case(3, 41, 57, 60, channels, alpha)
    labels = compiled_labels(xy, ref.shape)
    state = opt.State(ref, xy, labels, rule)
    fast = opt._estimate_moves(state), CellStats.from_labels(ref, labels, len(xy))
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    slow = opt._estimate_moves(state), CellStats.from_labels(ref, labels, len(xy))
    np.testing.assert_array_equal(fast[0], slow[0])
    for name in ("W", "S", "Q"):
        np.testing.assert_array_equal(getattr(fast[1], name), getattr(slow[1], name))


def _sweep_inputs(rule, steadiness=0.0):
    ref, _ = _random_case(7, 36, 44, 1)
    xy = hex_lattice_sites(ref.shape, interval=6, jitter=0.5, seed=1)
    state = opt.State(ref, xy, compiled_labels(xy, ref.shape), rule)
    h, w = ref.shape
    occ = np.full(h * w, -1, np.int32)
    occ[xy[:, 1] * w + xy[:, 0]] = np.arange(len(xy), dtype=np.int32)
    grid = _kernels.Grid(xy, ref.shape, 6.0)
    box = opt._cell_boxes(state.labels, xy)
    order = np.random.default_rng(0).permutation(len(xy))
    floor = opt.move_floor(state.energy, len(xy), steadiness)
    return state, [
        order, state.labels.reshape(-1), w, state.xy, occ, box, grid.head, grid.nxt,
        grid.size, grid.gw, grid.gh, ref.color, ref.w, ref.wc, ref.q, state.stats.W,
        state.stats.S, state.stats.Q, state.colors, state.cell_e, rule == "paper",
        state.energy, opt.tie_tolerance(ref, len(xy)), np.zeros(len(xy), bool), floor,
    ]  # fmt: skip


@needs_numba
@pytest.mark.parametrize("steadiness", [0.0, 0.05])
@pytest.mark.parametrize("rule", ["mean", "paper"])
def test_compiled_sweep_equals_its_python_source(rule, steadiness):
    # The compiled sweep and the very same code run by Python: numba's integer and float
    # semantics change nothing.
    _, compiled = _sweep_inputs(rule, steadiness)
    _, python = _sweep_inputs(rule, steadiness)
    out_c = _kernels.local_sweep(*compiled)
    out_p = _kernels.local_sweep.py_func(*python)
    assert out_c[1] > 0 and out_c == pytest.approx(out_p, rel=0, abs=0)
    for a, b in zip(compiled, python, strict=True):
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)


@needs_numba
def test_one_compiled_sweep_is_exact():
    # One sweep visits every site once; its predicted energy equals the energy recomputed
    # from scratch, and its labels are the exact labels of the moved sites.
    state, args = _sweep_inputs("mean")
    energy, moves, evaluations, _ = _kernels.local_sweep(*args)
    assert evaluations == len(state.xy) and moves > 0
    np.testing.assert_array_equal(state.labels, brute_force_labels(state.xy, state.labels.shape))
    state.refresh()
    assert energy == pytest.approx(state.energy, rel=1e-9)


@needs_numba
def test_a_sweep_shrinks_grown_boxes_and_moves_the_same():
    # Boxes only hold cells; an evaluation shrinks its site's to the cell's.  From boxes
    # grown by 7 pixels, a sweep moves the sites exactly as from the cells' own boxes,
    # and ends with the same boxes (each evaluated site's box is its cell's, then grows
    # with what later moves give the cell).
    _, exact = _sweep_inputs("mean")
    _, grown = _sweep_inputs("mean")
    box = grown[5]
    h, w = grown[1].shape[0] // grown[2], grown[2]
    box[:, 0] = np.maximum(box[:, 0] - 7, 0)
    box[:, 2] = np.maximum(box[:, 2] - 7, 0)
    box[:, 1] = np.minimum(box[:, 1] + 7, h)
    box[:, 3] = np.minimum(box[:, 3] + 7, w)
    assert not np.array_equal(box, exact[5])
    out_exact = _kernels.local_sweep(*exact)
    out_grown = _kernels.local_sweep(*grown)
    assert out_exact[1] > 0 and out_grown == out_exact
    for a, b in zip(exact, grown, strict=True):
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)


@needs_numba
def test_a_site_that_moved_far_from_a_cell_leaves_its_evaluation_standing():
    # Three cells side by side: s (site 0) on x < 10, site 2 on 10 <= x < 20, u (site 1)
    # beyond.  s's window (its box and 4 pixels more) holds labels 0 and 2 only.
    width, height = 40, 11
    cols = np.arange(width)
    labels = np.tile(np.where(cols < 10, 0, np.where(cols < 20, 2, 1)), height).astype(np.int32)
    xy = np.array([[5, 5], [30, 5], [15, 5]], np.int64)
    before = xy.copy()
    win = np.array([0, height, 0, 14], np.int64)

    def reaches(u_before, u_now, window=win):
        before[1], xy[1] = u_before, u_now
        return _kernels._move_reaches(0, 1, window, labels, width, xy, before)

    # Far from every pixel of s, before and after: the evaluation stands.
    assert not reaches((31, 5), (30, 5))
    # As near to a pixel of s, (9, 5), as s moved away from it (5 px and 1, 26): it may
    # take that pixel under some move, before the move or after it.
    assert reaches((31, 5), (14, 5))
    assert reaches((14, 5), (30, 5))
    # Owning a pixel of the window: the window's joining tests read its position.
    assert reaches((31, 5), (30, 5), np.array([0, height, 0, 22], np.int64))


def test_switching_numba_off_runs_the_numpy_code(tmp_path):
    code = (
        "import numpy as np, vitrail\n"
        "from vitrail import _kernels\n"
        "assert not _kernels.AVAILABLE\n"
        "img = np.random.default_rng(0).random((40, 50, 3)).astype(np.float32)\n"
        "p = vitrail.optimize(img, cell_size=8)\n"
        "assert p.history['local'] <= p.history['global'] <= p.history['initial']\n"
        "print('ok')\n"
    )
    env = dict(os.environ, VITRAIL_NUMBA="0")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def _python(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh Python, which must succeed."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out


@needs_numba
def test_numba_loads_on_the_first_call_and_compiles_every_kernel():
    # Importing the kernels does not import numba; the first call of any kernel turns
    # every one into a numba dispatcher (compiled kernels call each other by name), the
    # parallel ones behind a lock that lets one call at a time through.
    code = (
        "import sys\n"
        "import numpy as np\n"
        "from vitrail import _kernels\n"
        "assert _kernels.AVAILABLE and 'numba' not in sys.modules\n"
        "grid = _kernels.Grid(np.array([[1, 2], [5, 3]]), (8, 8), 4.0)\n"
        "from numba.core.registry import CPUDispatcher\n"
        "names = [n for n, (_, par) in _kernels._KERNELS.items() if not par and\n"
        "         not isinstance(getattr(_kernels, n), CPUDispatcher)]\n"
        "assert names == [], names\n"
        "par = [n for n, (_, p) in _kernels._KERNELS.items() if p]\n"
        "assert 'nearest_labels' in par, par\n"
        "assert all(getattr(_kernels, n).__wrapped__ is _kernels._KERNELS[n][0] for n in par)\n"
        "assert grid.head.max() >= 0 and _kernels.local_sweep.py_func.__name__ == 'local_sweep'\n"
        "print(len(_kernels._KERNELS))\n"
    )
    out = _python(code)
    assert int(out.stdout) >= len(_kernels.__all__) - 2  # every public kernel, and helpers


@needs_numba
def test_numba_version_is_read_from_its_folder_as_its_metadata_has_it(tmp_path, monkeypatch):
    from importlib import metadata

    assert _kernels._numba_version() == metadata.version("numba")
    # No dist-info folder beside the package (say, a source checkout on the path): the
    # metadata decide; and without any, numba counts as absent.
    package = tmp_path / "numba"
    package.mkdir()
    (package / "__init__.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "numba", raising=False)  # found anew, not as loaded
    monkeypatch.setattr(metadata, "version", lambda name: "0.58.1")
    assert _kernels._numba_version() == "0.58.1"
    assert not _kernels._numba_usable()

    def missing(name):
        raise metadata.PackageNotFoundError(name)

    monkeypatch.setattr(metadata, "version", missing)
    assert _kernels._numba_version() is None and not _kernels._numba_usable()


@needs_numba
def test_a_numba_that_fails_to_import_falls_back_to_numpy():
    # Installed (so AVAILABLE is True) but broken: the first call runs the Python source,
    # says so once, and the engine goes on with its numpy code.
    code = (
        "import sys\n"
        "import numpy as np, vitrail\n"
        "from vitrail import _kernels\n"
        "assert _kernels.AVAILABLE\n"
        "sys.modules['numba'] = None  # import numba now raises ImportError\n"
        "img = np.random.default_rng(0).random((40, 50, 3)).astype(np.float32)\n"
        "p = vitrail.optimize(img, cell_size=8)\n"
        "assert not _kernels.AVAILABLE\n"
        "assert p.history['local'] <= p.history['global'] <= p.history['initial']\n"
        "print('ok')\n"
    )
    out = _python(code)
    assert out.stdout.strip() == "ok"
    assert "numba does not load" in out.stderr


@needs_numba
def test_both_paths_reach_similar_energies(shapes):
    # Site by site (compiled) and by groups (numpy) are different orders of the same
    # exact step: different local optima, of about the same quality.
    paper_steps = {"cell_size": 8, "detail": 0, "relocation": 0}
    fast = vitrail.optimize(shapes, **paper_steps).energy
    _kernels.AVAILABLE = False
    try:
        slow = vitrail.optimize(shapes, **paper_steps).energy
    finally:
        _kernels.AVAILABLE = True
    assert fast == pytest.approx(slow, rel=0.25)


def test_reporter_still_sees_every_sweep():
    seen = []
    img = np.random.default_rng(1).random((30, 30, 3)).astype(np.float32)
    ref = Reference.from_image(img, None)
    xy = hex_lattice_sites(ref.shape, interval=6, jitter=0.3, seed=0)
    state = opt.State(ref, xy, compiled_labels(xy, ref.shape) if _kernels.AVAILABLE else
                      brute_force_labels(xy, ref.shape), "mean")  # fmt: skip
    opt.local_step(state, 5, 0.0, 0, Reporter(lambda stage, f: seen.append((stage, f))))
    assert seen[0] == ("local step", 0.0) and seen[-1] == ("local step", 1.0)


@needs_numba
@pytest.mark.parametrize("interval", [7, 2])
def test_groups_are_the_same_on_both_paths(monkeypatch, interval):
    # interval 2: cells of 3 or 4 pixels, some with more neighbours than a table row.
    xy = hex_lattice_sites((120, 150), interval=interval, jitter=0.5, seed=4)
    labels = brute_force_labels(xy, (120, 150)) if interval > 2 else compiled_labels(xy, (120, 150))
    active = np.random.default_rng(1).random(len(xy)) < 0.7
    codes = opt._touching(labels, len(xy))
    fast = opt.Grouping(labels, len(xy)).batches(active, np.random.default_rng(9))
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    np.testing.assert_array_equal(opt._touching(labels, len(xy)), codes)
    slow = opt.Grouping(labels, len(xy)).batches(active, np.random.default_rng(9))
    assert len(fast) == len(slow) > 1
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a, b)
    # Every pair of cells with touching pixels, and no other.
    u, v = codes // len(xy), codes % len(xy)
    right = labels[:, :-1] != labels[:, 1:]
    assert set(zip(u.tolist(), v.tolist(), strict=True)) >= {
        tuple(sorted(p)) for p in zip(labels[:, :-1][right], labels[:, 1:][right], strict=True)
    }
    # Two sites of one group are never neighbours.
    for group in fast:
        members = set(group.tolist())
        assert not any(a in members and b in members for a, b in zip(u, v, strict=True))


@needs_numba
@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    channels=st.sampled_from([1, 3]),
    scale=st.sampled_from([1.0, 1.5, 3.0]),
    glass=st.booleans(),
)
def test_compiled_lead_gives_the_numpy_pixels(seed, channels, scale, glass):
    # The lead's coverage and blend, compiled and in numpy: the same float32 pixels.
    from vitrail._render import render_mosaic

    rng = np.random.default_rng(seed)
    h, w, n = 30, 44, 25
    flat = rng.choice(h * w, size=n, replace=False)
    centres = np.stack([flat % w, flat // w], axis=1) + rng.random((n, 2)) * 0.9
    colors = rng.random((n, channels)).astype(np.float32)
    params = vitrail.Params(lead_width=1.5, lead_contrast=3.0, glass_variation=0.1 * glass)
    pattern = vitrail.Pattern((h, w), np.arange(n), centres, colors, None, params)
    compiled, _ = render_mosaic(pattern, scale=scale)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_kernels, "AVAILABLE", False)
        numpy_, _ = render_mosaic(pattern, scale=scale)
    np.testing.assert_array_equal(compiled, numpy_)
    lead = vitrail._render.lead_color_value(params, channels).astype(np.float32)
    assert np.all(np.abs(compiled - lead) < 1e-6, axis=2).any()  # some pixels are all lead


def _site_centres(seed, h, w, n):
    """``n`` distinct pixel sites, off the pixel centres by up to 0.9 px for odd seeds."""
    rng = np.random.default_rng(seed)
    flat = rng.choice(h * w, size=n, replace=False)
    centres = np.stack([flat % w, flat // w], axis=1).astype(np.float64)
    if seed % 2:
        centres += rng.random((n, 2)) * 0.9
    return rng, centres


@needs_numba
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("shaded", [False, True])
def test_compiled_scan_conversion_gives_the_numpy_spans(seed, shaded):
    # Cell polygons (on integer sites, so vertices and edges fall on pixel-centre rows
    # too), scan-converted compiled and in numpy: the same span ends and colours.
    from vitrail._diagram import voronoi_diagram
    from vitrail._raster import scan_convert

    h, w, n = 40, 57, 30
    rng, centres = _site_centres(seed, h, w, n)
    d = voronoi_diagram(centres, (h, w))
    for scale in (1.0, 2.5):
        vertices = d.vertices * scale
        corner = rng.random((n, vertices.shape[1], 3)) if shaded else None
        _assert_same(*_both(scan_convert, vertices, d.counts, int(h * scale), corner))


@needs_numba
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_compiled_clipping_gives_the_numpy_polygons(seed):
    # The analytic diagram (cells clipped half-plane by half-plane) and one more clip of
    # some of its cells by random lines, compiled and in numpy: the same arrays.
    from vitrail._diagram import clip_convex, voronoi_diagram

    h, w, n = 37, 61, 40
    rng, centres = _site_centres(seed, h, w, n)
    d, other = _both(voronoi_diagram, centres, (h, w))
    _assert_same(d, other)
    rows = np.sort(rng.choice(n, size=15, replace=False))
    angle = rng.random(15) * 2 * np.pi
    normal = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    offset = (d.sites[rows] * normal).sum(axis=1) + rng.normal(0, 2, 15)
    label = -rng.integers(1, 5, 15)
    a, b = _both(clip_convex, d.vertices, d.across, d.counts, rows, normal, offset, label)
    assert not np.array_equal(a[2], d.counts)  # some cells were clipped
    _assert_same(a, b)


# --- the renderer's compiled passes against their numpy code ------------------------------


def _both(fn, *args):
    """``fn(*args)`` with the compiled kernels, then with the numpy code."""
    compiled = fn(*args)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_kernels, "AVAILABLE", False)
        numpy_ = fn(*args)
    return compiled, numpy_


def _assert_same(a, b):
    """Bit-for-bit equality of arrays, None, and tuples or dataclasses of them."""
    import dataclasses

    if dataclasses.is_dataclass(a):
        a = [getattr(a, f.name) for f in dataclasses.fields(a)]
        b = [getattr(b, f.name) for f in dataclasses.fields(b)]
    if isinstance(a, tuple | list):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_same(x, y)
    elif a is None or b is None:
        assert a is None and b is None
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b


def _render_case(kind, seed, channels=3, alpha=False):
    """A pattern whose diagram has what the kernels must get right: random sites, a
    lattice (cocircular sites, zero-length edges), a ring (a cell of 20 corners), a line
    (strips), and few sites (every pair clipped)."""
    rng = np.random.default_rng(seed)
    h, w = 45, 70
    if kind == "random":
        flat = rng.choice(h * w, size=160, replace=False)
        xy = np.stack([flat % w, flat // w], axis=1)
    elif kind == "lattice":
        gx, gy = np.meshgrid(np.arange(2, w, 6), np.arange(1, h, 6))
        xy = np.stack([gx.ravel(), gy.ravel()], axis=1)
    elif kind == "ring":
        angle = np.arange(20) * (2 * np.pi / 20) + rng.random()
        ring = np.stack([35 + 18 * np.cos(angle), 22 + 18 * np.sin(angle)], axis=1)
        xy = np.unique(np.vstack([[[35, 22]], np.round(ring)]).astype(np.int64), axis=0)
    elif kind == "line":
        xy = np.stack([np.arange(3, w, 7), np.full(len(range(3, w, 7)), 20)], axis=1)
    else:  # few
        flat = rng.choice(h * w, size=9, replace=False)
        xy = np.stack([flat % w, flat // w], axis=1)
    n = len(xy)
    ids = np.sort(rng.choice(10 * n, size=n, replace=False))
    colors = rng.random((n, channels)).astype(np.float32)
    a = rng.random(n).astype(np.float32) if alpha else None
    return vitrail.Pattern((h, w), ids, xy.astype(np.int64), colors, a, vitrail.Params(seed=seed))


_KINDS = ["random", "lattice", "ring", "line", "few"]


@needs_numba
@pytest.mark.parametrize("n", [*range(1, 20), 31, 64, 65, 100, 127, 128])
def test_compiled_sums_add_as_numpy_does(n):
    # numpy's float sum along a row is pairwise (8 partial sums from 8 values on): the
    # kernels that must give its very results add in its order.
    rng = np.random.default_rng(n)
    a = rng.standard_normal((300, n)) * 10.0 ** rng.integers(-6, 7, (300, n))
    expect = a.sum(axis=1)
    got = np.array([_kernels._numpy_sum(row, n) for row in a])
    np.testing.assert_array_equal(got, expect)


@needs_numba
@pytest.mark.parametrize("kind", _KINDS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_diagram_gives_the_numpy_diagram(kind, seed):
    # The candidates (nearest first), the cells clipped and merged, and the edge lines at
    # two scales, compiled and in numpy: the same arrays.
    from vitrail._diagram import _candidates, edge_lines, voronoi_diagram

    pattern = _render_case(kind, seed)
    sites = pattern.centres
    if seed == 2:
        sites = sites + np.random.default_rng(seed).random(sites.shape) * 0.9
    _assert_same(*_both(_candidates, sites))
    d, other = _both(voronoi_diagram, sites, pattern.shape)
    _assert_same(d, other)
    for scale in (1.0, 2.5):
        v = d.vertices * scale
        _assert_same(*_both(edge_lines, v, d.counts))


@needs_numba
@pytest.mark.parametrize("kind", _KINDS)
@pytest.mark.parametrize("seed", [0, 1, 2, 7])
def test_compiled_corner_noise_gives_the_numpy_noise(kind, seed):
    from vitrail._diagram import voronoi_diagram
    from vitrail._render import _corner_noise

    pattern = _render_case(kind, seed)
    d = voronoi_diagram(pattern.centres, pattern.shape)
    fast, slow = _both(_corner_noise, d, pattern.ids, seed * 1000003)
    _assert_same(fast, slow)
    assert np.all(np.abs(fast) <= 1)


@needs_numba
@pytest.mark.parametrize("kind", _KINDS)
@pytest.mark.parametrize("scale", [1.0, 2.5, 0.7])
@pytest.mark.parametrize("channels", [1, 3])
def test_compiled_spans_and_runs_give_the_numpy_ones(kind, scale, channels):
    # The spans (sorted, their seam pixels, their Gouraud colours or none), the tie pixels,
    # the lead's half-widths and the pure-glass runs, compiled and in numpy: the same arrays.
    from vitrail._cells import cell_spans, tie_pixels
    from vitrail._diagram import voronoi_diagram
    from vitrail._lead import glass_runs, half_widths
    from vitrail._raster import Raster
    from vitrail._render import glass_corners

    pattern = _render_case(kind, int(scale * 10) + channels, channels)
    d = voronoi_diagram(pattern.centres, pattern.shape)
    colors = pattern.colors.astype(np.float64)
    for glass, border in ((0.0, True), (0.1, False)):
        p = pattern.params.replace(glass_variation=glass, border_lead=border)
        corner = glass_corners(d, pattern, p, colors)
        raster = Raster(pattern, d, scale)
        spans, other = _both(cell_spans, raster, corner)
        _assert_same(spans, other)
        _assert_same(*_both(tie_pixels, raster, spans, corner, colors))
        half, other = _both(half_widths, d, colors, p, raster.mean_scale)
        _assert_same(half, other)
        _assert_same(*_both(glass_runs, raster, spans, half))


@needs_numba
@pytest.mark.parametrize("kind", _KINDS)
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("scale", [1.0, 2.5])
def test_compiled_render_gives_the_numpy_pixels(kind, seed, scale):
    # Whole mosaics, shaded and flat, grey and RGB, with and without alpha, lead and
    # border lead: the same float32 pixels, and the same labels.
    from vitrail._render import render_labels, render_mosaic

    for channels, alpha, lead, border, glass in [
        (3, False, 2.0, True, 0.08),
        (1, True, 5.0, False, 0.0),
        (3, True, 0.0, True, 0.08),
        (1, False, 2.0, True, 0.3),
    ]:
        pattern = _render_case(kind, seed, channels, alpha)
        p = pattern.params.replace(lead_width=lead, border_lead=border, glass_variation=glass)
        fast, slow = _both(render_mosaic, pattern, p, scale)
        _assert_same(fast, slow)
        _assert_same(*_both(render_labels, pattern, scale))


@needs_numba
@pytest.mark.parametrize("kind", ["random", "ring"])
def test_compiled_render_is_the_same_on_any_thread_count(kind):
    # The diagram, the span sort, the glass runs and the drawing run pieces of cells or
    # rows on several threads, each on its own: one thread or more, the same pixels.
    from vitrail._render import render_mosaic

    pattern = _render_case(kind, 3, 3, alpha=True)
    try:
        results = []
        for count in (1, 2, 3):
            _kernels.set_threads(count)
            results.append(render_mosaic(pattern, pattern.params, 2.5))
    finally:
        _kernels.set_threads(None)
    for other in results[1:]:
        _assert_same(results[0], other)


@needs_numba
def test_cells_that_need_more_room_are_clipped_again_with_more():
    # Each cell gets room for 4 + K vertices; with less, the cells are clipped again with
    # twice the room until they fit, and come out the same.
    from vitrail._diagram import _candidates, _clipped_cells

    pattern = _render_case("ring", 0)
    sites = pattern.centres
    cand = _candidates(sites)
    wide = _clipped_cells(sites, cand, pattern.shape)
    assert wide[2].max() == 20
    _assert_same(_clipped_cells(sites, cand, pattern.shape, room=1), wide)


@needs_numba
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cell_boxes_equal_find_objects(monkeypatch, seed):
    rng = np.random.default_rng(seed)
    h, w, n = 41, 67, 90
    xy = np.stack([rng.integers(0, w, n), rng.integers(0, h, n)], axis=1)
    xy[7] = xy[6]
    labels = compiled_labels(xy, (h, w))  # a duplicate site owns no pixel
    labels[rng.random((h, w)) < 0.05] = 3  # and a cell in many pieces
    fast = opt._cell_boxes(labels, xy)
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    np.testing.assert_array_equal(fast, opt._cell_boxes(labels, xy))


@needs_numba
def test_touching_cells_past_a_table_row(monkeypatch):
    # One cell along the top touching 40 one-pixel cells: its pairs overflow the table's
    # rows into the extra list, and the set is the numpy code's.
    labels = np.zeros((3, 40), np.int32)
    labels[1] = np.arange(1, 41)
    labels[2] = 41
    fast = opt._touching(labels, 42)
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    slow = opt._touching(labels, 42)
    np.testing.assert_array_equal(fast, slow)
    assert len(fast) == 40 + 39 + 40  # the top cell's, the row's, the bottom cell's


@needs_numba
@pytest.mark.parametrize("shape", [(9, 14, 3), (10, 7, 1), (5, 6, 4), (11, 13)])
def test_halve_equals_numpy_bit_for_bit(monkeypatch, shape):
    # A last odd row or column is dropped; four float32 added in float64 are exact, so
    # the compiled means are numpy's, bit for bit.
    rng = np.random.default_rng(len(shape))
    a = (rng.random(shape) * rng.choice([1e-30, 1.0, 1e30], shape)).astype(np.float32)
    fast = opt._halve(a)
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    slow = opt._halve(a)
    assert fast.dtype == slow.dtype == np.float32 and fast.shape == slow.shape
    np.testing.assert_array_equal(fast.view(np.uint32), slow.view(np.uint32))


@needs_numba
def test_labels_where_keys_would_not_fit(monkeypatch):
    # Distance and index in one int64 key, unless a key could overflow (a picture of
    # millions of pixels a side): then the comparisons one by one, the same labels.
    rng = np.random.default_rng(5)
    h, w = 23, 31
    xy = np.concatenate([rng.integers(0, [w, h], (40, 2)), [[0, 0], [w - 1, h - 1]]])
    xy[5] = xy[2]  # a duplicate: the lower index wins
    grid = _kernels.Grid(xy, (h, w), 4.0)
    out = []
    for top in (_kernels._KEY_TOP, 1):  # the Python source reads it when called
        monkeypatch.setattr(_kernels, "_KEY_TOP", top)
        out.append(np.empty(h * w, np.int32))
        _kernels.nearest_labels.py_func(
            xy, h, w, grid.head, grid.nxt, grid.size, grid.gw, grid.gh, out[-1]
        )
    for labels in out:
        np.testing.assert_array_equal(labels.reshape(h, w), brute_force_labels(xy, (h, w)))


@needs_numba
@pytest.mark.parametrize("interval", [7, 3])
def test_compiled_square_of_the_touching_graph_is_scipys(monkeypatch, interval):
    # The groups' graph: a cell's neighbours, theirs, and itself if it has any (a
    # duplicate site owns no pixel: its row stays empty).
    xy = hex_lattice_sites((90, 110), interval=interval, jitter=0.5, seed=3)
    xy = np.concatenate([xy, xy[:1]])
    labels = compiled_labels(xy, (90, 110))
    fast = opt.Grouping(labels, len(xy)).square
    assert fast.has_sorted_indices
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    slow = opt.Grouping(labels, len(xy)).square
    np.testing.assert_array_equal(fast.toarray(), slow.toarray())
    assert fast[len(xy) - 1].nnz == 0 and fast[0, 0]


@needs_numba
@pytest.mark.parametrize("shape", [(1, 1, 3), (1, 6, 1), (5, 1, 3), (41, 57, 3), (30, 2, 4)])
def test_sobel_magnitude_is_scipys_bit_for_bit(monkeypatch, shape):
    # The detail map's Sobel magnitude: scipy's float64 passes, each rounded to float32,
    # whatever the values (tiny, huge, overflowing to inf).
    from vitrail._detail import detail_density

    rng = np.random.default_rng(shape[1])
    scale = rng.choice([1e-30, 1e-7, 1.0, 1e7, 3e38], shape)
    img = (rng.random(shape) * scale * rng.choice([-1, 1], shape)).astype(np.float32)
    fast = np.zeros(shape[:2], np.float32)
    _kernels.sobel_magnitude(img, fast)
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    from scipy import ndimage

    slow = np.zeros(shape[:2], np.float32)
    with np.errstate(over="ignore"):
        for c in range(shape[2]):
            for axis in (0, 1):
                d = ndimage.sobel(np.ascontiguousarray(img[..., c]), axis=axis, mode="nearest")
                slow += d * d
    np.testing.assert_array_equal(fast.view(np.uint32), np.sqrt(slow).view(np.uint32))
    smooth = np.clip(img, 0, 1)
    numpy_map = detail_density(smooth, 20)
    monkeypatch.setattr(_kernels, "AVAILABLE", True)
    np.testing.assert_array_equal(detail_density(smooth, 20), numpy_map)


@needs_numba
def test_estimate_is_the_same_in_any_number_of_groups():
    # The moves are shared out in groups (a group per thread); each sum still adds its
    # pixels in order, so the estimate does not depend on the groups.
    ref, xy = _random_case(4, 47, 61, 90)
    state = opt.State(ref, xy, compiled_labels(xy, ref.shape), "mean")
    out = []
    for groups in (1, 2, 3, 8):
        into = np.zeros((8, len(xy))), np.zeros((8, len(xy)))
        _kernels.estimate_moves(state.labels.reshape(-1), ref.shape[1], ref.color, ref.w,
                                state.colors.astype(np.float32), *into, groups)  # fmt: skip
        out.append(into[0] + into[1])
    for dE in out[1:]:
        np.testing.assert_array_equal(dE, out[0])
    assert np.count_nonzero(out[0]) > 100
