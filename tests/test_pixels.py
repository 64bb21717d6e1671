import numpy as np
import pytest

import vitrail
from vitrail._pixels import from_working, to_working

LAYOUTS = [(), (1,), (2,), (3,), (4,)]
DTYPES = [np.uint8, np.uint16, np.float32, np.float64]


def make(dtype, extra, rng):
    shape = (12, 10) + extra
    if np.issubdtype(dtype, np.integer):
        return rng.integers(0, np.iinfo(dtype).max, shape, endpoint=True).astype(dtype)
    return rng.random(shape).astype(dtype)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("extra", LAYOUTS)
def test_working_round_trip_is_lossless(dtype, extra):
    img = make(dtype, extra, np.random.default_rng(1))
    before = img.copy()
    color, alpha, layout = to_working(img)
    assert color.dtype == np.float32 and color.shape[2] in (1, 3)
    assert (alpha is not None) == (extra in ((2,), (4,)))
    out = from_working(color, alpha, layout)
    assert out.dtype == img.dtype and out.shape == img.shape
    np.testing.assert_array_equal(img, before)  # caller's array untouched
    if np.issubdtype(dtype, np.integer):
        np.testing.assert_array_equal(out, img)
    else:
        np.testing.assert_allclose(out, img, atol=1e-6)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("extra", LAYOUTS)
def test_stained_glass_returns_callers_dtype_and_layout(dtype, extra):
    img = make(dtype, extra, np.random.default_rng(2))
    before = img.copy()
    out = vitrail.stained_glass(img, cell_size=5, local_sweeps=2, global_iterations=2)
    assert out.dtype == img.dtype and out.shape == img.shape
    np.testing.assert_array_equal(img, before)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_and_inf_are_refused(bad):
    img = np.zeros((8, 8, 3), np.float32)
    img[2, 3, 1] = bad
    with pytest.raises(vitrail.ImageError, match="NaN or infinite"):
        vitrail.optimize(img)


@pytest.mark.parametrize(
    "img, message",
    [
        (np.zeros((4, 4, 5), np.uint8), r"shape \(4, 4, 5\)"),
        (np.zeros((4, 4), np.int32), "dtype int32 is not supported"),
        (np.zeros((0, 4, 3), np.uint8), "empty"),
        ([[0, 1]], "must be a numpy array"),
    ],
)
def test_bad_images_get_clear_errors(img, message):
    with pytest.raises(vitrail.ImageError, match=message):
        vitrail.optimize(img)


def test_transparent_pixels_do_not_pull_cell_colours():
    # Left half opaque grey, right half fully transparent bright red: with alpha, every
    # cell colour comes from opaque pixels only.
    img = np.zeros((32, 32, 4), np.float32)
    img[:, :, :3] = 0.5
    img[:, :, 3] = 1.0
    img[:, 16:, :3] = (1.0, 0.0, 0.0)
    img[:, 16:, 3] = 0.0
    pattern = vitrail.optimize(img, cell_size=6)
    opaque_cells = pattern.alpha > 0
    assert opaque_cells.any()
    np.testing.assert_allclose(pattern.colors[opaque_cells], 0.5, atol=1e-6)
    out = vitrail.render(pattern, lead_width=0, lead_contrast=0, glass_variation=0, like=img)
    assert out.shape == img.shape
    # Output alpha is each cell's mean opacity: the transparent side stays transparent.
    assert out[:, 28:, 3].max() == 0.0
    assert out[:, :4, 3].min() == 1.0
