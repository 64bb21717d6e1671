"""The Blender extension in real, headless Blender (``make test-blender``).

``run_checks.py`` runs in its own Blender process: it installs the extension zip as a user
would, runs the operator, the script function and a two-frame Cycles render, and saves
files.  These tests then check the files from outside against the engine's own output for
the same parameters, so a wrong row order (upside down) or colour space (darker) shows.

Skipped where ``bpy`` is not installed (the main venv); ``make test-blender`` makes the venv
with ``bpy==5.0.1`` and the zip.
"""

import importlib.metadata
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

if importlib.util.find_spec("bpy") is None:
    pytest.skip("bpy is not installed here (run: make test-blender)", allow_module_level=True)

import numpy as np  # noqa: E402
import png  # noqa: E402  (pypng: 16-bit PNGs, independent of Blender's reader)

HERE = Path(__file__).parent
REPO = HERE.parents[1]
CHELSEA = REPO / "engine" / "vitrail" / "data" / "chelsea.png"
BUILD = REPO / "packaging" / "blender" / "build.py"


def read_png(path: Path) -> np.ndarray:
    """``(H, W, C)`` uint8 or uint16, top row first, as the file holds it."""
    width, height, rows, info = png.Reader(filename=str(path)).asDirect()
    dtype = np.uint16 if info["bitdepth"] > 8 else np.uint8
    return np.array([np.asarray(row, dtype) for row in rows]).reshape(height, width, info["planes"])


def _zip_path() -> Path:
    """The Linux zip for this bpy's Blender range (each range has its own Python)."""
    folder = Path(os.environ.get("VITRAIL_BLENDER_ZIP_DIR", REPO / "build" / "blender"))
    spec = importlib.util.spec_from_file_location("blender_build", BUILD)
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    try:
        return build.zip_for(folder, importlib.metadata.version("bpy"))
    except SystemExit as e:
        pytest.fail(str(e))


@pytest.fixture(scope="module")
def blender_run(tmp_path_factory):
    """Run run_checks.py in a fresh Blender; give its output folder and results."""
    out = tmp_path_factory.mktemp("blender")
    command = [sys.executable, str(HERE / "run_checks.py"), str(_zip_path()), str(out)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    log = done.stdout + done.stderr
    (out / "blender.log").write_text(log)
    if done.returncode != 0 or not (out / "results.json").exists():
        pytest.fail(f"Blender run failed (exit {done.returncode}):\n{log[-4000:]}")
    return out, json.loads((out / "results.json").read_text()), log


@pytest.fixture(scope="module")
def engine(blender_run):
    """The engine as the zip vendors it (``make`` rebuilds the zip whenever engine/ changes),
    on the numpy of this venv and the scipy that Blender installed from the extension's
    wheel: the very code and libraries the add-on ran, outside Blender."""
    out, results, _ = blender_run
    # numba caches compiled code beside the sources, under the module's name in Blender
    # (bl_ext...); imported here as plain "vitrail", the engine needs a cache of its own.
    os.environ["NUMBA_CACHE_DIR"] = str(out / "numba-cache")
    sys.path.insert(0, str(Path(results["scipy"]["file"]).parents[1]))
    sys.path.insert(0, results["extension_dir"])
    import vitrail

    assert Path(vitrail.__file__).is_relative_to(results["extension_dir"])
    return vitrail


def assert_same_picture(actual: np.ndarray, expected: np.ndarray, what: str, atol=0) -> None:
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} != {expected.shape}"
    diff = np.abs(actual.astype(np.float64) - expected.astype(np.float64))
    if diff.max() <= atol:
        return
    flipped = np.abs(actual[::-1].astype(np.float64) - expected.astype(np.float64)).max()
    darker = float(expected.mean() - actual.mean())
    hint = "upside down" if flipped <= atol else f"mean is {darker:+.4g} darker"
    pytest.fail(f"{what} differs from the engine's output by up to {diff.max():.4g} ({hint})")


def test_installed_from_the_zip_with_its_own_scipy_and_numba(blender_run):
    _, results, log = blender_run
    # 5.0.1 in make's venv; Blender adds " LTS" to its LTS versions.
    assert results["blender"].split()[0] == importlib.metadata.version("bpy")
    assert 'Installed "vitrail"' in log
    # scipy came from the wheel in the zip (Blender's extension site-packages), not the venv.
    assert "/extensions/.local/" in results["scipy"]["file"]
    python = "python{}.{}".format(*sys.version_info[:2])
    assert f"/{python}/site-packages/scipy/" in results["scipy"]["file"]
    assert results["pil_blocked"], "the add-on ran with Pillow and pypng unimportable"
    # numba too (Linux, Windows and Apple-silicon zips): the engine ran its compiled loops,
    # so the add-on's mosaics are the command line's.
    assert results["compiled_loops"], "the engine in Blender ran without numba"
    assert f"/{python}/site-packages/numba/" in results["numba"]["file"]
    assert "/extensions/.local/" in results["numba"]["file"]


def test_byte_image_equals_the_engine_output(blender_run, engine):
    out, results, _ = blender_run
    photo = read_png(CHELSEA)
    expected = engine.stained_glass(photo, engine.Params(**results["params"]))
    mosaic = read_png(out / "byte.png")
    assert results["byte_output"] == {"name": "chelsea.png stained glass", "is_float": False}
    assert_same_picture(mosaic[..., :3], expected[..., :3], "byte image mosaic")
    assert (mosaic[..., 3] == 255).all(), "an opaque photo gives an opaque mosaic"


def test_float_image_equals_the_engine_output(blender_run, engine):
    """A scene-linear float image: converted to sRGB for the engine and back, then saved by
    Blender as a 16-bit sRGB PNG, it shows the same mosaic as the photo."""
    out, results, _ = blender_run
    photo = read_png(CHELSEA).astype(np.float32) / np.float32(255.0)
    expected = engine.stained_glass(photo, engine.Params(**results["params"]))
    mosaic = read_png(out / "float.png").astype(np.float32) / np.float32(65535.0)
    assert results["float_colorspace"] == "Linear Rec.709"
    assert results["float_output"]["is_float"]
    # 16-bit quantisation and the float round trip through linear light: about 1e-5.
    assert_same_picture(mosaic[..., :3], expected, "float image mosaic", atol=1e-4)


def test_alpha_is_preserved(blender_run, engine):
    out, results, _ = blender_run
    faded = read_png(out / "alpha_input.png")
    assert faded.shape[2] == 4 and faded[..., 3].min() == 0
    expected = engine.stained_glass(faded, engine.Params(**results["params"]))
    assert_same_picture(read_png(out / "alpha.png"), expected, "mosaic with alpha")


def test_density_map_makes_smaller_cells_where_bright(blender_run, engine):
    out, results, _ = blender_run
    params = engine.Params(**{**results["params"], "density_strength": 3.0})
    density = read_png(out / "density.png")
    expected = engine.stained_glass(read_png(CHELSEA), params, density=density)
    assert_same_picture(read_png(out / "density_mosaic.png")[..., :3], expected, "density")
    assert "there is no density map image named 'nothing'" in results["errors_density"]


def test_redo_gives_the_same_output(blender_run):
    _, results, _ = blender_run
    assert results["redo_same"]
    assert results["redo_images"] == ["chelsea.png stained glass"], "redo reuses its image"


def test_replace_source_redo_starts_from_the_original(blender_run):
    _, results, _ = blender_run
    assert results["replace_redo_same"], "running again made a mosaic of the mosaic"
    assert results["replace_equals_new_image"]


def test_script_function_equals_the_operator(blender_run):
    _, results, _ = blender_run
    assert results["function_output"] == "via function stained glass"
    assert results["function_equals_operator"]


def test_ui_path_runs_in_a_worker_and_equals_execute(blender_run):
    """invoke -> modal timer -> worker thread, as in the UI (driven by hand headless)."""
    _, results, _ = blender_run
    modal = results["modal"]
    assert modal["state"] == ["FINISHED"], modal["reports"]
    assert modal["showed_progress"]
    assert modal["equals_execute"]


def test_escape_cancels_and_leaves_the_image_alone(blender_run):
    _, results, _ = blender_run
    cancel = results["modal_cancel"]
    assert cancel["state"] == ["CANCELLED"]
    assert cancel["reports"] == [["WARNING", "Stained glass cancelled; the image is unchanged"]]
    assert cancel["no_output"]


def test_properties_are_generated_from_the_schema(blender_run):
    _, results, _ = blender_run
    assert results["schema_mismatches"] == []
    assert results["defaults_exact"], "float32 properties must give the schema's decimals"
    assert "cell_size" in results["schema_names"] and "key_every" in results["schema_names"]


def test_panels_show_every_parameter_and_the_operator(blender_run):
    _, results, _ = blender_run
    shown = set(results["panel_props"])
    assert set(results["schema_names"]) <= shown
    assert {"replace_source", "use_render"} <= shown
    assert results["panel_operators"] == ["image.vitrail_stained_glass"]


def test_panels_title_each_group_as_the_schema_does(blender_run):
    from vitrail.schema import GROUP_TITLES

    _, results, _ = blender_run
    titles = results["panel_titles"]
    assert titles and set(titles) <= set(GROUP_TITLES.values())
    assert {"Cells", "Glass and lead", "Run"} <= set(titles)


def test_bad_parameters_give_a_readable_report(blender_run):
    _, results, _ = blender_run
    errors = results["errors"]
    assert "cell_size: 0.5 is outside the allowed range 2 to 2000 px" in errors["cell_size"]
    assert "lead_width: -1.0 is outside the allowed range 0 to 100" in errors["lead_width"]
    assert "there is no image named 'no such image'" in errors["image_name"]
    assert "median" in errors["color_rule"] and "mean" in errors["color_rule"]
    # Python never sees the Render Result's pixels; say so instead of "no pixels".
    assert "does not give add-ons the pixels of 'Render Result'" in results["render_result_error"]


def test_render_post_processing_writes_the_key_frame_animation(blender_run, engine):
    """Three Cycles frames rendered with "Stained glass the render" on are the engine's
    key-frame animation of the same frames rendered with it off: key frames 1 and 3, and
    frame 2 drawn from their sites moved halfway (section 6)."""
    out, results, _ = blender_run
    params = engine.Params(**results["render_params"])
    numbers = results["render_frames"]
    raw = [read_png(out / "raw" / f"frame_{i:04d}.png") for i in numbers]
    mosaic = [read_png(out / "mosaic" / f"frame_{i:04d}.png") for i in numbers]
    assert not np.array_equal(raw[0], raw[-1]), "the scene must move between the frames"
    expected = []
    with engine.Animator(params, first=0, last=len(raw) - 1) as animator:
        for index, frame in enumerate(raw):
            expected += animator.push(index, frame)
        expected += animator.finish()
    assert [index for index, _ in expected] == list(range(len(raw)))
    for number, frame, written, (_, wanted) in zip(numbers, raw, mosaic, expected, strict=True):
        assert not np.array_equal(frame, written), f"frame {number} was not processed"
        assert_same_picture(written, wanted, f"rendered frame {number}")
    # The frame between the key frames is interpolated, not a mosaic of its own.
    alone = engine.stained_glass(raw[1], params)
    assert not np.array_equal(mosaic[1], alone), "frame 2 should come from the key frames"


def test_still_render_with_write_still_is_one_mosaic(blender_run, engine):
    out, results, _ = blender_run
    raw = read_png(out / "raw" / "still.png")
    written = read_png(out / "still" / "still.png")
    expected = engine.stained_glass(raw, engine.Params(**results["render_params"]))
    assert_same_picture(written, expected, "still render")


def test_a_job_starting_between_key_frames_starts_its_own(blender_run, engine):
    """Frames 2-3 of 1-3 with key frames every 2: 2 is no key frame, so the job's key frames
    start there; both frames are still written, as the animation of those two frames."""
    out, results, _ = blender_run
    params = engine.Params(**results["render_params"])
    raw = [read_png(out / "raw" / f"frame_{i:04d}.png") for i in results["partial_frames"]]
    with engine.Animator(params, first=1, last=2) as animator:
        expected = animator.push(1, raw[0]) + animator.push(2, raw[1]) + animator.finish()
    for number, (_, wanted) in zip(results["partial_frames"], expected, strict=True):
        written = read_png(out / "partial" / f"frame_{number:04d}.png")
        assert_same_picture(written, wanted, f"partial job frame {number}")


def test_rendered_key_frames_keep_their_site_ids(blender_run, engine):
    """Sites keep their IDs: both key frames start from the same initial sites, and a site
    of the static background stays where it was (no flicker)."""
    from vitrail import _animate  # the key-frame steps the Animator runs, one by one

    out, results, _ = blender_run
    params = engine.Params(**results["render_params"])
    first, last = (read_png(out / "raw" / f"frame_{i:04d}.png") for i in (1, 3))
    sites = _animate.initial_sites(first.shape[:2], params)
    a = _animate.optimize_key_frame(first, sites, params)
    b = _animate.optimize_key_frame(last, sites, params)
    assert np.array_equal(a.ids, b.ids)
    moved = np.hypot(*(a.centres - b.centres).T)
    assert np.median(moved) < 0.25 * params.cell_size, "most sites stay put between frames"
