"""Checks that need GIMP's GUI, run by test_gimp.py in ``gimp-3.0`` on a virtual display
(xvfb-run).  No PDB procedure performs Undo, and the plug-in's dialog only exists with a
display, so keys are pressed with xdotool, as a user would.  Writes
$VITRAIL_TEST_OUT/results.json; see batch_checks.py for the conventions.
"""

import glob
import json
import os
import signal
import subprocess
import sys
import time
import traceback

# The reference runs the engine on the numpy, scipy and numba the plug-in uses: its own
# packages, or the engine environment's (a venv of this very Python).
PLUGIN_DIR = os.environ["VITRAIL_PLUGIN_DIR"]
sys.path.insert(0, PLUGIN_DIR)
from vitrail_gimp import engine as plugin_engine  # noqa: E402

if not plugin_engine.use_own_packages(PLUGIN_DIR):
    _python = plugin_engine.engine_python(PLUGIN_DIR)
    _venv = os.path.dirname(os.path.dirname(_python)) if _python else ""
    for _site in glob.glob(os.path.join(_venv, "lib", "python3*", "site-packages")):
        sys.path.insert(0, _site)

import gi  # noqa: E402
import numpy as np  # noqa: E402

gi.require_version("Gimp", "3.0")
gi.require_version("Gegl", "0.4")
gi.require_version("Babl", "0.1")
from gi.repository import Gegl, Gimp  # noqa: E402

OUT = os.environ["VITRAIL_TEST_OUT"]
sys.path.insert(0, os.environ["VITRAIL_PLUGIN_DIR"])

import vitrail  # noqa: E402

FILTER = "plug-in-vitrail-stained-glass"
REFINE = "plug-in-vitrail-refine-from-path"
W, H = 64, 48
PARAMS = dict(cell_size=12.0, global_iterations=4, local_sweeps=3, seed=3)
pdb = Gimp.get_pdb()
results = []


#: $VITRAIL_GUI_CHECKS: a comma-separated list of the checks to run (default: all).
ONLY = [n for n in os.environ.get("VITRAIL_GUI_CHECKS", "").split(",") if n]


def check(fn):
    name = fn.__name__.replace("check_", "").replace("_", "-")
    if ONLY and name not in ONLY:
        return fn
    try:
        results.append({"name": name, "ok": True, "detail": fn() or ""})
    except Exception as e:
        results.append(
            {
                "name": name,
                "ok": False,
                "detail": f"{type(e).__name__}: {e}",
                "traceback": traceback.format_exc(),
            }
        )
    print(
        f"[vitrail check] {name}: {'ok' if results[-1]['ok'] else 'FAILED'} "
        f"{results[-1]['detail']}",
        flush=True,
    )
    return fn


def pixels_of(layer):
    raw = layer.get_buffer().get(
        Gegl.Rectangle.new(0, 0, layer.get_width(), layer.get_height()),
        1.0,
        "R'G'B' float",
        Gegl.AbyssPolicy.CLAMP,
    )
    return np.frombuffer(raw, np.float32).reshape(layer.get_height(), layer.get_width(), 3).copy()


def new_image():
    rng = np.random.default_rng(5)
    y, x = np.mgrid[0:H, 0:W]
    rgb = np.stack([x / W, y / H, 0.5 + 0.0 * x], axis=2) + rng.normal(0, 0.02, (H, W, 3))
    rgb = np.clip(rgb, 0, 1).astype(np.float32)
    image = Gimp.Image.new(W, H, Gimp.ImageBaseType.RGB)
    layer = Gimp.Layer.new(
        image, "photo", W, H, Gimp.ImageType.RGB_IMAGE, 100.0, Gimp.LayerMode.NORMAL
    )
    image.insert_layer(layer, None, 0)
    buf = layer.get_buffer()
    buf.set(Gegl.Rectangle.new(0, 0, W, H), "R'G'B' float", rgb.tobytes())
    buf.flush()
    display = Gimp.Display.new(image)
    Gimp.displays_flush()
    return image, layer, display, pixels_of(layer)


def run(image, drawables, mode, proc_name=FILTER, **args):
    proc = pdb.lookup_procedure(proc_name)
    cfg = proc.create_config()
    cfg.set_property("run-mode", mode)
    cfg.set_property("image", image)
    cfg.set_core_object_array("drawables", drawables)
    for key, value in args.items():
        cfg.set_property(key, value)
    res = proc.run(cfg)
    status = res.index(0)
    return status.value_nick, (str(res.index(1)) if res.length() > 1 else "")


def sh(command, timeout=30):
    return subprocess.run(["sh", "-c", command], capture_output=True, text=True, timeout=timeout)


def press_in_image_window(keys):
    """Focus the image window (there is no window manager) and press ``keys``."""
    done = sh(
        "w=$(timeout 20 xdotool search --sync --onlyvisible --name 'photo|Untitled' "
        "| head -n 1) && xdotool windowfocus --sync $w && "
        f"xdotool key --clearmodifiers {keys}"
    )
    if done.returncode != 0:
        raise AssertionError(f"xdotool: {done.stderr.strip()}")


def wait_for(condition, seconds=10.0):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.2)
    return condition()


@check
def check_undo():
    """One Edit > Undo (Ctrl+Z) takes back the whole filter: pixels, path and layers."""
    image, layer, display, before = new_image()
    image.select_rectangle(Gimp.ChannelOps.REPLACE, 8, 8, 40, 30)
    args = {k.replace("_", "-"): v for k, v in PARAMS.items()}
    status, message = run(
        image, [layer], Gimp.RunMode.NONINTERACTIVE, **args, **{"sites-path": True}
    )
    if status != "success":
        raise AssertionError(f"{status}: {message}")
    if np.array_equal(pixels_of(layer), before) or len(image.get_paths()) != 1:
        raise AssertionError("the filter changed nothing")
    press_in_image_window("ctrl+z")
    if not wait_for(lambda: np.array_equal(pixels_of(layer), before)):
        raise AssertionError("one undo did not restore the pixels")
    if image.get_paths():
        raise AssertionError("one undo left the sites path")
    bounds = tuple(Gimp.Selection.bounds(image))[1:]
    if bounds != (True, 8, 8, 48, 38):
        raise AssertionError(f"the selection changed: {bounds}")

    status, message = run(
        image, [layer], Gimp.RunMode.NONINTERACTIVE, **args, **{"output": "new-layer"}
    )
    if status != "success" or len(image.get_layers()) != 2:
        raise AssertionError(f"new layer run: {status}: {message}")
    press_in_image_window("ctrl+z")
    if not wait_for(lambda: len(image.get_layers()) == 1):
        raise AssertionError("one undo did not remove the new layer")
    if not np.array_equal(pixels_of(image.get_layers()[0]), before):
        raise AssertionError("the photo is not the original after undo")
    display.delete()
    return "one Ctrl+Z restored pixels, removed the path; and removed the new layer"


SHOT = r"""
import sys, gi
gi.require_version("Gdk", "3.0")
from gi.repository import Gdk
x, y, w, h = map(int, sys.argv[1:5])
shot = Gdk.pixbuf_get_from_window(Gdk.get_default_root_window(), x, y, w, h)
shot.savev(sys.argv[5], "png", [], [])
"""


def press_ok_when_shown(title, shot=None):
    """In the background: wait for the window ``title`` (a regex), photograph it into
    ``shot`` if given, press Return (OK); if it is still there after that, Escape, so a
    broken dialog fails its check instead of hanging GIMP.  Returns the process."""
    photograph = f"python3 {OUT}/shot.py $X $Y $WIDTH $HEIGHT {shot}; " if shot else ""
    with open(os.path.join(OUT, "shot.py"), "w") as f:
        f.write(SHOT)
    script = (
        f"w=$(timeout 60 xdotool search --sync --onlyvisible --name '{title}' "
        "| head -n 1) || exit 3; "
        # The pointer off the dialog, so no tooltip is in the picture.
        "xdotool mousemove 1279 1023; sleep 1.5; "
        "eval $(xdotool getwindowgeometry --shell $w); "
        f"{photograph}"
        "xdotool windowfocus --sync $w; xdotool key Return; sleep 20; "
        f"xdotool search --onlyvisible --name '{title}' && xdotool key Escape; exit 0"
    )
    return subprocess.Popen(["sh", "-c", script], stderr=subprocess.DEVNULL, start_new_session=True)


def run_with_dialog(proc_name, title, image, drawables, shot=None):
    clicker = press_ok_when_shown(title, shot)
    try:
        return run(image, drawables, Gimp.RunMode.INTERACTIVE, proc_name=proc_name)
    finally:
        os.killpg(clicker.pid, signal.SIGTERM)  # the shell and its sleep
        clicker.wait(timeout=10)


@check
def check_dialog():
    """INTERACTIVE: the ProcedureDialog opens with every option; OK (Return) runs the filter
    with the dialog's values, which are the schema's defaults in a fresh profile."""
    image, layer, display, before = new_image()
    shot = os.path.join(OUT, "gimp-dialog.png")
    status, message = run_with_dialog(FILTER, "^Stained Glass", image, [layer], shot)
    if status != "success":
        raise AssertionError(f"{status}: {message}")
    params = vitrail.Params()
    want = vitrail.render(vitrail.optimize(before, params), params, like=before)
    diff = float(np.abs(pixels_of(layer) - want).max())
    if diff > 0.5 / 255 + 1e-6:
        raise AssertionError(f"dialog run differs from the engine's defaults by {diff:.4f}")
    display.delete()
    shown = "screenshot saved" if os.path.exists(shot) else "no screenshot"
    return f"dialog shown ({shown}), OK ran with the defaults, max difference {diff:.2e}"


@check
def check_refine_dialog_and_undo():
    """Refine from its dialog after deleting an anchor, then one Ctrl+Z: the mosaic and the
    sites path are as they were before the refine."""
    image, layer, display, before = new_image()
    args = {k.replace("_", "-"): v for k, v in PARAMS.items()}
    status, message = run(
        image, [layer], Gimp.RunMode.NONINTERACTIVE, **args, **{"sites-path": True}
    )
    if status != "success":
        raise AssertionError(f"filter: {status}: {message}")
    mosaic = pixels_of(layer)
    path = image.get_paths()[0]
    path.remove_stroke(path.get_strokes()[0])
    cells = len(path.get_strokes())
    status, message = run_with_dialog(REFINE, "^Refine Stained Glass", image, [layer])
    if status != "success":
        raise AssertionError(f"refine: {status}: {message}")
    if np.array_equal(pixels_of(layer), mosaic) or len(image.get_paths()[0].get_strokes()) != cells:
        raise AssertionError("refine changed nothing, or the path lost count")
    press_in_image_window("ctrl+z")
    if not wait_for(lambda: np.array_equal(pixels_of(layer), mosaic)):
        raise AssertionError("one undo did not restore the mosaic before the refine")
    paths = image.get_paths()
    if len(paths) != 1 or len(paths[0].get_strokes()) != cells:
        raise AssertionError(f"after undo: {len(paths)} paths")
    display.delete()
    return f"refine dialog OK'd ({cells} cells), one Ctrl+Z took the refine back"


# --- the live preview ------------------------------------------------------------------

LOG = os.environ.get("VITRAIL_PREVIEW_LOG", "")
PW, PH = 720, 540  # larger than the preview, which shows a reduced copy


def preview_image():
    """The sample photo (720x540, from $VITRAIL_TEST_PHOTO) in a new image with a display."""
    from gi.repository import Gio

    image = Gimp.file_load(
        Gimp.RunMode.NONINTERACTIVE, Gio.File.new_for_path(os.environ["VITRAIL_TEST_PHOTO"])
    )
    layer = image.get_layers()[0]
    layer.set_name("photo")
    if (layer.get_width(), layer.get_height()) != (PW, PH) or layer.has_alpha():
        raise AssertionError("the sample photo is not the 720x540 RGB the checks expect")
    display = Gimp.Display.new(image)
    Gimp.displays_flush()
    return image, layer, display, pixels_of(layer)


def mnemonic(argument):
    """The key that focuses ``argument``'s widget in the filter's dialog, as the plug-in
    gives it (keyboard mnemonics in the dialog's order)."""
    from vitrail_gimp import arguments, layout

    args = arguments.engine_arguments(vitrail.SCHEMA) + arguments.HOST_ARGUMENTS
    return arguments.mnemonic_key(args, argument, layout.mnemonic_order(args))


def records():
    """The previews the dialog drew, oldest first: (record, source, mosaic, when)."""
    found = []
    for name in sorted(os.listdir(LOG)):
        if name.endswith(".json"):
            stem = os.path.join(LOG, name[: -len(".json")])
            with open(stem + ".json") as f:
                record = json.load(f)
            with open(stem + ".source", "rb") as f:
                source = f.read()
            with open(stem + ".mosaic", "rb") as f:
                mosaic = f.read()
            found.append((record, source, mosaic, os.path.getmtime(stem + ".json")))
    return found


def clear_records():
    os.makedirs(LOG, exist_ok=True)
    for name in os.listdir(LOG):
        os.remove(os.path.join(LOG, name))


def wait_for_record(cell_size):
    """Shell: wait until a preview optimised for Cell size ``cell_size`` was drawn."""
    return (
        f"for i in $(seq 600); do grep -l '\"cell_size_asked\": {cell_size}' {LOG}/*.json "
        '2>/dev/null | xargs -r grep -l \'"kind": "optimised"\' | grep -q . && break; '
        "sleep 0.1; done; "
    )


def set_cell_size(value):
    """Shell: focus Cell size by its mnemonic, type ``value``, leave the field."""
    key = mnemonic("cell-size")
    typed = f"xdotool type {value}; xdotool key Tab; "
    return f"xdotool key alt+{key}; sleep 0.3; xdotool key ctrl+a; " + typed


def in_dialog(steps, shot=None):
    """The shell script that does ``steps`` in the filter's dialog (``$w`` is its window),
    then photographs it into ``shot`` if given."""
    photograph = ""
    if shot:
        photograph = "eval $(xdotool getwindowgeometry --shell $w); "
        photograph += f"python3 {OUT}/shot.py $X $Y $WIDTH $HEIGHT {shot}; "
    with open(os.path.join(OUT, "shot.py"), "w") as f:
        f.write(SHOT)
    script = (
        "w=$(timeout 60 xdotool search --sync --onlyvisible --name '^Stained Glass' "
        "| head -n 1) || exit 3; xdotool mousemove 1279 1023; xdotool windowfocus --sync $w; "
        + steps
        + photograph
        + "sleep 0.5; exit 0"
    )
    return script


def run_steps(image, layer, script):
    clicker = subprocess.Popen(
        ["sh", "-c", script], stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        return run(image, [layer], Gimp.RunMode.INTERACTIVE)
    finally:
        try:
            clicker.wait(timeout=120)
        except subprocess.TimeoutExpired:
            os.killpg(clicker.pid, signal.SIGTERM)
            clicker.wait(timeout=10)


def expected_preview(record, source, cell_size):
    """The engine's mosaic of the preview's 8-bit copy, with the options scaled as the test
    works them out: lengths in pixels times the copy's scale, nothing else changed."""
    from vitrail import process

    h, w, c = record["shape"]
    scale = w / record["area"][2]
    params = vitrail.Params(
        cell_size=max(cell_size * scale, 2.0), lead_width=2.0 * scale, lead_contrast=3.0 * scale
    )
    job = process.Job("mosaic", source, (h, w, c), params.to_dict(), format="u8")
    return params, process.run_job(job)


@check
def check_preview():
    """The dialog opens with a live preview of a reduced copy; changing Cell size redraws
    it with the engine's exact result for that copy; the main loop keeps ticking while the
    engine runs; Preview off stops the updates; Cancel leaves the image bit for bit."""
    if not LOG:
        raise AssertionError("VITRAIL_PREVIEW_LOG is not set")
    clear_records()
    image, layer, display, before = preview_image()
    shot = os.path.join(OUT, "gimp-dialog-preview.png")
    script = in_dialog(
        wait_for_record(20.0)
        + set_cell_size(14)
        + wait_for_record(14.0)
        + "eval $(xdotool getwindowgeometry --shell $w); "
        + f"python3 {OUT}/shot.py $X $Y $WIDTH $HEIGHT {shot}; "
        + "xdotool key alt+p; sleep 0.5; "
        + set_cell_size(9)
        # Preview on again before Cancel (GIMP remembers the check box for next time);
        # the marker's time splits what was drawn while it was off from what came after.
        + f"sleep 4; touch {LOG}/preview-on-again; xdotool key alt+p; sleep 0.5; "
        + "xdotool key Escape; "
    )
    status, message = run_steps(image, layer, script)
    if status != "cancel":
        raise AssertionError(f"Escape gave {status}: {message}")
    if not np.array_equal(pixels_of(layer), before) or len(image.get_layers()) != 1:
        raise AssertionError("Cancel after a preview changed the image")
    drawn = records()
    if not drawn:
        raise AssertionError("no preview was drawn")
    first = drawn[0][0]
    if first["scale"] >= 1.0 or "reduced copy" not in first["caption"]:
        raise AssertionError(f"the first preview is not a reduced copy: {first['caption']}")
    after = [d for d in drawn if d[0]["cell_size_asked"] == 14.0 and d[0]["kind"] == "optimised"]
    if not after:
        raise AssertionError(f"no optimised preview for Cell size 14 among {len(drawn)}")
    record, source, mosaic, _ = after[-1]
    params, want = expected_preview(record, source, 14.0)
    if vitrail.Params(**record["params"]) != params:
        raise AssertionError(f"the preview scaled the options as {record['params']}")
    if bytes(want.image) != mosaic:
        got = np.frombuffer(mosaic, np.uint8).astype(int)
        diff = np.abs(got - np.frombuffer(want.image, np.uint8)).max()
        raise AssertionError(f"the preview differs from the engine's result by up to {diff}")
    on_again = os.path.getmtime(os.path.join(LOG, "preview-on-again"))
    if any(d[0]["cell_size_asked"] == 9.0 and d[3] < on_again for d in drawn):
        raise AssertionError("a preview was drawn after Preview was switched off")
    slowest = max((d[0] for d in drawn), key=lambda r: r["engine_seconds"])
    ticks = slowest["main_loop_ticks"]
    if slowest["engine_seconds"] > 0.2 and (
        ticks < slowest["engine_seconds"] / 0.02 / 4 or slowest["longest_main_loop_gap"] > 1.0
    ):
        raise AssertionError(f"the main loop stalled while the engine ran: {slowest}")
    display.delete()
    return (
        f"{len(drawn)} previews at 1:{1 / record['scale']:.2f}; Cell size 14 drawn as "
        f"the engine gives it; {ticks} main-loop ticks during the slowest job "
        f"({slowest['engine_seconds']:.2f} s, longest gap "
        f"{slowest['longest_main_loop_gap']:.3f} s); "
        f"nothing drawn with Preview off; Cancel left the image as it was; engine "
        f"{record['engine']}"
    )


@check
def check_preview_then_ok():
    """OK after a preview gives exactly the pixels of a run without the dialog, with the
    same options and the same selection."""
    clear_records()
    image, layer, display, before = preview_image()
    image.select_rectangle(Gimp.ChannelOps.REPLACE, 90, 60, 450, 360)
    script = in_dialog(
        wait_for_record(20.0) + set_cell_size(16) + wait_for_record(16.0) + "xdotool key Return; "
    )
    status, message = run_steps(image, layer, script)
    if status != "success":
        raise AssertionError(f"OK gave {status}: {message}")
    got = pixels_of(layer)
    drawn = [d[0] for d in records()]
    with_16 = [r for r in drawn if r["cell_size_asked"] == 16.0]
    if not with_16:
        seen = [(r["kind"], r["cell_size_asked"]) for r in drawn]
        raise AssertionError(f"no preview for Cell size 16 was drawn before OK: {seen}")
    record = with_16[-1]
    if not record["masked"] or record["area"][2] > 450:
        raise AssertionError(f"the preview did not follow the selection: {record['area']}")
    again = image.duplicate()
    fresh = again.get_layers()[0]
    buf = fresh.get_buffer()
    buf.set(Gegl.Rectangle.new(0, 0, PW, PH), "R'G'B' float", before.tobytes())
    buf.flush()
    status, message = run(again, [fresh], Gimp.RunMode.NONINTERACTIVE, **{"cell-size": 16.0})
    if status != "success":
        raise AssertionError(f"the run without the dialog gave {status}: {message}")
    diff = float(np.abs(pixels_of(fresh) - got).max())
    if diff != 0.0:
        raise AssertionError(f"OK after a preview differs from a plain run by {diff}")
    display.delete()
    return (
        "OK after the preview = the same options without the dialog, bit for bit; preview "
        f"engine {record['engine']}"
    )


with open(os.path.join(OUT, "results.json"), "w") as f:
    json.dump({"results": results}, f, indent=1)
