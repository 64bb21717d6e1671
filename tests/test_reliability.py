"""Issue 16: nothing lost, nothing hanging, every failure one clear line.

Each test is a case that used to give a traceback, a hang, a lost file or a silent wrong
result; it checks the one clear outcome that replaces it.
"""

import json
import os
import struct
import zlib

import numpy as np
import pytest

import vitrail
from vitrail import ImageError, Params, Pattern, SiteError, _tiff16
from vitrail._io import load_image, probe_image, read_image, write_image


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
