"""The OpenGL backend (moderngl, headless through EGL where there is no window).

Importing this package does not import moderngl; making a context does.
"""

from ._backend import GlBackend
from ._choose import choose_backend, render_effects
from ._context import GlUnavailable, create_context
from ._device import device, release_device, thread_scope
from ._render import render_mosaic

__all__ = [
    "GlBackend",
    "GlUnavailable",
    "choose_backend",
    "create_context",
    "device",
    "release_device",
    "render_effects",
    "render_mosaic",
    "thread_scope",
]
