"""Issue 16: nothing lost, nothing hanging, every failure one clear line.

Each test is a case that used to give a traceback, a hang, a lost file or a silent wrong
result; it checks the one clear outcome that replaces it.
"""

import glob
import json
import os
import shlex
import signal
import struct
import subprocess
import sys
import time
import zlib

import numpy as np
import pytest

import vitrail
from vitrail import ImageError, Params, Pattern, SiteError
from vitrail.cli import _tiff16, main
from vitrail.cli._io import load_image, probe_image, read_image, write_image


@pytest.fixture
def layout():
    pattern = Pattern((8, 8), [0, 1], [[1, 1], [5, 5]], [[0.2], [0.8]], None, Params())
    return pattern.to_dict()


# --- site layouts: one clear SiteError, never a traceback or a quiet guess ----------------


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d["sites"][0].update(x=float("inf")), "Infinity, which is not a JSON number"),
        (lambda d: d["sites"][0].update(x=10**30), '"x" is 1000000000000000000000000000000'),
        (lambda d: d["sites"][0].update(id=2**70), '"id" is'),
        (lambda d: d.update(energy="high"), '"energy" must be a number or null, not "high"'),
        (lambda d: d["sites"][0].update(x=1.7), '"x" must be a whole number, not a number with'),
        (lambda d: d["sites"][0].update(y="3"), '"y" must be a whole number, not a string'),
        (lambda d: d["sites"][0].update(x=True), '"x" must be a whole number, not a boolean'),
        (lambda d: d.update(version=True), "site layout version True is not supported"),
        (lambda d: d.update(width=None), '"width" must be a whole number, not null'),
        (lambda d: d["sites"][1].update(color=[0.1, 0.2]), '"color" must be a list of 1'),
        (lambda d: d["sites"][1].update(color=["a"]), '"color" must be a list of 1'),
        (lambda d: d.update(sites={}), 'needs "sites": a list'),
        (lambda d: d["sites"].append(7), "site 3 of the list is a number, not an object"),
    ],
)
def test_bad_values_in_a_layout_are_named(tmp_path, layout, edit, message):
    edit(layout)
    path = tmp_path / "sites.json"
    path.write_text(json.dumps(layout))  # json.dumps writes inf as Infinity, as a user might
    with pytest.raises(SiteError, match=message.replace("(", r"\(").replace("[", r"\[")):
        Pattern.load(path)


def test_layout_of_non_utf8_bytes(tmp_path, layout):
    path = tmp_path / "sites.json"
    path.write_bytes(json.dumps(layout).encode().replace(b'"mean"', b'"m\xe9an"'))
    with pytest.raises(SiteError, match="not UTF-8 text"):
        Pattern.load(path)


def test_deeply_nested_layout(tmp_path):
    path = tmp_path / "sites.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(SiteError, match="nested too deeply"):
        Pattern.load(path)


def test_layout_that_is_not_a_regular_file(tmp_path):
    with pytest.raises(SiteError, match="is a folder"):
        Pattern.load(tmp_path)


def test_a_layout_still_round_trips(tmp_path, layout):
    path = tmp_path / "sites.json"
    path.write_text(json.dumps(layout))
    loaded = Pattern.load(path)
    assert loaded.xy.tolist() == [[1, 1], [5, 5]] and loaded.colors.shape == (2, 1)


# --- patterns are checked when made, not deep inside render -------------------------------


def test_pattern_with_fewer_colours_than_sites():
    with pytest.raises(SiteError, match=r"colors has shape \(1, 1\) but the pattern has 2 sites"):
        Pattern((8, 8), [0, 1], [[1, 1], [5, 5]], [[0.5]], None, Params())


def test_pattern_with_nan_colours_cannot_reach_the_svg_writer():
    with pytest.raises(SiteError, match="colors contains NaN"):
        Pattern((8, 8), [0, 1], [[1, 1], [5, 5]], [[np.nan], [1.0]], None, Params())
    good = Pattern((8, 8), [0, 1], [[1, 1], [5, 5]], [[0.1], [1.0]], None, Params())
    with pytest.raises(SiteError, match="colors contains NaN"):
        good.__class__(good.shape, good.ids, good.xy, good.colors * np.nan, None, good.params)
    assert vitrail.mosaic_svg(good).startswith("<?xml") or "<svg" in vitrail.mosaic_svg(good)


def test_pattern_with_a_short_alpha():
    with pytest.raises(SiteError, match="alpha has 1 values but the pattern has 2 sites"):
        Pattern((8, 8), [0, 1], [[1, 1], [5, 5]], [[0.5], [0.1]], [1.0], Params())


# --- reading images: regular files only, header first, what a photo means kept -------------


def _chunks(data):
    """(offset, type, body) of each PNG chunk."""
    pos = 8
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        yield pos, data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + n]
        pos += 12 + n


def test_sixteen_bit_png_with_corrupt_deflate_data(tmp_path):
    path = tmp_path / "deep.png"
    write_image(path, np.arange(64 * 64 * 3, dtype=np.uint16).reshape(64, 64, 3))
    data = bytearray(path.read_bytes())
    for pos, kind, body in _chunks(bytes(data)):
        if kind == b"IDAT":
            bad = bytes(body[:2]) + bytes(b ^ 0x5A for b in body[2:])
            data[pos + 8 : pos + 8 + len(body)] = bad
            crc = zlib.crc32(b"IDAT" + bad) & 0xFFFFFFFF  # a valid CRC: only deflate is broken
            data[pos + 8 + len(body) : pos + 12 + len(body)] = struct.pack(">I", crc)
    path.write_bytes(bytes(data))
    with pytest.raises(ImageError, match="deep.png: the PNG file is corrupt|corrupt or truncated"):
        read_image(path)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_refused_without_reading_it(tmp_path):
    fifo = tmp_path / "in.png"
    os.mkfifo(fifo)  # opening it would block until a writer comes: the old hang
    with pytest.raises(ImageError, match="is not a regular file"):
        read_image(fifo)


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero here")
def test_a_device_is_refused_without_reading_it():
    with pytest.raises(ImageError, match="/dev/zero is not a regular file"):
        read_image("/dev/zero")


def _bytes_read():
    for line in open("/proc/self/io"):
        if line.startswith("rchar:"):
            return int(line.split()[1])


@pytest.mark.skipif(not os.path.exists("/proc/self/io"), reason="needs Linux's /proc/self/io")
def test_a_large_non_image_is_not_read_whole(tmp_path):
    big = tmp_path / "big.png"
    with open(big, "wb") as f:
        f.truncate(64 * 1024 * 1024)  # sparse: 64 MB of zeros, no disk spent
    before = _bytes_read()
    with pytest.raises(ImageError, match="not an image file"):
        read_image(big)
    assert _bytes_read() - before < 1024 * 1024  # it was read whole before


@pytest.mark.parametrize("limit", [float("nan"), float("inf"), 0.0, -1.0])
def test_a_megapixel_limit_that_is_no_limit_is_refused(tmp_path, limit):
    path = tmp_path / "a.png"
    write_image(path, np.zeros((4, 4), np.uint8))
    with pytest.raises(ImageError, match="max_megapixels"):
        read_image(path, limit)


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_is_applied(tmp_path, orientation):
    from PIL import Image, ImageOps

    rng = np.random.default_rng(orientation)
    a = rng.integers(0, 255, (6, 10, 3), endpoint=True).astype(np.uint8)
    im = Image.fromarray(a)
    exif = Image.Exif()
    exif[0x0112] = orientation
    path = tmp_path / "phone.jpg"
    im.save(path, exif=exif, quality=100, subsampling=0)
    with Image.open(path) as reference:
        expected = np.asarray(ImageOps.exif_transpose(reference))
    got = read_image(path)
    assert got.shape == expected.shape
    np.testing.assert_array_equal(got, expected)
    header = probe_image(path)
    assert (header.height, header.width) == got.shape[:2]


def _icc(space=b"RGB "):
    """A minimal ICC profile header: only its colour space matters here."""
    profile = bytearray(128)
    profile[:4] = struct.pack(">I", 128)
    profile[16:20] = space
    profile[36:40] = b"acsp"
    return bytes(profile)


@pytest.mark.parametrize(
    "suffix, dtype", [(".png", np.uint8), (".png", np.uint16), (".jpg", np.uint8),
                      (".tif", np.uint8), (".tif", np.uint16), (".webp", np.uint8)]
)  # fmt: skip
def test_icc_profile_travels_to_the_output(tmp_path, suffix, dtype):
    from PIL import Image

    profile = _icc()
    path = tmp_path / ("out" + suffix)
    write_image(path, np.zeros((4, 4, 3), dtype), icc_profile=profile)
    with Image.open(path) as im:
        assert im.info.get("icc_profile") == profile
    assert load_image(path).icc_profile == profile


def test_icc_profile_of_another_colour_space_is_not_attached(tmp_path):
    from PIL import Image

    path = tmp_path / "grey.png"
    write_image(path, np.zeros((4, 4), np.uint8), icc_profile=_icc(b"RGB "))
    with Image.open(path) as im:
        assert "icc_profile" not in im.info


@pytest.mark.parametrize("channels", [3, 4])
def test_sixteen_bit_tiff_stays_sixteen_bit(tmp_path, channels):
    rng = np.random.default_rng(channels)
    a = rng.integers(0, 65535, (33, 21, channels), endpoint=True).astype(np.uint16)
    path = tmp_path / "deep.tif"
    write_image(path, a)
    b = read_image(path)
    assert b.dtype == np.uint16
    np.testing.assert_array_equal(a, b)
    assert probe_image(path).bytes_per_sample == 2


def _tiff16_with_predictor(a):
    """A 16-bit RGB TIFF with the horizontal predictor (as Photoshop writes ZIP TIFFs)."""
    diff = a.copy()
    diff[:, 1:] = a[:, 1:] - a[:, :-1]  # modulo 2**16
    data = bytearray(_tiff16.encode(diff))
    (ifd,) = struct.unpack_from("<I", data, 4)
    (n,) = struct.unpack_from("<H", data, ifd)
    entries = [data[ifd + 2 + 12 * k : ifd + 14 + 12 * k] for k in range(n)]
    entries.append(struct.pack("<HHIHH", 317, 3, 1, 2, 0))  # Predictor: horizontal
    entries.sort(key=lambda e: struct.unpack_from("<H", e)[0])
    tail = data[ifd + 2 + 12 * n :]
    # The IFD grows by 12 bytes: move the values after it and fix their offsets.
    for k, e in enumerate(entries):
        tag, kind, count = struct.unpack_from("<HHI", e)
        size = {3: 2, 4: 4, 7: 1}[kind] * count
        if size > 4:
            (at,) = struct.unpack_from("<I", e, 8)
            entries[k] = e[:8] + struct.pack("<I", at + 12)
    return bytes(data[: ifd + 2 - 2]) + struct.pack("<H", n + 1) + b"".join(entries) + tail


def test_sixteen_bit_tiff_with_the_predictor(tmp_path):
    rng = np.random.default_rng(5)
    a = rng.integers(0, 65535, (9, 13, 3), endpoint=True).astype(np.uint16)
    path = tmp_path / "zip.tif"
    path.write_bytes(_tiff16_with_predictor(a))
    np.testing.assert_array_equal(read_image(path), a)


# --- the command line: checks before work, exit codes, what was written -------------------

FAST = ["--cell-size", "8", "--global-iterations", "3", "--local-sweeps", "2", "-q"]


@pytest.fixture
def photo(tmp_path, shapes):
    path = tmp_path / "in.png"
    write_image(path, (shapes * 255).astype(np.uint8))
    return path


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if the optimisation starts: the case must be refused before it."""

    def refuse(*a, **k):
        raise AssertionError("the work started")

    monkeypatch.setattr("vitrail._mosaic.optimize", refuse)
    monkeypatch.setattr("vitrail._mosaic.refine", refuse)


def err_line(capsys):
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "0", "-3"])
def test_max_megapixels_that_is_no_limit(photo, tmp_path, value, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["mosaic", str(photo), "-o", str(tmp_path / "o.png"), "--max-megapixels", value])
    assert stop.value.code == 2
    assert "--max-megapixels: " in capsys.readouterr().err


@pytest.mark.parametrize(
    "name, message",
    [
        ("out.xyz", "unknown image type .xyz"),
        ("missing/out.png", "the folder {tmp}/missing does not exist; create it first"),
        ("in.png/out.png", "{tmp}/in.png is a file, not a folder"),
        ("locked/out.png", "cannot write in the folder {tmp}/locked"),
        ("out.bmp", "out.bmp: .bmp cannot hold 8-bit grey+alpha images"),
        ("folder", "{tmp}/folder is a folder; give a file name"),
    ],
)
def test_outputs_are_checked_before_any_work(tmp_path, photo, no_work, name, message, capsys):
    (tmp_path / "folder").mkdir()
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    if os.access(locked, os.W_OK):
        locked.chmod(0o700)
        if name.startswith("locked"):
            pytest.skip("running as root: permissions do not stop writes")
    src = photo
    if name.endswith(".bmp"):
        src = tmp_path / "ga.png"
        write_image(src, np.zeros((16, 16, 2), np.uint8))
    try:
        assert main(["mosaic", str(src), "-o", str(tmp_path / name), *FAST]) == 2
    finally:
        locked.chmod(0o700)
    line = err_line(capsys)
    assert message.format(tmp=tmp_path) in line
    assert ".part" not in line and ".probe" not in line
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["folder", "locked", "in.png"] + (["ga.png"] if name.endswith(".bmp") else [])
    )


@pytest.mark.parametrize("flag", ["--svg", "--pattern", "--save-sites"])
def test_an_extra_output_that_cannot_be_written(tmp_path, photo, monkeypatch, flag, capsys):
    """The main image is written; the message says so, and which extra was not."""
    out = tmp_path / "out.png"
    extra = tmp_path / ("extra.svg" if flag != "--save-sites" else "extra.json")
    from vitrail import _pattern

    real = _pattern.write_atomic

    def full_disk(path, data):
        if os.fspath(path) == str(extra):
            raise OSError(28, "No space left on device", str(path))
        return real(path, data)

    for module in ("vitrail._pattern", "vitrail._svg", "vitrail.cli._io"):
        monkeypatch.setattr(f"{module}.write_atomic", full_disk)
    others = {"--svg": tmp_path / "m.svg"} if flag != "--svg" else {}
    argv = ["mosaic", str(photo), "-o", str(out), flag, str(extra), *FAST]
    for option, path in others.items():
        argv += [option, str(path)]
    assert main(argv) == 1
    line = err_line(capsys)
    assert f"could not write {flag} {extra} (No space left on device)" in line
    assert f"wrote {out}" in line and f"not written: {extra}" in line
    assert out.exists() and not extra.exists()
    for path in others.values():
        assert path.exists() and str(path) in line.split("not written")[0]
    assert not [p for p in tmp_path.iterdir() if ".part" in p.name]


def test_sigterm_during_the_write_leaves_no_part_file(tmp_path, photo, monkeypatch, capsys):
    out = tmp_path / "out.png"
    real = os.replace

    def terminated(src, dst):
        os.kill(os.getpid(), signal.SIGTERM)  # the handler raises at the next bytecode
        return real(src, dst)

    monkeypatch.setattr("os.replace", terminated)
    assert main(["mosaic", str(photo), "-o", str(out), *FAST]) == 130
    assert "vitrail: terminated; nothing was written" in err_line(capsys)
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if ".part" in p.name]
    assert signal.getsignal(signal.SIGTERM) is not None  # restored after the run


def test_sigint_just_after_the_rename_is_reported_truthfully(tmp_path, photo, monkeypatch, capsys):
    out = tmp_path / "out.png"
    out.write_bytes(b"previous result")
    real = os.replace

    def interrupted(src, dst):
        real(src, dst)
        raise KeyboardInterrupt  # Ctrl-C between the rename and the next line

    monkeypatch.setattr("os.replace", interrupted)
    assert main(["mosaic", str(photo), "-o", str(out), *FAST]) == 130
    line = err_line(capsys)
    assert f"interrupted; wrote {out}" in line and "nothing was written" not in line
    assert out.read_bytes() != b"previous result"


def test_density_with_sites_is_refused(tmp_path, photo, no_work, capsys):
    sites = tmp_path / "sites.json"
    Pattern((64, 64), [0], [[3, 3]], [[0.5, 0.5, 0.5]], None, Params()).save(sites)
    argv = ["mosaic", str(photo), "-o", str(tmp_path / "o.png"), "--sites", str(sites)]
    assert main([*argv, "--density", str(photo), *FAST]) == 2
    assert "--density does nothing with --sites" in err_line(capsys)


def test_density_of_the_wrong_size_is_refused_even_at_strength_1(tmp_path, photo, no_work, capsys):
    density = tmp_path / "density.png"
    write_image(density, np.zeros((20, 30), np.uint8))
    argv = ["mosaic", str(photo), "-o", str(tmp_path / "o.png"), "--density", str(density)]
    assert main([*argv, "--density-strength", "1", *FAST]) == 2
    assert f"the density map {density} is 30x20 but {photo} is 64x64" in err_line(capsys)


@pytest.mark.parametrize("n", [1, 3, 4])
def test_tiny_image_with_border_lead(tmp_path, no_work, n, capsys):
    src = tmp_path / "icon.png"
    write_image(src, np.full((n, n, 3), 200, np.uint8))
    assert main(["mosaic", str(src), "-o", str(tmp_path / "o.png"), *FAST]) == 2
    assert f"the image is {n}x{n} pixels, and the border lead" in err_line(capsys)
    with pytest.raises(ImageError, match="--no-border-lead"):
        vitrail.stained_glass(np.full((n, n, 3), 200, np.uint8))


def test_tiny_image_without_border_lead_is_drawn(tmp_path):
    out = vitrail.stained_glass(np.full((3, 3, 3), 200, np.uint8), border_lead=False)
    assert out.shape == (3, 3, 3) and (out > 100).any()


@pytest.mark.parametrize(
    "option, value, names",
    [("--output-scale", "16", "lower --output-scale"), ("--cell-size", "2", "raise --cell-size")],
)
def test_a_job_that_cannot_fit_is_refused_naming_the_option(
    tmp_path, photo, no_work, option, value, names, capsys
):
    argv = ["mosaic", str(photo), "-o", str(tmp_path / "o.png"), "--max-memory", "0.004"]
    assert main([*argv, *FAST, option, value]) == 2
    line = err_line(capsys)
    assert "this job needs about" in line and "allowed (--max-memory)" in line
    assert names in line and "nothing was written" in line


def test_the_estimate_grows_with_what_costs_memory():
    from vitrail.cli._budget import estimate

    base = estimate(2000, 2000, Params())
    assert estimate(2000, 2000, Params(output_scale=16)).bytes > 40e9  # the 53 GB
    assert estimate(2000, 2000, Params(cell_size=2)).cells > 1_000_000
    assert estimate(15000, 15000, Params()).bytes > 20e9  # the 656 KB PNG's 33 GB
    assert base.bytes < 1e9


def test_a_long_job_gets_a_note_beforehand(tmp_path, photo, monkeypatch, capsys):
    monkeypatch.setattr("vitrail.cli._budget._SECONDS_PER_CELL", 10.0)  # as if cells were slow

    def stop(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr("vitrail._mosaic.optimize", stop)
    argv = ["mosaic", str(photo), "-o", str(tmp_path / "o.png"), "--cell-size", "8"]
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert "vitrail: note: " in err and "is a long job" in err and "--cell-size" in err
    assert err.index("note") < err.index("interrupted")


def test_the_icc_profile_and_orientation_reach_the_mosaic(tmp_path, capsys):
    from PIL import Image

    src = tmp_path / "phone.jpg"
    a = np.zeros((40, 24, 3), np.uint8)
    a[:, :12] = 255  # left half white
    exif = Image.Exif()
    exif[0x0112] = 6  # "rotate 90 clockwise to view"
    Image.fromarray(a).save(src, exif=exif, icc_profile=_icc(), quality=95)
    out = tmp_path / "out.png"
    assert main(["mosaic", str(src), "-o", str(out), *FAST]) == 0
    with Image.open(out) as im:
        assert im.size == (40, 24)  # upright: landscape, as the phone showed it
        assert im.info.get("icc_profile") == _icc()
        top, bottom = np.asarray(im)[4:8, 16:24].mean(), np.asarray(im)[16:20, 16:24].mean()
    assert top > 128 > bottom  # the white half is on top once turned


# --- animations ------------------------------------------------------------------------------

H, W = 32, 48


@pytest.fixture
def frames(tmp_path, shapes):
    folder = tmp_path / "in"
    folder.mkdir()
    scene = (shapes * 250).astype(np.uint8)
    for i in range(1, 10):
        frame = np.roll(scene, 2 * i, axis=1)[:H, :W].copy()
        write_image(folder / f"f{i}.png", frame)
    return folder


ANIM = ["--cell-size", "8", "--global-iterations", "3", "--local-sweeps", "2", "-q"]


def test_frames_past_the_end_are_refused(tmp_path, frames, capsys):
    out = f"{tmp_path}/o/"
    assert main(["animate", str(frames), "-o", out, "--frames", "1-100", *ANIM]) == 2
    assert "--frames 1-100: the input has 9 frames (1-9); use 1-9 or 1-" in err_line(capsys)


def test_mixed_bit_depths_are_refused_before_work(tmp_path, frames, capsys):
    write_image(frames / "f5.png", np.zeros((H, W, 3), np.uint16))
    out = tmp_path / "o"
    assert main(["animate", str(frames), "-o", f"{out}/", *ANIM]) == 2
    line = err_line(capsys)
    assert "f5.png is 16-bit but" in line and "f1.png is 8-bit" in line
    assert not list(out.glob("*.png"))  # refused before the first frame, not at frame 5


def test_workers_are_capped_by_the_cores(tmp_path, frames, capsys):
    from vitrail.cli.animate import default_workers

    many = default_workers() + 5
    out = tmp_path / "o"
    argv = ["animate", str(frames), "-o", f"{out}/", "--workers", str(many), "--key-every", "4"]
    assert main([*argv, *ANIM[:-1]]) == 0
    err = capsys.readouterr().err
    assert f"vitrail: note: --workers {many}: using {default_workers()}" in err
    assert "core" in err
    assert len(list(out.glob("*.png"))) == 9


def test_a_dead_worker_is_one_line_and_keeps_the_finished_frames(
    tmp_path, frames, monkeypatch, capsys
):
    import dying_worker

    from vitrail import _animate

    marked = read_image(frames / "f7.png")
    marked.reshape(-1)[0] = dying_worker.MARK
    write_image(frames / "f7.png", marked)
    monkeypatch.setattr(_animate, "_optimize_task", dying_worker.optimize_or_die)
    out = tmp_path / "o"
    argv = ["animate", str(frames), "-o", f"{out}/", "--key-every", "2", "--workers", "2", *ANIM]
    assert main(argv) == 1
    line = err_line(capsys)
    assert line.startswith("vitrail: error: a worker process died (killed, or out of memory")
    kept = sorted(int(p.stem.split("_")[1]) for p in out.glob("frame_*.png"))
    assert kept == list(range(1, len(kept) + 1))  # the finished frames, in one run
    for p in out.glob("frame_*.png"):
        assert read_image(p).shape == (H, W, 3)  # whole files, none half-written
    assert not [p for p in out.iterdir() if ".part" in p.name]
    if not kept:  # the worker died before any frame was finished
        assert line.endswith("nothing was written; the same command starts again")
        return
    assert f"frames 1-{kept[-1]} are complete in {out}" in line
    resume = line.split("to go on from there: ")[-1]
    assert resume.startswith("vitrail animate ") and "--frames" in resume
    monkeypatch.setattr(_animate, "_optimize_task", _animate.optimize_key_frame)
    assert main(shlex.split(resume)[1:]) == 0
    assert sorted(int(p.stem.split("_")[1]) for p in out.glob("frame_*.png")) == list(range(1, 10))


def test_an_interrupted_sequence_gives_the_command_that_goes_on(
    tmp_path, frames, monkeypatch, capsys
):
    from vitrail import _animate

    whole = tmp_path / "whole"
    argv = ["animate", str(frames), "--key-every", "2", "--workers", "1", *ANIM]
    assert main([*argv, "-o", f"{whole}/"]) == 0
    real = _animate.Animator.push

    def push(self, index, image):
        if index == 7:
            raise KeyboardInterrupt
        return real(self, index, image)

    monkeypatch.setattr(_animate.Animator, "push", push)
    out = tmp_path / "o"
    assert main([*argv, "-o", f"{out}/"]) == 130
    line = err_line(capsys)
    assert f"interrupted; frames 1-5 are complete in {out}; to go on from there: " in line
    resume = line.split("to go on from there: ")[-1]
    assert resume.endswith("--frames 5-")
    monkeypatch.setattr(_animate.Animator, "push", real)
    assert main(shlex.split(resume)[1:]) == 0
    got = {p.name: read_image(p) for p in out.glob("*.png")}
    want = {p.name: read_image(p) for p in whole.glob("*.png")}
    assert sorted(got) == sorted(want) and len(got) == 9
    for name in want:
        np.testing.assert_array_equal(got[name], want[name])


def _descendants(pid):
    """Pids of every process below ``pid`` (Linux /proc)."""
    children = {}
    for stat in glob.glob("/proc/[0-9]*/stat"):
        try:
            fields = open(stat).read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.split("/")[2]))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _wait_for(condition, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.1)
    return condition()


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="reads Linux's /proc")
def test_kill_9_of_animate_leaves_no_process_and_no_part_file(tmp_path, frames):
    out = tmp_path / "glass.gif"
    cmd = [sys.executable, "-m", "vitrail.cli", "animate", str(frames), "-o", str(out),
           "--workers", "2", "--key-every", "2", "--cell-size", "3", "-q"]  # fmt: skip
    run = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        parts = lambda: [p for p in tmp_path.iterdir() if ".part" in p.name]  # noqa: E731
        # Wait for the workers (forkserver, resource tracker, 2 workers, the janitor).
        assert _wait_for(lambda: parts() and len(_descendants(run.pid)) >= 4, 60)
        below = _descendants(run.pid)
        run.kill()
        run.wait()
        assert _wait_for(lambda: not any(_alive(p) for p in below), 30), [
            open(f"/proc/{p}/cmdline").read() for p in below if _alive(p)
        ]
        assert _wait_for(lambda: not parts(), 10), parts()
        assert not out.exists()
    finally:
        if run.poll() is None:
            run.kill()


def test_python_m_vitrail_cli_gives_one_line_too(tmp_path, frames):
    """Run as ``python -m vitrail.cli``, an animate error was a traceback (two CliErrors)."""
    cmd = [sys.executable, "-m", "vitrail.cli", "animate", str(frames), "-o", f"{tmp_path}/o/",
           "--frames", "1-100", "-q"]  # fmt: skip
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert "Traceback" not in run.stderr and "the input has 9 frames" in run.stderr


def test_workers_are_capped_by_the_memory(tmp_path, frames, capsys):
    out = tmp_path / "o"
    argv = ["animate", str(frames), "-o", f"{out}/", "--workers", "2", "--key-every", "4"]
    assert main([*argv, "--max-memory", "0.3", *ANIM[:-1]]) == 0  # room for one worker
    err = capsys.readouterr().err
    assert "vitrail: note: --workers 2: using 1 (" in err and "memory for 1" in err
    assert len(list(out.glob("*.png"))) == 9
