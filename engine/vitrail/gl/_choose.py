"""Choosing the backend: ``auto`` falls back to the CPU (logged once), ``gl`` insists."""

from __future__ import annotations

import logging

from .._voronoi import CpuBackend
from ..schema import ParamError
from ._context import GlUnavailable

__all__ = ["choose_backend", "is_software", "render_effects"]

log = logging.getLogger("vitrail.gl")


def _unavailable(e: GlUnavailable) -> ParamError:
    return ParamError(f"backend: 'gl' cannot be used here: {e}")


_told = False


# Renderers that rasterise on the CPU cores: slower than the CPU backend (bench/bench_gpu.py).
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "swiftshader", "lavapipe")


def is_software(renderer: str) -> bool:
    """Whether the GL renderer string names a software rasteriser (Mesa's llvmpipe...)."""
    name = renderer.lower()
    return any(s in name for s in SOFTWARE_RENDERERS)


def choose_backend(name: str):
    """The backend for the ``backend`` parameter's value ``name`` (auto, cpu or gl).

    ``auto`` takes the GPU when an OpenGL 4.5 context can be made on real graphics
    hardware; a software rasteriser (Mesa's llvmpipe on a machine without a GPU) runs the
    same shaders on the CPU cores, slower than the CPU backend, so ``auto`` leaves it to
    ``gl`` (which the tests use).  Falling back is logged once.

    Raises
    ------
    ParamError
        For ``gl`` where no OpenGL 4.5 context can be made; the message says why and how
        to fix it.
    """
    global _told
    if name == "cpu":
        return CpuBackend()
    try:
        from ._backend import GlBackend

        backend = GlBackend()
    except GlUnavailable as e:
        if name == "gl":
            raise _unavailable(e) from None
        why = str(e)
    else:
        renderer = backend.ctx.info["GL_RENDERER"]
        if name == "gl" or not is_software(renderer):
            return backend
        why = f"OpenGL here is {renderer}, a software rasteriser (slower); backend='gl' uses it"
    if not _told:
        log.info("vitrail: using the CPU backend: %s", why)
        _told = True
    return CpuBackend()


def render_effects(pattern, params, scale: float):
    """The effects (section 5.2) drawn on the GPU, for ``backend='gl'``.

    Raises
    ------
    ParamError
        Where no OpenGL 4.5 context can be made.
    """
    from ._device import device
    from ._render import render_mosaic

    try:
        dev = device()
    except GlUnavailable as e:
        raise _unavailable(e) from None
    return render_mosaic(pattern, params, scale, dev=dev)
