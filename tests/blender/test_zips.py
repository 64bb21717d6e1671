"""The extension zips as built (``make blender-zip``): one per Blender range and platform,
each holding only the wheels of its Blender's Python, and the licence.  No Blender needed;
skipped where no zips were built (outside ``make test-blender``)."""

import os
import re
import zipfile
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib", reason="Python 3.11+ reads the manifests")
REPO = Path(__file__).resolve().parents[2]
FOLDER = Path(os.environ.get("VITRAIL_BLENDER_ZIP_DIR", REPO / "build" / "blender"))
ZIPS = sorted(FOLDER.glob("vitrail-*.zip"))
# Blender's Python per range: 3.11 in 4.2 LTS to 5.0, 3.13 from 5.1.
PYTHON_OF = {("4.2.0", "5.1.0"): "cp311", ("5.1.0", None): "cp313"}

if not ZIPS:
    if os.environ.get("VITRAIL_BLENDER_ZIP_DIR"):
        pytest.fail(f"no extension zips in {FOLDER}", pytrace=False)
    pytest.skip("no extension zips built here (run: make blender-zip)", allow_module_level=True)


def _manifest(archive: zipfile.ZipFile) -> dict:
    """The zip's manifest, with what Blender's --split-platforms build wrote for this zip
    ([build.generated]: its one platform and its wheels) in place of the source's lists."""
    manifest = tomllib.loads(archive.read("blender_manifest.toml").decode())
    manifest.update(manifest.get("build", {}).get("generated", {}))
    return manifest


@pytest.mark.parametrize("path", ZIPS, ids=[p.name for p in ZIPS])
def test_each_zip_has_only_its_pythons_wheels(path):
    with zipfile.ZipFile(path) as archive:
        manifest = _manifest(archive)
        names = set(archive.namelist())
    bounds = (manifest["blender_version_min"], manifest.get("blender_version_max"))
    python = PYTHON_OF[bounds]
    wheels = [w.removeprefix("./") for w in manifest["wheels"]]
    assert wheels and set(wheels) <= names
    assert {n for n in names if n.endswith(".whl")} == set(wheels)
    for wheel in wheels:
        assert re.search(rf"-{python}-{python}-", wheel), f"{wheel} is not for {python}"
    assert len(manifest["platforms"]) == 1  # --split-platforms: one platform a zip
    assert (
        "LICENSE" in names
        and "GNU GENERAL PUBLIC LICENSE" in zipfile.ZipFile(path).read("LICENSE").decode()
    )
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]


def test_the_ranges_cover_every_blender_once():
    found = {}
    for path in ZIPS:
        with zipfile.ZipFile(path) as archive:
            m = _manifest(archive)
        key = (m["blender_version_min"], m.get("blender_version_max"))
        found.setdefault(key, set()).add(m["platforms"][0])
    assert set(found) == set(PYTHON_OF)
    # Every platform for both ranges (numba only where it has wheels: not Intel Macs).
    assert len({frozenset(p) for p in found.values()}) == 1
    assert found[("4.2.0", "5.1.0")] == {"linux-x64", "windows-x64", "macos-arm64", "macos-x64"}
