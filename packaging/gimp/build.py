#!/usr/bin/env python3
"""Build what a GIMP user installs: the plug-in folder with the engine bundled inside it.

    python3 packaging/gimp/build.py [--out build/gimp]

makes::

    build/gimp/
      vitrail-stained-glass/        <- copy this folder into GIMP 3's plug-ins folder
        vitrail-stained-glass.py    (executable)
        vitrail_gimp/               (the GIMP adapter)
        vitrail/                    (the engine, as in engine/vitrail)
      install.sh                    <- one-command install on Linux
      README.md
    build/gimp/vitrail-stained-glass-<version>.zip   (the three above, for any system)

Only the standard library is used, so any Python 3 builds it.
"""

from __future__ import annotations

import argparse
import re
import shutil
import stat
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PLUGIN = "vitrail-stained-glass"
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.pyo", ".*")


def engine_version() -> str:
    text = (REPO / "engine" / "vitrail" / "__init__.py").read_text()
    m = re.search(r'^__version__ = "([^"]+)"', text, re.M)
    return m.group(1) if m else "0"


def build(out: Path) -> Path:
    """Build into ``out`` (replacing what a previous build left) and return the zip."""
    folder = out / PLUGIN
    if folder.exists():
        shutil.rmtree(folder)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copytree(REPO / "gimp_plugin" / PLUGIN, folder, ignore=IGNORE)
    shutil.copytree(REPO / "engine" / "vitrail", folder / "vitrail", ignore=IGNORE)
    main = folder / f"{PLUGIN}.py"
    # GIMP runs plug-ins as programs: the main file must be executable, the rest must not
    # (GIMP would try to run any other executable it finds there too).
    for f in folder.rglob("*"):
        if f.is_file():
            f.chmod(0o644)
    main.chmod(0o755)
    for name in ("install.sh", "README.md"):
        shutil.copy2(REPO / "packaging" / "gimp" / name, out / name)
    (out / "install.sh").chmod(0o755)

    archive = out / f"{PLUGIN}-{engine_version()}.zip"
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as z:
        for f in sorted([out / "install.sh", out / "README.md", *folder.rglob("*")]):
            if f.is_dir():
                continue
            info = zipfile.ZipInfo.from_file(f, f.relative_to(out).as_posix())
            mode = f.stat().st_mode
            info.external_attr = (stat.S_IFREG | (mode & 0o777)) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, f.read_bytes())
    return archive


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=REPO / "build" / "gimp",
        help="output folder (default: build/gimp in the repository)",
    )
    args = parser.parse_args(argv)
    archive = build(args.out)
    print(f"built {args.out / PLUGIN} and {archive}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
