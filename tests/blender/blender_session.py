"""A fresh headless Blender session with the extension installed from its zip, as a user
would (Edit > Preferences > Get Extensions > Install from Disk), for the in-Blender scripts.

Import this module before anything else in the script: it points Blender's user folders at
a temporary directory (nothing lands in ``~/.config``) and makes Pillow and pypng
unimportable, because the engine's core must not need them inside Blender.
"""

import os
import shutil
import sys
import tempfile

# The user folder start() made itself, removed by exit(); the extension's scipy alone
# takes 180 MB there.
_MADE: list[str] = []


def block_modules(*names: str) -> None:
    """Make ``import name`` raise ImportError, as in a Blender that never had them."""
    for name in names:
        sys.modules[name] = None  # type: ignore[assignment]


def start(user_resources: str | None = None):
    """Import ``bpy`` with its user folders in ``user_resources`` (by default a new
    temporary folder, which :func:`exit` removes)."""
    if user_resources is None:
        folder = tempfile.mkdtemp(prefix="vitrail-blender-")
        _MADE.append(folder)
    else:
        folder = str(user_resources)
        os.makedirs(folder, exist_ok=True)
    os.environ["BLENDER_USER_RESOURCES"] = folder
    block_modules("PIL", "png")
    import bpy

    return bpy, folder


def install(bpy, zip_path: str):
    """Install and enable the extension zip; return the add-on's module."""
    import importlib

    result = bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True
    )
    if result != {"FINISHED"}:
        raise RuntimeError(f"installing {zip_path} gave {result}")
    module = importlib.import_module("bl_ext.user_default.vitrail")
    if not hasattr(bpy.types, "IMAGE_OT_vitrail_stained_glass"):
        raise RuntimeError("the extension installed but its operator is not registered")
    return module


def exit(code: int) -> None:
    """Leave at once, through os._exit (skipping the teardown noise of Blender as a module),
    after removing the temporary user folder."""
    sys.stdout.flush()
    sys.stderr.flush()
    for folder in _MADE:
        shutil.rmtree(folder, ignore_errors=True)
    os._exit(code)
