import os

import numpy as np
import pytest
from PIL import Image

from vitrail import Pattern
from vitrail.cli import main
from vitrail.cli._io import read_image, write_image

FAST = ["--cell-size", "8", "--global-iterations", "3", "--local-sweeps", "2", "-q"]


@pytest.fixture
def photo(tmp_path, shapes):
    path = tmp_path / "in.png"
    Image.fromarray((shapes * 255).astype(np.uint8)).save(path)
    return path


def test_mosaic_writes_output(tmp_path, photo):
    out = tmp_path / "out.png"
    assert main(["mosaic", str(photo), "-o", str(out), *FAST]) == 0
    img = np.asarray(Image.open(out))
    assert img.shape == (64, 64, 3)
    assert not list(tmp_path.glob("*.part"))


def test_sites_round_trip_through_the_cli(tmp_path, photo):
    sites = tmp_path / "sites.json"
    out1 = tmp_path / "a.png"
    assert main(["mosaic", str(photo), "-o", str(out1), "--save-sites", str(sites), *FAST]) == 0
    layout = Pattern.load(sites)
    edited = layout.deleted(int(layout.ids[0]))
    edited.save(sites)
    out2 = tmp_path / "b.png"
    assert main(["mosaic", str(photo), "-o", str(out2), "--sites", str(sites), "-q"]) == 0
    assert out2.exists()


def test_refuses_to_overwrite_the_input(photo, capsys):
    before = photo.read_bytes()
    assert main(["mosaic", str(photo), "-o", str(photo), *FAST]) == 2
    assert "refusing to overwrite the input file" in capsys.readouterr().err
    assert photo.read_bytes() == before


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "no such file"),
        (b"this is not an image", "not an image file"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x10", "corrupt or truncated"),
    ],
)
def test_bad_input_files(tmp_path, content, message, capsys):
    src = tmp_path / "bad.png"
    if content is not None:
        src.write_bytes(content)
    out = tmp_path / "out.png"
    assert main(["mosaic", str(src), "-o", str(out), *FAST]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_truncated_png(tmp_path, photo, capsys):
    cut = tmp_path / "cut.png"
    cut.write_bytes(photo.read_bytes()[:200])
    assert main(["mosaic", str(cut), "-o", str(tmp_path / "o.png"), *FAST]) == 2
    assert "corrupt or truncated" in capsys.readouterr().err


def test_decompression_bomb_is_refused(tmp_path, photo, capsys):
    out = tmp_path / "out.png"
    code = main(["mosaic", str(photo), "-o", str(out), "--max-megapixels", "0.001", *FAST])
    assert code == 2
    assert "more than the limit" in capsys.readouterr().err
    assert not out.exists()


def test_bad_parameter_is_named(tmp_path, photo, capsys):
    out = tmp_path / "out.png"
    assert main(["mosaic", str(photo), "-o", str(out), "--cell-size", "0.1", "-q"]) == 2
    err = capsys.readouterr().err
    assert "cell_size: 0.1 is outside the allowed range 2 to 2000 px" in err


def test_unknown_output_type(tmp_path, photo, capsys):
    assert main(["mosaic", str(photo), "-o", str(tmp_path / "out.xyz"), *FAST]) == 2
    assert "unknown image type .xyz" in capsys.readouterr().err


def test_interrupt_leaves_no_partial_output(tmp_path, photo, monkeypatch, capsys):
    out = tmp_path / "out.png"
    out.write_bytes(b"previous result")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("vitrail._mosaic.optimize", interrupted)
    assert main(["mosaic", str(photo), "-o", str(out), *FAST]) == 130
    assert "interrupted; nothing was written" in capsys.readouterr().err
    assert out.read_bytes() == b"previous result"
    assert not list(tmp_path.glob("*.part"))


def test_atomic_write_keeps_old_file_when_encoding_fails(tmp_path, monkeypatch):
    out = tmp_path / "keep.png"
    out.write_bytes(b"old")

    def broken(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr("os.replace", broken)
    with pytest.raises(OSError, match="disk full"):
        write_image(out, np.zeros((4, 4, 3), np.uint8))
    assert out.read_bytes() == b"old"
    assert not list(tmp_path.glob("*.part"))


@pytest.mark.parametrize("channels", [1, 2, 3, 4])
def test_sixteen_bit_png_round_trip(tmp_path, channels):
    rng = np.random.default_rng(0)
    shape = (9, 7) if channels == 1 else (9, 7, channels)
    a = rng.integers(0, 65535, shape, endpoint=True).astype(np.uint16)
    path = tmp_path / "deep.png"
    write_image(path, a)
    b = read_image(path)
    assert b.dtype == np.uint16
    np.testing.assert_array_equal(a, b)


def test_sixteen_bit_mosaic_keeps_bit_depth(tmp_path, shapes):
    src = tmp_path / "deep.png"
    write_image(src, (shapes * 65535).astype(np.uint16))
    out = tmp_path / "deep-out.png"
    assert main(["mosaic", str(src), "-o", str(out), *FAST]) == 0
    assert read_image(out).dtype == np.uint16


def test_demo(tmp_path, capsys):
    out = tmp_path / "demo.png"
    assert main(["demo", "-o", str(out), "--cell-size", "30"]) == 0
    assert "bundled sample photo" in capsys.readouterr().out
    assert Image.open(out).size == (451, 300)


def test_quiet_demo_prints_nothing(tmp_path, capsys):
    out = tmp_path / "demo.png"
    assert main(["demo", "-o", str(out), "--cell-size", "30", "-q"]) == 0
    assert capsys.readouterr() == ("", "")
    assert out.exists()


def test_outputs_get_ordinary_permissions(tmp_path, photo):
    out = tmp_path / "out.png"
    umask = os.umask(0o022)
    try:
        assert main(["mosaic", str(photo), "-o", str(out), *FAST]) == 0
    finally:
        os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o644


def test_out_of_memory_is_a_clear_error(tmp_path, photo, monkeypatch, capsys):
    def too_big(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr("vitrail._mosaic.optimize", too_big)
    out = tmp_path / "out.png"
    assert main(["mosaic", str(photo), "-o", str(out), *FAST]) == 1
    assert "not enough memory for this image" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("flag", ["-o", "--svg"])
def test_refuses_to_overwrite_the_density_map(photo, tmp_path, flag, capsys):
    """An output named like the density map would destroy it (issue 16, item 1)."""
    density = tmp_path / "density.png"
    density.write_bytes(photo.read_bytes())
    before = density.read_bytes()
    outputs = {"-o": str(tmp_path / "out.png"), flag: str(density)}
    argv = ["mosaic", str(photo), "--density", str(density), *FAST]
    for option, value in outputs.items():
        argv += [option, value]
    assert main(argv) == 2
    assert f"refusing to overwrite the input file {density}" in capsys.readouterr().err
    assert density.read_bytes() == before
    assert not (tmp_path / "out.png").exists()


@pytest.mark.parametrize(("flag", "name"), [("--save-sites", "--save-sites"), ("--svg", "--svg")])
def test_two_outputs_with_one_name_are_refused_before_any_work(photo, tmp_path, flag, name, capsys):
    out = tmp_path / "out.png"
    assert main(["mosaic", str(photo), "-o", str(out), flag, str(out), *FAST]) == 2
    err = capsys.readouterr().err
    assert f"-o and {name} both name {out}" in err and "give each its own name" in err
    assert not out.exists()


def test_png_compression_changes_the_file_not_the_pixels(tmp_path, photo, capsys):
    # A picture with smooth shading, where zlib's effort shows in the size.
    y, x = np.mgrid[0:96, 0:128]
    noise = np.random.default_rng(3).integers(0, 3, (96, 128, 3))
    shaded = np.stack([x * 2, y * 2, (x + y)], axis=2) + noise
    src = tmp_path / "shaded.png"
    write_image(src, shaded.astype(np.uint8))
    sizes = {}
    pixels = {}
    for level in ("fast", "small"):
        out = tmp_path / f"{level}.png"
        args = ["mosaic", str(src), "-o", str(out), "--png-compression", level, *FAST]
        assert main(args) == 0
        sizes[level] = out.stat().st_size
        pixels[level] = np.asarray(Image.open(out))
    np.testing.assert_array_equal(pixels["fast"], pixels["small"])
    assert sizes["small"] < sizes["fast"]
    with pytest.raises(SystemExit) as stop:
        main(["mosaic", str(src), "-o", str(tmp_path / "x.png"), "--png-compression", "9"])
    assert stop.value.code == 2
    assert "--png-compression: invalid choice" in capsys.readouterr().err
    with pytest.raises(ValueError, match="png_compression 'best'"):
        write_image(tmp_path / "y.png", shaded.astype(np.uint8), png_compression="best")
    assert not (tmp_path / "y.png").exists()
