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


def _free_pixels(pattern, n):
    h, w = pattern.shape
    taken = {(int(x), int(y)) for x, y in pattern.xy}
    return [(x, y) for y in range(h) for x in range(w) if (x, y) not in taken][:n]


def test_a_bulk_edit_is_the_same_as_one_edit_at_a_time(pattern):
    ids = [int(i) for i in pattern.ids]
    (a, b, c) = _free_pixels(pattern, 3)
    chained = pattern.moved(ids[2], *a)
    chained, _ = chained.added(*b)
    chained, _ = chained.added(*c)
    chained = chained.deleted(ids[0]).deleted(ids[7])
    bulk = pattern.edited(moves=[(ids[2], *a)], adds=[b, c], deletes=[ids[7], ids[0]])
    for name in ("ids", "xy", "colors"):
        np.testing.assert_array_equal(getattr(bulk, name), getattr(chained, name))
    assert bulk.params == chained.params and np.isnan(bulk.energy)
    np.testing.assert_array_equal(pattern.edited().xy, pattern.xy)


def test_a_bulk_edit_may_swap_two_sites(pattern):
    first, second = (int(i) for i in pattern.ids[:2])
    (x1, y1), (x2, y2) = (tuple(int(v) for v in pattern.xy[i]) for i in (0, 1))
    with pytest.raises(SiteError, match="already holds site"):
        pattern.moved(first, x2, y2)  # one at a time, the first move lands on the second
    swapped = pattern.edited(moves=[(first, x2, y2), (second, x1, y1)])
    assert swapped.xy[:2].tolist() == [[x2, y2], [x1, y1]]


@pytest.mark.parametrize(
    ("edits", "match"),
    [
        ({"moves": [(999_999, 0, 0)]}, "no site with id 999999"),
        ({"deletes": [1, 1]}, "site 1 is deleted twice"),
        ({"moves": [(1, 0, 0)], "deletes": [1]}, "both moved and deleted"),
        ({"adds": [(64, 0)]}, r"pixel \(64, 0\) is outside"),
    ],
)
def test_a_bad_bulk_edit_says_what_is_wrong(pattern, edits, match):
    with pytest.raises(SiteError, match=match):
        pattern.edited(**edits)


def test_a_bulk_edit_cannot_delete_every_site(pattern):
    with pytest.raises(SiteError, match="delete every site"):
        pattern.edited(deletes=[int(i) for i in pattern.ids])
