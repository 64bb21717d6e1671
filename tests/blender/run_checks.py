"""Runs inside headless Blender (the bpy venv's Python): installs the extension zip, uses it
the way a user or a script would, and saves what it made as files for test_blender.py to
check from outside.

    python tests/blender/run_checks.py ZIP OUT_DIR

writes into OUT_DIR: PNG files and ``results.json`` (parameters used, operator reports,
which scipy the add-on got).
"""

import hashlib
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import blender_session  # noqa: E402  (must come first: it sets Blender up)

bpy, USER_FOLDER = blender_session.start()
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
RENDER_PARAMS = {"cell_size": 10.0, "global_iterations": 2, "local_sweeps": 2, "seed": 3}


def digest(image) -> str:
    buffer = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(buffer)
    return hashlib.sha256(buffer.tobytes()).hexdigest()


def save_png(image, path: Path) -> None:
    """Write ``image`` as PNG with Blender's own writer (16-bit for float images)."""
    image.file_format = "PNG"
    image.save(filepath=str(path), save_copy=True)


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
    save_png(mosaic, out / "byte.png")
    first = digest(mosaic)
    # Redo: the redo panel and Repeat Last run execute() again with the same properties;
    # headless there is no window to redo in, so do what redo does: run it again.
    assert run_operator(image_name=photo.name) == {"FINISHED"}
    results["redo_same"] = digest(mosaic) == first
    results["redo_images"] = sorted(i.name for i in bpy.data.images if "stained" in i.name)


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


def script_function(module, results: dict) -> None:
    """The documented function gives what the operator gives."""
    photo = bpy.data.images.load(str(CHELSEA), check_existing=False)
    photo.name = "via function"
    mosaic = module.stained_glass(photo, PARAMS)
    by_operator = bpy.data.images[f"{CHELSEA.name} stained glass"]
    results["function_output"] = mosaic.name
    results["function_equals_operator"] = digest(mosaic) == digest(by_operator)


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


def tiny_scene(out: Path, frames: Path, *, post_process: bool) -> None:
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 4
    scene.cycles.use_denoising = False
    scene.cycles.seed = 1
    scene.render.threads_mode = "FIXED"
    scene.render.threads = 2
    scene.render.resolution_x, scene.render.resolution_y = 96, 64
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    scene.frame_start, scene.frame_end = 1, 2
    scene.render.filepath = str(frames / "frame_")
    cube = bpy.data.objects.get("Cube")
    if cube is not None and not (cube.animation_data and cube.animation_data.action):
        for frame, angle in ((1, 0.0), (2, 0.35)):
            cube.rotation_euler[2] = angle
            cube.keyframe_insert("rotation_euler", index=2, frame=frame)
    settings = scene.vitrail
    settings.use_render = post_process
    for name, value in RENDER_PARAMS.items():
        setattr(settings, name, value)
    bpy.ops.render.render(animation=True)


def render(out: Path, results: dict) -> None:
    tiny_scene(out, out / "raw", post_process=False)
    started = time.perf_counter()
    tiny_scene(out, out / "mosaic", post_process=True)
    results["render_seconds"] = time.perf_counter() - started
    results["render_params"] = RENDER_PARAMS
    results["key_every"] = bpy.context.scene.vitrail.key_every


def main() -> int:
    zip_path, out = sys.argv[1], Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    results = {"params": PARAMS, "blender": bpy.app.version_string}
    module = blender_session.install(bpy, zip_path)
    import scipy  # the add-on's wheel, installed by Blender with the extension

    results["scipy"] = {"version": scipy.__version__, "file": scipy.__file__}
    results["pil_blocked"] = "PIL" in sys.modules and sys.modules["PIL"] is None
    byte_image(out, results)
    replace_source(results)
    float_image(out, results)
    alpha_image(out, results)
    script_function(module, results)
    bad_parameters(results)
    render(out, results)
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    # Leaving Blender through its own exit avoids teardown noise of the module build.
    os._exit(code)
