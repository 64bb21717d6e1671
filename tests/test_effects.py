"""Lead lines, glass and rendering at any scale (section 5.2)."""

from __future__ import annotations

import numpy as np
import pytest

import vitrail
from vitrail._diagram import voronoi_diagram
from vitrail._lattice import hex_lattice_sites
from vitrail._render import lead_color_value, render_labels, render_mosaic
from vitrail.schema import color_to_rgb

NO_EFFECTS = dict(lead_width=0.0, lead_contrast=0.0, glass_variation=0.0)
BLACK_LEAD = dict(lead_color="#000000", glass_variation=0.0, border_lead=False)


def pattern_of(shape, xy, colors, alpha=None, **params):
    n = len(xy)
    return vitrail.Pattern(
        tuple(shape),
        np.arange(n),
        np.asarray(xy),
        np.asarray(colors, np.float32),
        alpha,
        vitrail.Params(**params),
    )


def lattice_pattern(shape=(48, 64), channels=3, alpha=False, seed=0, interval=8.0):
    xy = hex_lattice_sites(shape, interval=interval, jitter=0.6, seed=seed)
    rng = np.random.default_rng(seed)
    colors = rng.random((len(xy), channels))
    a = rng.random(len(xy)).astype(np.float32) if alpha else None
    return pattern_of(shape, xy, colors, a)


def random_pattern(shape=(40, 50), n=70, seed=0):
    h, w = shape
    rng = np.random.default_rng(seed)
    idx = rng.choice(h * w, n, replace=False)
    return pattern_of(shape, np.stack([idx % w, idx // w], 1), rng.random((n, 3)))


def coverage(pattern, params, scale=1.0):
    """Lead coverage per output pixel, from the rendered colour (flat glass).

    out = glass + (lead - glass) * coverage, so coverage is the projection of out - glass
    on lead - glass; the lead colour must differ from every cell colour.
    """
    p = vitrail.Params(**params)
    out, _ = render_mosaic(pattern, p, scale)
    glass = pattern.colors[render_labels(pattern, scale)]
    towards = lead_color_value(p, glass.shape[2]) - glass
    return ((out - glass) * towards).sum(axis=2) / (towards**2).sum(axis=2)


# --- flat reproduction ---------------------------------------------------------------


@pytest.mark.parametrize("channels", [1, 3])
@pytest.mark.parametrize("alpha", [False, True])
@pytest.mark.parametrize("seed", [0, 1])
def test_zero_lead_and_variation_reproduce_the_flat_image(channels, alpha, seed):
    pattern = lattice_pattern(channels=channels, alpha=alpha, seed=seed)
    color, a = render_mosaic(pattern, vitrail.Params(**NO_EFFECTS), 1.0)
    flat, flat_alpha = vitrail.flat_image(pattern)
    assert color.dtype == np.float32 and color.shape == flat.shape
    np.testing.assert_array_equal(color, flat)
    if alpha:
        np.testing.assert_array_equal(a, flat_alpha)
    else:
        assert a is None


def test_zero_effects_reproduce_the_flat_image_of_random_sites():
    for seed in range(4):
        pattern = random_pattern(seed=seed)
        color, _ = render_mosaic(pattern, vitrail.Params(**NO_EFFECTS), 1.0)
        np.testing.assert_array_equal(color, vitrail.flat_image(pattern)[0])


def test_render_draws_the_effects_in_the_callers_layout():
    pattern = lattice_pattern()
    like = np.zeros((48, 64, 3), np.uint8)
    out = vitrail.render(pattern, like=like, output_scale=2.0)
    assert out.dtype == np.uint8 and out.shape == (96, 128, 3)
    plain = vitrail.render(pattern, **NO_EFFECTS)
    np.testing.assert_array_equal(plain, vitrail.flat_image(pattern)[0])
    with_lead = vitrail.render(pattern)
    assert not np.array_equal(with_lead, plain)


# --- lead width, equation 2 ----------------------------------------------------------

COLOR_PAIRS = [
    ([0.9, 0.8, 0.7], [0.2, 0.5, 0.9]),
    ([1.0, 1.0, 1.0], [0.5, 0.5, 0.5]),
    ([0.3, 0.6, 0.3], [0.3, 0.6, 0.3]),
]


@pytest.mark.parametrize("base,contrast", [(2.0, 3.0), (1.5, 4.0), (0.3, 0.0), (0.0, 2.0)])
@pytest.mark.parametrize("pair", COLOR_PAIRS)
@pytest.mark.parametrize("scale", [1.0, 2.0, 1.5])
@pytest.mark.parametrize("orientation", ["vertical", "horizontal"])
def test_lead_width_follows_equation_2(base, contrast, pair, scale, orientation):
    c1, c2 = pair
    if orientation == "vertical":
        shape, xy, axis = (21, 41), [[10, 10], [30, 10]], 1
    else:
        shape, xy, axis = (41, 21), [[10, 10], [10, 30]], 0
    pattern = pattern_of(shape, xy, [c1, c2])
    cov = coverage(pattern, dict(BLACK_LEAD, lead_width=base, lead_contrast=contrast), scale)
    # The lead's width across the edge: the sum of coverage along a line of pixels.
    middle = cov.shape[1 - axis] // 2
    line = cov[middle] if axis == 1 else cov[:, middle]
    # Input pixels per output pixel: widths scale with the geometric mean of the x and y
    # scales (they differ slightly when W * scale or H * scale is rounded).
    pixel = 1.0 / np.sqrt(cov.shape[0] / shape[0] * cov.shape[1] / shape[1])
    d_color = np.linalg.norm(np.subtract(c1, c2))
    assert line.sum() * pixel == pytest.approx(base + contrast * d_color, abs=1e-4)


def test_grey_colour_difference_is_the_absolute_difference():
    pattern = pattern_of((21, 41), [[10, 10], [30, 10]], [[0.9], [0.3]])
    cov = coverage(pattern, dict(BLACK_LEAD, lead_width=1.0, lead_contrast=5.0))
    assert cov[10].sum() == pytest.approx(1.0 + 5.0 * 0.6, abs=1e-4)


def test_border_lead_is_lead_width_wide_inside_the_image():
    pattern = pattern_of((30, 30), [[15, 15]], [[0.8, 0.6, 0.4]])
    on = coverage(pattern, dict(BLACK_LEAD, lead_width=2.5, border_lead=True))
    assert on[15].sum() == pytest.approx(2 * 2.5, abs=1e-4)  # left and right border
    assert on[0, 0] == pytest.approx(1.0)
    off = coverage(pattern, dict(BLACK_LEAD, lead_width=2.5, border_lead=False))
    assert np.abs(off).max() < 1e-6


@pytest.mark.parametrize("channels", [1, 3])
def test_full_lead_has_the_lead_colour(channels):
    pattern = lattice_pattern(channels=channels)
    params = vitrail.Params(lead_width=4.0, lead_color="#336699", glass_variation=0.0)
    out, _ = render_mosaic(pattern, params, 1.0)
    rgb = np.array(color_to_rgb("#336699"))
    expected = [rgb @ [0.299, 0.587, 0.114]] if channels == 1 else rgb
    np.testing.assert_allclose(lead_color_value(params, channels), expected)
    # Pixel (0, 0) is under the border lead.
    np.testing.assert_allclose(out[0, 0], expected, atol=1e-6)


# --- junctions and corners -----------------------------------------------------------


def three_cells():
    """Cells A (white), B (black) share a thick edge; C (grey) meets both at a junction."""
    xy = [[10, 12], [30, 12], [20, 34]]
    colors = [[1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.5, 0.5, 0.5]]
    return pattern_of((44, 40), xy, colors)


def test_no_gap_at_junctions():
    pattern = three_cells()
    params = vitrail.Params(
        lead_width=2.0,
        lead_contrast=4.0,
        glass_variation=0.0,
        lead_color="#ff0000",
        border_lead=False,
    )
    out, _ = render_mosaic(pattern, params, 4.0)
    d = voronoi_diagram(pattern.centres, pattern.shape)
    (vertex,) = {
        tuple(np.round(p, 9))
        for p in d.edge_points.reshape(-1, 2)
        if 0 < p[0] < 40 and 0 < p[1] < 44
    }
    # Every output pixel within (half the thinnest lead - half a pixel) of the junction is
    # fully lead.
    thinnest = 2.0 * 4.0 / 2  # lead_width at scale 4, halved
    ys, xs = np.mgrid[0 : out.shape[0], 0 : out.shape[1]]
    r = np.hypot(xs + 0.5 - 4 * vertex[0], ys + 0.5 - 4 * vertex[1])
    near = r < thinnest - 0.5
    assert near.sum() > 10
    np.testing.assert_allclose(out[near], [[1.0, 0.0, 0.0]] * int(near.sum()), atol=1e-6)


def test_no_lead_overshoots_past_its_cells():
    """The thick A|B lead stops at the junction: inside any cell, lead only lies within
    the half-width (plus the half-pixel anti-aliasing margin) of that cell's own edges."""
    pattern = three_cells()
    params = dict(BLACK_LEAD, lead_width=1.0, lead_contrast=6.0, lead_color="#ff0000")
    scale = 4.0
    cov = coverage(pattern, params, scale).ravel()
    labels = render_labels(pattern, scale).ravel()
    d = voronoi_diagram(pattern.centres, pattern.shape)
    colors = pattern.colors.astype(np.float64)
    h, w = cov.size // (4 * 40), 4 * 40
    ys, xs = np.mgrid[0:h, 0:w]
    pts = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], axis=1)  # output pixels
    for i, poly in enumerate(d.polygons()):
        mine = labels == i
        reach = np.zeros(mine.sum(), bool)
        for t in range(len(poly)):
            j = d.across[i, t]
            if j < 0:
                continue  # no border lead
            a, b = poly[t] * scale, poly[(t + 1) % len(poly)] * scale
            normal = np.array([-(b - a)[1], (b - a)[0]]) / np.hypot(*(b - a))
            half = scale * (1.0 + 6.0 * np.linalg.norm(colors[i] - colors[j])) / 2
            reach |= np.abs((pts[mine] - a) @ normal) <= half + 0.5 + 1e-4
        assert np.abs(cov[mine][~reach]).max(initial=0.0) < 1e-5
        assert reach.sum() < mine.sum()
    # The thick lead reaches the junction.
    assert cov.max() == pytest.approx(1.0)


# --- glass -----------------------------------------------------------------------


def test_glass_is_seeded_and_bounded_by_its_amplitude():
    pattern = lattice_pattern(seed=3)
    params = vitrail.Params(lead_width=0.0, lead_contrast=0.0, glass_variation=0.1, seed=5)
    a, _ = render_mosaic(pattern, params, 1.0)
    b, _ = render_mosaic(pattern, params, 1.0)
    np.testing.assert_array_equal(a, b)
    c, _ = render_mosaic(pattern, params.replace(seed=6), 1.0)
    assert not np.array_equal(a, c)
    flat = vitrail.flat_image(pattern)[0]
    diff = a - flat
    assert np.abs(diff).max() <= 0.1 + 1e-6
    assert np.abs(diff).max() > 0.02
    # A brightness variation: the same offset on every channel (where nothing clips).
    unclipped = np.all((flat > 0.11) & (flat < 0.89), axis=2)
    spread = diff.max(axis=2) - diff.min(axis=2)
    assert spread[unclipped].max() < 1e-5


def test_glass_is_smooth_inside_each_cell():
    pattern = lattice_pattern(seed=1, interval=12.0)
    params = vitrail.Params(lead_width=0.0, lead_contrast=0.0, glass_variation=0.2)
    out, _ = render_mosaic(pattern, params, 2.0)
    labels = render_labels(pattern, 2.0)
    same = labels[:, 1:] == labels[:, :-1]
    step = np.abs(out[:, 1:] - out[:, :-1]).max(axis=2)
    # Gouraud shading: neighbours in a cell differ by a small fraction of the amplitude.
    assert step[same].max() < 0.05


def test_corner_values_do_not_depend_on_far_away_sites():
    """Glass of a cell stays the same when a site far from it moves (animation frames)."""
    pattern = lattice_pattern(shape=(60, 80), seed=2)
    moved = pattern.moved(int(pattern.ids[-1]), 79, 59)
    params = vitrail.Params(lead_width=0.0, lead_contrast=0.0, glass_variation=0.15)
    a, _ = render_mosaic(pattern, params, 1.0)
    b, _ = render_mosaic(moved, params, 1.0)
    np.testing.assert_array_equal(a[:20, :30], b[:20, :30])


# --- scale ---------------------------------------------------------------------------


def test_scale_two_is_scale_one_upsampled():
    pattern = lattice_pattern(seed=4)
    h, w = pattern.shape
    for params in (vitrail.Params(), vitrail.Params(**NO_EFFECTS)):
        one, _ = render_mosaic(pattern, params, 1.0)
        two, _ = render_mosaic(pattern, params, 2.0)
        assert two.shape == (2 * h, 2 * w, 3)
        down = two.reshape(h, 2, w, 2, 3).mean(axis=(1, 3))
        diff = np.abs(down - one).max(axis=2)
        # Away from cell boundaries the 2x2 block and the pixel agree; on boundaries they
        # differ by anti-aliasing only.
        labels1 = render_labels(pattern, 1.0)
        labels2 = render_labels(pattern, 2.0).reshape(h, 2, w, 2)
        inner = np.all(labels2 == labels1[:, None, :, None], axis=(1, 3))
        if params.lead_width == 0:
            assert diff[inner].max() < 1e-3
        else:
            assert diff.mean() < 0.01
            assert np.mean(diff > 0.1) < 0.02


def test_output_shape_follows_the_scale():
    pattern = lattice_pattern(shape=(30, 41))
    for scale, shape in ((0.5, (15, 20)), (1.5, (45, 62)), (3.0, (90, 123)), (0.01, (1, 1))):
        out, _ = render_mosaic(pattern, vitrail.Params(), scale)
        assert out.shape[:2] == shape
        assert out.dtype == np.float32
        assert 0.0 <= out.min() and out.max() <= 1.0


def test_degenerate_patterns_render():
    one = pattern_of((9, 7), [[3, 4]], [[0.2, 0.4, 0.6]])
    out, _ = render_mosaic(one, vitrail.Params(), 1.0)
    assert np.allclose(out[4, 3], [0.2, 0.4, 0.6], atol=0.07)
    tiny = pattern_of((1, 1), [[0, 0]], [[0.5]])
    out, _ = render_mosaic(tiny, vitrail.Params(), 3.0)
    assert out.shape == (3, 3, 1)
    strip = pattern_of((1, 30), [[i, 0] for i in range(0, 30, 3)], np.linspace(0, 1, 10)[:, None])
    out, _ = render_mosaic(strip, vitrail.Params(**NO_EFFECTS), 1.0)
    np.testing.assert_array_equal(out, vitrail.flat_image(strip)[0])


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan")])
def test_bad_scale_is_refused(scale):
    with pytest.raises(ValueError, match="scale must be a positive number"):
        render_mosaic(lattice_pattern(), vitrail.Params(), scale)
