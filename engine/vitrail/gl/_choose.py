"""Choosing the backend: ``auto`` falls back to the CPU (logged once), ``gl`` insists."""

from __future__ import annotations

import logging

from .._schema import ParamError
from .._voronoi import CpuBackend
from ._context import GlUnavailable

__all__ = ["choose_backend"]

log = logging.getLogger("vitrail.gl")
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
            raise ParamError(f"backend: 'gl' cannot be used here: {e}") from None
        if not _told:
            log.info("vitrail: using the CPU backend: %s", e)
            _told = True
        return CpuBackend()
