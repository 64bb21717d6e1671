import numpy as np
import pytest

import vitrail
from vitrail._lattice import hex_lattice_sites


def test_hexagonal_lattice_spacing_without_jitter():
    xy = hex_lattice_sites((200, 200), interval=20)
    # Each site's nearest neighbour is one interval away (up to the pixel rounding).
    d = np.sqrt(((xy[:, None, :] - xy[None, :, :]) ** 2).sum(-1))
    d[np.arange(len(xy)), np.arange(len(xy))] = np.inf
    nearest = d.min(axis=1)
    assert np.all(np.abs(nearest - 20) <= 1.5)
    assert 90 <= len(xy) <= 130  # 200*200 / (sqrt(3)/2 * 20^2) = 115


@pytest.mark.parametrize("cells", [341, 1278])
def test_target_number_of_cells(cells):
    xy = hex_lattice_sites((256, 256), interval=0, cells=cells, jitter=0.3, seed=1)
    assert abs(len(xy) - cells) / cells < 0.05


def test_jitter_and_seed():
    a = hex_lattice_sites((100, 100), interval=10, jitter=0.5, seed=7)
    b = hex_lattice_sites((100, 100), interval=10, jitter=0.5, seed=7)
    c = hex_lattice_sites((100, 100), interval=10, jitter=0.5, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    plain = hex_lattice_sites((100, 100), interval=10)
    assert len(a) == len(plain)
    moved = np.sqrt(((a - plain) ** 2).sum(axis=1))
    assert moved.max() <= 0.5 * 10 / 2 + 1.5 and moved.mean() > 0.5


def test_density_map_makes_cells_smaller_where_bright():
    density = np.zeros((120, 240), np.float32)
    density[:, 120:] = 1.0
    xy = hex_lattice_sites(
        (120, 240), interval=16, density=density, density_strength=2.0, jitter=0.2
    )
    left = (xy[:, 0] < 120).sum()
    right = (xy[:, 0] >= 120).sum()
    # Half the spacing on the bright side: about four times the cells.
    assert 3.0 < right / left < 5.0
    # Same through the public API, and a uint8 grey image works as a map.
    pattern = vitrail.optimize(
        np.zeros((120, 240, 3), np.uint8),
        cell_size=16,
        global_iterations=0,
        local_sweeps=0,
        density=(density * 255).astype(np.uint8),
    )
    assert len(pattern) == len(xy) or abs(len(pattern) - len(xy)) < 0.1 * len(xy)


def test_density_map_size_must_match():
    with pytest.raises(vitrail.ImageError, match="density map is 10x10 but the image is 20x20"):
        vitrail.optimize(np.zeros((20, 20, 3)), density=np.zeros((10, 10)))


def test_sites_are_unique_pixels_with_stable_ids():
    xy = hex_lattice_sites((50, 50), interval=2.0, jitter=1.0, seed=3)
    assert len(np.unique(xy, axis=0)) == len(xy)
    pattern = vitrail.optimize(np.zeros((50, 50)), cell_size=5, local_sweeps=0)
    np.testing.assert_array_equal(pattern.ids, np.arange(len(pattern)))
