"""Runs inside headless Blender (the bpy venv's Python): installs the extension zip, uses it
the way a user or a script would, and saves what it made as files for test_blender.py to
check from outside.

    python tests/blender/run_checks.py ZIP OUT_DIR

writes into OUT_DIR: PNG files and ``results.json`` (parameters used, operator reports,
which scipy the add-on got).
"""

import hashlib
import json
import shutil
import sys
import time
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).parent))
import blender_session  # noqa: E402  (must come first: it sets Blender up)

# Blender's user folder (the installed extension, its scipy) goes beside the outputs: the
# tests read the vendored engine and scipy from there, and pytest cleans its tmp folders.
bpy, USER_FOLDER = blender_session.start(str(Path(sys.argv[2]) / "blender-user"))
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
CHELSEA = REPO / "engine" / "vitrail" / "data" / "chelsea.png"
OP = "image.vitrail_stained_glass"

# Big cells and few iterations: seconds, not minutes, on two shared cores.
PARAMS = {
    "cell_size": 24.0,
    "global_iterations": 3,
    "local_sweeps": 2,
    "seed": 7,
    "lead_width": 1.5,
    "glass_variation": 0.05,
}
# Three frames, key frames 1 and 3 (first and last), frame 2 between them interpolated.
RENDER_PARAMS = {
    "cell_size": 10.0,
    "global_iterations": 2,
    "local_sweeps": 2,
    "seed": 3,
    "key_every": 2,
}
RENDER_FRAMES = (1, 3)


def digest(image) -> str:
    buffer = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(buffer)
    return hashlib.sha256(buffer.tobytes()).hexdigest()


def save_png(image, path: Path) -> None:
    """Write ``image`` as PNG with Blender's own writer (16-bit for float images)."""
    image.file_format = "PNG"
    if bpy.app.version >= (4, 3):
        image.save(filepath=str(path), save_copy=True)
    else:  # Blender 4.2 has no save_copy
        image.save(filepath=str(path))


def run_operator(**properties) -> set:
    return bpy.ops.image.vitrail_stained_glass(**PARAMS, **properties)


def error_of(**properties) -> str:
    try:
        result = bpy.ops.image.vitrail_stained_glass(**properties)
    except RuntimeError as error:  # bpy.ops raises the operator's ERROR report
        return str(error)
    return f"no error, the operator returned {result}"


def srgb_to_linear(x):
    x = np.asarray(x, np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def byte_image(out: Path, results: dict) -> None:
    photo = bpy.data.images.load(str(CHELSEA))
    started = time.perf_counter()
    assert run_operator(image_name=photo.name) == {"FINISHED"}
    results["byte_seconds"] = time.perf_counter() - started
    mosaic = bpy.data.images[f"{photo.name} stained glass"]
    results["byte_output"] = {"name": mosaic.name, "is_float": mosaic.is_float}
    first = digest(mosaic)
    # Redo: the redo panel and Repeat Last run execute() again with the same properties;
    # headless there is no window to redo in, so do what redo does: run it again.
    assert run_operator(image_name=photo.name) == {"FINISHED"}
    results["redo_same"] = digest(mosaic) == first
    results["redo_images"] = sorted(i.name for i in bpy.data.images if "stained" in i.name)
    save_png(mosaic, out / "byte.png")  # last: in Blender 4.2 saving makes it file-backed


def replace_source(results: dict) -> None:
    photo = bpy.data.images.load(str(CHELSEA), check_existing=False)
    photo.name = "replace me"
    assert run_operator(image_name=photo.name, replace_source=True) == {"FINISHED"}
    first = digest(photo)
    # Running again (redo) must start from the original, not make a mosaic of the mosaic.
    assert run_operator(image_name=photo.name, replace_source=True) == {"FINISHED"}
    results["replace_redo_same"] = digest(photo) == first
    reference = bpy.data.images[f"{CHELSEA.name} stained glass"]
    results["replace_equals_new_image"] = first == digest(reference)


def float_image(out: Path, results: dict) -> None:
    photo = bpy.data.images.load(str(CHELSEA), check_existing=False)
    width, height = photo.size
    encoded = np.empty(width * height * 4, np.float32)
    photo.pixels.foreach_get(encoded)
    linear = encoded.reshape(-1, 4).copy()
    linear[:, :3] = srgb_to_linear(linear[:, :3])
    hdr = bpy.data.images.new("chelsea linear", width, height, alpha=True, float_buffer=True)
    hdr.pixels.foreach_set(linear.astype(np.float32).reshape(-1))
    results["float_colorspace"] = hdr.colorspace_settings.name
    assert run_operator(image_name=hdr.name) == {"FINISHED"}
    mosaic = bpy.data.images["chelsea linear stained glass"]
    results["float_output"] = {"name": mosaic.name, "is_float": mosaic.is_float}
    save_png(mosaic, out / "float.png")


def alpha_image(out: Path, results: dict) -> None:
    """A byte image whose alpha fades from left to right: alpha must come through."""
    photo = bpy.data.images.load(str(CHELSEA), check_existing=False)
    width, height = photo.size
    pixels = np.empty(width * height * 4, np.float32)
    photo.pixels.foreach_get(pixels)
    pixels = pixels.reshape(height, width, 4)
    pixels[..., 3] = np.linspace(0.0, 1.0, width, dtype=np.float32)[None, :]
    faded = bpy.data.images.new("faded", width, height, alpha=True)
    faded.pixels.foreach_set(pixels.reshape(-1))
    save_png(faded, out / "alpha_input.png")
    assert run_operator(image_name=faded.name) == {"FINISHED"}
    save_png(bpy.data.images["faded stained glass"], out / "alpha.png")


def density_map(out: Path, results: dict) -> None:
    """A density map (bright on the right: smaller cells there) from an image of the file."""
    photo = bpy.data.images[CHELSEA.name]
    width, height = photo.size
    ramp = np.zeros((height, width, 4), np.float32)
    ramp[..., :3] = np.linspace(0.0, 1.0, width, dtype=np.float32)[None, :, None]
    ramp[..., 3] = 1.0
    density = bpy.data.images.new("density", width, height, alpha=True)
    density.pixels.foreach_set(ramp.reshape(-1))
    save_png(density, out / "density.png")
    photo.name = "dense"
    try:
        state = run_operator(image_name="dense", density_image="density", density_strength=3.0)
    finally:
        photo.name = CHELSEA.name
    assert state == {"FINISHED"}
    save_png(bpy.data.images["dense stained glass"], out / "density_mosaic.png")
    results["errors_density"] = error_of(image_name=CHELSEA.name, density_image="nothing")


def script_function(module, results: dict) -> None:
    """The documented function gives what the operator gives."""
    photo = bpy.data.images.load(str(CHELSEA), check_existing=False)
    photo.name = "via function"
    mosaic = module.stained_glass(photo, PARAMS)
    by_operator = bpy.data.images[f"{CHELSEA.name} stained glass"]
    results["function_output"] = mosaic.name
    results["function_equals_operator"] = digest(mosaic) == digest(by_operator)


class ModalDriver:
    """Plays the window manager for the operator's UI path (invoke, then a modal timer
    polling a worker thread): headless Blender never ticks modal operators."""

    def __init__(self, operator_class, worker) -> None:
        for name in ("modal", "_status", "_end_modal", "_finish", "_show"):
            setattr(self, name, getattr(operator_class, name).__get__(self))
        self._worker, self._timer, self._started = worker, object(), time.perf_counter()
        self.reports, self.status = [], []
        wm = SimpleNamespace(
            event_timer_remove=lambda timer: None,
            progress_update=lambda value: None,
            progress_end=lambda: None,
        )
        workspace = SimpleNamespace(status_text_set=self.status.append)
        self.context = SimpleNamespace(window_manager=wm, workspace=workspace, space_data=None)

    def report(self, kind, message) -> None:
        self.reports.append((sorted(kind)[0], message))

    def send(self, kind: str, value: str = "PRESS") -> set:
        return self.modal(self.context, SimpleNamespace(type=kind, value=value))

    def run(self) -> set:
        self._worker.start()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            time.sleep(0.05)
            state = self.send("TIMER")
            if state != {"RUNNING_MODAL"}:
                return state
        raise TimeoutError("the modal operator never finished")


def modal_path(module, results: dict) -> None:
    operator_class = bpy.types.IMAGE_OT_vitrail_stained_glass
    worker_class = module.operators._Worker
    params = module.api.to_params(PARAMS)
    photo = bpy.data.images.load(str(CHELSEA), check_existing=False)
    photo.name = "modal"
    driver = ModalDriver(operator_class, worker_class(module.api.prepare(photo, params)))
    state = driver.run()
    by_execute = bpy.data.images[f"{CHELSEA.name} stained glass"]
    results["modal"] = {
        "state": sorted(state),
        "reports": driver.reports,
        "showed_progress": any("Esc cancels" in str(s) for s in driver.status),
        "equals_execute": digest(bpy.data.images["modal stained glass"]) == digest(by_execute),
    }
    photo.name = "modal cancelled"
    driver = ModalDriver(operator_class, worker_class(module.api.prepare(photo, params)))
    driver.send("ESC")  # before the worker starts, so the engine stops at its first report
    state = driver.run()
    results["modal_cancel"] = {
        "state": sorted(state),
        "reports": driver.reports,
        "no_output": "modal cancelled stained glass" not in bpy.data.images,
    }


def schema_properties(module, results: dict) -> None:
    """Every schema parameter is a property of the operator and of the scene settings,
    with the schema's label, help, default, slider range and choices."""
    from bl_ext.user_default.vitrail.vitrail import SCHEMA

    mismatches = []
    owners = {
        "operator": bpy.ops.image.vitrail_stained_glass.get_rna_type(),
        "settings": bpy.types.Scene.bl_rna.properties["vitrail"].fixed_type,
    }
    for owner_name, rna in owners.items():
        for param in SCHEMA:
            prop = rna.properties.get(param.name)
            if prop is None:
                mismatches.append(f"{owner_name}: no property {param.name}")
                continue
            if prop.name != param.label or not prop.description.startswith(param.help):
                mismatches.append(f"{owner_name}.{param.name}: label or help differ")
            if param.kind == "choice":
                nicks = [item.identifier for item in prop.enum_items]
                if nicks != list(param.nicks) or prop.default != param.default:
                    mismatches.append(f"{owner_name}.{param.name}: choices {nicks}")
            elif param.kind in ("int", "float"):
                # Blender stores float properties as float32.
                for what, theirs, ours in (
                    ("default", prop.default, param.default),
                    ("soft min", prop.soft_min, param.soft_minimum),
                    ("soft max", prop.soft_max, param.soft_maximum),
                ):
                    if ours is not None and abs(theirs - ours) > 1e-6 * max(1.0, abs(ours)):
                        mismatches.append(f"{owner_name}.{param.name}: {what} {theirs}")
                # Digits and step: the schema's, as every host shows them.
                if param.kind == "float" and prop.precision != param.digits:
                    mismatches.append(f"{owner_name}.{param.name}: precision {prop.precision}")
                want = module.properties.float_step(param) if param.kind == "float" else 1
                if prop.step != want:
                    mismatches.append(f"{owner_name}.{param.name}: step {prop.step}")
    results["schema_mismatches"] = mismatches
    results["schema_names"] = [p.name for p in SCHEMA]
    # Float properties are float32 in Blender; the defaults must still reach the engine as
    # the schema's decimals (0.05, not 0.0500000007), like the CLI's.
    fresh = bpy.data.scenes.new("defaults")
    params = module.properties.params_from(fresh.vitrail)
    results["defaults_exact"] = params == module.vitrail.Params()
    bpy.data.scenes.remove(fresh)


class RecordingLayout:
    """Stands in for a UILayout: records what a draw() asks for (no UI headless)."""

    def __init__(self, calls: list) -> None:
        self.calls = calls

    def __getattr__(self, name):
        return lambda *args, **kwargs: self._call(name, args, kwargs)

    def __setattr__(self, name, value) -> None:
        object.__setattr__(self, name, value)

    def _call(self, name, args, kwargs):
        self.calls.append((name, args, kwargs))
        if name == "panel":
            return RecordingLayout(self.calls), RecordingLayout(self.calls)
        if name == "prop" and not hasattr(args[0], args[1]):
            raise AttributeError(f"draw() shows a property {args[1]!r} that does not exist")
        if name == "operator":
            return SimpleNamespace()
        return RecordingLayout(self.calls)


def panels_draw(module, results: dict) -> None:
    calls = []
    scene = bpy.context.scene
    image = bpy.data.images[CHELSEA.name]
    context = SimpleNamespace(scene=scene, space_data=SimpleNamespace(image=image))
    for panel in (
        bpy.types.IMAGE_PT_vitrail_stained_glass,
        bpy.types.RENDER_PT_vitrail_stained_glass,
    ):
        drawer = SimpleNamespace(layout=RecordingLayout(calls))
        for method in ("draw_header", "draw"):
            if hasattr(panel, method):
                getattr(panel, method)(drawer, context)
    module.operators.menu_entry(SimpleNamespace(layout=RecordingLayout(calls)), context)
    results["panel_props"] = sorted({c[1][1] for c in calls if c[0] == "prop"})
    # The sections' headings: a label right after each panel() call.
    results["panel_titles"] = [
        after[2].get("text")
        for before, after in zip(calls, calls[1:], strict=False)
        if before[0] == "panel" and after[0] == "label"
    ]
    results["panel_operators"] = sorted({c[1][0] for c in calls if c[0] == "operator"})


def bad_parameters(results: dict) -> None:
    results["errors"] = {
        "cell_size": error_of(image_name=CHELSEA.name, cell_size=0.5),
        "lead_width": error_of(image_name=CHELSEA.name, lead_width=-1.0),
        "image_name": error_of(image_name="no such image"),
    }
    try:
        bpy.ops.image.vitrail_stained_glass(image_name=CHELSEA.name, color_rule="median")
        results["errors"]["color_rule"] = "no error"
    except TypeError as error:  # Blender checks enum values itself
        results["errors"]["color_rule"] = str(error)


def keep_raw_frames(raw: Path, written):
    """A render_write handler, run before the add-on's, that copies each frame as Cycles
    wrote it (``written(scene)`` is its path): the exact input of the post-processing, as
    two renders may differ in a bit."""
    raw.mkdir(parents=True, exist_ok=True)

    def copy(scene, *_):
        path = Path(written(scene))
        shutil.copyfile(path, raw / path.name)

    bpy.app.handlers.render_write.insert(0, copy)
    return copy


def render(out: Path, results: dict) -> None:
    """A tiny Cycles scene (the default cube turning), three frames, post-processing on."""
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 4
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = 96, 64
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    scene.frame_start, scene.frame_end = RENDER_FRAMES
    scene.render.filepath = str(out / "mosaic" / "frame_")
    cube = bpy.data.objects["Cube"]
    for frame, angle in ((1, 0.0), (3, 0.5)):
        cube.rotation_euler[2] = angle
        cube.keyframe_insert("rotation_euler", index=2, frame=frame)
    settings = scene.vitrail
    settings.use_render = True
    for name, value in RENDER_PARAMS.items():
        setattr(settings, name, value)
    copy = keep_raw_frames(out / "raw", lambda s: s.render.frame_path(frame=s.frame_current))
    started = time.perf_counter()
    try:
        bpy.ops.render.render(animation=True)
    finally:
        bpy.app.handlers.render_write.remove(copy)
    results["render_seconds"] = time.perf_counter() - started
    results["render_result_error"] = error_of(image_name="Render Result")
    # A still with write_still: one mosaic, written where Blender wrote the render.
    scene.frame_current = 2
    scene.render.filepath = str(out / "still" / "still.png")
    copy = keep_raw_frames(out / "raw", lambda s: bpy.path.abspath(s.render.filepath))
    try:
        bpy.ops.render.render(write_still=True)
    finally:
        bpy.app.handlers.render_write.remove(copy)
    results["render_params"] = RENDER_PARAMS
    results["render_frames"] = list(range(RENDER_FRAMES[0], RENDER_FRAMES[1] + 1))


def partial_range(module, out: Path, results: dict) -> None:
    """A job that starts between key frames (``blender -b -f 2``, or frames 2-3 of 1-3)."""
    partial = out / "partial"
    partial.mkdir()
    params = module.api.to_params(RENDER_PARAMS)
    sequence = None
    for frame in (2, 3):
        path = partial / f"frame_{frame:04d}.png"
        shutil.copyfile(out / "raw" / path.name, path)
        if sequence is None:
            sequence = module.render.FrameSequence(params, *RENDER_FRAMES, 1, frame)
        sequence.push(frame, str(path), keep_alpha=False)
    sequence.finish()
    results["partial_frames"] = [2, 3]


def main() -> int:
    zip_path, out = sys.argv[1], Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    results = {"params": PARAMS, "blender": bpy.app.version_string}
    module = blender_session.install(bpy, zip_path)
    import scipy  # the add-on's wheel, installed by Blender with the extension

    results["scipy"] = {"version": scipy.__version__, "file": scipy.__file__}
    kernels = sys.modules[module.__name__ + ".vitrail._kernels"]
    results["compiled_loops"] = kernels.AVAILABLE
    if kernels.AVAILABLE:
        import numba

        results["numba"] = {"version": numba.__version__, "file": numba.__file__}
    results["extension_dir"] = str(Path(module.__file__).parent)
    results["pil_blocked"] = "PIL" in sys.modules and sys.modules["PIL"] is None
    byte_image(out, results)
    replace_source(results)
    float_image(out, results)
    alpha_image(out, results)
    density_map(out, results)
    script_function(module, results)
    modal_path(module, results)
    schema_properties(module, results)
    panels_draw(module, results)
    bad_parameters(results)
    render(out, results)
    partial_range(module, out, results)
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    blender_session.exit(main())
