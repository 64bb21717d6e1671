#!/usr/bin/env python3
"""Check the sdist as a packager uses it: build it, build the wheel from it, unpack it in a
temporary folder, install it into a fresh venv and run its own tests there.

    python packaging/check_sdist.py [--keep DIR] [pytest arguments ...]

Steps, each of which fails the check:

1. ``python -m build`` makes the sdist, then the wheel *from the sdist* (as pip does).
2. The sdist holds the whole project (``SDIST_MUST_HOLD``: tests with their conftest.py,
   synthetic.py and data, the GIMP and Blender adapters, packaging, CHANGELOG, LICENSE);
   the wheel holds the engine with ``py.typed``, its data and shaders, and the licence.
3. The unpacked sdist's tests are all collected without an error, from the installed
   package (not the unpacked sources).
4. ``FAST_TESTS`` (or the pytest arguments given) pass.  The whole suite runs the optimiser
   many times; the chosen files cover the package's import, schema, pixels, command line,
   SVG, doctests and the GIMP and Blender adapters' pure-Python parts in about a minute.

Needs the ``build`` package (the ``dev`` extra) and the network or a wheel cache for the
fresh venv's dependencies.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tarfile
import tempfile
import venv
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

SDIST_MUST_HOLD = (
    "LICENSE",
    "README.md",
    "CHANGELOG.md",
    "Makefile",
    "pyproject.toml",
    "engine/vitrail/__init__.py",
    "engine/vitrail/py.typed",
    "engine/vitrail/data/chelsea.png",
    "tests/conftest.py",
    "tests/synthetic.py",
    "tests/data/paper_mode.json",
    "tests/gimp/conftest.py",
    "tests/blender/run_checks.py",
    "gimp_plugin/vitrail-stained-glass/vitrail-stained-glass.py",
    "gimp_plugin/vitrail-stained-glass/vitrail_gimp/engine.py",
    "blender_addon/__init__.py",
    "blender_addon/blender_manifest.toml",
    "packaging/gimp/build.py",
    "packaging/blender/build.py",
    "mk/blender.mk",
    "docs/conf.py",
)
WHEEL_MUST_HOLD = (
    "vitrail/__init__.py",
    "vitrail/__main__.py",
    "vitrail/_version.py",
    "vitrail/py.typed",
    "vitrail/data/chelsea.png",
    "vitrail/gl/shaders/cones.glsl",
)
FAST_TESTS = (
    "tests/test_packaging.py",
    "tests/test_doctests.py",
    "tests/test_host_neutral.py",
    "tests/test_schema.py",
    "tests/test_pixels.py",
    "tests/test_svg.py",
    "tests/test_cli.py",
    "tests/gimp/test_adapter.py",
    "tests/gimp/test_installer.py",
    "tests/gimp/test_bundle.py",
    "tests/blender/test_pixel_layout.py",
)


def run(command: list[str], **kwargs) -> subprocess.CompletedProcess:
    print("+", " ".join(map(str, command)), flush=True)
    return subprocess.run(command, check=True, **kwargs)


def check_contents(sdist: Path, wheel: Path) -> None:
    with tarfile.open(sdist) as tar:
        root = tar.getnames()[0].split("/")[0]
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    missing = [n for n in SDIST_MUST_HOLD if n not in names]
    stray = sorted(n for n in names if "__pycache__" in n or n.endswith(".pyc"))
    with zipfile.ZipFile(wheel) as z:
        in_wheel = set(z.namelist())
    missing += [f"(wheel) {n}" for n in WHEEL_MUST_HOLD if n not in in_wheel]
    if not any(n.endswith(".dist-info/licenses/LICENSE") for n in in_wheel):
        missing.append("(wheel) *.dist-info/licenses/LICENSE")
    stray += sorted(n for n in in_wheel if n.startswith(("tests/", "gimp_plugin/")))
    if missing or stray:
        raise SystemExit(f"{root}: missing {missing}; should not be there {stray}")
    print(f"{sdist.name}: {len(names)} files, {sdist.stat().st_size / 1e6:.2f} MB; "
          f"{wheel.name}: {len(in_wheel)} files, {wheel.stat().st_size / 1e6:.2f} MB")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="work in DIR and keep it (else a temp dir)")
    args, pytest_args = parser.parse_known_args(argv)
    with tempfile.TemporaryDirectory(prefix="vitrail-sdist-") as tmp:
        work = args.keep.resolve() if args.keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        dist = work / "dist"
        run([sys.executable, "-m", "build", "--outdir", str(dist), str(REPO)],
            stdout=subprocess.DEVNULL)  # fmt: skip
        (sdist,) = dist.glob("vitrail-*.tar.gz")
        (wheel,) = dist.glob("vitrail-*.whl")
        check_contents(sdist, wheel)

        with tarfile.open(sdist) as tar:
            tar.extractall(work / "unpacked", filter="data")
        (source,) = (work / "unpacked").iterdir()
        env = work / "venv"
        venv.create(env, with_pip=True)
        python = env / "bin" / "python"
        run([str(python), "-m", "pip", "install", "--quiet", f"{sdist}[test]"])
        # The tests must see the installed package, never the unpacked sources.
        where = run(
            [str(python), "-c", "import vitrail; print(vitrail.__file__)"],
            cwd=source, capture_output=True, text=True,
        ).stdout.strip()  # fmt: skip
        if not Path(where).is_relative_to(env):
            raise SystemExit(f"the tests would import vitrail from {where}, not the venv")

        pytest = [str(python), "-m", "pytest", "-p", "no:cacheprovider"]
        # addopts cleared: one -q, so pytest ends with "N tests collected ...".
        collected = subprocess.run([*pytest, "-o", "addopts=", "--collect-only", "-q"],
                                   cwd=source, capture_output=True, text=True)  # fmt: skip
        tail = collected.stdout.strip().splitlines()[-1:] or ["(nothing)"]
        print("collected from the unpacked sdist:", tail[0])
        if collected.returncode != 0:
            sys.stdout.write(collected.stdout[-6000:] + collected.stderr[-2000:])
            raise SystemExit("the unpacked sdist's tests do not all collect")
        return subprocess.run([*pytest, *(pytest_args or FAST_TESTS)], cwd=source).returncode


if __name__ == "__main__":
    sys.exit(main())
