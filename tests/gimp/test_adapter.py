"""The host-free half of the GIMP plug-in: arguments from the schema, sites as path data,
the user's path edits, and the missing-numpy message.  No GIMP needed; runs in make test."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from vitrail_gimp import arguments, requirements, sites_path

import vitrail

PLUGIN_DIR = Path(__file__).resolve().parents[2] / "gimp_plugin" / "vitrail-stained-glass"
FILTER_ARGS = arguments.engine_arguments(vitrail.SCHEMA) + arguments.HOST_ARGUMENTS


def test_every_engine_parameter_is_an_argument():
    by_name = {a.name: a for a in FILTER_ARGS}
    for p in vitrail.SCHEMA:
        a = by_name[p.name.replace("_", "-")]
        assert a.engine_name == p.name
        assert (a.kind, a.default, a.minimum, a.maximum) == (
            p.kind,
            p.default,
            p.minimum,
            p.maximum,
        )
        assert [c[0] for c in a.choices] == [c.nick for c in p.choices]
        assert a.label.startswith(p.label) and a.help == p.help


@pytest.mark.parametrize("args", [FILTER_ARGS, arguments.REFINE_ARGUMENTS])
def test_argument_names_are_unique_and_documented(args):
    arguments.check_names(args)
    for a in args:
        assert a.name == a.name.lower() and "_" not in a.name
        assert a.label.strip() and a.help.strip(), a.name
        if a.kind == "choice":
            assert a.default in [c[0] for c in a.choices]


def test_a_clash_with_gimp_arguments_is_refused():
    clash = arguments.Argument("image", "int", "Image", "clash", 0)
    with pytest.raises(ValueError, match="'image' is used twice"):
        arguments.check_names(FILTER_ARGS + (clash,))


def test_gimp_values_become_params():
    defaults = {a.name: a.default for a in FILTER_ARGS}
    params = vitrail.Params(**arguments.engine_values(FILTER_ARGS, defaults.get))
    assert params == vitrail.Params()
    host = arguments.host_values(FILTER_ARGS, defaults.get)
    assert host["output"] == "replace" and host["density_source"] == "none"
    assert host["sites_path"] is False and host["load_sites"] is None


def _pattern(xy, shape=(20, 30)):
    n = len(xy)
    return vitrail.Pattern(
        shape=shape,
        ids=np.arange(1, n + 1),
        xy=xy,
        colors=np.full((n, 3), 0.5, np.float32),
        alpha=None,
        params=vitrail.Params(),
    )


def _path_of(pattern, origin):
    """The sites path as GIMP holds it: strokes 1..N in order, and the record."""
    svg = sites_path.sites_svg(pattern.centres, origin, (100, 80), 'sites "one"')
    strokes = sites_path.parse_svg_paths(svg)
    stroke_ids = list(range(1, len(strokes) + 1))
    record = sites_path.SitesRecord(
        pattern.to_dict(), origin, tuple(stroke_ids), tuple(int(i) for i in pattern.ids)
    )
    return stroke_ids, strokes, record


def test_sites_round_trip_through_path_data():
    pattern = _pattern([[0, 0], [29, 19], [10, 5]])
    stroke_ids, strokes, record = _path_of(pattern, (7, 3))
    assert strokes == [[(7.5, 3.5)], [(36.5, 22.5)], [(17.5, 8.5)]]
    edited, edits = sites_path.edited_pattern(pattern, record, stroke_ids, strokes)
    assert np.array_equal(edited.xy, pattern.xy) and np.array_equal(edited.ids, pattern.ids)
    assert (edits.moved, edits.added, edits.deleted) == (0, 0, 0)


def test_gimp_export_syntax_with_curves_and_closed_strokes():
    # As gimp_path_export_path_data writes them: M anchor, C (handle, handle, anchor)...
    svg = (
        '<path id="p" d="M 1.00,2.00 M 10.00,10.00\n C 10.00,10.00 20.00,20.00 20.00,20.00'
        "\n  20.00,20.00 30.00,5.00 30.00,5.00 M 4.00,4.00\n C 4.00,4.00 8.00,4.00 8.00,4.00"
        '\n  8.00,4.00 4.00,4.00 4.00,4.00 Z" />'
    )
    assert sites_path.parse_svg_paths(svg) == [
        [(1.0, 2.0)],
        [(10.0, 10.0), (20.0, 20.0), (30.0, 5.0)],
        [(4.0, 4.0), (8.0, 4.0)],
    ]
    with pytest.raises(ValueError, match="unexpected path command 'Q'"):
        sites_path.parse_svg_paths('<path d="M 1,1 Q 2,2 3,3" />')


def test_edits_delete_move_and_add_keep_site_ids():
    pattern = _pattern([[1, 1], [10, 10], [20, 15], [25, 2]])
    stroke_ids, strokes, record = _path_of(pattern, (0, 0))
    del stroke_ids[1], strokes[1]  # delete site 2
    strokes[0] = [(5.2, 6.9)]  # move site 1 to pixel (5, 6)
    strokes[2] = strokes[2] + [(0.5, 19.5)]  # extend site 4's stroke: a new site
    stroke_ids.append(99)  # a new stroke: another new site
    strokes.append([(12.5, 12.5)])
    edited, edits = sites_path.edited_pattern(pattern, record, stroke_ids, strokes)
    assert list(edited.ids) == [1, 3, 4, 5, 6]
    assert edited.xy.tolist() == [[5, 6], [20, 15], [25, 2], [0, 19], [12, 12]]
    assert (edits.moved, edits.added, edits.deleted, edits.ignored) == (1, 2, 1, 0)
    assert edited.colors.shape == (5, 3)


def test_edits_outside_the_region_or_on_taken_pixels_are_ignored():
    pattern = _pattern([[1, 1], [10, 10]])
    stroke_ids, strokes, record = _path_of(pattern, (50, 40))
    strokes[1] = [(10.0, 10.0)]  # dragged out of the region: deleted
    stroke_ids += [7, 8]
    strokes += [[(51.9, 41.1)], [(200.0, 5.0)]]  # on site 1's pixel; outside
    edited, edits = sites_path.edited_pattern(pattern, record, stroke_ids, strokes)
    assert list(edited.ids) == [1] and edits.deleted == 1 and edits.ignored == 2
    with pytest.raises(ValueError, match="no anchors inside"):
        sites_path.edited_pattern(pattern, record, [], [])


def test_sites_record_is_ascii_and_round_trips():
    pattern = _pattern([[1, 1], [10, 10]])
    _, _, record = _path_of(pattern, (3, 4))
    data = record.to_bytes()
    assert max(data) < 128  # PyGObject passes parasite bytes as signed chars
    assert sites_path.SitesRecord.from_bytes(data) == record
    with pytest.raises(ValueError, match="damaged"):
        sites_path.SitesRecord.from_bytes(b"not a record")


def test_install_hint_names_packages_and_this_python():
    hint = requirements.install_hint(["numpy", "scipy"])
    assert "numpy and scipy" in hint and sys.executable in hint and "restart GIMP" in hint


def test_schema_loads_without_numpy(tmp_path):
    fake = tmp_path / "numpy"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise ImportError('hidden', name='numpy')\n")
    engine = Path(vitrail.__file__).resolve().parents[1]
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(PLUGIN_DIR), str(engine)])
    )
    code = (
        "from vitrail_gimp import requirements as r; "
        "print(len(r.load_schema()), r.missing_modules())"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[0] == str(len(vitrail.SCHEMA))
    assert "'numpy'" in out.stdout and "'scipy'" in out.stdout


def test_gimp_docs_describe_every_option():
    docs = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    for a in FILTER_ARGS:
        missing = f"README.md (GIMP section) lacks {a.label}"
        assert f"| {a.label} |" in docs or a.group == "animation", missing
