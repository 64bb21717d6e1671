"""The engine in a process of its own: the host contract across a process boundary.

This carries exactly the in-process host contract of :mod:`vitrail.contract` (the same
parameters, pixels, site layouts and edits, progress stages and errors) over two pipes, so
a host has one code path whichever side the engine is on.

A host whose Python cannot load numpy, scipy or numba (GIMP's MSYS2 Python on Windows, a
Flatpak without them) still runs the very same engine: it starts a Python that has them
and talks to it through two pipes.  The host side of this module needs only the standard
library; the engine side imports numpy when it runs a job.

The contract
------------
One **job** is one mosaic: the region's pixels, the parameters as schema JSON, an optional
density map, an optional site layout.  The engine answers with progress, then the mosaic's
pixels and its sites, or an error.  The same job runs in-process with :func:`run_job`, so a
host has one code path whichever side the engine is on.

- **Pixels** are float32 in [0, 1], row-major ``(H, W, C)`` with C = 1 (grey), 2 (grey and
  alpha), 3 (RGB) or 4 (RGBA), colour non-linear (sRGB-encoded) as in the image file, alpha
  straight.  Every precision a host has (8-bit, 16-bit, half, float) converts to this
  without loss.  The density map is float32 ``(H, W)``, bright where cells are smaller.
  A job may say ``"format": "u8"`` instead (a preview's 8-bit thumbnails): then its image,
  its density map and the result are bytes, 0 to 255, in the same layout.
- **Parameters** are ``Params.to_dict()`` keywords (schema names and JSON values); missing
  ones take the schema's default.  ``None`` in a refine job means "the layout's own".
- **Sites** are the JSON site layout of ``Pattern.to_dict()`` (format ``vitrail-sites``).
  ``edits`` (``{"moves": [[id, x, y], ...], "adds": [[x, y], ...], "deletes": [id, ...]}``)
  are a host editor's changes to that layout, applied by the engine with
  :meth:`vitrail.Pattern.edited` before the job runs (GIMP's sites path sends them).
  ``save_sites`` names a file the engine also writes the result's layout to, atomically,
  once the mosaic is made.
- **Progress** is ``(stage, fraction)`` exactly as the in-process ``progress`` callback gets
  it (``stage`` one of :data:`vitrail.STAGES`); the host's callback returning ``False``
  cancels.
- **Errors** carry a ``kind``: ``ParamError``, ``ImageError`` and ``SiteError`` (what the
  user gave cannot work: say the message as it is), ``Cancelled``, ``MemoryError``,
  ``SaveError`` (a file the job writes could not be written), ``EngineStopped`` (the
  process died: killed, out of memory) or ``internal`` (a bug: its traceback is on stderr).

On the wire
-----------
Each message is a **frame**: one line of UTF-8 JSON (the header) ending in ``\\n``, then the
raw bytes of each payload whose length the header lists in ``"payloads"``.  Pixels travel as
raw bytes, never base64, and nothing is written to disk, so a dead process leaves no file.

host -> engine::

    {"op": "run", "contract": 1, "task": "mosaic" | "refine", "params": {...} | null,
     "image": {"shape": [H, W, C], "format": "f32" | "u8"}, "density": {"shape": [H, W]} | null,
     "sites": {...} | null, "edits": {"moves": [...], "adds": [...], "deletes": [...]} | null,
     "save_sites": "path" | null,
     "payloads": [image bytes, density bytes]}
    {"op": "cancel"}                      (while a job runs; the job ends with Cancelled)

engine -> host::

    {"event": "ready", "contract": 2, "engine": "0.1.0", "python": "3.13.5", "numba": true}
    {"event": "progress", "stage": "global step", "fraction": 0.4}
    {"event": "result", "image": {"shape": [H', W', C], "format": ...}, "sites": {...},
     "payloads": [n]}
    {"event": "error", "kind": "SiteError", "message": "..."}

The engine process ends when its standard input closes, so it never outlives its host: a
host that is killed (GIMP kills a plug-in whose run the user cancels) takes the engine with
it.  On Linux the kernel also kills it when the host dies (``PR_SET_PDEATHSIG``).  Start it
with :class:`EngineProcess`; run it by hand with ``python -m vitrail.process``.
"""

from __future__ import annotations

import json
import math
import os
import queue
import subprocess
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import IO, Any

from .contract import ProgressCallback

__all__ = [
    "CONTRACT",
    "EngineError",
    "EngineProcess",
    "Job",
    "Result",
    "as_engine_error",
    "read_frame",
    "run_job",
    "serve",
    "write_frame",
]

#: Version of the contract; both sides refuse another.  2: refine jobs carry ``edits``.
CONTRACT = 2
#: Error kinds that mean "what the user gave cannot work", not a failure of the engine.
USER_ERRORS = ("ParamError", "ImageError", "SiteError")
_ERROR_KINDS = (*USER_ERRORS, "Cancelled", "MemoryError", "SaveError")

Progress = ProgressCallback  # the contract's callback, under its old name here


class SaveError(Exception):
    """A file the job was asked to write could not be written."""


class EngineError(Exception):
    """The engine could not finish a job; ``kind`` says why (see the module's docstring)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass
class Job:
    """One mosaic to make.  ``image`` holds ``shape`` float32 pixels (bytes-like)."""

    task: str  # "mosaic" or "refine"
    image: bytes | bytearray | memoryview
    shape: tuple[int, int, int]
    params: dict[str, Any] | None = None
    density: bytes | bytearray | memoryview | None = None
    sites: dict[str, Any] | None = None
    edits: dict[str, list] | None = None  # moves, adds, deletes: see Pattern.edited
    save_sites: str | None = None  # also write the result's layout there (atomically)
    format: str = "f32"  # or "u8": image, density and result as bytes 0..255

    def header(self) -> dict[str, Any]:
        h, w, _ = self.shape
        return {
            "op": "run",
            "contract": CONTRACT,
            "task": self.task,
            "params": self.params,
            "image": {"shape": list(self.shape), "format": self.format},
            "density": None if self.density is None else {"shape": [h, w]},
            "sites": self.sites,
            "edits": self.edits,
            "save_sites": self.save_sites,
        }


@dataclass
class Result:
    """The mosaic: ``image`` holds ``shape`` pixels in the job's ``format``; ``sites`` is its
    site layout."""

    image: bytes | bytearray
    shape: tuple[int, int, int]
    sites: dict[str, Any] = field(default_factory=dict)
    format: str = "f32"


# --- frames ---------------------------------------------------------------------------------


def write_frame(stream: IO[bytes], header: dict[str, Any], payloads: Sequence = ()) -> None:
    """Write one frame (header line, then the payloads' raw bytes) and flush."""
    views = [memoryview(p).cast("B") for p in payloads]
    line = json.dumps({**header, "payloads": [v.nbytes for v in views]}, allow_nan=False)
    stream.write(line.encode() + b"\n")
    for v in views:
        stream.write(v)
    stream.flush()


def _read_exactly(stream: IO[bytes], n: int) -> bytearray:
    buffer = bytearray(n)
    view, done = memoryview(buffer), 0
    while done < n:
        got = stream.readinto(view[done:])
        if not got:
            raise EOFError(f"the stream ended {n - done} bytes before the end of a payload")
        done += got
    return buffer


def read_frame(stream: IO[bytes]) -> tuple[dict[str, Any], list[bytearray]]:
    """The next frame: its header and payloads.  Raises ``EOFError`` at the end of the
    stream and ``ValueError`` for bytes that are not a frame."""
    line = stream.readline()
    if not line:
        raise EOFError("the stream ended")
    try:
        header = json.loads(line)
        sizes = [int(n) for n in header.get("payloads", [])]
    except (ValueError, TypeError, AttributeError) as e:
        raise ValueError(f"not a vitrail frame: {line[:80]!r} ({e})") from None
    if any(n < 0 for n in sizes):
        raise ValueError("a frame cannot have a negative payload size")
    return header, [_read_exactly(stream, n) for n in sizes]


# --- the job itself (engine side: imports numpy) --------------------------------------------


#: Bytes per value of each pixel format of the contract.
FORMATS = {"f32": 4, "u8": 1}


def _pixels(data, shape, what: str, format: str = "f32"):
    import numpy as np

    from ._pixels import ImageError

    if format not in FORMATS:
        raise ImageError(f"the {what} has pixel format {format!r}; expected f32 or u8")
    shape = tuple(int(n) for n in shape)
    expected = FORMATS[format] * math.prod(shape)
    size = memoryview(data).nbytes
    if size != expected:
        raise ImageError(f"the {what} has {size} bytes; shape {shape} needs {expected}")
    if format == "u8":
        return (np.frombuffer(data, np.uint8).reshape(shape) / np.float32(255.0)).astype(np.float32)
    return np.frombuffer(data, np.float32).reshape(shape)


def run_job(job: Job, progress: Progress | None = None) -> Result:
    """Make the mosaic of ``job`` in this process: what the engine process does for a host.

    Raises the engine's own exceptions (``vitrail.ParamError``, ``ImageError``,
    ``SiteError``, ``Cancelled``), as the in-process API does.
    """
    import numpy as np

    from ._mosaic import optimize, refine, render
    from ._pattern import Pattern, SiteError
    from .schema import Params

    image = _pixels(job.image, job.shape, "image", job.format)
    density = None
    if job.density is not None:
        density = _pixels(job.density, job.shape[:2], "density map", job.format)
    pattern = None
    if job.sites is not None:
        pattern = Pattern.from_dict(job.sites)
        if job.edits:
            pattern = _edited(pattern, job.edits)
        if tuple(pattern.shape) != image.shape[:2]:
            raise SiteError(
                f"the site layout was made for {pattern.shape[1]}x{pattern.shape[0]} pixels "
                f"but the region is {image.shape[1]}x{image.shape[0]}; select a region of "
                "that size"
            )
    if job.task == "mosaic":
        params = Params.from_dict(job.params or {})
        if pattern is None:
            pattern = optimize(image, params, density=density, progress=progress)
    elif job.task == "refine":
        if pattern is None:
            raise SiteError("a refine job needs a site layout")
        params = pattern.params if job.params is None else Params.from_dict(job.params)
        pattern = refine(image, pattern, params, progress=progress)
    else:
        raise ValueError(f"unknown task {job.task!r}; expected 'mosaic' or 'refine'")
    mosaic = np.ascontiguousarray(
        render(pattern, params, like=image, progress=progress), np.float32
    )
    if job.save_sites:
        try:
            pattern.save(job.save_sites)
        except OSError as e:
            raise SaveError(f"cannot save the sites to {job.save_sites}: {e.strerror}") from None
    shape = mosaic.shape if mosaic.ndim == 3 else (*mosaic.shape, 1)
    if job.format == "u8":
        mosaic = np.rint(np.clip(mosaic, 0.0, 1.0) * 255.0).astype(np.uint8)
    return Result(mosaic.tobytes(), tuple(int(n) for n in shape), pattern.to_dict(), job.format)


def _edited(pattern, edits: dict[str, Any]):
    """``pattern`` with a host's ``edits`` (``moves``, ``adds``, ``deletes``) applied."""
    from ._pattern import SiteError

    if not isinstance(edits, dict) or set(edits) - {"moves", "adds", "deletes"}:
        raise SiteError(f"edits must be an object of moves, adds and deletes, not {edits!r}")
    try:
        return pattern.edited(**{k: v or () for k, v in edits.items()})
    except (TypeError, ValueError) as e:
        if isinstance(e, SiteError):
            raise
        raise SiteError(f"the site edits are not lists of whole numbers: {e}") from None


def as_engine_error(error: Exception) -> EngineError:
    """The :class:`EngineError` a host gets for ``error`` raised by a job; an internal one
    also prints its traceback to stderr, for the bug report."""
    kind = type(error).__name__
    if kind not in _ERROR_KINDS:
        import traceback

        traceback.print_exception(type(error), error, error.__traceback__)
        return EngineError("internal", f"{kind}: {error}")
    if kind == "MemoryError":
        message = "the engine ran out of memory; use fewer cells or a smaller region"
        return EngineError(kind, message)
    return EngineError(kind, str(error))


# --- the engine process (engine side) ---------------------------------------------------------


def _die_with_parent() -> None:
    """Linux: the kernel kills this process when the host that started it dies."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass  # the end of standard input still ends the process


def serve(stdin: IO[bytes] | None = None, stdout: IO[bytes] | None = None) -> int:
    """Run jobs read from ``stdin`` until it closes; answer on ``stdout``.

    Standard output is kept for frames: anything the engine prints goes to stderr.  A
    reader thread watches the input while a job runs, for ``cancel`` and for the host's
    end: when the input closes mid-job the process exits at once (``os._exit``), since
    nobody is left to take the result.
    """
    _die_with_parent()
    if stdout is None:
        # Frames need a stdout of their own: move fd 1 aside and point it at stderr, so a
        # stray print anywhere in the engine cannot corrupt the stream.
        stdout = os.fdopen(os.dup(1), "wb")
        os.dup2(2, 1)
        sys.stdout = sys.stderr
    stdin = sys.stdin.buffer if stdin is None else stdin

    from . import __version__
    from ._kernels import AVAILABLE as numba_available

    write_frame(
        stdout,
        {
            "event": "ready",
            "contract": CONTRACT,
            "engine": __version__,
            "python": ".".join(map(str, sys.version_info[:3])),
            "numba": bool(numba_available),
        },
    )
    jobs: queue.Queue = queue.Queue()
    cancel = threading.Event()
    busy = threading.Event()

    def read() -> None:
        while True:
            try:
                header, payloads = read_frame(stdin)
            except (EOFError, ValueError, OSError):
                if busy.is_set():
                    os._exit(0)  # the host is gone mid-job; drop the job
                jobs.put(None)
                return
            if header.get("op") == "cancel":
                cancel.set()
            else:
                jobs.put((header, payloads))

    threading.Thread(target=read, name="vitrail-engine-input", daemon=True).start()
    while True:
        item = jobs.get()
        if item is None:
            return 0
        header, payloads = item
        busy.set()
        cancel.clear()
        try:
            reply = _serve_job(header, payloads, cancel, stdout)
        finally:
            busy.clear()
        write_frame(stdout, *reply)


def _serve_job(header, payloads, cancel: threading.Event, stdout) -> tuple[dict, list]:
    """Run one ``run`` frame; returns the reply frame (result or error)."""
    if header.get("op") != "run" or header.get("contract") != CONTRACT:
        message = (
            f"this engine speaks contract {CONTRACT}, the host sent {header.get('contract')!r}"
            f" with op {header.get('op')!r}; install the plug-in and its engine together"
        )
        return {"event": "error", "kind": "internal", "message": message}, []

    def progress(stage: str, fraction: float) -> bool:
        write_frame(stdout, {"event": "progress", "stage": stage, "fraction": float(fraction)})
        return not cancel.is_set()

    try:
        shape = tuple(header["image"]["shape"])
        job = Job(
            task=header.get("task", "mosaic"),
            image=payloads[0],
            shape=shape,
            params=header.get("params"),
            density=payloads[1] if header.get("density") else None,
            sites=header.get("sites"),
            edits=header.get("edits"),
            save_sites=header.get("save_sites"),
            format=header["image"].get("format", "f32"),
        )
        result = run_job(job, progress)
    except Exception as e:  # every failure becomes one error frame
        error = as_engine_error(e)
        return {"event": "error", "kind": error.kind, "message": str(error)}, []
    image = {"shape": list(result.shape), "format": result.format}
    reply = {"event": "result", "image": image, "sites": result.sites}
    return reply, [result.image]


# --- the engine process (host side: standard library only) -----------------------------------

# Started as ``python -E -c _BOOT <folder>``: -E ignores the host's PYTHON* variables (GIMP's
# own PYTHONPATH or PYTHONHOME would break another Python), and the folder holding the
# host's copy of the engine goes first on the path, so host and engine are one version.
_BOOT = "import sys; sys.path.insert(0, sys.argv[1]); from vitrail.process import serve; sys.exit(serve())"  # noqa: E501


class EngineProcess:
    """An engine process started from ``python`` with the engine found in ``engine_dir``
    (the folder that holds the ``vitrail`` package).

    >>> with EngineProcess(sys.executable, engine_dir) as engine:   # doctest: +SKIP
    ...     result = engine.run(Job("mosaic", pixels, (h, w, 3), {"cell_size": 14}))

    The process starts on first use and serves any number of jobs.  :meth:`close` ends it;
    :meth:`kill` ends it at once.  It also ends by itself when this process dies.
    """

    def __init__(self, python: str, engine_dir: str, env: dict[str, str] | None = None) -> None:
        self.python, self.engine_dir = python, engine_dir
        self.env = env
        self.process: subprocess.Popen | None = None
        self.ready: dict[str, Any] = {}
        self._stderr_tail: list[str] = []
        self._stderr_thread: threading.Thread | None = None

    # -- life cycle --
    def start(self) -> dict[str, Any]:
        """Start the process (if not running) and return its ``ready`` header."""
        if self.process is not None:
            return self.ready
        kwargs: dict[str, Any] = {}
        if sys.platform == "win32":
            kwargs["creationflags"] = getattr(subprocess, "CREATE_NO_WINDOW", 0)
        try:
            self.process = subprocess.Popen(
                [self.python, "-E", "-c", _BOOT, self.engine_dir],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                env=self.env,
                bufsize=1 << 20,
                **kwargs,
            )
        except OSError as e:
            raise EngineError(
                "EngineStopped", f"cannot start the engine's Python {self.python}: {e.strerror}"
            ) from None
        # The engine's stderr is passed on line by line, and its end kept for messages.
        self._stderr_thread = threading.Thread(target=self._pass_stderr, daemon=True)
        self._stderr_thread.start()
        header, _ = self._next_frame()
        if header.get("event") != "ready" or header.get("contract") != CONTRACT:
            self.kill()
            raise EngineError(
                "EngineStopped",
                f"the engine at {self.python} speaks contract {header.get('contract')!r}, "
                f"not {CONTRACT}; install the plug-in and its engine together",
            )
        self.ready = header
        return header

    def _pass_stderr(self) -> None:
        assert self.process is not None and self.process.stderr is not None
        for raw in self.process.stderr:
            line = raw.decode(errors="replace")
            sys.stderr.write(line)
            self._stderr_tail = (self._stderr_tail + [line.rstrip()])[-20:]

    def close(self) -> None:
        """End the process: close its input (it exits), kill it if it does not."""
        process, self.process = self.process, None
        if process is None:
            return
        try:
            process.stdin.close()
        except OSError:
            pass
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        process.stdout.close()

    def kill(self) -> None:
        """End the process now (a cancel that must not wait)."""
        if self.process is not None:
            self.process.kill()
        self.close()

    def __enter__(self) -> EngineProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- jobs --
    def _stopped(self) -> EngineError:
        assert self.process is not None
        try:
            code = self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            code = None
        if code is not None and self._stderr_thread is not None:
            # Its last words may still be in the pipe: read to the end before quoting them.
            self._stderr_thread.join(timeout=2)
        why = "was killed" if code is not None and code < 0 else f"exited with status {code}"
        if code in (-9, 137) and sys.platform != "win32":
            why = "was killed (perhaps it ran out of memory)"
        last = next((ln for ln in reversed(self._stderr_tail) if ln.strip()), "")
        message = f"the stained-glass engine stopped unexpectedly: it {why}"
        if last and code not in (-9, -15):
            message += f" ({last.strip()[:200]})"
        self.kill()
        return EngineError("EngineStopped", message)

    def _next_frame(self) -> tuple[dict[str, Any], list[bytearray]]:
        assert self.process is not None and self.process.stdout is not None
        try:
            return read_frame(self.process.stdout)
        except (EOFError, OSError):
            raise self._stopped() from None
        except ValueError as e:
            self.kill()
            raise EngineError("internal", f"the engine sent garbage: {e}") from None

    def run(self, job: Job, progress: Progress | None = None) -> Result:
        """Run ``job`` and return its result; raises :class:`EngineError`.  ``progress``
        returning False sends a cancel (the job then ends with kind ``Cancelled``)."""
        self.start()
        assert self.process is not None
        payloads = [job.image] + ([job.density] if job.density is not None else [])
        try:
            write_frame(self.process.stdin, job.header(), payloads)
        except (OSError, ValueError):
            raise self._stopped() from None
        cancelled = False
        while True:
            header, data = self._next_frame()
            event = header.get("event")
            if event == "progress":
                if progress is not None and not cancelled:
                    if progress(str(header["stage"]), float(header["fraction"])) is False:
                        cancelled = True
                        write_frame(self.process.stdin, {"op": "cancel"})
            elif event == "result":
                shape = tuple(int(n) for n in header["image"]["shape"])
                format = header["image"].get("format", "f32")
                return Result(data[0], shape, header.get("sites") or {}, format)
            elif event == "error":
                raise EngineError(str(header.get("kind")), str(header.get("message")))
            else:
                self.kill()
                raise EngineError("internal", f"the engine sent an unknown event {event!r}")


if __name__ == "__main__":
    sys.exit(serve())
