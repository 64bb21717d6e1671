"""Issue 16: nothing lost, nothing hanging, every failure one clear line.

Each test is a case that used to give a traceback, a hang, a lost file or a silent wrong
result; it checks the one clear outcome that replaces it.
"""

import json

import numpy as np
import pytest

import vitrail
from vitrail import Params, Pattern, SiteError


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
