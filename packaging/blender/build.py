#!/usr/bin/env python3
"""Build the Blender extension zips: the add-on with the engine, scipy and numba inside.

    python packaging/blender/build.py [--output build/blender] [--wheels ~/.cache/vitrail/wheels]
    python packaging/blender/build.py --zip-for-bpy     # the Linux zip for this venv's bpy

makes, validated with the validator that ships in Blender (the ``bpy`` wheel), one zip per
Blender range (its Python) and platform, each holding only the wheels of its Python::

    build/blender/
      stage/blender4.2-5.0/vitrail/     the extension folder as it is zipped, for Blender
        blender_manifest.toml           4.2-5.0 (Python 3.11): version, Blender range and
        __init__.py, operators.py ...   wheels = [...] filled in; the add-on (blender_addon/)
        vitrail/                        the engine (engine/vitrail), vendored
        wheels/                         scipy (4 platforms), numba and llvmlite (3: no Intel
                                        Mac) for Python 3.11 only
        LICENSE
      stage/blender5.1/vitrail/         the same for Blender 5.1 and later (Python 3.13)
      vitrail-<version>-blender4.2-5.0-linux_x64.zip     one zip per range and platform
      vitrail-<version>-blender4.2-5.0-windows_x64.zip   (--split-platforms): 8 in all
      vitrail-<version>-blender4.2-5.0-macos_arm64.zip
      vitrail-<version>-blender4.2-5.0-macos_x64.zip
      vitrail-<version>-blender5.1-linux_x64.zip ...

Run it with the Python of the venv that has ``bpy`` (``make blender-zip``): the validator
and builder are Blender's own ``blender_ext.py``.  The wheels are downloaded once with
``pip download`` into the cache folder, outside the clone, and never committed.  Unchanged
inputs skip the build.
"""

from __future__ import annotations

import argparse
import glob
import hashlib
import importlib.util
import json
import os
import re
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ADDON = REPO / "blender_addon"
ENGINE = REPO / "engine" / "vitrail"
EXTENSION_ID = "vitrail"
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.pyo", ".*")

# One version of each wheel for every Blender: scipy 1.17 supports numpy 1.26.4 (Blender
# 4.2-5.0, Python 3.11) and numpy 2.x (Blender 5.1+, Python 3.13); numba 0.68 (with its
# llvmlite) supports numpy 1.22-2.5 and compiles the engine's inner loops.  numba has no
# wheels for Intel Macs any more: there the engine runs its numpy code.
WHEELS = {
    "scipy": ("1.17.1", ("linux-x64", "windows-x64", "macos-arm64", "macos-x64")),
    "numba": ("0.68.1", ("linux-x64", "windows-x64", "macos-arm64")),
    "llvmlite": ("0.50.0", ("linux-x64", "windows-x64", "macos-arm64")),
}
#: Blender ranges and the Python each runs: (name, Python, blender_version_min,
#: blender_version_max).  The max is the first version a zip does not support, as
#: Blender's manifest means it; None: no upper bound.
RANGES = (
    ("blender4.2-5.0", "3.11", "4.2.0", "5.1.0"),
    ("blender5.1", "3.13", "5.1.0", None),
)
# Blender platform -> pip --platform tags, oldest first, so the wheel runs on the oldest
# system Blender supports that scipy still builds for.
PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_12_0_arm64",),
    "macos-x64": ("macosx_10_14_x86_64", "macosx_14_0_x86_64"),
}
# The part of a wheel's platform tag that tells the platform apart.
WHEEL_SUFFIX = {
    "linux-x64": "x86_64.whl",
    "windows-x64": "win_amd64.whl",
    "macos-arm64": "arm64.whl",
    "macos-x64": "x86_64.whl",
}


def engine_version() -> str:
    """The version, from the package's one source (``vitrail/_version.py``, also read by
    setuptools)."""
    return runpy.run_path(str(REPO / "engine" / "vitrail" / "_version.py"))["__version__"]


def bpy_scripts() -> Path:
    """Blender's scripts folder inside the installed ``bpy`` wheel."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("bpy is not installed in this Python; run: make blender-venv")
    root = Path(list(spec.submodule_search_locations)[0])
    found = sorted(root.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise SystemExit(f"no blender_ext.py under {root}")
    return found[-1].parents[3]


def _find_wheel(cache: Path, package: str, python: str, platform: str) -> Path | None:
    cp = "cp" + python.replace(".", "")
    name = f"{package}-{WHEELS[package][0]}"
    for path in sorted(glob.glob(str(cache / f"{name}-{cp}-{cp}-*.whl"))):
        tag = path.rsplit("-", 1)[1]
        wanted = WHEEL_SUFFIX[platform]
        is_mac = "macosx" in tag
        if tag.endswith(wanted) and is_mac == platform.startswith("macos"):
            return Path(path)
    return None


def fetch_wheel(cache: Path, package: str, python: str, platform: str) -> Path:
    """``package``'s wheel for ``python`` on ``platform``, downloaded into ``cache`` if missing."""
    found = _find_wheel(cache, package, python, platform)
    if found is not None:
        return found
    cache.mkdir(parents=True, exist_ok=True)
    spec = f"{package}=={WHEELS[package][0]}"
    for tag in PLATFORMS[platform]:
        command = [
            sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
            "--only-binary=:all:", "--implementation", "cp", "--python-version", python,
            "--platform", tag, "--dest", str(cache), spec,
        ]  # fmt: skip
        if subprocess.run(command).returncode == 0:
            found = _find_wheel(cache, package, python, platform)
            if found is not None:
                return found
    raise SystemExit(f"no {spec} wheel for Python {python} on {platform}")


def _inputs_digest(wheels: list[Path]) -> str:
    digest = hashlib.sha256()
    for folder in (ADDON, ENGINE, Path(__file__).parent):
        for path in sorted(folder.rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(REPO)).encode())
                digest.update(path.read_bytes())
    digest.update((REPO / "LICENSE").read_bytes())
    digest.update(json.dumps([w.name for w in wheels]).encode())
    return digest.hexdigest()


def _manifest(version: str, wheels: list[Path], minimum: str, maximum: str | None) -> str:
    text = (ADDON / "blender_manifest.toml").read_text()
    text = re.sub(r"^version = .*$", f'version = "{version}"', text, count=1, flags=re.M)
    bounds = f'blender_version_min = "{minimum}"'
    if maximum is not None:
        bounds += f'\nblender_version_max = "{maximum}"'
    text, count = re.subn(r"^blender_version_min = .*$", bounds, text, count=1, flags=re.M)
    if count != 1:
        raise SystemExit("blender_manifest.toml lacks its blender_version_min line")
    listing = "wheels = [\n" + "".join(f'  "./wheels/{w.name}",\n' for w in wheels) + "]"
    text, count = re.subn(r"^# wheels = .*$", listing, text, count=1, flags=re.M)
    if count != 1:
        raise SystemExit("blender_manifest.toml lacks the '# wheels = ...' line to fill in")
    return text


def blender_ext(scripts: Path, *args: str) -> None:
    tool = scripts / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    tags = scripts / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    command = [sys.executable, str(tool), args[0], "--valid-tags", str(tags), *args[1:]]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        sys.stderr.write(result.stdout + result.stderr)
        raise SystemExit(f"blender_ext {args[0]} failed")


def _wheels(cache: Path, python: str) -> list[Path]:
    return [
        fetch_wheel(cache, package, python, plat)
        for plat in PLATFORMS
        for package, (_, platforms) in WHEELS.items()
        if plat in platforms
    ]


def _stage(output: Path, name: str, version: str, python: str, minimum, maximum, wheels):
    """The extension folder for one Blender range, with only its Python's wheels."""
    stage = output / "stage" / name / EXTENSION_ID
    if stage.exists():
        shutil.rmtree(stage)
    shutil.copytree(ADDON, stage, ignore=IGNORE)
    shutil.copytree(ENGINE, stage / "vitrail", ignore=IGNORE)
    shutil.copy2(REPO / "LICENSE", stage / "LICENSE")
    (stage / "wheels").mkdir()
    for wheel in wheels:
        # Hard links: the 35-60 MB wheels need no second copy on disk.
        try:
            os.link(wheel, stage / "wheels" / wheel.name)
        except OSError:
            shutil.copy2(wheel, stage / "wheels" / wheel.name)
    (stage / "blender_manifest.toml").write_text(_manifest(version, wheels, minimum, maximum))
    return stage


def build(output: Path, cache: Path) -> list[Path]:
    """Build (unless nothing changed) and validate; return the zips."""
    version = engine_version()
    wheels = {name: _wheels(cache, python) for name, python, _, _ in RANGES}
    digest = _inputs_digest([w for ws in wheels.values() for w in ws])
    stamp = output / ".inputs-digest"
    zips = sorted(output.glob(f"{EXTENSION_ID}-{version}-*.zip"))
    expected = len(PLATFORMS) * len(RANGES)
    if len(zips) == expected and stamp.exists() and stamp.read_text() == digest:
        print(f"extension zips up to date in {output}")
        return zips

    scripts = bpy_scripts()
    for old in zips:
        old.unlink()
    for name, python, minimum, maximum in RANGES:
        stage = _stage(output, name, version, python, minimum, maximum, wheels[name])
        blender_ext(scripts, "validate", str(stage))
        built = output / "stage" / name / "zips"
        shutil.rmtree(built, ignore_errors=True)
        built.mkdir(parents=True)
        blender_ext(scripts, "build", "--source-dir", str(stage), "--output-dir", str(built),
                    "--split-platforms")  # fmt: skip
        for archive in sorted(built.glob(f"{EXTENSION_ID}-{version}-*.zip")):
            platform = archive.name.removeprefix(f"{EXTENSION_ID}-{version}-")
            archive.replace(output / f"{EXTENSION_ID}-{version}-{name}-{platform}")
    zips = sorted(output.glob(f"{EXTENSION_ID}-{version}-*.zip"))
    if len(zips) != expected:
        raise SystemExit(f"expected {expected} zips in {output}, found {len(zips)}")
    for archive in zips:
        blender_ext(scripts, "validate", str(archive))
    stamp.write_text(digest)
    for archive in zips:
        print(f"{archive}  {archive.stat().st_size / 2**20:.0f} MiB")
    return zips


def zip_for(output: Path, blender: str, platform: str = "linux_x64") -> Path:
    """The zip of ``output`` for Blender version ``blender`` (e.g. "5.0.1") on ``platform``."""

    def key(v):
        return tuple(int(n) for n in re.findall(r"\d+", v)[:3])

    for name, _, minimum, maximum in RANGES:
        if key(minimum) <= key(blender) and (maximum is None or key(blender) < key(maximum)):
            found = sorted(output.glob(f"{EXTENSION_ID}-*-{name}-{platform}.zip"))
            if found:
                return found[-1]
            raise SystemExit(f"no {name} zip for {platform} in {output}; run: make blender-zip")
    raise SystemExit(f"Blender {blender} is older than any zip supports")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output", type=Path, default=REPO / "build" / "blender")
    parser.add_argument(
        "--wheels",
        type=Path,
        default=Path(os.environ.get("VITRAIL_WHEELS", "~/.cache/vitrail/wheels")).expanduser(),
        help="cache folder of downloaded wheels (outside the clone)",
    )
    parser.add_argument(
        "--zip-for-bpy",
        action="store_true",
        help="print the Linux zip for the bpy installed in this Python, and build nothing",
    )
    args = parser.parse_args(argv)
    if args.zip_for_bpy:
        import importlib.metadata

        print(zip_for(args.output.resolve(), importlib.metadata.version("bpy")))
        return 0
    build(args.output.resolve(), args.wheels.expanduser().resolve())
    return 0


if __name__ == "__main__":
    sys.exit(main())
