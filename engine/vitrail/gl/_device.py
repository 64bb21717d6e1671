"""GL devices: a context, its compiled programs and its limits, one per thread using GL."""

from __future__ import annotations

import atexit
import contextlib
import threading
from collections.abc import Iterator
from typing import Any

from ._context import GlUnavailable, Resources, create_context

__all__ = ["Device", "device", "release_device", "thread_scope"]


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


# A GL context is current in one thread only: the one that made it.  The main thread
# keeps one device for the process; any other thread (Blender runs operators in a worker
# thread, a host may use a thread pool) gets a device of its own, made on first use and
# released when its outermost :func:`thread_scope` ends (or by release_device()).
_device: Device | None = None
_failure: GlUnavailable | None = None
_local = threading.local()


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _make() -> Device:
    global _failure
    if _failure is not None:
        raise _failure
    try:
        return Device(create_context())
    except GlUnavailable as e:
        _failure = e  # no EGL here is no EGL in any thread
        raise


def device() -> Device:
    """This thread's device, made on first use; raises :class:`GlUnavailable` (remembered).

    The main thread's device lasts until :func:`release_device` or the end of the
    process; another thread's lasts until the end of its outermost :func:`thread_scope`.
    """
    global _device
    if _in_main_thread():
        if _device is None:
            _device = _make()
        return _device
    dev = getattr(_local, "device", None)
    if dev is None:
        dev = _local.device = _make()
    return dev


def release_device() -> None:
    """Release this thread's device (it is made again on next use)."""
    global _device
    if _in_main_thread():
        if _device is not None:
            _device.release()
            _device = None
        return
    dev = getattr(_local, "device", None)
    if dev is not None:
        _local.device = None
        dev.release()


@contextlib.contextmanager
def thread_scope() -> Iterator[None]:
    """A block of GL work: outside the main thread, the thread's device (if the block made
    one) is released when the outermost block ends, in the thread it is current in."""
    if _in_main_thread():
        yield
        return
    depth = getattr(_local, "depth", 0)
    _local.depth = depth + 1
    try:
        yield
    finally:
        _local.depth = depth
        if depth == 0:
            release_device()


atexit.register(release_device)
