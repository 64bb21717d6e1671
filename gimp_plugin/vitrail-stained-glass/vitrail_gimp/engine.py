"""Where the plug-in's engine runs: in GIMP's Python, or in an engine process beside it.

The plug-in itself needs only the standard library and ``gi``.  The engine needs numpy,
scipy and (for the command line's speed and its very mosaics) numba.  They come from, in
this order:

1. **The plug-in's own packages**: ``python-packages/<tag>/`` inside the plug-in folder,
   unpacked by the installer from the bundle's wheels for the exact Python GIMP runs
   (Linux distributions, the Flatpak, macOS).  It goes first on ``sys.path``.
2. **GIMP's Python itself**, when it has numpy, scipy and numba.
3. **An engine environment**: a separate Python that has them (Windows, where GIMP's
   MSYS2 Python cannot load PyPI's wheels; or anywhere the installer made one).  The
   engine then runs as a process of its own (:mod:`vitrail.process`) and pixels travel
   through pipes.  Found through ``$VITRAIL_ENGINE_PYTHON``, the ``engine-python.txt`` the
   installer writes into the plug-in folder, or the installer's default location.
4. GIMP's Python with numpy and scipy but no numba: the engine's numpy code, slower.

When none of these exists the filter still registers, and running it says which one
installer to run.  ``$VITRAIL_ENGINE`` (``auto``, ``in-process``, ``process``) forces a way,
for tests and benchmarks.

Everything here is standard library, shared with the bundle's ``install.py``.
"""

from __future__ import annotations

import importlib
import os
import platform
import sys
import sysconfig
from pathlib import Path

__all__ = [
    "ENGINE_PYTHON_FILE",
    "NoEngine",
    "choose",
    "default_engine_env",
    "engine_python",
    "environment_tag",
    "use_own_packages",
    "wheels_load",
]

#: Folder of the plug-in that holds unpacked packages, one subfolder per environment tag.
PACKAGES_FOLDER = "python-packages"
#: File of the plug-in folder naming the engine environment's Python (one line).
ENGINE_PYTHON_FILE = "engine-python.txt"
NEEDED = ("numpy", "scipy", "numba")


class NoEngine(Exception):
    """No Python with the engine's packages could be found; the message says what to run."""


def _machine() -> str:
    machine = platform.machine().lower()
    return {"amd64": "x86_64", "x64": "x86_64", "aarch64": "arm64"}.get(machine, machine)


def _system() -> str:
    if sys.platform == "win32":
        return "windows"
    if sys.platform == "darwin":
        return "macos"
    return sys.platform.rstrip("0123456789") or "unknown"


def environment_tag() -> str:
    """This Python's environment tag, e.g. ``cp313-linux-x86_64``: which unpacked wheels
    it can load (CPython version, system, processor)."""
    return f"cp{sys.version_info[0]}{sys.version_info[1]}-{_system()}-{_machine()}"


def wheels_load() -> bool:
    """Whether this Python can load PyPI's binary wheels.  GIMP's Windows build is an MSYS2
    Python (``mingw`` platform), which cannot load wheels built for python.org's."""
    if sys.implementation.name != "cpython":
        return False
    return "mingw" not in sysconfig.get_platform().lower()


def own_packages(plugin_dir: str | os.PathLike) -> Path:
    """The folder of unpacked packages for this very Python, inside ``plugin_dir``."""
    return Path(plugin_dir) / PACKAGES_FOLDER / environment_tag()


def use_own_packages(plugin_dir: str | os.PathLike) -> bool:
    """Put the plug-in's own packages for this Python first on ``sys.path``, if it has them."""
    folder = own_packages(plugin_dir)
    if not folder.is_dir():
        return False
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    return True


def default_engine_env(system: str | None = None, environ=os.environ) -> Path:
    """Where the installers create an engine environment (a venv) on ``system``."""
    system = system or _system()
    home = Path(environ.get("HOME") or environ.get("USERPROFILE") or Path.home())
    if system == "windows":
        base = Path(environ.get("LOCALAPPDATA") or home / "AppData" / "Local")
        return base / "vitrail" / "engine"
    if system == "macos":
        return home / "Library" / "Application Support" / "vitrail" / "engine"
    base = Path(environ.get("XDG_DATA_HOME") or home / ".local" / "share")
    return base / "vitrail" / "engine"


def venv_python(env: Path, system: str | None = None) -> Path:
    """The interpreter of the venv ``env``."""
    if (system or _system()) == "windows":
        return env / "Scripts" / "python.exe"
    return env / "bin" / "python3"


def engine_python(plugin_dir: str | os.PathLike, environ=os.environ) -> str | None:
    """The engine environment's Python, if one was set up, else None."""
    given = environ.get("VITRAIL_ENGINE_PYTHON")
    if given:
        return given
    recorded = Path(plugin_dir) / ENGINE_PYTHON_FILE
    if recorded.is_file():
        path = recorded.read_text(encoding="utf-8").strip()
        if path and Path(path).is_file():
            return path
    python = venv_python(default_engine_env(environ=environ))
    return str(python) if python.is_file() else None


def _have(*modules: str) -> bool:
    """Whether the modules import (a module found but broken counts as missing)."""
    for m in modules:
        try:
            importlib.import_module(m)
        except Exception:
            return False
    return True


# --- the two ways to run a job ------------------------------------------------------------


class InProcess:
    """The engine in GIMP's own Python."""

    where = "in GIMP's Python"

    def run(self, job, progress=None):
        from vitrail import process

        try:
            return process.run_job(job, progress)
        except Exception as e:
            raise process.as_engine_error(e) from None

    def close(self) -> None:
        pass


class InEngineProcess:
    """The engine in a process of its own, started from ``python``."""

    def __init__(self, python: str, plugin_dir: str | os.PathLike) -> None:
        from vitrail.process import EngineProcess

        self.where = f"in the engine process ({python})"
        self.process = EngineProcess(python, str(plugin_dir))

    def run(self, job, progress=None):
        return self.process.run(job, progress)

    def close(self) -> None:
        self.process.close()


def choose(plugin_dir: str | os.PathLike, environ=os.environ):
    """The engine to run jobs with (see the module's docstring for the order); raises
    :class:`NoEngine` with the message to show when there is none."""
    from .i18n import _

    use_own_packages(plugin_dir)
    forced = environ.get("VITRAIL_ENGINE", "auto")
    if forced not in ("auto", "in-process", "process"):
        raise NoEngine(
            _("VITRAIL_ENGINE={value!r}: use auto, in-process or process").format(value=forced)
        )
    in_process = _have("numpy", "scipy")
    compiled = _have("numba") or environ.get("VITRAIL_NUMBA") == "0"
    python = engine_python(plugin_dir, environ)
    if forced == "in-process" or (forced == "auto" and in_process and compiled):
        if not in_process:
            raise NoEngine(missing_message())
        return InProcess()
    if python is not None:
        return InEngineProcess(python, plugin_dir)
    if forced == "auto" and in_process:
        return InProcess()  # the numpy code: slower, same method
    raise NoEngine(missing_message())


def installer_command(system: str | None = None) -> str:
    """The one thing a user runs to set the engine up, in their system's words."""
    from .i18n import _

    system = system or _system()
    if system == "windows":
        return _("install.ps1 (right-click it, then 'Run with PowerShell')")
    if system == "macos":
        return _("install.command (double-click it)")
    if os.path.exists("/.flatpak-info"):
        return "sh install.sh --flatpak"
    return "sh install.sh"


def missing_message() -> str:
    """What to tell a user whose GIMP has no engine for the filter."""
    from .i18n import _

    missing = [m for m in NEEDED if not _have(m)]
    version = ".".join(map(str, sys.version_info[:2]))
    return _(
        "Stained Glass (Voronoi) needs its engine: GIMP's Python ({python}, "
        "Python {version}) lacks {missing}. Run {installer} from the "
        "folder you downloaded the plug-in in, then restart GIMP. It sets up numpy, scipy "
        "and numba for this GIMP without touching the rest of your system."
    ).format(
        python=sys.executable,
        version=version,
        missing=", ".join(missing),
        installer=installer_command(),
    )
