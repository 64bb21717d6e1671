import json

import numpy as np
import pytest

import vitrail
from vitrail import Pattern, SiteError


@pytest.fixture
def pattern(shapes):
    return vitrail.optimize(shapes, cell_size=8)


def test_move_add_delete_then_refine(shapes, pattern):
    ids = pattern.ids
    x, y = (int(v) for v in pattern.xy[3])
    free = next(
        (x + dx, y)
        for dx in (1, -1, 2, -2)
        if 0 <= x + dx < 64 and not ((pattern.xy[:, 0] == x + dx) & (pattern.xy[:, 1] == y)).any()
    )
    edited = pattern.moved(int(ids[3]), *free)
    edited, new_id = (
        edited.added(1, 1) if not ((pattern.xy == [1, 1]).all(1)).any() else (edited.added(2, 2))
    )
    edited = edited.deleted(int(ids[0]))
    assert new_id == int(ids[-1]) + 1
    assert len(edited) == len(pattern)
    refined = vitrail.refine(shapes, edited)
    # IDs survive the local step; the refined layout is no worse than the edited one.
    np.testing.assert_array_equal(refined.ids, edited.ids)
    assert refined.energy <= refined.history["initial"] + 1e-9
    assert int(ids[0]) not in refined.ids and new_id in refined.ids


def test_deleting_a_site_gives_one_cell_fewer(shapes, pattern):
    edited = pattern.deleted(int(pattern.ids[5]))
    out = vitrail.refine(shapes, edited)
    assert len(out) == len(pattern) - 1


def test_edit_errors(pattern):
    with pytest.raises(SiteError, match="no site with id 99999"):
        pattern.deleted(99999)
    x, y = (int(v) for v in pattern.xy[1])
    with pytest.raises(SiteError, match=f"pixel \\({x}, {y}\\) already holds site"):
        pattern.moved(int(pattern.ids[0]), x, y)
    with pytest.raises(SiteError, match="outside the 64x64 image"):
        pattern.added(64, 0)


def test_json_round_trip(tmp_path, pattern):
    path = tmp_path / "sites.json"
    pattern.save(path)
    loaded = Pattern.load(path)
    np.testing.assert_array_equal(loaded.ids, pattern.ids)
    np.testing.assert_array_equal(loaded.xy, pattern.xy)
    np.testing.assert_allclose(loaded.colors, pattern.colors, atol=1e-6)
    assert loaded.params == pattern.params
    assert loaded.shape == pattern.shape


def test_bad_layout_files(tmp_path, shapes, pattern):
    bad = tmp_path / "bad.json"
    bad.write_text("{nope")
    with pytest.raises(SiteError, match="not valid JSON"):
        Pattern.load(bad)
    bad.write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(SiteError, match="not a vitrail site layout"):
        Pattern.load(bad)
    d = pattern.to_dict()
    d["sites"][1]["x"], d["sites"][1]["y"] = d["sites"][0]["x"], d["sites"][0]["y"]
    bad.write_text(json.dumps(d))
    with pytest.raises(SiteError, match="are both at pixel"):
        Pattern.load(bad)
    with pytest.raises(SiteError, match="cannot read site layout"):
        Pattern.load(tmp_path / "missing.json")
    with pytest.raises(vitrail.ImageError, match="site layout was made for 64x64"):
        vitrail.refine(np.zeros((10, 10, 3)), pattern)
