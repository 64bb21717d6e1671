"""Issue 17: the command line follows the conventions of command lines.

``--version``; ``-v`` through :mod:`logging`; ``-`` for standard input and output;
several inputs in one process with an output folder or a name template; one-line errors;
a quiet ``-q``; help without glitches.
"""

import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from synthetic import flat_shapes

import vitrail
from vitrail import _mosaic
from vitrail.cli import build_parser, main

FAST = ["--cell-size", "8", "--global-iterations", "3", "--local-sweeps", "2"]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}


def _photo(path, shapes, shift=0):
    a = np.roll((shapes * 255).astype(np.uint8), shift, axis=1)
    Image.fromarray(a).save(path)
    return path


@pytest.fixture
def photos(tmp_path, shapes):
    src = tmp_path / "in"
    src.mkdir()
    return [_photo(src / f"{n}.png", shapes, k * 7) for k, n in enumerate(("a", "b", "c"))]


def _vitrail(*args, stdin=None, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "vitrail", *args],
        input=stdin,
        capture_output=True,
        timeout=timeout,
        env=ENV,
    )


# --- --version ---------------------------------------------------------------------------


def test_version_prints_the_package_version():
    run = _vitrail("--version")
    assert run.returncode == 0
    assert run.stdout.decode() == f"vitrail {vitrail.__version__}\n"


def _prints_no_modules(code: str) -> None:
    """Run ``code`` in a fresh Python; it must end by printing an empty list of modules."""
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=60
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.endswith("[]\n"), run.stdout


def test_version_loads_neither_numpy_nor_numba():
    code = (
        "import sys\n"
        "from vitrail.cli import main\n"
        "try:\n"
        "    main(['--version'])\n"
        "except SystemExit as e:\n"
        "    assert e.code == 0, e.code\n"
        "print(sorted(m for m in ('numpy', 'numba', 'scipy', 'PIL') if m in sys.modules))\n"
    )
    _prints_no_modules(code)


def test_a_still_image_imports_neither_numba_nor_animation_gl_or_video():
    # What a still image imports (the package, its API, the mosaic command) waits with
    # numba and scipy's submodules until the first mosaic, and never loads the animation,
    # the GL backend or the video writer; nor, until they are needed, the standard
    # library's costlier modules (numba's version is read without importlib.metadata).
    code = (
        "import sys, vitrail\n"
        "vitrail.Params, vitrail.Pattern, vitrail.optimize, vitrail.render\n"
        "vitrail.stained_glass, vitrail.flat_image\n"
        "import vitrail.cli.mosaic, vitrail._render, vitrail._voronoi, vitrail._svg\n"
        "from vitrail import _kernels\n"
        "_kernels.AVAILABLE, _kernels.local_sweep.py_func\n"
        "late = ('numba', 'llvmlite', 'scipy.ndimage', 'scipy.sparse', 'scipy.spatial',\n"
        "        'scipy.cluster', 'vitrail._optimize', 'importlib.metadata', 'tempfile',\n"
        "        'difflib')\n"
        "never = ('vitrail._animate', 'vitrail.gl', 'moderngl', 'av', 'vitrail.cli._sequence')\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'llvmlite', 'av')\n"
        "             or m in late + never or m.startswith('vitrail.gl.')))\n"
    )
    _prints_no_modules(code)


def test_the_script_freezes_the_collector_as_its_process_ends_and_main_does_not():
    # The script and `python -m vitrail` run console(): main, then gc.freeze (the
    # interpreter's shutdown skips full collections); main itself, which tests and hosts
    # call in a process that goes on, leaves the collector alone.
    code = (
        "import gc\n"
        "from vitrail import cli\n"
        "for entry in (cli.main, cli.console):\n"
        "    try:\n"
        "        entry(['--version'])\n"
        "    except SystemExit as e:\n"
        "        assert e.code == 0, e.code\n"
        "    print(entry.__name__, gc.get_freeze_count() > 0)\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=60
    )
    assert run.returncode == 0, run.stderr
    lines = [line for line in run.stdout.splitlines() if not line.startswith("vitrail ")]
    assert lines == ["main False", "console True"]
    pyproject = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    assert 'vitrail = "vitrail.cli:console"' in pyproject


# --- -v ----------------------------------------------------------------------------------


def test_verbose_says_backend_cells_and_stage_times(tmp_path, photos, capsys, monkeypatch):
    monkeypatch.setattr(_mosaic, "_said", set())  # said once a process: say it again here
    out = tmp_path / "out.png"
    args = ["mosaic", str(photos[0]), "-o", str(out), *FAST, "--relocation", "1", "-q", "-v"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "vitrail: backend: cpu (asked for auto)" in err
    line = next(x for x in err.splitlines() if " cells, " in x)
    cells = int(line.split(": ")[2].split()[0])
    assert cells == len(vitrail.optimize(np.asarray(Image.open(photos[0])), **_fast()))
    for stage in ("reading", "initial sites", "global step", "local step", "relocation",
                  "rendering"):  # fmt: skip
        assert f"{stage} " in line and " s" in line, line


def _fast():
    return {"cell_size": 8, "global_iterations": 3, "local_sweeps": 2, "relocation": 1}


def test_without_verbose_nothing_more_is_said(tmp_path, photos, capsys, monkeypatch):
    monkeypatch.setattr(_mosaic, "_said", set())
    assert main(["mosaic", str(photos[0]), "-o", str(tmp_path / "o.png"), *FAST, "-q"]) == 0
    assert capsys.readouterr() == ("", "")


def test_the_logging_setup_is_undone_after_main(tmp_path, photos):
    import logging

    logger = logging.getLogger("vitrail")
    before = (logger.level, logger.propagate, list(logger.handlers))
    main(["mosaic", str(photos[0]), "-o", str(tmp_path / "o.png"), *FAST, "-q", "-v"])
    assert (logger.level, logger.propagate, list(logger.handlers)) == before


# --- standard input and output -----------------------------------------------------------


def test_stdin_to_stdout_carries_only_the_image(photos):
    run = _vitrail("mosaic", "-", "-o", "-", *FAST, stdin=photos[0].read_bytes())
    assert run.returncode == 0, run.stderr.decode()
    image = Image.open(io.BytesIO(run.stdout))
    assert image.format == "PNG" and image.size == (64, 64)
    err = run.stderr.decode()
    assert "wrote standard output (" in err  # messages go to stderr
    assert not list(photos[0].parent.glob(".*part*"))


@pytest.mark.parametrize("fmt, pil", [("jpg", "JPEG"), ("tif", "TIFF"), ("webp", "WEBP")])
def test_stdout_format_comes_from_format(photos, fmt, pil):
    run = _vitrail("mosaic", str(photos[0]), "-o", "-", "--format", fmt, *FAST, "-q")
    assert run.returncode == 0, run.stderr.decode()
    assert Image.open(io.BytesIO(run.stdout)).format == pil
    assert run.stderr == b""


def test_stdout_svg(photos):
    run = _vitrail("mosaic", str(photos[0]), "-o", "-", "--format", "svg", *FAST, "-q")
    assert run.returncode == 0, run.stderr.decode()
    assert run.stdout.lstrip().startswith(b"<?xml") or b"<svg" in run.stdout[:400]


class _Stdin(io.TextIOWrapper):
    def __init__(self, data: bytes, tty: bool = False):
        super().__init__(io.BytesIO(data))
        self.tty = tty

    def isatty(self):
        return self.tty


def test_stdin_to_a_file(tmp_path, photos, monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdin", _Stdin(photos[0].read_bytes()))
    out = tmp_path / "out.png"
    assert main(["mosaic", "-", "-o", str(out), *FAST, "-q"]) == 0
    assert Image.open(out).size == (64, 64)


@pytest.mark.parametrize(
    "data, tty, message",
    [
        (b"", False, "standard input is empty"),
        (b"not an image at all", False, "standard input: not an image file"),
        (b"", True, "standard input, which is a terminal"),
    ],
)
def test_bad_stdin_is_one_clear_line(tmp_path, monkeypatch, capsys, data, tty, message):
    monkeypatch.setattr(sys, "stdin", _Stdin(data, tty))
    assert main(["mosaic", "-", "-o", str(tmp_path / "o.png"), *FAST, "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vitrail: error: ") and message in err and err.count("\n") == 1, err


def test_stdout_on_a_terminal_is_refused_before_work(photos, monkeypatch, capsys):
    monkeypatch.setattr(sys.stdout, "isatty", lambda: True)
    monkeypatch.setattr(_mosaic, "optimize", _no_work)
    assert main(["mosaic", str(photos[0]), "-o", "-", *FAST]) == 2
    assert "standard output, which is a terminal" in capsys.readouterr().err


def test_stdin_with_other_inputs_is_refused(tmp_path, photos, capsys):
    assert main(["mosaic", "-", str(photos[0]), "-o", str(tmp_path) + "/", *FAST]) == 2
    assert "give it alone" in capsys.readouterr().err


def test_format_is_refused_where_a_suffix_names_the_type(tmp_path, photos, capsys):
    assert main(["mosaic", str(photos[0]), "-o", str(tmp_path / "o.png"), "--format", "jpg"]) == 2
    assert "--format is for -o - and output folders" in capsys.readouterr().err


def _no_work(*a, **k):
    raise AssertionError("the work started")


# --- several inputs ----------------------------------------------------------------------


def test_several_inputs_into_a_folder(tmp_path, photos, capsys):
    out = tmp_path / "out"
    out.mkdir()
    assert main(["mosaic", *map(str, photos), "-o", str(out), *FAST]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["a.png", "b.png", "c.png"]
    captured = capsys.readouterr()
    assert captured.out.count("wrote ") == 3
    # One progress display for the batch: a line an input where stderr is no terminal.
    lines = captured.err.splitlines()
    assert lines == [f"[{k}/3] {p}..." for k, p in enumerate(photos, start=1)], lines
    # The same pixels as one run each.
    single = tmp_path / "single.png"
    assert main(["mosaic", str(photos[1]), "-o", str(single), *FAST, "-q"]) == 0
    assert np.array_equal(np.asarray(Image.open(single)), np.asarray(Image.open(out / "b.png")))


def test_a_folder_name_ending_in_a_slash_and_format(tmp_path, photos):
    out = tmp_path / "out"
    out.mkdir()
    assert main(["mosaic", str(photos[0]), "-o", f"{out}/", "--format", "jpg", *FAST, "-q"]) == 0
    assert Image.open(out / "a.jpg").format == "JPEG"


def test_several_inputs_with_a_template(tmp_path, photos):
    out = tmp_path / "out"
    out.mkdir()
    template = str(out / "{index:02d}-{stem}-glass{suffix}")
    svg = str(out / "{stem}.svg")
    assert main(["mosaic", *map(str, photos), "-o", template, "--svg", svg, *FAST, "-q"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["01-a-glass.png", "02-b-glass.png", "03-c-glass.png", "a.svg", "b.svg",
                     "c.svg"]  # fmt: skip


@pytest.mark.parametrize(
    "output, message",
    [
        ("{tmp}/one.png", "names one file for 3 inputs"),
        ("{tmp}/{{suffix}}.png", "both name"),
        ("{tmp}/{{colour}}.png", "unknown field {colour}"),
        ("{tmp}/{{stem.png", "not a name template"),
        ("{src}/{{name}}", "refusing to overwrite the input file"),
        ("-", "-o - writes one image to standard output, but 3 inputs"),
        ("{tmp}/missing/{{stem}}.png", "does not exist"),
    ],
)
def test_batch_outputs_are_checked_before_any_work(
    tmp_path, photos, monkeypatch, capsys, output, message
):
    monkeypatch.setattr(_mosaic, "optimize", _no_work)
    target = output.format(tmp=tmp_path, src=photos[0].parent)
    before = sorted(tmp_path.rglob("*"))
    assert main(["mosaic", *map(str, photos), "-o", target, *FAST, "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vitrail: error: ") and message in err, err
    assert sorted(tmp_path.rglob("*")) == before


def test_sites_and_density_belong_to_one_input(tmp_path, photos, capsys):
    out = f"{tmp_path}/"
    assert main(["mosaic", *map(str, photos), "-o", out, "--density", str(photos[0])]) == 2
    assert "--density belongs to one image" in capsys.readouterr().err


def test_a_batch_stops_at_the_first_failing_input_and_says_what_was_written(
    tmp_path, photos, capsys
):
    # The header is whole, so every check passes; the pixels are cut short.
    whole = photos[1].read_bytes()
    photos[1].write_bytes(whole[: len(whole) // 2])
    out = tmp_path / "out"
    out.mkdir()
    assert main(["mosaic", *map(str, photos), "-o", str(out), *FAST, "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vitrail: error: ") and err.count("\n") == 1, err
    assert str(photos[1]) in err and "corrupt or truncated" in err
    assert f"wrote {out / 'a.png'}; not written: {out / 'b.png'}, {out / 'c.png'}" in err
    assert sorted(p.name for p in out.iterdir()) == ["a.png"]


# --- errors and help ---------------------------------------------------------------------


def test_an_error_is_one_line_with_no_empty_line_before(tmp_path, capsys):
    assert main(["mosaic", str(tmp_path / "none.png"), "-o", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    assert err == f"vitrail: error: {tmp_path / 'none.png'}: no such file\n"


def _helps():
    parser = build_parser()
    yield parser.format_help()
    sub = next(a for a in parser._actions if a.dest == "command")
    for command in sub.choices.values():
        yield command.format_help()


def test_help_has_no_glitches():
    for text in _helps():
        flat = " ".join(text.split())
        assert ".;" not in flat
        assert "e+0" not in flat
        assert "MAX_MEGAPIXELS" not in flat and "MAX_MEMORY" not in flat
    mosaic = " ".join(list(_helps())[1].split())
    assert "[0 to 2147483647; default 0]" in mosaic
    assert "--max-megapixels X" in mosaic


# --- animate: the sound and the colour of the video --------------------------------------


def _clip(n=9):
    full = (flat_shapes(64, 128) * 255).astype(np.uint8)
    return [full[8:40, 2 * i : 2 * i + 48].copy() for i in range(n)]


@pytest.fixture
def talking_video(tmp_path):
    """A 9-frame H.264 video with an AAC sound track (a 440 Hz tone)."""
    av = pytest.importorskip("av")
    path = tmp_path / "talk.mp4"
    with av.open(str(path), "w") as container:
        video = container.add_stream("libx264", rate=24)
        video.width, video.height, video.pix_fmt = 48, 32, "yuv420p"
        audio = container.add_stream("aac", rate=48000)
        for frame in _clip():
            for packet in video.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                container.mux(packet)
        for packet in video.encode(None):
            container.mux(packet)
        t = np.arange(48000 * 9 // 24) / 48000
        tone = (0.3 * np.sin(2 * np.pi * 440 * t)).astype(np.float32)[None]
        sound = av.AudioFrame.from_ndarray(tone, format="flt", layout="mono")
        sound.sample_rate = 48000
        for packet in [*audio.encode(sound), *audio.encode(None)]:
            container.mux(packet)
    return path


def _audio_packets(path):
    import av

    with av.open(str(path)) as container:
        if not container.streams.audio:
            return None
        stream = container.streams.audio[0]
        name = stream.codec_context.name
        return name, sum(1 for p in container.demux(stream) if p.size)


FAST_VIDEO = ["--cell-size", "8", "--global-iterations", "5", "--local-sweeps", "3"]
FAST_VIDEO += ["--key-every", "4", "--workers", "1"]


@pytest.mark.parametrize("suffix", [".mp4", ".mkv", ".mov"])
def test_animate_copies_the_sound_where_the_container_takes_it(
    tmp_path, talking_video, capsys, suffix
):
    out = tmp_path / f"glass{suffix}"
    assert main(["animate", str(talking_video), "-o", str(out), *FAST_VIDEO]) == 0
    assert "with the input's aac audio" in capsys.readouterr().out
    assert _audio_packets(out) == _audio_packets(talking_video)


@pytest.mark.parametrize(
    "output, extra, message",
    [
        ("glass.webm", [], "dropped the input's audio: .webm cannot hold aac audio as it is"),
        ("glass.gif", [], "an animated image holds no sound"),
        ("frames/", [], "an image sequence holds no sound"),
        ("glass.mkv", ["--frames", "1-5"], "--frames makes a chunk"),
    ],
)
def test_animate_says_when_it_drops_the_sound(
    tmp_path, talking_video, capsys, output, extra, message
):
    out = f"{tmp_path}/{output}"  # a trailing / names a folder
    assert main(["animate", str(talking_video), "-o", out, *FAST_VIDEO, *extra]) == 0
    err = capsys.readouterr().err
    assert "vitrail: note: dropped the input's" in err and message in err, err
    if Path(out).suffix in (".webm", ".mkv"):
        assert _audio_packets(out) is None


def test_quiet_animate_drops_the_sound_without_a_word(tmp_path, talking_video, capsys):
    out = tmp_path / "glass.gif"
    assert main(["animate", str(talking_video), "-o", str(out), *FAST_VIDEO, "-q"]) == 0
    assert capsys.readouterr() == ("", "")


@pytest.mark.parametrize("suffix", [".mp4", ".webm"])
def test_video_is_tagged_bt709_limited_and_decodes_to_its_colours(tmp_path, suffix):
    av = pytest.importorskip("av")
    from vitrail.cli._sequence import VideoWriter

    # Saturated colours: BT.601 and BT.709 matrices differ most there (by about 20 levels
    # of green for pure red), so an untagged or mistagged conversion shows.
    colours = [(220, 20, 30), (20, 200, 40), (30, 40, 210), (128, 128, 128)]
    frames = [np.full((32, 48, 3), c, np.uint8) for c in colours]
    path = tmp_path / f"flat{suffix}"
    with VideoWriter(path, 24) as writer:
        for i, f in enumerate(frames):
            writer.write(i, f)
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        context = stream.codec_context
        # libavutil/pixfmt.h: 1 is BT.709 (matrix, primaries, transfer), 1 is "tv" range.
        tags = (context.colorspace, context.color_primaries, context.color_trc)
        assert tags == (1, 1, 1) and context.color_range == 1
        decoded = [
            f.reformat(format="rgb24", src_colorspace="ITU709", src_color_range="MPEG")
            .to_ndarray()
            .reshape(-1, 3)
            .mean(axis=0)
            for f in container.decode(stream)
        ]
    for got, want in zip(decoded, colours, strict=True):
        assert np.abs(got - np.array(want)).max() <= 4, (got, want)
