#!/usr/bin/env python3
"""Build what a GIMP user installs: the plug-in folder with the engine inside, its
installers, and per platform the wheels of numpy, scipy and numba for the Python that
platform's GIMP runs.

    python3 packaging/gimp/build.py [--out build/gimp] [--platform linux-x86_64 ...]
                                    [--environments cp313-linux-x86_64,...] [--no-wheels]

makes::

    build/gimp/
      vitrail-stained-glass/          the plug-in folder (what GIMP loads)
        vitrail-stained-glass.py      (executable)
        vitrail_gimp/                 (the GIMP adapter, standard library + gi only)
        vitrail/                      (the engine's modules the filter runs, from engine/vitrail)
        LICENSE                       (GPL-3.0-or-later)
        locale/vitrail-stained-glass.pot  (the gettext template; only English ships)
      install.py                      the installer (any Python 3.8+, standard library)
      install.sh, install.ps1, install.command   its launchers: Linux, Windows, macOS
      README.md
      vitrail-stained-glass-<version>.zip                    no wheels (any system)
      vitrail-stained-glass-<version>-<platform>.zip         the above + wheels/<tag>/

The wheels per platform (``ENVIRONMENTS``) follow the Pythons GIMP's own builds ship,
found in their build scripts (see packaging/gimp/README.md): Linux distributions and the
Flatpak run CPython 3.12-3.14 (the Flatpak: 3.12 for GIMP 3.0 on GNOME 48, 3.13 for 3.0.6+
and 3.2 on freedesktop 25.08); macOS GIMP 3.0 and 3.2 bundle MacPorts' Python 3.10;
Windows GIMP bundles MSYS2's Python, which loads no PyPI wheel, so the Windows zip carries
python.org wheels for the engine environment the installer makes (3.12-3.14).  pip
resolves each set (numpy, scipy, numba and llvmlite) for its Python; they are downloaded
once into the cache folder, outside the clone.
"""

from __future__ import annotations

import argparse
import ast
import os
import re
import runpy
import shutil
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
PLUGIN = "vitrail-stained-glass"
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.pyo", ".*")
INSTALLERS = ("install.py", "install.sh", "install.ps1", "install.command", "README.md")
#: Engine files the filter never imports, left out of the bundle: the command line and its
#: image and video I/O, animation, SVG export, the GL backend (GIMP's Python has no moderngl;
#: ``backend=auto`` then runs on the CPU) and the command line's sample photo.
#: tests/gimp/test_bundle.py runs jobs on what is left.
ENGINE_LEFT_OUT = (
    "__main__.py", "cli", "_animate.py", "_svg.py", "gl", "data",
)  # fmt: skip
PACKAGES = ("numpy", "scipy", "numba")
#: The engine's own lower bounds (pyproject.toml), so pip never falls back to older sets.
CONSTRAINTS = ("numpy>=1.26", "scipy>=1.11", "numba>=0.59")

#: Bundle platform -> the environment tags (``vitrail_gimp.engine.environment_tag``) whose
#: wheels it carries.
ENVIRONMENTS = {
    "linux-x86_64": ("cp312-linux-x86_64", "cp313-linux-x86_64", "cp314-linux-x86_64"),
    "macos": ("cp310-macos-arm64", "cp310-macos-x86_64"),
    "windows-x86_64": ("cp312-windows-x86_64", "cp313-windows-x86_64", "cp314-windows-x86_64"),
}
#: System and processor of a tag -> pip's platform tags, newest first (pip takes any).
PIP_PLATFORMS = {
    "linux-x86_64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
    # GIMP 3 needs macOS 11; scipy's arm64 wheels need 12 or newer.
    "macos-arm64": ("macosx_11_0_arm64", "macosx_12_0_arm64"),
    "macos-x86_64": (
        "macosx_11_0_x86_64",
        "macosx_10_15_x86_64",
        "macosx_10_14_x86_64",
        "macosx_10_13_x86_64",
        "macosx_10_9_x86_64",
    ),
    "windows-x86_64": ("win_amd64",),
}


def engine_version() -> str:
    """The version, from the package's one source (``vitrail/_version.py``, also read by
    setuptools)."""
    return runpy.run_path(str(REPO / "engine" / "vitrail" / "_version.py"))["__version__"]


def fetch_wheels(cache: Path, tag: str) -> list[Path]:
    """The wheels of numpy, scipy and numba (with llvmlite) for the environment ``tag``,
    downloaded once into ``cache/<tag>``.  Where numba has no wheel (Intel Macs) the set
    is numpy and scipy: the engine runs its numpy code there."""
    folder = cache / tag
    done = folder / ".complete"
    if done.is_file():
        return sorted(folder.glob("*.whl"))
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    m = re.fullmatch(r"cp(\d)(\d+)-(\w+)-(\w+)", tag)
    if not m:
        raise SystemExit(f"not an environment tag: {tag}")
    python = f"{m.group(1)}.{m.group(2)}"
    platforms = PIP_PLATFORMS[f"{m.group(3)}-{m.group(4)}"]
    command = [
        sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
        "--only-binary=:all:", "--implementation", "cp", "--python-version", python,
        "--abi", f"cp{m.group(1)}{m.group(2)}", "--dest", str(folder),
    ]  # fmt: skip
    for p in platforms:
        command += ["--platform", p]
    for packages in (CONSTRAINTS, CONSTRAINTS[:2]):
        if subprocess.run([*command, *packages]).returncode == 0:
            if packages != CONSTRAINTS:
                print(f"{tag}: no numba wheel; this set has numpy and scipy only")
            done.write_text(" ".join(packages) + "\n")
            return sorted(folder.glob("*.whl"))
    raise SystemExit(f"pip could not download {', '.join(PACKAGES)} for {tag}")


def _link_or_copy(source: Path, target: Path) -> None:
    try:
        os.link(source, target)  # the wheels are 10-60 MB each: no second copy on disk
    except OSError:
        shutil.copy2(source, target)


def stage(out: Path) -> None:
    """The plug-in folder and the installers in ``out``, replacing an older build's."""
    folder = out / PLUGIN
    if folder.exists():
        shutil.rmtree(folder)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copytree(REPO / "gimp_plugin" / PLUGIN, folder, ignore=IGNORE)
    engine = REPO / "engine" / "vitrail"

    def leave_out(directory, names):
        top = [n for n in names if n in ENGINE_LEFT_OUT] if Path(directory) == engine else []
        return set(IGNORE(directory, names)) | set(top)

    shutil.copytree(engine, folder / "vitrail", ignore=leave_out)
    # The GPL's text travels with the plug-in, into every profile it is installed in.
    shutil.copy2(REPO / "LICENSE", folder / "LICENSE")
    # GIMP binds the translation domain to locale/ (vitrail_gimp/i18n.py): it must exist.
    write_template(folder, folder / "locale" / f"{PLUGIN}.pot", engine_version())
    # GIMP runs plug-ins as programs: the main file must be executable, the rest must not
    # (GIMP would try to run any other executable it finds there too).
    for f in folder.rglob("*"):
        if f.is_file():
            f.chmod(0o644)
    (folder / f"{PLUGIN}.py").chmod(0o755)
    for name in INSTALLERS:
        shutil.copy2(HERE / name, out / name)
    for name in ("install.sh", "install.command", "install.py"):
        (out / name).chmod(0o755)


def _po_quote(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def translatable_strings(plugin: Path) -> dict[str, list[str]]:
    """Every string the plug-in translates -> where it comes from: the ``_("...")`` and
    ``N_("...")`` calls of its files, and the engine parameters' labels, help and choices
    as GIMP's arguments carry them (they pass through ``_`` when declared)."""
    found: dict[str, list[str]] = {}
    for path in sorted(plugin.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Call)
                and getattr(node.func, "id", None) in ("_", "N_")
                and node.args
                and isinstance(node.args[0], ast.Constant)
                and isinstance(node.args[0].value, str)
            ):
                where = f"{path.relative_to(plugin).as_posix()}:{node.lineno}"
                found.setdefault(node.args[0].value, []).append(where)
    sys.path[:0] = [str(plugin), str(REPO / "engine")]
    try:
        from vitrail_gimp import arguments

        import vitrail
        import vitrail.schema

        for a in arguments.engine_arguments(vitrail.SCHEMA):
            texts = [a.label, a.help] + [t for _, *pair in a.choices for t in pair]
            for text in texts:
                found.setdefault(text, []).append(f"vitrail/schema.py ({a.engine_name})")
        for group, title in vitrail.schema.GROUP_TITLES.items():  # the dialog's frames
            found.setdefault(title, []).append(f"vitrail/schema.py (group {group})")
        for preset in vitrail.PRESETS:  # the dialog's preset list
            for text in (preset.label, preset.help):
                found.setdefault(text, []).append(f"vitrail/schema.py (preset {preset.nick})")
    finally:
        del sys.path[:2]
    return found


def write_template(plugin: Path, target: Path, version: str) -> None:
    """The gettext template (``.pot``) of the plug-in's strings; only English ships."""
    lines = [
        "# Translations template of the vitrail-stained-glass GIMP plug-in.",
        "# This file is distributed under the same licence as vitrail (GPL-3.0-or-later).",
        'msgid ""',
        'msgstr ""',
        f'"Project-Id-Version: vitrail {version}\\n"',
        '"MIME-Version: 1.0\\n"',
        '"Content-Type: text/plain; charset=UTF-8\\n"',
        '"Content-Transfer-Encoding: 8bit\\n"',
        "",
    ]
    for text, where in translatable_strings(plugin).items():
        lines += [f"#: {w}" for w in dict.fromkeys(where)]
        if "{" in text:
            lines.append("#, python-brace-format")
        lines += [f"msgid {_po_quote(text)}", 'msgstr ""', ""]
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text("\n".join(lines), encoding="utf-8")


def _zip(archive: Path, root: Path, files: list[Path]) -> Path:
    tmp = archive.with_name(archive.name + ".part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for f in sorted(files):
            info = zipfile.ZipInfo.from_file(f, f.relative_to(root).as_posix())
            info.external_attr = (stat.S_IFREG | (f.stat().st_mode & 0o777)) << 16
            # Wheels are zips already: storing them is as small and much faster.
            info.compress_type = zipfile.ZIP_STORED if f.suffix == ".whl" else zipfile.ZIP_DEFLATED
            with open(f, "rb") as src, z.open(info, "w") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
    tmp.replace(archive)
    return archive


def build(
    out: Path, platforms: list[str], cache: Path, environments: list[str] | None = None
) -> list[Path]:
    """Build into ``out`` and return the zips.  ``environments`` narrows the wheels to those
    tags (the tests fetch only what their GIMP runs)."""
    stage(out)
    version = engine_version()
    base = [out / name for name in INSTALLERS]
    plugin_files = [f for f in (out / PLUGIN).rglob("*") if f.is_file()]
    zips = [_zip(out / f"{PLUGIN}-{version}.zip", out, base + plugin_files)]
    wheels_dir = out / "wheels"
    shutil.rmtree(wheels_dir, ignore_errors=True)
    for platform in platforms:
        tags = [t for t in ENVIRONMENTS[platform] if environments is None or t in environments]
        if environments is not None:
            tags += [t for t in environments if t not in tags and _platform_of(t) == platform]
        wheel_files = []
        for tag in tags:
            (wheels_dir / tag).mkdir(parents=True, exist_ok=True)
            for wheel in fetch_wheels(cache, tag):
                target = wheels_dir / tag / wheel.name
                _link_or_copy(wheel, target)
                wheel_files.append(target)
        if tags:
            archive = out / f"{PLUGIN}-{version}-{platform}.zip"
            zips.append(_zip(archive, out, base + plugin_files + wheel_files))
    return zips


def _platform_of(tag: str) -> str:
    system, machine = tag.split("-")[1:]
    return "macos" if system == "macos" else f"{system}-{machine}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "build" / "gimp")
    parser.add_argument(
        "--platform",
        action="append",
        choices=sorted(ENVIRONMENTS),
        help="bundles to build with wheels (default: all)",
    )
    parser.add_argument("--environments", help="only these environment tags, comma-separated")
    parser.add_argument("--no-wheels", action="store_true", help="only the zip without wheels")
    parser.add_argument(
        "--wheels",
        type=Path,
        default=Path(os.environ.get("VITRAIL_WHEELS", "~/.cache/vitrail/wheels")).expanduser()
        / "gimp",
        help="cache folder of downloaded wheels (outside the clone)",
    )
    args = parser.parse_args(argv)
    environments = args.environments.split(",") if args.environments else None
    platforms = [] if args.no_wheels else args.platform or sorted(ENVIRONMENTS)
    if environments and not args.platform:
        platforms = sorted({_platform_of(t) for t in environments})
    for archive in build(args.out, platforms, args.wheels, environments):
        print(f"{archive}  {archive.stat().st_size / 2**20:.1f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
