"""numba's compiled loops in the extension's user folder, so that they survive updates.

numba caches the engine's compiled inner loops beside their sources by default: inside the
extension's folder, which Blender empties on every update and reinstall, so each one paid
the first run's compile again (about 20 s).  The extension's user folder
(``bpy.utils.extension_path_user``) is kept across updates.  numba reads
``NUMBA_CACHE_DIR`` when it is imported, so this runs before the engine is (numba checks
each cached loop against its source file's contents, so an update that changes the engine's
loops still recompiles them).
"""

import os

import bpy

FOLDER = "numba-cache"


def use_user_folder(package: str) -> str | None:
    """Point numba's cache at the extension's user folder; return it, or None where it
    cannot be had (a user's own ``NUMBA_CACHE_DIR`` is kept; so is numba's default where
    the add-on is not installed as an extension)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    try:
        folder = bpy.utils.extension_path_user(package, path=FOLDER, create=True)
    except (ValueError, OSError):
        return None
    os.environ["NUMBA_CACHE_DIR"] = folder
    return folder
