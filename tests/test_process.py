"""The engine process (vitrail.process): the host contract across a process boundary.

Jobs run in a real child process, as GIMP's plug-in runs them where its own Python has no
numpy; the results must be the in-process ones, byte for byte.
"""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from synthetic import flat_shapes

import vitrail
from vitrail import process

ENGINE_DIR = str(Path(vitrail.__file__).resolve().parents[1])
PARAMS = {"cell_size": 10.0, "global_iterations": 3, "local_sweeps": 2, "seed": 5}


def _job(channels=3, shape=(40, 56), **kw):
    rng = np.random.default_rng(channels)
    image = flat_shapes(*shape) + rng.normal(0, 0.03, (*shape, 3)).astype(np.float32)
    image = np.clip(image, 0, 1)
    if channels == 1:
        image = image.mean(axis=2, keepdims=True)
    elif channels == 2:
        image = np.dstack([image.mean(axis=2), rng.random(shape, dtype=np.float32)])
    elif channels == 4:
        image = np.dstack([image, rng.random(shape, dtype=np.float32)])
    image = np.ascontiguousarray(image, np.float32)
    return process.Job("mosaic", image.tobytes(), image.shape, dict(PARAMS), **kw), image


@pytest.fixture
def engine():
    with process.EngineProcess(sys.executable, ENGINE_DIR) as e:
        yield e


def test_frames_round_trip_headers_and_raw_payloads():
    stream = io.BytesIO()
    payload = np.arange(10, dtype=np.float32)
    process.write_frame(stream, {"event": "x", "n": 1}, [payload, b"ab"])
    stream.seek(0)
    header, payloads = process.read_frame(stream)
    assert header == {"event": "x", "n": 1, "payloads": [40, 2]}
    assert bytes(payloads[0]) == payload.tobytes() and bytes(payloads[1]) == b"ab"
    with pytest.raises(EOFError):
        process.read_frame(stream)


@pytest.mark.parametrize("data", [b"not json\n", b'{"payloads": [-1]}\n', b'{"payloads": ["x"]}\n'])
def test_bad_frames_are_refused(data):
    with pytest.raises(ValueError, match="frame"):
        process.read_frame(io.BytesIO(data))


def test_a_payload_cut_short_is_an_end_of_stream():
    with pytest.raises(EOFError, match="before the end of a payload"):
        process.read_frame(io.BytesIO(b'{"payloads": [10]}\nabc'))


@pytest.mark.parametrize("channels", [1, 2, 3, 4])
def test_engine_process_gives_the_in_process_mosaic(engine, channels):
    job, image = _job(channels)
    local = process.run_job(job)
    remote = engine.run(job)
    assert remote.shape == local.shape == image.shape
    assert remote.image == local.image
    assert remote.sites == local.sites
    # ... and the in-process job is the public API's own mosaic.
    params = vitrail.Params(**PARAMS)
    expected = vitrail.render(vitrail.optimize(image, params), params, like=image)
    assert np.frombuffer(local.image, np.float32).tobytes() == expected.tobytes()


def test_density_and_sites_travel_too(engine):
    job, image = _job(3)
    h, w = image.shape[:2]
    density = np.zeros((h, w), np.float32)
    density[:, : w // 2] = 1.0
    job.density = density.tobytes()
    job.params = dict(PARAMS, density_strength=3.0)
    remote = engine.run(job)
    assert remote.image == process.run_job(job).image
    pattern = vitrail.Pattern.from_dict(remote.sites)
    left = (pattern.xy[:, 0] < w // 2).sum()
    assert left > len(pattern) - left  # smaller cells where the density is bright
    # A layout given back is rendered as it is, without optimising (its colours are
    # stored to 6 decimals).
    again = process.Job("mosaic", image.tobytes(), image.shape, dict(PARAMS), sites=remote.sites)
    pixels = [np.frombuffer(r.image, np.float32) for r in (engine.run(again), remote)]
    assert np.allclose(*pixels, atol=1e-5)
    # A refine job starts from the sites and uses the layout's own parameters.
    refined = engine.run(process.Job("refine", image.tobytes(), image.shape, sites=remote.sites))
    assert (
        refined.image
        == process.run_job(
            process.Job("refine", image.tobytes(), image.shape, sites=remote.sites)
        ).image
    )


def test_progress_is_reported_and_a_false_cancels(engine):
    job, _ = _job(3)
    stages = []
    engine.run(job, lambda stage, fraction: stages.append((stage, fraction)))
    names = [s for s, _ in stages]
    assert names[0] == "initial sites" and names[-1] == "drawing glass and lead"
    assert {"global step", "local step"} <= set(names)
    assert all(0.0 <= f <= 1.0 for _, f in stages)
    with pytest.raises(process.EngineError) as caught:
        engine.run(job, lambda stage, fraction: stage != "global step")
    assert caught.value.kind == "Cancelled"
    assert engine.run(job).image == process.run_job(job).image  # the process serves on


@pytest.mark.parametrize(
    ("change", "kind", "words"),
    [
        ({"params": {"cell_size": -3}}, "ParamError", "cell_size"),
        ({"params": {"cell_sise": 3}}, "ParamError", "cell_sise"),
        ({"sites": {"format": "nope"}}, "SiteError", "not a vitrail site layout"),
        ({"shape": (40, 56, 7)}, "ImageError", "bytes"),
        ({"task": "paint"}, "internal", "unknown task"),
    ],
)
def test_errors_come_back_with_their_kind(engine, change, kind, words):
    job, _ = _job(3)
    for key, value in change.items():
        setattr(job, key, value)
    with pytest.raises(process.EngineError, match=words) as caught:
        engine.run(job)
    assert caught.value.kind == kind
    if kind != "internal":  # the same message in-process
        with pytest.raises(Exception, match=words):
            process.run_job(job)


def test_a_layout_for_another_size_is_a_site_error(engine):
    job, _ = _job(3)
    sites = engine.run(job).sites
    small, _ = _job(3, shape=(30, 30), sites=sites)
    with pytest.raises(process.EngineError, match="made for 56x40 pixels") as caught:
        engine.run(small)
    assert caught.value.kind == "SiteError"


def test_a_killed_engine_is_one_clear_error(engine):
    job, _ = _job(3, shape=(300, 400))
    job.params = dict(PARAMS, cell_size=4.0, global_iterations=50, local_sweeps=50)
    engine.start()
    pid = engine.process.pid
    threading.Timer(0.5, os.kill, (pid, signal.SIGKILL)).start()
    with pytest.raises(process.EngineError, match="stopped unexpectedly: it was killed") as e:
        engine.run(job)
    assert e.value.kind == "EngineStopped"
    assert "\n" not in str(e.value)


def test_a_python_without_the_engine_says_so(tmp_path):
    # An engine copy whose Python lacks numpy: the import fails before the handshake.
    (tmp_path / "vitrail").mkdir()
    (tmp_path / "vitrail" / "__init__.py").write_text("import numpy_that_is_missing\n")
    with pytest.raises(process.EngineError, match="stopped unexpectedly") as caught:
        process.EngineProcess(sys.executable, str(tmp_path)).start()
    assert "No module named 'numpy_that_is_missing'" in str(caught.value)
    with pytest.raises(process.EngineError, match="cannot start the engine's Python"):
        process.EngineProcess(str(tmp_path / "no-python"), ENGINE_DIR).start()


def _engine_of(host_pid):
    """PIDs of processes whose parent is ``host_pid``."""
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(host_pid)], capture_output=True)
    return [int(p) for p in out.stdout.split()]


def _gone(pid, within=10.0):
    end = time.monotonic() + within
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        # A child of ours that exited is a zombie until reaped; that counts as gone.
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().split()[2] == "Z":
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.05)
    return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc and ps")
@pytest.mark.parametrize("how", ["kill", "close"])
def test_the_engine_never_outlives_its_host(tmp_path, how):
    """A host that dies mid-job (GIMP kills a plug-in whose run the user cancels) or closes
    the engine's input takes the engine process with it."""
    host = tmp_path / "host.py"
    host.write_text(
        "import sys, numpy as np\n"
        "from vitrail import process\n"
        f"e = process.EngineProcess(sys.executable, {ENGINE_DIR!r})\n"
        "e.start()\n"
        "img = np.random.default_rng(0).random((600, 800, 3), dtype=np.float32)\n"
        "job = process.Job('mosaic', img.tobytes(), img.shape, {'cell_size': 3.0})\n"
        "print(e.process.pid, flush=True)\n"
        "def progress(stage, fraction):\n"
        "    print(stage, flush=True)\n"
        f"    if {how == 'close'!r}: e.process.stdin.close(); sys.exit(0)\n"
        "e.run(job, progress)\n"
    )
    env = dict(os.environ, PYTHONPATH=ENGINE_DIR)
    child = subprocess.Popen(
        [sys.executable, str(host)], stdout=subprocess.PIPE, text=True, env=env
    )
    engine_pid = int(child.stdout.readline())
    assert child.stdout.readline().strip() == "initial sites"  # the job is running
    if how == "kill":
        child.kill()
    child.wait(timeout=30)
    assert _gone(engine_pid), "the engine process outlived its host"


def test_an_8_bit_job_is_the_float_job_of_its_bytes_over_255(engine):
    """A preview sends GIMP's 8-bit thumbnails and gets 8-bit pixels back: the mosaic of
    the bytes / 255, rounded to the nearest byte, in the process and in-process."""
    _, image = _job(4)
    h, w = image.shape[:2]
    raw = np.rint(image * 255).astype(np.uint8)
    density = np.zeros((h, w), np.uint8)
    density[: h // 2] = 255
    job = process.Job(
        "mosaic", raw.tobytes(), raw.shape, dict(PARAMS), density=density.tobytes(), format="u8"
    )
    remote, local = engine.run(job), process.run_job(job)
    assert remote.format == local.format == "u8"
    assert remote.image == local.image and remote.sites == local.sites
    params = vitrail.Params(**PARAMS)
    as_float = raw.astype(np.float32) / 255
    pattern = vitrail.optimize(as_float, params, density=density.astype(np.float32) / 255)
    expected = vitrail.render(pattern, params, like=as_float)
    want = np.rint(np.clip(expected, 0, 1) * 255).astype(np.uint8)
    assert np.frombuffer(remote.image, np.uint8).reshape(raw.shape).tobytes() == want.tobytes()
    with pytest.raises(process.EngineError, match="pixel format 'u16'"):
        engine.run(process.Job("mosaic", raw.tobytes(), raw.shape, format="u16"))
    short = process.Job("mosaic", raw.tobytes()[:-1], raw.shape, format="u8")
    with pytest.raises(process.EngineError, match="bytes"):
        engine.run(short)
