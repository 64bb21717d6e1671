"""The GIMP bundle as built (packaging/gimp/build.py, no wheels): lean, licensed,
translatable, and its engine runs every job the filter sends with only the modules it
ships.  No GIMP needed; runs in make test."""

import importlib.util
import json
import os
import shutil
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BUILD = REPO / "packaging" / "gimp" / "build.py"
PLUGIN = "vitrail-stained-glass"


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    if not BUILD.is_file():
        pytest.skip("packaging/gimp/build.py is not beside these tests")
    out = tmp_path_factory.mktemp("gimp-bundle")
    done = subprocess.run(
        [sys.executable, str(BUILD), "--no-wheels", "--out", str(out)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    (archive,) = out.glob(f"{PLUGIN}-*.zip")
    return out / PLUGIN, archive


def test_the_bundle_holds_only_what_the_filter_runs(bundle):
    folder, archive = bundle
    engine = folder / "vitrail"
    for left_out in ("cli", "__main__.py", "_animate.py", "_svg.py", "gl", "data"):
        assert not (engine / left_out).exists(), left_out
    names = zipfile.ZipFile(archive).namelist()
    assert f"{PLUGIN}/LICENSE" in names
    assert f"{PLUGIN}/locale/{PLUGIN}.pot" in names
    assert not [n for n in names if n.endswith(".png") or "/gl/" in n]
    assert "GNU GENERAL PUBLIC LICENSE" in (folder / "LICENSE").read_text()


_JOBS = r"""
import json, sys
import numpy as np
import vitrail
from vitrail import process
assert vitrail.__file__.startswith(sys.argv[1]), vitrail.__file__
rng = np.random.default_rng(0)
image = rng.random((40, 48, 4)).astype(np.float32)
fast = dict(cell_size=10, global_iterations=2, local_sweeps=1, relocation=1)
out = {}
for backend in ("auto", "cpu"):
    job = process.Job(task="mosaic", image=image.tobytes(), shape=image.shape,
                      params=vitrail.Params(backend=backend, **fast).to_dict())
    result = process.run_job(job)
    out[backend] = [result.shape, [[s["x"], s["y"]] for s in result.sites["sites"]]]
layout = result.sites
refine = process.Job(task="refine", image=image.tobytes(), shape=image.shape, sites=layout)
out["refine"] = list(process.run_job(refine).shape)
try:
    process.run_job(process.Job(task="mosaic", image=image.tobytes(), shape=image.shape,
                                params=vitrail.Params(backend="gl", **fast).to_dict()))
except vitrail.ParamError as e:
    out["gl"] = str(e)
try:
    import vitrail.cli
except ModuleNotFoundError:
    out["cli"] = "absent"
print(json.dumps(out))
"""


def test_the_bundled_engine_runs_the_filters_jobs(bundle, tmp_path):
    folder, _ = bundle
    # numpy, scipy and numba from this venv; vitrail from the bundle only.
    site = [p for p in sys.path if p.endswith("site-packages")]
    environ = dict(os.environ, PYTHONPATH=os.pathsep.join([str(folder), *site]))
    done = subprocess.run(
        [sys.executable, "-c", _JOBS, str(folder)], cwd=tmp_path, env=environ,
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["auto"][0] == out["cpu"][0] == [40, 48, 4]
    assert len(out["cpu"][1]) > 4
    assert out["auto"][1] == out["cpu"][1]  # auto ran on the CPU: the very same sites
    assert out["refine"] == [40, 48, 4]
    assert "'gl' is not part of this build" in out["gl"] and "auto or cpu" in out["gl"]
    assert out["cli"] == "absent"


def _write_mo(path: Path, catalogue: dict[str, str]) -> None:
    """A GNU .mo file (the format msgfmt writes): header, two tables, then the strings."""
    items = sorted({"": "Content-Type: text/plain; charset=UTF-8\n", **catalogue}.items())
    ids = [k.encode() for k, _ in items]
    strs = [v.encode() for _, v in items]
    start = 7 * 4 + 16 * len(items)
    table, data = [], b""
    for blob in ids + strs:
        table.append((len(blob), start + len(data)))
        data += blob + b"\0"
    n = len(items)
    header = struct.pack("<7I", 0x950412DE, 0, n, 28, 28 + 8 * n, 0, 0)
    body = b"".join(struct.pack("<2I", *t) for t in table)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(header + body + data)


def test_the_plugins_strings_are_translatable(bundle, tmp_path, monkeypatch):
    folder, _ = bundle
    template = (folder / "locale" / f"{PLUGIN}.pot").read_text(encoding="utf-8")
    sys.path.insert(0, str(folder))
    try:
        spec = importlib.util.spec_from_file_location(
            "bundle_i18n", folder / "vitrail_gimp" / "i18n.py"
        )
        i18n = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(i18n)
    finally:
        sys.path.remove(str(folder))
    # GIMP gets the domain and a catalogue folder relative to the plug-in, which exists.
    assert i18n.set_i18n() == (True, PLUGIN, "locale")
    # The template has the GIMP-only options and the engine's labels, marked or declared.
    from vitrail_gimp import arguments

    import vitrail

    for a in arguments.HOST_ARGUMENTS + arguments.engine_arguments(vitrail.SCHEMA):
        assert f'msgid "{a.label}"' in template, a.label
    assert 'msgid "{moved} moved, {added} added, {deleted} deleted"' in template
    if shutil.which("msgfmt"):  # GNU gettext accepts the template
        check = subprocess.run(
            ["msgfmt", "--check", "-o", os.devnull, str(folder / "locale" / f"{PLUGIN}.pot")],
            capture_output=True, text=True,
        )  # fmt: skip
        assert check.returncode == 0, check.stderr

    # With a catalogue for the user's language, the plug-in's own strings change.
    locale = tmp_path / "locale"
    _write_mo(
        locale / "xx" / "LC_MESSAGES" / f"{PLUGIN}.mo",
        {
            "{moved} moved, {added} added, {deleted} deleted": "{moved} bougés, {added} "
            "ajoutés, {deleted} supprimés",
            "Result": "Résultat",
        },
    )
    from vitrail_gimp import i18n as plugin_i18n
    from vitrail_gimp import sites_path

    monkeypatch.setattr(plugin_i18n, "_translation", plugin_i18n.translation(str(locale), ["xx"]))
    assert str(sites_path.Edits(moved=2, added=1)) == "2 bougés, 1 ajoutés, 0 supprimés"
    assert plugin_i18n._("Result") == "Résultat"
    assert plugin_i18n._("Nothing") == "Nothing"  # English where the catalogue has none


def test_a_checkout_without_catalogues_leaves_gimp_translations_off():
    from vitrail_gimp import i18n

    if os.path.isdir(i18n.LOCALE_DIR):
        pytest.skip("this checkout has a locale/ folder")
    assert i18n.set_i18n() is False
