"""The add-on's pixel conversions without Blender (they are plain numpy): row order,
colour space, premultiplied alpha and channel layout.  Runs in every venv; the same
conversions are checked end to end in real Blender by test_blender.py."""

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

PIXELS = Path(__file__).resolve().parents[2] / "blender_addon" / "pixels.py"
_spec = importlib.util.spec_from_file_location("vitrail_blender_pixels", PIXELS)
pixels = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pixels)


class FakePixels:
    """``image.pixels``: flat float32 with foreach_get/foreach_set, as Blender has it."""

    def __init__(self, values: np.ndarray) -> None:
        self.values = np.asarray(values, np.float32).reshape(-1)

    def __len__(self) -> int:
        return len(self.values)

    def foreach_get(self, buffer) -> None:
        buffer[:] = self.values

    def foreach_set(self, buffer) -> None:
        self.values = np.array(buffer, np.float32)


def fake_image(bottom_up: np.ndarray, *, is_float: bool, is_data: bool = False):
    height, width, channels = bottom_up.shape
    return SimpleNamespace(
        name="fake",
        filepath="",
        type="IMAGE",
        size=(width, height),
        channels=channels,
        is_float=is_float,
        colorspace_settings=SimpleNamespace(is_data=is_data),
        pixels=FakePixels(bottom_up),
        update=lambda: None,
    )


def test_srgb_round_trip_and_known_values():
    x = np.linspace(0, 1, 1001, dtype=np.float32)
    assert np.allclose(pixels.linear_from_srgb(pixels.srgb_from_linear(x)), x, atol=1e-6)
    # Mid-grey: sRGB 0.5 is 0.214 in linear light (IEC 61966-2-1).
    assert pixels.linear_from_srgb(np.float32(0.5)) == pytest.approx(0.21404, abs=1e-5)
    assert pixels.srgb_from_linear(np.float32(-0.1)) == 0.0


def test_byte_image_reads_top_row_first_as_the_file_bytes():
    top_down = np.zeros((2, 3, 4), np.float32)
    top_down[0, :, :3] = 200 / 255  # the top row is bright
    top_down[..., 3] = 1.0
    image = fake_image(top_down[::-1], is_float=False)
    array, encoding = pixels.read(image)
    assert array.dtype == np.uint8 and array.shape == (2, 3, 3)  # opaque: alpha left out
    assert (array[0] == 200).all() and (array[1] == 0).all()
    assert encoding == pixels.Encoding(is_float=False, is_data=False)


def test_float_image_is_unpremultiplied_and_encoded_then_back():
    linear = np.array([[[0.2140, 0.2140, 0.2140, 0.5]]], np.float32)
    premultiplied = linear.copy()
    premultiplied[..., :3] *= 0.5
    image = fake_image(premultiplied, is_float=True)
    array, encoding = pixels.read(image)
    assert array[0, 0, :3] == pytest.approx([0.5, 0.5, 0.5], abs=1e-4)  # straight sRGB
    assert array[0, 0, 3] == pytest.approx(0.5)
    pixels.write(image, array, encoding)
    assert image.pixels.values == pytest.approx(premultiplied.reshape(-1), abs=1e-5)


def test_non_colour_data_is_left_as_it_is():
    values = np.array([[[0.25, 0.5, 0.75, 1.0]]], np.float32)
    array, encoding = pixels.read(fake_image(values, is_float=True, is_data=True))
    assert array[0, 0] == pytest.approx([0.25, 0.5, 0.75])
    flat = pixels.to_blender(array, encoding, 4)
    assert flat == pytest.approx(values.reshape(-1))


def test_to_blender_flips_rows_and_fills_the_target_channels():
    grey = np.array([[10], [20]], np.uint8).reshape(2, 1, 1)  # top 10, bottom 20
    flat = pixels.to_blender(grey, pixels.Encoding(False, False), 4).reshape(2, 1, 4)
    assert flat[0, 0] == pytest.approx([20 / 255] * 3 + [1.0])  # Blender's first row: bottom
    assert flat[1, 0] == pytest.approx([10 / 255] * 3 + [1.0])


def test_keep_alpha_keeps_an_opaque_alpha_channel():
    opaque = np.ones((1, 2, 4), np.float32)
    array, _ = pixels.read(fake_image(opaque, is_float=False), keep_alpha=True)
    assert array.shape == (1, 2, 4)


def test_an_image_without_pixels_says_so():
    image = fake_image(np.zeros((1, 1, 4), np.float32), is_float=False)
    image.pixels = FakePixels(np.zeros(0))
    with pytest.raises(pixels.ImagePixelsError, match="has no pixels to read"):
        pixels.read(image)
