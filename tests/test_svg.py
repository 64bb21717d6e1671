"""SVG export: the mosaic and the cutting pattern."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

import vitrail
from vitrail._diagram import voronoi_diagram
from vitrail._lattice import hex_lattice_sites
from vitrail._svg import (
    cutting_pattern_svg,
    mosaic_svg,
    quantise_palette,
    save_cutting_pattern_svg,
    save_mosaic_svg,
)

NS = {"svg": "http://www.w3.org/2000/svg"}


def lattice_pattern(shape=(40, 56), channels=3, alpha=False, seed=0, **params):
    xy = hex_lattice_sites(shape, interval=7.0, jitter=0.6, seed=seed)
    rng = np.random.default_rng(seed)
    colors = rng.random((len(xy), channels)).astype(np.float32)
    a = rng.random(len(xy)).astype(np.float32) if alpha else None
    return vitrail.Pattern(
        shape, np.arange(len(xy)) * 3 + 1, xy, colors, a, vitrail.Params(**params)
    )


def group(root, name):
    (g,) = [g for g in root.iter("{http://www.w3.org/2000/svg}g") if g.get("id") == name]
    return g


@pytest.mark.parametrize("channels", [1, 3])
@pytest.mark.parametrize("alpha", [False, True])
def test_mosaic_svg_has_one_polygon_per_cell_and_lead_per_edge(channels, alpha):
    pattern = lattice_pattern(channels=channels, alpha=alpha)
    params = vitrail.Params(lead_width=1.5, lead_contrast=2.0, output_scale=2.0)
    root = ET.fromstring(mosaic_svg(pattern, params))
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    assert root.get("viewBox") == "0 0 56 40"
    assert float(root.get("width")) == 112 and float(root.get("height")) == 80
    polygons = group(root, "glass").findall("svg:polygon", NS)
    assert len(polygons) == len(pattern)
    assert [p.get("id") for p in polygons] == [f"cell-{i}" for i in pattern.ids]
    if alpha:
        assert all(p.get("fill-opacity") is not None for p in polygons)
    # Polygon areas tile the image.
    total = 0.0
    for p in polygons:
        pts = np.array([[float(v) for v in xy.split(",")] for xy in p.get("points").split()])
        x, y = pts[:, 0], pts[:, 1]
        total += 0.5 * (x * np.roll(y, -1) - np.roll(x, -1) * y).sum()
    assert total == pytest.approx(56 * 40, abs=0.05)
    # One line per shared edge, with the width of equation 2.
    d = voronoi_diagram(pattern.centres, pattern.shape)
    lines = group(root, "lead").findall("svg:line", NS)
    assert len(lines) == len(d.edges)
    colors = pattern.colors.astype(np.float64)
    id_to_index = {int(v): k for k, v in enumerate(pattern.ids)}
    for line in lines:
        i, j = (id_to_index[int(v)] for v in line.get("data-cells").split())
        expected = 1.5 + 2.0 * np.linalg.norm(colors[i] - colors[j])
        assert float(line.get("stroke-width")) == pytest.approx(expected, abs=1e-3)
    assert group(root, "lead").find("svg:rect", NS).get("id") == "border"


def test_mosaic_svg_leaves_out_zero_width_lead():
    pattern = lattice_pattern()
    params = vitrail.Params(lead_width=0.0, lead_contrast=0.0, border_lead=True)
    root = ET.fromstring(mosaic_svg(pattern, params))
    assert group(root, "lead").findall("svg:line", NS) == []
    assert group(root, "lead").find("svg:rect", NS) is None


def test_lead_colour_is_written():
    pattern = lattice_pattern()
    root = ET.fromstring(mosaic_svg(pattern, vitrail.Params(lead_color="#204060")))
    assert group(root, "lead").get("stroke") == "#204060"


@pytest.mark.parametrize("palette_size", [1, 4, 16])
def test_cutting_pattern_numbers_every_piece_and_lists_the_palette(palette_size):
    pattern = lattice_pattern(seed=2)
    root = ET.fromstring(cutting_pattern_svg(pattern, vitrail.Params(palette_size=palette_size)))
    pieces = group(root, "pieces").findall("svg:polygon", NS)
    numbers = group(root, "numbers").findall("svg:text", NS)
    assert len(pieces) == len(numbers) == len(pattern)
    glass = [int(p.get("data-glass")) for p in pieces]
    assert [int(t.text) for t in numbers] == glass
    entries = [g for g in group(root, "legend").findall("svg:g", NS)]
    assert 1 <= len(entries) <= palette_size
    assert set(glass) == set(range(1, len(entries) + 1))
    # The legend's piece counts add up to the pieces.
    counts = [int(g.find("svg:text", NS).text.rsplit("(", 1)[1].rstrip(")")) for g in entries]
    assert sum(counts) == len(pattern)
    # Each number sits inside its piece.
    for piece, text in zip(pieces, numbers, strict=True):
        pts = np.array([[float(v) for v in xy.split(",")] for xy in piece.get("points").split()])
        x = float(text.get("x"))
        assert pts[:, 0].min() <= x <= pts[:, 0].max()


def test_quantise_palette():
    rng = np.random.default_rng(0)
    colors = rng.random((300, 3))
    palette, index = quantise_palette(colors, 8, seed=1)
    assert palette.shape == (8, 3) and index.shape == (300,)
    again, index2 = quantise_palette(colors, 8, seed=1)
    np.testing.assert_array_equal(palette, again)
    np.testing.assert_array_equal(index, index2)
    # Every colour goes to its nearest palette entry.
    nearest = np.argmin(((colors[:, None] - palette[None]) ** 2).sum(axis=2), axis=1)
    assert np.mean(nearest == index) > 0.95
    # Few distinct colours are kept exactly, darkest first.
    few = np.array([[1.0, 1, 1], [0, 0, 0], [1.0, 1, 1], [0.5, 0.2, 0.1]])
    palette, index = quantise_palette(few, 8)
    np.testing.assert_array_equal(palette[index], few)
    assert palette[0].tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match="size must be at least 1"):
        quantise_palette(few, 0)


def _hand_assigned_kmeans(colors, size, weights, seed, iterations=50):
    """The palette's k-means as it was before scipy's vq did the assignment: every distance
    at once by broadcasting.  The oracle for the test below."""
    from vitrail._svg import _kmeans_pp

    unique, inverse = np.unique(colors, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    uw = np.bincount(inverse, weights, len(unique))
    centres = _kmeans_pp(unique, uw, size, np.random.default_rng(seed))
    label = np.zeros(len(unique), np.int64)
    for it in range(iterations):
        d2 = ((unique[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
        new = np.argmin(d2, axis=1)
        if it > 0 and np.array_equal(new, label):
            break
        label = new
        mass = np.bincount(label, uw, size)
        for c in range(colors.shape[1]):
            total = np.bincount(label, uw * unique[:, c], size)
            centres[:, c] = np.where(mass > 0, total / np.where(mass > 0, mass, 1), 0)
        empty = mass <= 0
        if empty.any():
            far = np.argsort(-d2[np.arange(len(unique)), label])[: int(empty.sum())]
            centres[empty] = unique[far]
    return centres[label][inverse]


def _weighted_error(colors, weights, quantised):
    return float((weights * ((colors - quantised) ** 2).sum(axis=1)).sum())


@pytest.mark.parametrize(
    ("n", "size", "channels", "seed"),
    [(2000, 16, 3, 0), (3000, 64, 3, 1), (500, 8, 1, 2), (4000, 256, 3, 3)],
)
def test_palette_error_is_that_of_the_hand_assigned_kmeans(n, size, channels, seed):
    # Cell colours on a grid of 8-bit values (repeats included) with cell areas as weights.
    rng = np.random.default_rng(seed)
    colors = rng.integers(0, 256, (n, channels)) / 255.0
    weights = rng.uniform(20, 400, n)
    palette, index = quantise_palette(colors, size, weights=weights, seed=seed)
    before = _hand_assigned_kmeans(colors, size, weights, seed)
    error, error_before = (_weighted_error(colors, weights, q) for q in (palette[index], before))
    assert error == pytest.approx(error_before, rel=1e-12)
    # The very same palette: the same colours, each cell in the same piece.
    np.testing.assert_allclose(palette[index], before, rtol=0, atol=1e-12)


def test_single_site_svgs():
    pattern = vitrail.Pattern(
        (5, 9),
        np.arange(1),
        np.array([[2, 2]]),
        np.array([[0.4]], np.float32),
        None,
        vitrail.Params(),
    )
    root = ET.fromstring(mosaic_svg(pattern))
    assert len(group(root, "glass").findall("svg:polygon", NS)) == 1
    root = ET.fromstring(cutting_pattern_svg(pattern))
    assert len(group(root, "pieces").findall("svg:polygon", NS)) == 1


def test_svg_files_are_written_atomically(tmp_path):
    pattern = lattice_pattern()
    mosaic = tmp_path / "mosaic.svg"
    cutting = tmp_path / "cutting.svg"
    save_mosaic_svg(mosaic, pattern)
    save_cutting_pattern_svg(cutting, pattern, vitrail.Params(palette_size=5))
    assert ET.parse(mosaic).getroot().tag.endswith("svg")
    assert ET.parse(cutting).getroot().tag.endswith("svg")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cutting.svg", "mosaic.svg"]
