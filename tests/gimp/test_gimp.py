"""The plug-in in real GIMP: 3.0 (Debian 13, whose Python has numpy and scipy but not
numba) and 3.2 (Debian forky, whose Python has none of them), in roots that
tests/gimp/build-root.sh builds once and caches.

Skipped unless VITRAIL_GIMP_ROOT (and VITRAIL_GIMP32_ROOT) name such roots, so plain
``make test-fast`` stays fast; ``make test-gimp`` builds them when missing.  Each GIMP
session runs every check of a batch script; each test below reports one of them.  The
plug-in is installed by the bundle's install.sh each time, as a user would, so every
session also tests the installer.

The engine runs three ways here, as it does for users:
- GIMP 3.0: in-process, from the numpy, scipy and numba the installer unpacked into the
  plug-in (GIMP's Python lacks numba);
- GIMP 3.0 with numpy, scipy and numba hidden from GIMP's Python (as on Windows): in an
  engine process, from an engine environment the installer made the way it does on
  Windows (a venv, the bundle's wheels installed offline);
- GIMP 3.2, whose Python has no numpy at all: in-process from the unpacked wheels.
"""

import os
import shutil
import signal
import time
from pathlib import Path

import gimproot
import pytest

ROOT = gimproot.root_from_env()
ROOT_32 = gimproot.root_from_env("VITRAIL_GIMP32_ROOT")
pytestmark = pytest.mark.skipif(
    ROOT is None,
    reason="set VITRAIL_GIMP_ROOT to a root built by tests/gimp/build-root.sh (make test-gimp)",
)
needs_32 = pytest.mark.skipif(
    ROOT_32 is None, reason="set VITRAIL_GIMP32_ROOT to the GIMP 3.2 root (make gimp-root-3.2)"
)

CHECKS = [
    "registered",
    "pixels-rgb8",
    "pixels-rgba8",
    "pixels-grey8",
    "pixels-greya8",
    "pixels-rgb16",
    "pixels-rgbaf32",
    "selection",
    "new-layer",
    "new-image",
    "several-drawables",
    "density-channel",
    "density-selection",
    "bad-arguments",
    "sites-path-refine",
    "load-sites",
    "progress",
]
PREVIEW_CHECKS = ["preview", "preview-then-ok"]
GUI_CHECKS = ["undo", "dialog", "refine-dialog-and-undo", *PREVIEW_CHECKS]


def _run(script, root=None, profile="profile", install=(), hide=False, env=None, photo=False, **kw):
    session = gimproot.Session(root or ROOT)
    try:
        session.install(profile, options=install)
        if photo:  # the bundled sample photo, 720x540: larger than the dialog's preview
            from PIL import Image

            (session.host_dir / "out").mkdir(exist_ok=True)
            sample = gimproot.REPO / "engine" / "vitrail" / "data" / "chelsea.png"
            Image.open(sample).convert("RGB").resize((720, 540)).save(
                session.host_dir / "out" / "photo.png"
            )
            env = {**(env or {}), "VITRAIL_TEST_PHOTO": session.inside("out", "photo.png")}
        environment = {
            "VITRAIL_PROGRESS_LOG": session.inside("out", "progress.log"),
            "VITRAIL_PREVIEW_LOG": session.inside("out", "previews"),
        }
        if hide:
            environment["PYTHONPATH"] = gimproot.hide_numpy(session)
        environment.update(env or {})
        done = session.batch(gimproot.HERE / script, profile=profile, env=environment, **kw)
        found = {r["name"]: r for r in session.results().get("results", [])}
        _keep_screenshots(session)
    finally:
        session.close()
    if not found:
        pytest.fail(f"GIMP ran no checks (exit {done.returncode}):\n{done.stdout}\n{done.stderr}")
    return done, found


def _keep_screenshots(session):
    """With ``$VITRAIL_SCREENSHOTS`` (``make gimp-screenshots``), keep the pictures of the
    dialogs the session took, for the README."""
    keep = os.environ.get("VITRAIL_SCREENSHOTS")
    if keep:
        for shot in (session.host_dir / "out").glob("gimp-*.png"):
            shutil.copy(shot, Path(keep) / shot.name)


@pytest.fixture(scope="module")
def checks():
    return _run("batch_checks.py")


@pytest.fixture(scope="module")
def process_checks():
    """GIMP's Python without numpy, scipy and numba: the engine runs in its own process."""
    return _run("batch_checks.py", install=["--engine", "venv"], hide=True)


@pytest.fixture(scope="module")
def gimp_32_checks():
    """GIMP 3.2 with no numpy in its Python, installed as a user would (no profile given:
    install.sh finds GIMP 3.2's own folder)."""
    return _run("batch_checks.py", root=ROOT_32, profile=None)


@pytest.fixture(scope="module")
def gui_checks():
    """GIMP's GUI on a virtual display: Undo is a key press, the dialog needs a screen."""
    return _run("batch_gui_checks.py", gui=True, photo=True)


@pytest.fixture(scope="module")
def gui_process_checks():
    """The dialog's preview with numpy, scipy and numba hidden from GIMP's Python (as on
    Windows): the preview's jobs go to the engine process, in 8-bit, through pipes."""
    return _run(
        "batch_gui_checks.py",
        gui=True,
        photo=True,
        install=["--engine", "venv"],
        hide=True,
        env={"VITRAIL_GUI_CHECKS": ",".join(PREVIEW_CHECKS)},
    )


def _report(done, result):
    text = f"{result['detail']}\n{result.get('traceback', '')}"
    if "traceback" in result:
        text += "\n--- GIMP's output ---\n" + done.stderr[-6000:]
    return text


def _assert_passed(session_checks, name, engine=None):
    """Check ``name`` of a GIMP session ran and passed; ``engine`` is the words the
    progress log must use for where the engine ran."""
    done, found = session_checks
    assert name in found, f"check {name} did not run:\n{done.stderr[-6000:]}"
    assert found[name]["ok"], _report(done, found[name])
    if name == "progress" and engine:
        assert f"engine {engine}" in found[name]["detail"], found[name]["detail"]


@pytest.mark.parametrize("name", CHECKS)
def test_in_gimp(checks, name):
    _assert_passed(checks, name, "in GIMP's Python")


@pytest.mark.parametrize("name", CHECKS)
def test_in_gimp_through_the_engine_process(process_checks, name):
    _assert_passed(process_checks, name, "in the engine process")


@needs_32
@pytest.mark.parametrize("name", CHECKS)
def test_in_gimp_3_2_with_the_plugins_own_packages(gimp_32_checks, name):
    _assert_passed(gimp_32_checks, name, "in GIMP's Python")


@pytest.mark.parametrize("name", GUI_CHECKS)
def test_in_gimp_gui(gui_checks, name):
    done, found = gui_checks
    assert name in found, f"check {name} did not run:\n{done.stderr[-6000:]}"
    assert found[name]["ok"], _report(done, found[name])


@pytest.mark.parametrize("name", PREVIEW_CHECKS)
def test_in_gimp_gui_through_the_engine_process(gui_process_checks, name):
    done, found = gui_process_checks
    assert name in found, f"check {name} did not run:\n{done.stderr[-6000:]}"
    assert found[name]["ok"], _report(done, found[name])
    assert "in the engine process" in found[name]["detail"], found[name]["detail"]


def test_no_undo_group_left_open(checks):
    """GIMP says so when a plug-in exits with an undo group open (gimpplugin-cleanup.c:
    "left image undo in inconsistent state"); no run, failed ones included, may cause it."""
    done, _ = checks
    assert "inconsistent state" not in done.stderr, done.stderr[-6000:]


def test_missing_engine_message():
    """With no engine at all (GIMP's Python lacks numpy, the installer was not run) the
    filter still registers, and running it names the one command to run."""
    session = gimproot.Session(ROOT)
    try:
        session.install(options=["--engine", "gimp"])  # copies the plug-in, adds no engine
        hidden = gimproot.hide_numpy(session)
        done = session.batch(gimproot.HERE / "batch_missing_numpy.py", env={"PYTHONPATH": hidden})
        found = {r["name"]: r for r in session.results().get("results", [])}
    finally:
        session.close()
    assert "missing-numpy" in found, done.stderr[-6000:]
    assert found["missing-numpy"]["ok"], found["missing-numpy"]["detail"]
    assert "Traceback" not in done.stderr, done.stderr[-6000:]


def _wait_for(words, within=120.0, other_than=()):
    end = time.monotonic() + within
    while time.monotonic() < end:
        found = [p for p in gimproot.processes(words) if p not in other_than]
        if found:
            return found[0]
        time.sleep(0.1)
    raise AssertionError(f"no process with {words!r} appeared within {within:.0f} s")


def _gone(pid, within):
    end = time.monotonic() + within
    while time.monotonic() < end:
        if pid not in gimproot.processes(""):
            return True
        time.sleep(0.05)
    return False


def test_cancel_and_a_killed_engine_leave_the_image_and_no_process():
    """Cancel (GIMP kills the plug-in) ends the engine process at once; a killed engine
    process gives one clear line; the image stays exactly as it was either way, and no
    file is left behind."""
    session = gimproot.Session(ROOT)
    try:
        session.install(options=["--engine", "venv"])
        hidden = gimproot.hide_numpy(session)
        tmp_before = set(os.listdir(ROOT / "tmp"))
        gimp = session.start_batch(gimproot.HERE / "batch_faults.py", env={"PYTHONPATH": hidden})
        try:
            engine = _wait_for("vitrail.process")
            plugin = _wait_for("vitrail-stained-glass.py")
            time.sleep(2.0)  # well into the run
            os.kill(plugin, signal.SIGKILL)  # what GIMP does when the user cancels
            started = time.monotonic()
            assert _gone(engine, 5.0), "the engine process outlived the cancelled plug-in"
            ended_after = time.monotonic() - started
            second = _wait_for("vitrail.process", other_than=[engine])
            time.sleep(2.0)
            os.kill(second, signal.SIGKILL)  # as the OOM killer would
            out, err = gimp.communicate(timeout=300)
        finally:
            if gimp.poll() is None:
                gimp.kill()
        found = {r["name"]: r for r in session.results().get("results", [])}
        left = set(os.listdir(ROOT / "tmp")) - tmp_before
        leftovers = [p for p in Path(session.host_dir).rglob("*") if ".part" in p.name]
    finally:
        session.close()
    assert set(found) == {"cancel", "engine-killed"}, err[-6000:]
    cancel, killed = found["cancel"], found["engine-killed"]
    assert cancel["status"] != "success" and cancel["unchanged"], cancel
    assert killed["status"] == "execution-error" and killed["unchanged"], killed
    message = killed["message"]
    assert "engine stopped unexpectedly" in message and "not changed" in message, message
    assert "\n" not in message and "Traceback" not in message, message
    assert not left and not leftovers, (left, leftovers)
    print(f"engine ended {ended_after:.2f} s after the plug-in was killed")
