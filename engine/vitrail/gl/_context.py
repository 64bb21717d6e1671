"""The one place that creates OpenGL contexts, and the loading of shader programs.

moderngl is imported here, lazily: the engine works without it, and only a run that asks
for the GL backend (or ``auto``) tries to import it.
"""

from __future__ import annotations

import logging
import re
from importlib import resources
from typing import Any

__all__ = ["GlUnavailable", "create_context", "load_source", "Resources"]

log = logging.getLogger("vitrail.gl")

# OpenGL 4.5 core: compute shaders, std430 storage buffers, doubles (ARB_gpu_shader_fp64).
REQUIRED_VERSION = 450

FIX = (
    "install the GL extra (pip install 'vitrail[gl]') and, on a machine without a GPU, "
    "Mesa's EGL (apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri); "
    "or choose backend='cpu'"
)


_INCLUDE = re.compile(r'^\s*#include\s+"(\w+)"\s*$')


class GlUnavailable(RuntimeError):
    """No OpenGL 4.5 context can be made here; the message says why and how to fix it."""


def create_context(*, share: Any = None) -> Any:
    """A headless OpenGL 4.5 core context (EGL), or the host's current one.

    Parameters
    ----------
    share : moderngl.Context, optional
        A context a host already has (Blender's, a window's): it is returned as it is,
        after checking its version.

    Returns
    -------
    moderngl.Context

    Raises
    ------
    GlUnavailable
        If moderngl is missing, EGL cannot make a context, or the context is older than
        OpenGL 4.5.
    """
    try:
        import moderngl
    except ImportError as e:
        raise GlUnavailable(f"moderngl is not installed ({e}); {FIX}") from None
    if share is not None:
        ctx = share
    else:
        try:
            ctx = moderngl.create_context(standalone=True, backend="egl", require=REQUIRED_VERSION)
        except Exception as e:  # moderngl raises plain Exceptions for missing EGL/drivers
            raise GlUnavailable(
                f"no headless OpenGL 4.5 context through EGL ({e}); {FIX}"
            ) from None
    if ctx.version_code < REQUIRED_VERSION:
        version = ctx.version_code
        if share is None:
            ctx.release()
        raise GlUnavailable(f"OpenGL {version / 100:.1f} is too old, 4.5 is needed; {FIX}")
    return ctx


def _shader_text(name: str) -> str:
    # The shaders live beside the GL code that runs them (vitrail/gl/shaders/).
    return (resources.files(__package__) / "shaders" / f"{name}.glsl").read_text()


def load_source(name: str) -> str:
    """The text of ``gl/shaders/<name>.glsl``, shipped with the package.

    A line ``#include "other"`` is replaced by ``gl/shaders/other.glsl`` (one level deep).
    """
    text = _shader_text(name)
    lines = []
    for line in text.splitlines():
        m = _INCLUDE.match(line)
        if m:
            lines.append(_shader_text(m[1]))
        else:
            lines.append(line)
    return "\n".join(lines)


def _with_defines(source: str, defines: dict[str, Any]) -> str:
    # The #version line must stay first; the stage and variant defines follow it.
    first, _, rest = source.partition("\n")
    lines = [f"#define {k} {v}" for k, v in defines.items()]
    return "\n".join([first, *lines, "#line 2", rest])


class Resources:
    """The GL objects one job creates, released together (explicitly, in reverse order).

    ``with Resources(ctx) as res: ...`` releases everything made through ``res`` when the
    block ends, also when it raises; moderngl's garbage collection is never relied on.
    """

    def __init__(self, ctx: Any) -> None:
        self.ctx = ctx
        self._objects: list[Any] = []

    def keep(self, obj: Any) -> Any:
        """Track ``obj`` for release; returns it."""
        self._objects.append(obj)
        return obj

    def program(self, name: str, **defines: Any) -> Any:
        """The vertex + fragment program of ``shaders/<name>.glsl``.

        One file holds both stages, selected by ``VERTEX_SHADER`` / ``FRAGMENT_SHADER``;
        ``defines`` pick a variant.
        """
        src = load_source(name)
        return self.keep(
            self.ctx.program(
                vertex_shader=_with_defines(src, {"VERTEX_SHADER": 1, **defines}),
                fragment_shader=_with_defines(src, {"FRAGMENT_SHADER": 1, **defines}),
            )
        )

    def compute(self, name: str, **defines: Any) -> Any:
        """The compute program of ``shaders/<name>.glsl``."""
        return self.keep(self.ctx.compute_shader(_with_defines(load_source(name), defines)))

    def __getattr__(self, factory: str) -> Any:
        # res.buffer(...), res.texture(...), res.framebuffer(...): made by the context, kept.
        make = getattr(self.ctx, factory)

        def tracked(*args: Any, **kw: Any) -> Any:
            return self.keep(make(*args, **kw))

        return tracked

    def release(self) -> None:
        """Release every kept object, newest first."""
        while self._objects:
            self._objects.pop().release()

    def __enter__(self) -> Resources:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
