"""Choosing the backend: ``auto`` falls back to the CPU (logged once), ``gl`` insists."""

from __future__ import annotations

import logging

from .._schema import ParamError
from .._voronoi import CpuBackend
from ._context import GlUnavailable

__all__ = ["choose_backend", "render_effects"]

log = logging.getLogger("vitrail.gl")


def _unavailable(e: GlUnavailable) -> ParamError:
    return ParamError(f"backend: 'gl' cannot be used here: {e}")


_told = False


def choose_backend(name: str):
    """The backend for the ``backend`` parameter's value ``name`` (auto, cpu or gl).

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

        return GlBackend()
    except GlUnavailable as e:
        if name == "gl":
            raise _unavailable(e) from None
        if not _told:
            log.info("vitrail: using the CPU backend: %s", e)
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
