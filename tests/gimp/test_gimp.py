"""The plug-in in real GIMP 3.0 (Debian 13's gimp-console-3.0, in a root that
tests/gimp/build-root.sh builds once and caches).

Skipped unless VITRAIL_GIMP_ROOT names such a root, so plain ``make test`` stays fast; run
``make test-gimp`` (which builds the root when missing).  One GIMP session runs every check
of batch_checks.py; each test below reports one of them.
"""

import gimproot
import pytest

ROOT = gimproot.root_from_env()
pytestmark = pytest.mark.skipif(
    ROOT is None,
    reason="set VITRAIL_GIMP_ROOT to a root built by tests/gimp/build-root.sh (make test-gimp)",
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
]
GUI_CHECKS = ["undo", "dialog", "refine-dialog-and-undo"]


def _run(script, **kw):
    session = gimproot.Session(ROOT)
    try:
        session.install()
        done = session.batch(gimproot.HERE / script, **kw)
        found = {r["name"]: r for r in session.results().get("results", [])}
    finally:
        session.close()
    if not found:
        pytest.fail(f"GIMP ran no checks (exit {done.returncode}):\n{done.stdout}\n{done.stderr}")
    return done, found


@pytest.fixture(scope="module")
def checks():
    return _run("batch_checks.py")


@pytest.fixture(scope="module")
def gui_checks():
    """GIMP's GUI on a virtual display: Undo is a key press, the dialog needs a screen."""
    return _run("batch_gui_checks.py", gui=True)


def _report(done, result):
    text = f"{result['detail']}\n{result.get('traceback', '')}"
    if "traceback" in result:
        text += "\n--- GIMP's output ---\n" + done.stderr[-6000:]
    return text


@pytest.mark.parametrize("name", CHECKS)
def test_in_gimp(checks, name):
    done, found = checks
    assert name in found, f"check {name} did not run:\n{done.stderr[-6000:]}"
    assert found[name]["ok"], _report(done, found[name])


@pytest.mark.parametrize("name", GUI_CHECKS)
def test_in_gimp_gui(gui_checks, name):
    done, found = gui_checks
    assert name in found, f"check {name} did not run:\n{done.stderr[-6000:]}"
    assert found[name]["ok"], _report(done, found[name])


def test_no_undo_group_left_open(checks):
    """GIMP says so when a plug-in exits with an undo group open (gimpplugin-cleanup.c:
    "left image undo in inconsistent state"); no run, failed ones included, may cause it."""
    done, _ = checks
    assert "inconsistent state" not in done.stderr, done.stderr[-6000:]


def test_missing_numpy_message():
    """Without numpy the filter still registers, and says exactly what to install."""
    session = gimproot.Session(ROOT)
    try:
        session.install()
        hidden = gimproot.hide_numpy(session)
        done = session.batch(gimproot.HERE / "batch_missing_numpy.py", env={"PYTHONPATH": hidden})
        found = {r["name"]: r for r in session.results().get("results", [])}
    finally:
        session.close()
    assert "missing-numpy" in found, done.stderr[-6000:]
    assert found["missing-numpy"]["ok"], found["missing-numpy"]["detail"]
    assert "Traceback" not in done.stderr, done.stderr[-6000:]
