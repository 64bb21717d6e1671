"""Shared test images: tiny synthetic pictures whose right answer is known."""

import numpy as np
import pytest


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


@pytest.fixture
def shapes() -> np.ndarray:
    return flat_shapes()


@pytest.fixture
def quadrants() -> np.ndarray:
    img = np.zeros((40, 40, 3), np.float32)
    img[:20, 20:] = (1, 0, 0)
    img[20:, :20] = (0, 1, 0)
    img[20:, 20:] = (0, 0, 1)
    return img
