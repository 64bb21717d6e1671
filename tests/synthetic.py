"""Synthetic test images whose right answer is known (shared by tests and bench)."""

import numpy as np


def flat_shapes(h: int = 64, w: int = 64) -> np.ndarray:
    """Flat-colour shapes with sharp edges: a disc, a bar and a triangle on a background."""
    img = np.zeros((h, w, 3), np.float32)
    img[:] = (0.1, 0.2, 0.6)
    yy, xx = np.mgrid[0:h, 0:w]
    img[(yy - h * 0.35) ** 2 + (xx - w * 0.3) ** 2 < (h * 0.2) ** 2] = (0.9, 0.8, 0.1)
    img[int(h * 0.6) : int(h * 0.75), int(w * 0.1) : int(w * 0.9)] = (0.8, 0.1, 0.1)
    img[(yy > h * 0.1) & (xx > w * 0.6) & (yy < h * 0.5) & (xx - w * 0.6 < (yy - h * 0.1))] = (
        0.1,
        0.7,
        0.2,
    )
    return img
