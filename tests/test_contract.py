"""The host contract (vitrail.contract) and the finished schema, as every host uses them:
hosts import only public names, key their progress on the engine's STAGES, and show the
schema's digits, steps and group titles."""

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vitrail
from vitrail import process
from vitrail.schema import GROUP_TITLES, SCHEMA, Kind, option_name

REPO = Path(__file__).resolve().parents[1]
PLUGIN = REPO / "gimp_plugin" / "vitrail-stained-glass"
if str(PLUGIN) not in sys.path:  # the plug-in's host-free half, as tests/gimp import it
    sys.path.insert(0, str(PLUGIN))
from vitrail_gimp import arguments, layout  # noqa: E402

ADDON = REPO / "blender_addon"
FILTER_ARGS = arguments.engine_arguments(SCHEMA) + arguments.HOST_ARGUMENTS
#: The public modules of the package; everything else in it is private.
PUBLIC_MODULES = {"vitrail", "vitrail.contract", "vitrail.process", "vitrail.schema"}


def _private_imports(path: Path, package: str) -> list[str]:
    """Imports of the engine's private names in ``path``; ``package`` is how the file names
    the engine (``vitrail``, or the Blender add-on's vendored ``.vitrail``)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            modules = [a.name for a in node.names]
            names: list[str] = []
        elif isinstance(node, ast.ImportFrom):
            modules = ["." * node.level + (node.module or "")]
            names = [a.name for a in node.names]
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            if node.value.id == "vitrail" and node.attr.startswith("_"):
                if node.attr != "__version__":
                    found.append(f"{path.name}: vitrail.{node.attr}")
            continue
        else:
            continue
        for module in modules:
            if module != package and not module.startswith(package + "."):
                continue
            dotted = "vitrail" + module[len(package) :]
            if dotted not in PUBLIC_MODULES:
                found.append(f"{path.name}: {module}")
            elif dotted == "vitrail":
                found += [f"{path.name}: {module}.{n}" for n in names if n.startswith("_")]
    return found


def test_hosts_import_only_public_names():
    """GIMP's plug-in and Blender's add-on use the contract only."""
    offenders = []
    for path in sorted(PLUGIN.rglob("*.py")):
        offenders += _private_imports(path, "vitrail")
    for path in sorted(ADDON.glob("*.py")):
        offenders += _private_imports(path, ".vitrail")
    assert offenders == []


#: What the command line (``vitrail/cli/``) still takes from the engine's private modules,
#: and why: ``_mosaic`` (the tests stub the optimiser there), ``check_glass_shows``
#: (refuse an image all lead before any work), ``write_atomic`` (the one atomic writer),
#: ``cells_for_interval`` (the memory estimate's cell count).
CLI_PRIVATE = {"_mosaic", "_render.check_glass_shows", "_pattern.write_atomic"}
CLI_PRIVATE |= {"_lattice.cells_for_interval"}


def _cli_private_imports(path: Path) -> list[str]:
    """The engine's private names a module of ``vitrail/cli/`` imports (``from ..x``)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.startswith("vitrail._")]
        elif isinstance(node, ast.ImportFrom) and node.level == 2:
            if not node.module:
                found += [a.name for a in node.names if a.name[:1] == "_" != a.name[1:2]]
            elif node.module.startswith("_"):
                found += [f"{node.module}.{a.name}" for a in node.names]
    return found


def test_the_command_line_is_a_host_that_imports_only_public_names_but_a_few():
    cli = REPO / "engine" / "vitrail" / "cli"
    used = {name for path in sorted(cli.glob("*.py")) for name in _cli_private_imports(path)}
    assert used <= CLI_PRIVATE, sorted(used - CLI_PRIVATE)
    # ... and the engine never imports its command line (no cycle, the GIMP bundle leaves
    # the folder out).
    for path in (REPO / "engine" / "vitrail").glob("*.py"):
        text = path.read_text(encoding="utf-8")
        assert "from .cli" not in text or path.name == "__main__.py", path.name


def test_the_check_sees_private_imports(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(
        "from vitrail._schema import SCHEMA\nimport vitrail._mosaic\nfrom vitrail import _io\n"
        "x = vitrail._pattern\nfrom vitrail.schema import Param\nfrom .vitrail._animate import A\n"
    )
    assert len(_private_imports(bad, "vitrail")) == 4
    assert set(_private_imports(bad, ".vitrail")) == {
        "bad.py: .vitrail._animate",
        "bad.py: vitrail._pattern",
    }


def _dict_keys(path: Path, name: str) -> list[str]:
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == name for t in node.targets
        ):
            return [k.value for k in node.value.keys]
    raise AssertionError(f"{path.name} has no {name}")


@pytest.mark.parametrize("table", ["FILTER_STAGES", "REFINE_STAGES", "STAGE_TEXT"])
def test_gimp_progress_is_keyed_on_the_engine_stages(table):
    keys = _dict_keys(PLUGIN / "vitrail_gimp" / "progress.py", table)
    assert set(keys) <= set(vitrail.STAGES)
    assert keys == sorted(keys, key=vitrail.STAGES.index), "in the order the engine runs them"
    if table != "REFINE_STAGES":
        assert keys == list(vitrail.STAGES)


def test_the_engine_reports_only_its_stages_in_order():
    image = np.zeros((40, 48, 3), np.uint8)
    image[:, 24:] = 255
    seen = []
    vitrail.stained_glass(image, cell_size=8, progress=lambda s, f: seen.append(s))
    assert set(seen) <= set(vitrail.STAGES)
    firsts = list(dict.fromkeys(seen))
    assert firsts == sorted(firsts, key=vitrail.STAGES.index)
    assert seen[-1] == "drawing glass and lead"


def test_render_reports_and_can_be_cancelled():
    image = np.zeros((24, 24, 3), np.float32)
    pattern = vitrail.optimize(image, cell_size=8, local_sweeps=1, global_iterations=1)
    seen = []
    out = vitrail.render(pattern, progress=lambda s, f: seen.append((s, f)))
    assert seen == [("drawing glass and lead", 0.0), ("drawing glass and lead", 1.0)]
    assert np.array_equal(out, vitrail.render(pattern))
    with pytest.raises(vitrail.Cancelled, match="drawing glass and lead"):
        vitrail.render(pattern, progress=lambda s, f: False)


def test_gimp_output_modes_are_the_contract_s():
    (output,) = [a for a in arguments.HOST_ARGUMENTS if a.name == "output"]
    assert tuple(c[0] for c in output.choices) == vitrail.OUTPUT_MODES
    assert output.default in vitrail.OUTPUT_MODES


def test_digits_and_step_follow_one_rule():
    for p in SCHEMA:
        if p.kind == Kind.FLOAT:
            assert 2 <= p.digits <= 6
            for value in (p.default, p.soft_minimum, p.soft_maximum):
                assert round(value, p.digits) == value, (p.name, "shows its values exactly")
            assert p.step == pytest.approx(10.0 ** (1 - p.digits))
        elif p.kind == Kind.INT:
            assert (p.digits, p.step) == (0, 1)
        else:
            assert (p.digits, p.step) == (None, None)
    by_name = {p.name: p for p in SCHEMA}
    assert [by_name[n].digits for n in ("cell_size", "jitter", "global_tolerance")] == [2, 3, 4]


def test_gimp_shows_the_schema_s_digits_steps_and_titles():
    by_name = {option_name(p.name): p for p in SCHEMA}
    widgets = layout.number_widgets(FILTER_ARGS)
    assert widgets
    for name, low, high, digits, step in widgets:
        p = by_name[name]
        assert (low, high, digits, step) == (p.soft_minimum, p.soft_maximum, p.digits, p.step)
    titles = [title for title, _ in layout.layout(FILTER_ARGS)]
    assert titles[:3] == [GROUP_TITLES[g] for g in ("pattern", "effects", "output")]
    assert set(titles) <= set(GROUP_TITLES.values()) | {layout.ADVANCED_TITLE}


def test_the_blender_addon_takes_digits_steps_and_titles_from_the_schema():
    """Without Blender here: the add-on spells no digits, steps or titles of its own (its
    real properties are checked in real Blender, tests/blender)."""
    text = (ADDON / "properties.py").read_text() + (ADDON / "panels.py").read_text()
    assert "precision=param.digits" in text and "step=float_step(param)" in text
    assert "GROUP_TITLES[group]" in text
    for title in ("Pattern", "Glass and Lead"):
        assert f'"{title}"' not in text


def test_labels_are_unique():
    for labels in (
        [p.label for p in SCHEMA],
        [a.label for a in FILTER_ARGS],
        [a.label for a in arguments.REFINE_ARGUMENTS],
        list(GROUP_TITLES.values()),
    ):
        assert len(labels) == len(set(labels)), labels
    for p in SCHEMA:
        assert len({c.label for c in p.choices}) == len(p.choices), p.name


def test_params_fields_are_typed():
    fields = vitrail.Params.__dataclass_fields__
    assert fields["cell_size"].type is float and fields["seed"].type is int
    assert fields["border_lead"].type is bool and fields["lead_color"].type is str


def test_the_contract_and_schema_need_no_numpy_and_are_never_loaded_by_path():
    code = (
        "import sys, vitrail.schema, vitrail.contract; vitrail.STAGES; vitrail.OUTPUT_MODES; "
        "print('numpy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False"]
    for path in [*PLUGIN.rglob("*.py"), *ADDON.glob("*.py")]:
        text = path.read_text(encoding="utf-8")
        assert "spec_from_file_location" not in text and "_schema.py" not in text, path.name


def test_a_refine_job_applies_the_host_s_edits():
    """GIMP's sites path sends its edits with the layout; the engine applies them with
    Pattern.edited, in process and through the engine process alike."""
    image = np.zeros((20, 30, 3), np.float32)
    image[:, 15:] = 1.0
    pattern = vitrail.Pattern(
        (20, 30), [1, 2, 3], [[2, 2], [20, 10], [8, 15]], np.zeros((3, 3)), None, vitrail.Params()
    )
    edits = {"moves": [[1, 3, 4]], "adds": [[25, 18]], "deletes": [3]}
    job = process.Job(
        "refine",
        image.tobytes(),
        (20, 30, 3),
        sites=pattern.to_dict(),
        edits=edits,
        params={"local_sweeps": 0},
    )
    result = process.run_job(job)
    assert [s["id"] for s in result.sites["sites"]] == [1, 2, 4]
    assert [(s["x"], s["y"]) for s in result.sites["sites"]] == [(3, 4), (20, 10), (25, 18)]
    expected = pattern.edited(moves=[(1, 3, 4)], adds=[(25, 18)], deletes=[3])
    refined = vitrail.refine(image, expected, local_sweeps=0)
    assert result.image == np.ascontiguousarray(vitrail.render(refined, like=image)).tobytes()
    with pytest.raises(vitrail.SiteError, match="no site with id 9"):
        process.run_job(process.Job(**{**job.__dict__, "edits": {"deletes": [9]}}))
    with pytest.raises(vitrail.SiteError, match="moves, adds and deletes"):
        process.run_job(process.Job(**{**job.__dict__, "edits": {"swaps": []}}))


def test_the_readme_layout_names_every_engine_module():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    layout = readme[readme.index("## Layout") :]
    engine = REPO / "engine" / "vitrail"
    for path in sorted(engine.glob("*.py")):
        assert path.name in layout, f"README's Layout leaves out {path.name}"
    for folder in ("gl/", "cli/", "data/"):
        assert folder in layout, folder
    for path in sorted((engine / "cli").glob("*.py")):
        if path.stem not in ("__init__", "__main__"):
            assert path.stem in layout, f"README's Layout leaves out cli/{path.name}"
