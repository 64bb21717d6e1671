"""The GL backend (moderngl, headless EGL; Mesa llvmpipe where there is no GPU).

Skipped, with the reason, where no OpenGL 4.5 context can be made.  Every test checks
that GL recorded no error and that no GL object was left for the garbage collector.
"""

import gc
import logging
import subprocess
import sys

import numpy as np
import pytest

import vitrail
from vitrail import _kernels
from vitrail._energy import Reference
from vitrail._lattice import hex_lattice_sites
from vitrail._optimize import State, global_step
from vitrail._progress import Reporter
from vitrail._voronoi import CpuBackend, brute_force_labels

gl = pytest.importorskip("vitrail.gl")


@pytest.fixture(scope="module")
def dev():
    try:
        d = gl.device()
    except gl.GlUnavailable as e:
        pytest.skip(f"no OpenGL 4.5 context: {e}")
    # Objects dropped without release() land in ctx.objects instead of being freed.
    d.ctx.gc_mode = "context_gc"
    yield d
    d.ctx.gc_mode = None


@pytest.fixture(autouse=True)
def no_gl_errors_or_leaks(dev):
    dev.ctx.clear_errors()
    yield
    gc.collect()
    assert dev.ctx.error == "GL_NO_ERROR"
    import moderngl

    leaked = [o for o in dev.ctx.objects if not isinstance(o, moderngl.InvalidObject)]
    names = [type(o).__name__ for o in leaked]
    for o in leaked:
        o.release()
    dev.ctx.objects.clear()  # released ones (InvalidObject) too: ctx.gc() trips on those
    assert names == [], f"GL objects dropped without release(): {names}"


@pytest.fixture
def backend(dev):
    return gl.GlBackend(dev)


class ExactCpu(CpuBackend):
    """The CPU backend with the exact tie rule everywhere (the GL backend always has it)."""

    def labels(self, xy, shape, exact_ties=True):
        return super().labels(xy, shape, True)


# --- labels ------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(40))
def test_labels_equal_the_cpu_backend(backend, seed):
    rng = np.random.default_rng(seed)
    h, w = rng.integers(1, 65, 2)
    n = int(rng.integers(1, 80))
    # Sites on a coarse lattice, duplicates included, make many exact ties.
    step = int(rng.choice([1, 2, 3, 5]))
    xy = np.stack(
        [
            rng.integers(0, (w - 1) // step + 1, n) * step,
            rng.integers(0, (h - 1) // step + 1, n) * step,
        ],
        axis=1,
    )
    labels = backend.labels(xy, (h, w))
    assert labels.dtype == np.int32
    np.testing.assert_array_equal(labels, CpuBackend().labels(xy, (h, w)))
    np.testing.assert_array_equal(labels, brute_force_labels(xy, (h, w)))


def test_labels_of_far_apart_sites_come_from_the_cpu(backend, caplog):
    # One site 1200 px from the far end: beyond the cones' depth range (about 1024 px).
    xy = np.array([[0, 0], [3, 0]])
    with caplog.at_level(logging.INFO, logger="vitrail.gl"):
        labels = backend.labels(xy, (1, 1200))
    np.testing.assert_array_equal(labels, CpuBackend().labels(xy, (1, 1200)))
    assert "CPU" in caplog.text


# --- optimisation ------------------------------------------------------------------------


def _start(img, rule, cell=8.0):
    ref = Reference.from_image(img.astype(np.float32), None)
    xy = hex_lattice_sites(
        ref.shape, interval=cell, cells=0, jitter=0.25, seed=0, density=None, density_strength=2
    )
    return State(ref, xy, CpuBackend().labels(xy, ref.shape), rule)


def test_global_step_moves_the_sites_the_cpu_moves(backend, shapes):
    # With the same labels (exact ties on both) the GPU's estimate picks the CPU's moves.
    a, ia = global_step(_start(shapes, "mean"), ExactCpu(), 40, 0.002, Reporter(None))
    b, ib = global_step(_start(shapes, "mean"), backend, 40, 0.002, Reporter(None))
    assert ia == ib > 0
    np.testing.assert_array_equal(a.xy, b.xy)
    assert b.energy == pytest.approx(a.energy, rel=1e-9)


@pytest.mark.parametrize("rule", ["mean", "paper"])
def test_local_step_is_exact(backend, shapes, rule):
    state = _start(shapes, rule)
    start = state.energy
    state, record = backend.local_step(state, 30, 0.0005, 0, Reporter(None))
    assert record["moves"] > 0 and record["predicted_energy"] < start
    np.testing.assert_array_equal(state.labels, CpuBackend().labels(state.xy, state.labels.shape))
    state.refresh()  # everything from scratch
    assert record["predicted_energy"] == pytest.approx(state.energy, rel=1e-9, abs=1e-9)


def test_both_backends_solve_the_quadrants(quadrants):
    # Four flat quadrants: any good local optimum with a site in each has no error left.
    for backend in ("cpu", "gl"):
        pattern = vitrail.optimize(quadrants, cell_size=20, jitter=0.0, backend=backend)
        assert pattern.energy == pytest.approx(0.0, abs=1e-9), backend


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("rule", ["mean", "paper"])
def test_same_seed_same_sites_as_the_cpu(dev, rule, shapes):
    # The same labels (exact ties on both), the same global moves, and local steps that
    # take the sites one by one in the same order: the same sites, seed by seed.
    from importlib import resources

    from PIL import Image

    with resources.as_file(resources.files("vitrail") / "data" / "chelsea.png") as path:
        photo = Image.open(path).convert("RGB")
    # A photo, and flat shapes, whose many exactly equal moves only the tie rule tells apart.
    cases = [(np.asarray(photo.resize((s, s), Image.LANCZOS)), s, seeds) for s, seeds in
             ((64, range(4)), (96, range(1)))] + [(shapes, "shapes", range(2))]  # fmt: skip
    for img, size, seeds in cases:
        for seed in seeds:
            a, b = (
                vitrail.optimize(img, cell_size=8, color_rule=rule, backend=k, seed=seed)
                for k in ("cpu", "gl")
            )
            np.testing.assert_array_equal(a.xy, b.xy, err_msg=f"{size} px, seed {seed}")
            assert b.energy == pytest.approx(a.energy, rel=1e-9)
            assert a.history["local_moves"] > 0


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba is not installed")
def test_steady_key_frames_same_sites_as_the_cpu(dev):
    # Animation key frames move a site only for a gain over the floor, on both backends.
    from importlib import resources

    from PIL import Image

    from vitrail._animate import initial_sites, optimize_key_frame

    with resources.as_file(resources.files("vitrail") / "data" / "chelsea.png") as path:
        photo = np.asarray(Image.open(path).convert("RGB").resize((64, 64), Image.LANCZOS))
    sites = initial_sites((64, 64), vitrail.Params(cell_size=8))
    free, steady, steady_gl = (
        optimize_key_frame(photo, sites, vitrail.Params(cell_size=8, steadiness=s, backend=k))
        for s, k in ((0.0, "cpu"), (0.02, "cpu"), (0.02, "gl"))
    )
    np.testing.assert_array_equal(steady.xy, steady_gl.xy)
    assert steady_gl.energy == pytest.approx(steady.energy, rel=1e-9)
    assert steady.history["local_moves"] > 0 and not np.array_equal(steady.xy, free.xy)


# --- choosing ----------------------------------------------------------------------------


def test_schema_offers_auto_cpu_gl():
    p = vitrail.schema.schema_param("backend")
    assert p.nicks == ("auto", "cpu", "gl") and p.default == "auto"


def test_auto_falls_back_with_one_log_line(monkeypatch, caplog):
    from vitrail.gl import _choose

    def fail(*a, **k):
        raise gl.GlUnavailable(f"no EGL display (test); {gl._context.FIX}")

    monkeypatch.setattr("vitrail.gl._backend.device", fail)
    monkeypatch.setattr(_choose, "_told", False)
    with caplog.at_level(logging.INFO, logger="vitrail.gl"):
        for _ in range(3):
            assert isinstance(_choose.choose_backend("auto"), CpuBackend)
    assert len(caplog.records) == 1 and "no EGL display" in caplog.text
    with pytest.raises(vitrail.ParamError, match="backend: 'gl' cannot be used here.*apt-get"):
        _choose.choose_backend("gl")


def test_auto_leaves_software_rasterisers_to_gl(dev, monkeypatch, caplog):
    from vitrail.gl import _choose

    monkeypatch.setattr(_choose, "_told", False)
    with caplog.at_level(logging.INFO, logger="vitrail.gl"):
        auto = _choose.choose_backend("auto")
        _choose.choose_backend("auto")
    assert isinstance(_choose.choose_backend("gl"), gl.GlBackend)
    if _choose.is_software(dev.ctx.info["GL_RENDERER"]):
        assert isinstance(auto, CpuBackend)
        assert len(caplog.records) == 1 and "software rasteriser" in caplog.text
    else:
        assert isinstance(auto, gl.GlBackend) and not caplog.records
    assert _choose.is_software("llvmpipe (LLVM 15.0.6, 256 bits)")
    assert not _choose.is_software("NVIDIA H100 PCIe/PCIe/SSE2")


def test_engine_works_without_moderngl(tmp_path):
    code = (
        "import sys; sys.modules['moderngl'] = None\n"
        "import numpy as np, vitrail\n"
        "img = np.zeros((16, 16, 3), np.uint8); img[:, 8:] = 255\n"
        "assert len(vitrail.optimize(img, cell_size=6, backend='auto')) > 1\n"
        "try:\n"
        "    vitrail.optimize(img, cell_size=6, backend='gl')\n"
        "except vitrail.ParamError as e:\n"
        "    assert 'moderngl is not installed' in str(e), e\n"
        "else:\n"
        "    raise AssertionError('gl without moderngl did not raise')\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path)


def test_cli_has_backend_option(capsys):
    from vitrail.cli import main

    with pytest.raises(SystemExit):
        main(["mosaic", "--help"])
    out = capsys.readouterr().out
    assert "--backend {auto,cpu,gl}" in out


# --- effects -----------------------------------------------------------------------------


def _distance_to_edges(pattern, params, scale):
    """Per output pixel, how far its centre is from a cell edge or a lead band's edge."""
    from vitrail._diagram import edge_lines, voronoi_diagram
    from vitrail._lead import half_widths
    from vitrail._render import output_shape, render_labels

    d = voronoi_diagram(pattern.centres, pattern.shape)
    h_out, w_out = output_shape(pattern.shape, scale)
    sx, sy = w_out / pattern.shape[1], h_out / pattern.shape[0]
    inward, offset = edge_lines(d.vertices * np.array([sx, sy]), d.counts)
    half = half_widths(d, pattern.colors.astype(np.float64), params, np.sqrt(sx * sy))
    cell = render_labels(pattern, scale, diagram=d).reshape(-1)
    yy, xx = np.mgrid[0:h_out, 0:w_out]
    p = np.stack([xx.reshape(-1) + 0.5, yy.reshape(-1) + 0.5], axis=1)
    dist = (inward[cell] * p[:, None, :]).sum(axis=2) - offset[cell]
    valid = np.arange(d.vertices.shape[1])[None, :] < d.counts[cell][:, None]
    near = np.minimum(np.abs(dist), np.where(half[cell] > 0, np.abs(dist - half[cell]), np.inf))
    return np.where(valid, near, np.inf).min(axis=1).reshape(h_out, w_out)


@pytest.mark.parametrize(
    "effects",
    [
        {"lead_width": 0.0, "lead_contrast": 0.0, "glass_variation": 0.0},
        {},  # the defaults: lead of equation 2, Gouraud glass, border lead
        {"output_scale": 2.0, "glass_variation": 0.2},
    ],
)
def test_effects_differ_from_the_cpu_only_along_antialiased_edges(dev, shapes, effects):
    from vitrail._render import render_mosaic
    from vitrail.gl import render_mosaic as render_gl

    pattern = vitrail.optimize((shapes * 255).astype(np.uint8), cell_size=10, backend="cpu")
    params = pattern.params.replace(**effects)
    cpu, _ = render_mosaic(pattern, params)
    gpu, alpha = render_gl(pattern, params, dev=dev)
    assert gpu.shape == cpu.shape and gpu.dtype == np.float32 and alpha is None
    diff = np.abs(gpu - cpu).max(axis=2)
    near = _distance_to_edges(pattern, params, params.output_scale)
    # A pixel box reaches 0.71 px from its centre: beyond that only the Gouraud shading
    # at the samples (not the centre) differs, by about a grey level at most.
    assert diff[near > 0.75].max() < 5e-3
    assert (diff > 0.02).mean() < 0.3


def test_render_with_backend_gl_draws_on_the_gpu(dev, shapes):
    img = (shapes * 255).astype(np.uint8)
    pattern = vitrail.optimize(img, cell_size=10, backend="cpu")
    out_gl = vitrail.render(pattern, backend="gl", like=img)
    out_cpu = vitrail.render(pattern, backend="cpu", like=img)
    assert out_gl.shape == img.shape and out_gl.dtype == np.uint8
    assert 0 < np.mean(out_gl != out_cpu) < 0.3  # anti-aliasing only


def test_any_thread_can_use_the_gl_backend(dev, shapes):
    """Issue 16: a GL context is current in one thread only; Blender's operator runs the
    engine in a worker thread, where it failed with 'cannot create buffer'."""
    import threading

    from vitrail.gl import _device

    img = (shapes * 255).astype(np.uint8)
    params = vitrail.Params(cell_size=8, global_iterations=3, local_sweeps=2, backend="gl")
    expected = vitrail.optimize(img, params)
    expected_image = vitrail.render(expected, params)
    results, errors, leftover = {}, [], []

    def work(k):
        try:
            pattern = vitrail.optimize(img, params)
            results[k] = (pattern, vitrail.render(pattern, params))
            leftover.append(getattr(_device._local, "device", None))
        except Exception as e:  # reported below, with the thread's message
            errors.append(repr(e))

    threads = [threading.Thread(target=work, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert sorted(results) == [0, 1, 2]
    for pattern, image in results.values():
        np.testing.assert_array_equal(pattern.xy, expected.xy)
        np.testing.assert_array_equal(image, expected_image)
    assert leftover == [None, None, None]  # each thread released the context it made
    assert gl.device() is dev  # and the main thread's device is untouched
