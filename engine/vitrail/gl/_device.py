"""The process's GL device: one context, its compiled programs, and its limits."""

from __future__ import annotations

import atexit
from typing import Any

from ._context import GlUnavailable, Resources, create_context

__all__ = ["Device", "device", "release_device"]


class Device:
    """A context and the programs compiled for it (compiled once, kept until release)."""

    def __init__(self, ctx: Any) -> None:
        self.ctx = ctx
        self._programs = Resources(ctx)
        self._cache: dict[tuple, Any] = {}
        self.max_size = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        # Bound after our draws when the context had nothing bound: a released framebuffer
        # must never stay bound (moderngl rebinds the current one when it makes another).
        self.rest = self._programs.simple_framebuffer((1, 1))

    def program(self, name: str, **defines: Any) -> Any:
        """The vertex + fragment program ``name`` (see :meth:`Resources.program`), cached."""
        key = ("program", name, tuple(sorted(defines.items())))
        if key not in self._cache:
            self._cache[key] = self._programs.program(name, **defines)
        return self._cache[key]

    def compute(self, name: str, **defines: Any) -> Any:
        """The compute program ``name``, cached."""
        key = ("compute", name, tuple(sorted(defines.items())))
        if key not in self._cache:
            self._cache[key] = self._programs.compute(name, **defines)
        return self._cache[key]

    def check(self, where: str) -> None:
        """Raise if GL recorded an error (a bug here, not the user's)."""
        error = self.ctx.error
        if error != "GL_NO_ERROR":
            raise RuntimeError(f"OpenGL error {error} after {where}")

    def release(self) -> None:
        """Release the programs, then the context."""
        self._cache.clear()
        self._programs.release()
        self.ctx.release()


_device: Device | None = None
_failure: GlUnavailable | None = None


def device() -> Device:
    """The shared device, made on first use; raises :class:`GlUnavailable` (remembered)."""
    global _device, _failure
    if _device is None:
        if _failure is not None:
            raise _failure
        try:
            _device = Device(create_context())
        except GlUnavailable as e:
            _failure = e
            raise
    return _device


def release_device() -> None:
    """Release the shared device (it is made again on next use)."""
    global _device
    if _device is not None:
        _device.release()
        _device = None


atexit.register(release_device)
