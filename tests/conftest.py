"""Shared test images: tiny synthetic pictures whose right answer is known."""

import numpy as np
import pytest
from synthetic import flat_shapes


@pytest.fixture(params=["compiled", "numpy"])
def engine_path(request, monkeypatch):
    """Run a test on the compiled (numba) inner loops and again on the numpy ones."""
    # Imported here: the GIMP and Blender suites share this file and have no vitrail.
    from vitrail import _kernels

    if request.param == "compiled" and not _kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    monkeypatch.setattr(_kernels, "AVAILABLE", request.param == "compiled")
    return request.param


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
