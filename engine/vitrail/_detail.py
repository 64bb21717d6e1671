"""Automatic detail density (beyond the paper): cells placed where the picture needs them.

The paper lets the user paint where cells should be denser (section 4.1).  Most of the
error left after optimisation sits where the picture has detail, so vitrail can make that
map itself: the Sobel derivatives of each colour channel (values in [0, 1]), combined as
the root of the sum of their squares over channels and directions, blurred with a
Gaussian of sigma = half the mean cell spacing sqrt(H W / N), divided by its 99th
percentile and clipped to [0, 1].  Bright means detailed, so smaller cells.  (On big
photos the blur runs on averaged blocks a quarter of sigma wide: the same smooth map.)
"""

from __future__ import annotations

import math

import numpy as np

from . import _kernels

__all__ = ["detail_density"]


def detail_density(color: np.ndarray, cells: int) -> np.ndarray:
    """``(H, W)`` float32 detail map in [0, 1] of the float32 ``(H, W, C)`` image ``color``,
    for a mosaic of about ``cells`` cells."""
    from scipy import ndimage  # only a mosaic with detail > 0 pays its import

    h, w, channels = color.shape
    magnitude = np.zeros((h, w), np.float32)
    if _kernels.AVAILABLE:  # one parallel pass, scipy's numbers
        _kernels.sobel_magnitude(np.ascontiguousarray(color, np.float32), magnitude)
    else:
        for c in range(channels):
            plane = np.ascontiguousarray(color[:, :, c], np.float32)
            for axis in (0, 1):
                d = ndimage.sobel(plane, axis=axis, mode="nearest")
                magnitude += d * d
        np.sqrt(magnitude, out=magnitude)
    spacing = math.sqrt(h * w / max(cells, 1))
    sigma = 0.5 * spacing
    # The blur is wide (half a cell), so it runs on blocks of `step` pixels averaged, a
    # quarter of sigma wide: the same smooth map, many times cheaper on big photos.
    step = max(1, int(sigma // 4))
    if step > 1:
        hh, ww = -(-h // step) * step, -(-w // step) * step
        padded = np.pad(magnitude, ((0, hh - h), (0, ww - w)), mode="edge")
        small = padded.reshape(hh // step, step, ww // step, step).mean(axis=(1, 3))
        small = ndimage.gaussian_filter(small, sigma=sigma / step, mode="nearest")
        blurred = ndimage.zoom(small, step, order=1, mode="nearest", grid_mode=True)[:h, :w]
    else:
        blurred = ndimage.gaussian_filter(magnitude, sigma=sigma, mode="nearest")
    top = float(np.percentile(blurred, 99.0))
    if not top > 0.0:  # a flat picture has no detail anywhere
        return np.zeros((h, w), np.float32)
    return np.clip(blurred / top, 0.0, 1.0).astype(np.float32)
