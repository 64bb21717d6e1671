"""What the engine needs from GIMP's Python, and what to tell a user who lacks it.

GIMP ships its own Python on Windows, macOS and in the Flatpak; numpy and scipy are often
missing there.  The plug-in must still register (so the menu entry and its arguments exist,
and GIMP's cached registration stays right once the packages are installed) and then say
exactly what to install instead of printing a traceback.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys

__all__ = ["install_hint", "load_schema", "missing_modules"]

#: Modules the engine imports, with the name pip and Debian know them by.
NEEDED = (("numpy", "numpy", "python3-numpy"), ("scipy", "scipy", "python3-scipy"))


def missing_modules() -> list[str]:
    """The pip names of the needed modules that cannot be imported."""
    missing = []
    for module, pip_name, _ in NEEDED:
        try:
            importlib.import_module(module)
        except ImportError:
            missing.append(pip_name)
    return missing


def install_hint(missing: list[str]) -> str:
    """A message naming the missing packages and the command that installs them for this
    very Python."""
    names = " and ".join(missing)
    python = sys.executable or "python3"
    version = ".".join(map(str, sys.version_info[:2]))
    lines = [
        f"Stained Glass (Voronoi) needs the Python package{'s' if len(missing) > 1 else ''} "
        f"{names} in GIMP's Python ({python}, Python {version}).",
    ]
    if os.path.exists("/.flatpak-info"):
        lines.append(
            "GIMP runs as a Flatpak; install them with:\n"
            "  flatpak run --command=python3 org.gimp.GIMP -m pip install --user "
            + " ".join(missing)
        )
    elif sys.platform.startswith("linux") and python.startswith("/usr/"):
        debs = " ".join(d for _, p, d in NEEDED if p in missing)
        lines.append(f"Install them with your package manager, e.g.\n  sudo apt install {debs}")
    else:
        lines.append(
            "Install them into that Python, e.g.\n"
            f'  "{python}" -m pip install {" ".join(missing)}\n'
            "(see 'Windows and macOS' in the plug-in's README for details)."
        )
    lines.append("Then restart GIMP.")
    return "\n".join(lines)


def load_schema():
    """The engine's ``SCHEMA``, even when numpy or scipy is missing.

    ``import vitrail`` needs numpy; the schema module itself needs only the standard
    library, so without numpy it is loaded on its own from the engine's folder.
    """
    try:
        import vitrail

        return vitrail.SCHEMA
    except ImportError:
        spec = importlib.util.find_spec("vitrail")
        if spec is None or not spec.submodule_search_locations:
            raise
        path = os.path.join(list(spec.submodule_search_locations)[0], "_schema.py")
        schema_spec = importlib.util.spec_from_file_location("vitrail_schema_alone", path)
        module = importlib.util.module_from_spec(schema_spec)
        sys.modules[schema_spec.name] = module  # dataclasses look their module up here
        schema_spec.loader.exec_module(module)
        return module.SCHEMA
