"""An update of the extension keeps numba's compiled loops (``make test-blender``).

The extension points numba's cache at its user folder (``bpy.utils.extension_path_user``),
which Blender keeps across updates, while it empties the extension's own folder.  So the
first run after an update loads the compiled loops instead of compiling them again.

Two Blender processes on one user folder: the first installs the zip and runs the operator
(numba compiles and writes its cache); the second installs the same extension as version
+0.0.1 (an update: Blender replaces the extension's folder) and runs it again.
"""

import importlib.metadata
import importlib.util
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

if importlib.util.find_spec("bpy") is None:
    pytest.skip("bpy is not installed here (run: make test-blender)", allow_module_level=True)

from test_blender import _zip_path  # noqa: E402

HERE = Path(__file__).parent


def bumped(zip_path: Path, folder: Path) -> tuple[Path, str]:
    """A copy of ``zip_path`` whose manifest says the next patch version: an update."""
    with zipfile.ZipFile(zip_path) as source:
        (name,) = [n for n in source.namelist() if n.endswith("blender_manifest.toml")]
        manifest = source.read(name).decode()
        line = next(x for x in manifest.splitlines() if x.startswith("version = "))
        major, minor, patch = line.split('"')[1].split(".")
        version = f"{major}.{minor}.{int(patch) + 1}"
        target = folder / zip_path.name.replace(line.split('"')[1], version)
        with zipfile.ZipFile(target, "w") as out:
            for info in source.infolist():
                data = source.read(info)
                if info.filename == name:
                    data = manifest.replace(line, f'version = "{version}"').encode()
                out.writestr(info, data)
    return target, version


def run_session(zip_path: Path, user: Path, out: Path) -> dict:
    environ = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "VITRAIL_NUMBA")}
    command = [sys.executable, str(HERE / "update_checks.py"), str(zip_path), str(user), str(out)]
    done = subprocess.run(command, env=environ, capture_output=True, text=True, timeout=600)
    if done.returncode != 0 or not out.exists():
        pytest.fail(
            f"Blender run failed (exit {done.returncode}):\n{(done.stdout + done.stderr)[-4000:]}"
        )
    return json.loads(out.read_text())


def test_an_update_does_not_recompile(tmp_path):
    first_zip = _zip_path()
    update_zip, version = bumped(first_zip, tmp_path)
    user = tmp_path / "blender-user"
    first = run_session(first_zip, user, tmp_path / "first.json")
    second = run_session(update_zip, user, tmp_path / "second.json")
    (tmp_path / "timings.txt").write_text(
        f"first {first['seconds']:.1f} s, after the update {second['seconds']:.1f} s\n"
    )
    print(
        f"operator: first run {first['seconds']:.1f} s, after the update {second['seconds']:.1f} s"
    )

    assert first["result"] == second["result"] == ["FINISHED"]
    assert first["compiled_loops"] and second["compiled_loops"]
    # The cache is in the extension's user folder, not in the extension's own folder.
    assert first["cache_dir"].startswith(first["user_dir"])
    assert not first["cache_in_extension_dir"]
    assert first["cache_misses"] > 0 and first["cache_files"], "the first run compiled nothing"
    # The second install was an update: a new version in a new folder at the same place.
    assert second["version"] == version
    assert second["extension_dir"] == first["extension_dir"]
    # ... and it loaded every loop from the cache: no compile, no file rewritten.
    assert second["cache_dir"] == first["cache_dir"]
    assert second["cache_misses"] == 0 and second["cache_hits"] > 0
    assert second["cache_files"] == first["cache_files"]
