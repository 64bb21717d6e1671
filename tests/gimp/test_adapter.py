"""The host-free half of the GIMP plug-in: arguments from the schema, sites as path data,
the user's path edits, and where the engine runs.  No GIMP needed; runs in make test."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from vitrail_gimp import arguments, engine, sites_path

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


def _edited(pattern, record, stroke_ids, strokes):
    """``sites_path.path_edits`` of ``pattern``'s layout, applied as the engine applies a
    refine job's edits (``vitrail.process``: ``Pattern.edited``)."""
    edits, summary = sites_path.path_edits(pattern.to_dict(), record, stroke_ids, strokes)
    layout = json.loads(json.dumps(pattern.to_dict()))  # as it crosses the pipe
    return vitrail.Pattern.from_dict(layout).edited(**json.loads(json.dumps(edits))), summary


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
    edited, edits = _edited(pattern, record, stroke_ids, strokes)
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
    edited, edits = _edited(pattern, record, stroke_ids, strokes)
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
    edited, edits = _edited(pattern, record, stroke_ids, strokes)
    assert list(edited.ids) == [1] and edits.deleted == 1 and edits.ignored == 2
    with pytest.raises(ValueError, match="no anchors inside"):
        _edited(pattern, record, [], [])


def test_sites_record_is_ascii_and_round_trips():
    pattern = _pattern([[1, 1], [10, 10]])
    _, _, record = _path_of(pattern, (3, 4))
    data = record.to_bytes()
    assert max(data) < 128  # PyGObject passes parasite bytes as signed chars
    assert sites_path.SitesRecord.from_bytes(data) == record
    with pytest.raises(ValueError, match="damaged"):
        sites_path.SitesRecord.from_bytes(b"not a record")


def _hide(tmp_path, *modules):
    for m in modules:
        (tmp_path / m).mkdir()
        (tmp_path / m / "__init__.py").write_text(f"raise ImportError('hidden', name={m!r})\n")


def _choose(tmp_path, code, **env):
    engine_dir = Path(vitrail.__file__).resolve().parents[1]
    path = os.pathsep.join([str(tmp_path / "hidden"), str(PLUGIN_DIR), str(engine_dir)])
    environ = {k: v for k, v in os.environ.items() if not k.startswith("VITRAIL_")}
    environ.update(PYTHONPATH=path, HOME=str(tmp_path / "home"), **env)
    script = f"from vitrail_gimp import engine\n{code}"
    return subprocess.run(
        [sys.executable, "-c", script], env=environ, capture_output=True, text=True
    )


def test_without_numpy_the_plugin_still_has_its_schema_and_names_the_installer(tmp_path):
    (tmp_path / "hidden").mkdir()
    _hide(tmp_path / "hidden", "numpy", "scipy", "numba")
    code = (
        "import sys, vitrail\n"
        "print(len(vitrail.SCHEMA))\n"
        "try:\n    engine.choose(sys.argv[0])\n"
        "except engine.NoEngine as e:\n    print(e)\n"
    )
    out = _choose(tmp_path, code)
    assert out.returncode == 0, out.stderr
    count, message = out.stdout.split("\n", 1)
    assert count == str(len(vitrail.SCHEMA))
    assert "lacks numpy, scipy, numba" in message and "sh install.sh" in message
    assert "restart GIMP" in message and "\n" not in message.strip()


def test_an_engine_python_is_used_when_gimps_python_lacks_numpy(tmp_path):
    (tmp_path / "hidden").mkdir()
    _hide(tmp_path / "hidden", "numpy", "scipy", "numba")
    code = (
        "import sys\n"
        f"e = engine.choose({str(PLUGIN_DIR)!r})\n"
        "print(type(e).__name__, e.process.python)\n"
    )
    out = _choose(tmp_path, code, VITRAIL_ENGINE_PYTHON=sys.executable)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["InEngineProcess", sys.executable]
    # The installer's record in the plug-in folder is found without any variable.
    plugin = tmp_path / "plugin"
    plugin.mkdir()
    (plugin / engine.ENGINE_PYTHON_FILE).write_text(sys.executable + "\n")
    code = f"e = engine.choose({str(plugin)!r}); print(type(e).__name__, e.process.python)"
    out = _choose(tmp_path, code)
    assert out.stdout.split() == ["InEngineProcess", sys.executable], out.stderr


def test_the_plugins_own_packages_come_first(tmp_path):
    """The installer unpacks wheels into python-packages/<tag>; that folder goes first on
    sys.path, ahead of GIMP's Python's own (hidden) packages."""
    (tmp_path / "hidden").mkdir()
    _hide(tmp_path / "hidden", "numpy", "scipy", "numba")
    plugin = tmp_path / "plugin"
    own = plugin / engine.PACKAGES_FOLDER / engine.environment_tag()
    own.mkdir(parents=True)
    for m in ("numpy", "scipy", "numba"):
        (own / m).mkdir()
        (own / m / "__init__.py").write_text(f"WHERE = 'own {m}'\n")
    code = f"e = engine.choose({str(plugin)!r})\nimport numpy\nprint(type(e).__name__, numpy.WHERE)"
    out = _choose(tmp_path, code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["InProcess", "own", "numpy"]


def test_environment_tags_and_engine_locations():
    tag = engine.environment_tag()
    assert tag.startswith(f"cp{sys.version_info[0]}{sys.version_info[1]}-")
    assert engine.wheels_load()
    env = {"HOME": "/home/u", "LOCALAPPDATA": r"C:\Users\u\AppData\Local"}
    assert str(engine.default_engine_env("linux", env)) == "/home/u/.local/share/vitrail/engine"
    assert str(engine.default_engine_env("macos", env)).endswith(
        "Library/Application Support/vitrail/engine"
    )
    assert "vitrail" in str(engine.default_engine_env("windows", env))
    assert engine.installer_command("windows").startswith("install.ps1")
    assert engine.installer_command("macos").startswith("install.command")


def test_gimp_docs_describe_every_option():
    """The README's GIMP section has a row for every option the dialog shows, and names
    the ones it leaves out."""
    from vitrail_gimp import layout

    docs = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    shown = {a.name for a in layout.shown(FILTER_ARGS)}
    for a in FILTER_ARGS:
        if a.name in shown:
            assert f"| {a.label} |" in docs, f"README.md (GIMP section) lacks {a.label}"
        elif a.kind != "path":
            name = a.label.split(" (")[0]  # without its unit
            assert f"*{name}*" in docs, f"README.md does not say {name} is left out"
