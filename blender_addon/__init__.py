"""Vitrail for Blender: Voronoi stained-glass mosaics of images and rendered frames.

This file only registers (after pointing numba's cache at the extension's user folder,
``numba_cache``, before the engine is imported).  The operator is in ``operators``, the
panels in ``panels``, the properties (generated from the engine's schema) in
``properties``, render post-processing in ``render`` and the function for scripts,
:func:`stained_glass`, in ``api``.
"""

import bpy

from . import numba_cache

# Before anything imports the engine (and with it numba), which reads it at import.
numba_cache.use_user_folder(__package__)

from . import api, operators, panels, properties, render  # noqa: E402
from .api import stained_glass  # noqa: E402

__all__ = ["register", "stained_glass", "unregister"]

classes = (
    properties.VitrailSettings,
    operators.IMAGE_OT_vitrail_stained_glass,
    panels.IMAGE_PT_vitrail_stained_glass,
    panels.RENDER_PT_vitrail_stained_glass,
)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.vitrail = bpy.props.PointerProperty(type=properties.VitrailSettings)
    bpy.types.IMAGE_MT_image.append(operators.menu_entry)
    render.register()


def unregister():
    render.unregister()
    bpy.types.IMAGE_MT_image.remove(operators.menu_entry)
    del bpy.types.Scene.vitrail
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
    api.forget_originals()
