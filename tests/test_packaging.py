"""What Python's packaging conventions promise: ``python -m vitrail``, one version for the
package, its metadata and the GIMP and Blender builds, ``py.typed``, the licence."""

import importlib.metadata
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import vitrail

REPO = Path(__file__).resolve().parents[1]
PACKAGE = Path(vitrail.__file__).parent


def _python_m_vitrail(*args, cwd):
    # PYTHONPATH as the test run has it (make test-oldest imports the engine from there).
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    return subprocess.run(
        [sys.executable, "-m", "vitrail", *args],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_python_m_vitrail_is_the_command_line(tmp_path, shapes):
    photo = tmp_path / "in.png"
    Image.fromarray((shapes * 255).astype(np.uint8)).save(photo)
    out = tmp_path / "out.png"
    done = _python_m_vitrail(
        "mosaic", str(photo), "-o", str(out), "--cell-size", "8", "--global-iterations", "2",
        "--local-sweeps", "1", "-q", cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert np.asarray(Image.open(out)).shape == (64, 64, 3)

    done = _python_m_vitrail("--help", cwd=tmp_path)
    assert done.returncode == 0
    assert done.stdout.startswith("usage: vitrail ")


def test_python_m_vitrail_passes_on_the_exit_status(tmp_path):
    done = _python_m_vitrail("mosaic", str(tmp_path / "missing.png"), "-o", "x.png", cwd=tmp_path)
    assert done.returncode == 2
    assert "missing.png" in done.stderr


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("build", ["packaging/gimp/build.py", "packaging/blender/build.py"])
def test_the_host_builds_take_the_packages_version(build):
    if not (REPO / build).is_file():
        pytest.skip(f"{build} is not beside these tests")
    assert _load(REPO / build).engine_version() == vitrail.__version__


def test_one_version_source():
    assert vitrail.__version__ == _load(PACKAGE / "_version.py").__version__
    # Nothing else in the engine, the add-ons or pyproject.toml assigns a version.
    assigned = re.compile(r'^\s*(__version__|version)\s*=\s*["\']\d', re.M)
    sources = [REPO / "pyproject.toml", *PACKAGE.rglob("*.py")]
    for folder in ("blender_addon", "gimp_plugin"):
        sources += (REPO / folder).rglob("*.py")
    for path in sources:
        if path.is_file() and path.name != "_version.py":
            assert not assigned.search(path.read_text(encoding="utf-8")), path


def test_installed_metadata_matches():
    try:
        dist = importlib.metadata.distribution("vitrail")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("vitrail is imported from its sources, not installed (PYTHONPATH)")
    assert dist.version == vitrail.__version__
    assert dist.metadata["License-Expression"] == "GPL-3.0-or-later"
    assert "Typing :: Typed" in dist.metadata.get_all("Classifier")
    urls = dict(u.split(", ", 1) for u in dist.metadata.get_all("Project-URL"))
    assert urls["Source"].startswith("https://github.com/")


def test_typed_package():
    # PEP 561: without the marker a type checker treats every result as Any.
    assert (PACKAGE / "py.typed").is_file()


def test_licence_is_the_gpl_version_declared():
    licence = REPO / "LICENSE"
    if not licence.is_file():
        pytest.skip("no LICENSE beside these tests")
    text = licence.read_text(encoding="utf-8")
    assert "GNU GENERAL PUBLIC LICENSE" in text and "Version 3, 29 June 2007" in text
    assert 'license = "GPL-3.0-or-later"' in (REPO / "pyproject.toml").read_text()


def test_the_api_reference_lists_every_public_name():
    api = REPO / "docs" / "api.rst"
    if not api.is_file():
        pytest.skip("docs/ is not beside these tests")
    listed = set(re.findall(r"^\.\. \w+:: vitrail\.(\w+)\s*$", api.read_text(), re.M))
    assert listed - {"contract", "process", "schema"} == set(vitrail.__all__)  # - modules


def test_the_long_description_links_absolutely():
    # README.md is the package index's page, where a relative link or picture breaks.
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)\s]+)", readme)
    assert targets, "README.md has no links"
    relative = [t for t in targets if not t.startswith("https://")]
    assert relative == []
    first_screen = "\n".join(readme.splitlines()[:12])
    assert "![" in first_screen and "pip install vitrail" in first_screen
