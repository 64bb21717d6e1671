"""Removing temporary files even when this process is killed outright.

A single-file animation output (a video, a GIF) grows in a hidden ``.NAME.*.part`` file
for the whole run.  Ctrl-C and SIGTERM remove it (the writer's ``abort``), but nothing in
a process survives ``kill -9`` or the OOM killer.  So a tiny helper process, started on
the first temporary file, is told each one as it is made and as it is done with; when
its standard input ends without a word (the parent died), it deletes the ones left.  It
needs only the standard library, ignores Ctrl-C and SIGTERM (the parent cleans up then,
and the helper must outlive a parent that dies while cleaning), and ends with its parent.
"""

from __future__ import annotations

import atexit
import os
import subprocess
import sys
import threading

__all__ = ["forget", "watch"]

_HELPER = r"""
import os, signal, sys
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, signal.SIG_IGN)
left = set()
for line in sys.stdin.buffer:
    path = line[1:-1]
    (left.add if line[:1] == b"+" else left.discard)(path)
for path in left:
    try:
        os.unlink(path)
    except OSError:
        pass
"""

_lock = threading.Lock()
_helper: subprocess.Popen | None = None
_broken = False


def _start() -> subprocess.Popen | None:
    global _helper, _broken
    if _helper is None and not _broken:
        if "python" not in os.path.basename(sys.executable).lower():
            _broken = True  # embedded (Blender, GIMP): no Python to start; abort() still runs
            return None
        try:
            _helper = subprocess.Popen(
                [sys.executable, "-I", "-S", "-c", _HELPER],
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                close_fds=True,
            )
        except OSError:
            _broken = True
            return None
        atexit.register(_stop)
    return _helper


def _tell(op: bytes, path: str | os.PathLike) -> None:
    raw = os.fsencode(os.path.abspath(path))
    if b"\n" in raw:
        return  # cannot be said on one line; abort() still removes it
    with _lock:
        helper = _start()
        if helper is None:
            return
        try:
            helper.stdin.write(op + raw + b"\n")
            helper.stdin.flush()
        except (OSError, ValueError):
            pass


def watch(path: str | os.PathLike) -> None:
    """Have ``path`` deleted if this process dies before :func:`forget` is called."""
    _tell(b"+", path)


def forget(path: str | os.PathLike) -> None:
    """``path`` is renamed or removed: leave it alone."""
    if _helper is not None:
        _tell(b"-", path)


def _stop() -> None:
    global _helper
    with _lock:
        if _helper is None:
            return
        try:
            _helper.stdin.close()  # nothing is left to delete: each file was forgotten
            _helper.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            pass
        _helper = None
