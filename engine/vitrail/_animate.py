"""Stained-glass animations by the key-frame method (section 6 of the paper).

Some frames are *key frames*: the first, every ``key_every``-th one after it, and the
last.  Every key frame is optimised (sections 4.2-4.3) from the *same* initial sites, the
lattice of section 4.1, so a site has the same ID and starts from the same point in every
key frame.  The paper starts each key frame afresh rather than from the previous key
frame's result because the cells would otherwise distort more and more as the animation
goes on.  A frame between two key frames moves each site, and its colour, linearly
between the two key frames (taking colours from the frame's own image flickers, the paper
notes).  Every frame is then drawn with the effects of section 5 from its own analytic
diagram.

Beyond the paper, key frames are *steadied* (``steadiness``): a site moves only where that
lowers E_color by a clear margin, so that small changes of the picture do not send the
sites of neighbouring key frames to different local optima, and the animation flickers
less.  ``steadiness=0`` optimises as the paper does.

Key frames do not depend on one another, so they are optimised in parallel, and a run
over frames that starts and ends on key frames gives exactly the frames that a whole run
gives there: a long video can be split over processes and machines.

:class:`Animator` takes frames one at a time (a host such as Blender's render
post-processing, or a decoder); :func:`animate` wraps it for any iterable of frames.
Only key frames are kept until they are optimised, so memory does not grow with the
length of the animation.
"""

from __future__ import annotations

import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from . import _mosaic, _optimize
from ._lattice import hex_lattice_sites
from ._pattern import Pattern
from ._pixels import ImageError, Layout, from_working, to_working
from ._progress import Reporter
from ._render import render_mosaic
from .schema import Params, schema_param

__all__ = [
    "Animator",
    "FrameSites",
    "KeyFrames",
    "animate",
    "initial_sites",
    "interpolate",
    "optimize_key_frame",
    "render_frame",
]

# Interpolated sites closer than this (px) are pushed apart: the analytic diagram needs
# distinct sites, and two paths between key frames may cross.
_MIN_GAP = 1e-6


@dataclass(frozen=True)
class KeyFrames:
    """Which frames of an animation are key frames (section 6).

    Frames are numbered ``first`` to ``last`` (any integers: 0-based indices, Blender's
    frame numbers, ...).  The key frames are ``first``, ``first + key_every``,
    ``first + 2 * key_every``, ... and ``last``.

    Attributes
    ----------
    key_every : int
        The key frame interval K, at least 1 (1: every frame is a key frame).
    first : int
        Number of the animation's first frame.
    last : int or None
        Number of its last frame; None while it is not known (a stream), in which case
        the last frame that arrives becomes a key frame.

    Raises
    ------
    ParamError
        If ``key_every`` is not a whole number of at least 1.
    ValueError
        If ``last`` is before ``first``.

    Examples
    --------
    >>> k = KeyFrames(4, first=1, last=10)
    >>> k.keys()
    [1, 5, 9, 10]
    >>> k.previous_key(7), k.next_key(7)
    (5, 9)
    """

    key_every: int
    first: int = 0
    last: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "key_every", schema_param("key_every").validate(self.key_every))
        object.__setattr__(self, "first", int(self.first))
        if self.last is not None:
            object.__setattr__(self, "last", int(self.last))
            if self.last < self.first:
                raise ValueError(f"last frame {self.last} is before the first frame {self.first}")

    def is_key(self, index: int) -> bool:
        """Whether frame ``index`` is a key frame."""
        return (index - self.first) % self.key_every == 0 or index == self.last

    def previous_key(self, index: int) -> int:
        """The last key frame at or before frame ``index``."""
        if self.last is not None and index >= self.last:
            return self.last
        return self.first + (index - self.first) // self.key_every * self.key_every

    def next_key(self, index: int) -> int:
        """The first key frame at or after frame ``index`` (``last`` caps it, when known)."""
        k = self.first - (self.first - index) // self.key_every * self.key_every
        return k if self.last is None else min(k, self.last)

    def keys(self, start: int | None = None, stop: int | None = None) -> list[int]:
        """The key frames from ``start`` to ``stop`` (inclusive; default: all of them)."""
        start = self.first if start is None else start
        stop = self.last if stop is None else stop
        if stop is None:
            raise ValueError("the last frame is not known; give stop")
        if self.last is not None:
            stop = min(stop, self.last)
        grid = self.first - (self.first - start) // self.key_every * self.key_every
        out = list(range(grid, stop + 1, self.key_every))
        if self.last is not None and self.last == stop and (not out or out[-1] != stop):
            out.append(stop)
        return out

    def check_range(self, start: int, stop: int | None) -> None:
        """Raise ValueError unless frames ``start`` to ``stop`` start and end on key frames.

        Such a range, computed alone, gives exactly the frames of a whole run there.
        ``stop`` None means up to the last frame.
        """
        last = "" if self.last is None else f" and the last frame, {self.last}"
        rule = f"key frames are {self.first}, {self.first} + {self.key_every}, ...{last}"
        if start < self.first or (self.last is not None and start > self.last):
            raise ValueError(f"frame {start} is outside the animation's frames ({rule})")
        if stop is not None and stop < start:
            raise ValueError(f"the range {start}-{stop} ends before it starts")
        for name, k in (("start", start), ("end", stop)):
            if k is None or self.is_key(k) or (self.last is not None and k >= self.last):
                continue
            before, after = self.previous_key(k), self.next_key(k)
            raise ValueError(
                f"the range must {name} on a key frame, and {k} is not one ({rule}); "
                f"use {before} or {after}"
            )


@dataclass(frozen=True)
class FrameSites:
    """The sites of one animation frame, as the renderer reads them.

    Like a :class:`~vitrail.Pattern`, but the positions are continuous: frames between
    key frames put sites between pixel centres.  ``vitrail.render(sites, like=image)``
    draws it like a pattern.

    Attributes
    ----------
    shape : (H, W)
        Size of the frames, in pixels.
    ids : (N,) int64
        Site IDs, the same in every frame of an animation.
    centres : (N, 2) float64
        Site positions (x, y) in continuous image coordinates (the image spans
        [0, W] x [0, H]; a pattern's site at pixel (x, y) is at (x + 0.5, y + 0.5)).
    colors : (N, C) float32
        Cell colours in [0, 1].
    alpha : (N,) float32 or None
        Cell opacities, when the frames have alpha.
    params : Params
        The parameters of the animation.
    """

    shape: tuple[int, int]
    ids: np.ndarray
    centres: np.ndarray
    colors: np.ndarray
    alpha: np.ndarray | None
    params: Any

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def from_pattern(cls, pattern: Pattern) -> FrameSites:
        """The sites of a key frame: ``pattern``'s, at their pixel centres."""
        return cls(
            tuple(pattern.shape),
            pattern.ids,
            pattern.centres,
            pattern.colors,
            pattern.alpha,
            pattern.params,
        )


def initial_sites(shape: tuple[int, int], params: Params) -> np.ndarray:
    """The initial sites that every key frame starts from (section 4.1, section 6).

    Parameters
    ----------
    shape : (H, W)
        Frame size.
    params : Params
        ``cell_size``, ``cells``, ``jitter`` and ``seed`` are read.

    Returns
    -------
    (N, 2) int64
        Pixel positions, x = column, y = row; site i gets ID i in every key frame.
    """
    return hex_lattice_sites(
        tuple(shape),
        interval=params.cell_size,
        cells=params.cells,
        jitter=params.jitter,
        seed=params.seed,
    )


def optimize_key_frame(image: np.ndarray, sites: np.ndarray, params: Params) -> Pattern:
    """Optimise one key frame from the shared initial ``sites`` (sections 4.2-4.3).

    Parameters
    ----------
    image : (H, W) or (H, W, C) array
        The key frame, in any dtype and layout :func:`vitrail.optimize` takes.
    sites : (N, 2) int array
        The initial sites from :func:`initial_sites`, the same for every key frame.
    params : Params
        Pattern parameters, and ``steadiness``: a site moves only for a gain of more than
        that fraction of the mean cell energy, so that key frames agree more (0: the
        paper's optimisation).

    Returns
    -------
    Pattern
        Site i has ID i, so IDs match across key frames.
    """
    color, alpha, _ = to_working(image)
    with _mosaic._gl_thread(params):
        backend = _mosaic._backend(params)
        return _optimize.generate_from(
            color, alpha, sites, params, backend, Reporter(None), steadiness=params.steadiness
        )


def interpolate(a: Pattern, b: Pattern, t: float) -> FrameSites:
    """The sites of the frame a fraction ``t`` of the way from key frame ``a`` to ``b``.

    Each site's position, colour and opacity move linearly (section 6):
    ``p = p_a + t * (p_b - p_a)``, written so that when the key frames agree the frame
    equals them exactly.  Two sites whose paths cross at this very point are set
    ``1e-6`` px apart, since cells need distinct sites.

    Parameters
    ----------
    a, b : Pattern
        Consecutive key frames of one animation (same size and site IDs).
    t : float
        In [0, 1]: 0 gives ``a``'s sites, 1 ``b``'s.

    Returns
    -------
    FrameSites

    Raises
    ------
    ValueError
        If the key frames do not belong to one animation or ``t`` is outside [0, 1].

    Examples
    --------
    >>> import numpy as np, vitrail
    >>> a = vitrail.Pattern((8, 8), [0, 1], [[1, 1], [5, 5]], [[0.0], [1.0]], None,
    ...                     vitrail.Params())
    >>> b = vitrail.Pattern((8, 8), [0, 1], [[3, 1], [5, 7]], [[0.5], [1.0]], None,
    ...                     vitrail.Params())
    >>> s = interpolate(a, b, 0.5)
    >>> s.centres.tolist(), s.colors.ravel().tolist()
    ([[2.5, 1.5], [5.5, 6.5]], [0.25, 1.0])
    """
    t = float(t)
    if not 0.0 <= t <= 1.0:
        raise ValueError(f"t must be in [0, 1], not {t!r}")
    if tuple(a.shape) != tuple(b.shape) or not np.array_equal(a.ids, b.ids):
        raise ValueError(
            "the two key frames do not belong to one animation: their sizes or site IDs "
            "differ; optimise every key frame from the same initial sites"
        )
    ca, cb = a.centres, b.centres
    centres = _separate(ca + t * (cb - ca))
    colors = _lerp(a.colors, b.colors, t).astype(np.float32)
    alpha = None
    if a.alpha is not None and b.alpha is not None:
        alpha = _lerp(a.alpha, b.alpha, t).astype(np.float32)
    return FrameSites(tuple(a.shape), a.ids, centres, colors, alpha, a.params)


def _lerp(x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
    x = x.astype(np.float64)
    return x + t * (y.astype(np.float64) - x)


def _separate(centres: np.ndarray) -> np.ndarray:
    """Move sites that share a point (to within ``_MIN_GAP``) apart, deterministically."""
    for _ in range(8):
        pairs = cKDTree(centres).query_pairs(_MIN_GAP, output_type="ndarray")
        if len(pairs) == 0:
            return centres
        centres = centres.copy()
        # Move the later site of each pair a little along x, away from the left border.
        j = np.unique(pairs.max(axis=1))
        centres[j, 0] += np.where(centres[j, 0] < 1.0, 4 * _MIN_GAP, -4 * _MIN_GAP)
    return centres


def render_frame(sites: FrameSites, params: Params, layout: Layout | None = None) -> np.ndarray:
    """Draw one frame with lead and glass (section 5) from its own analytic diagram.

    Returns float32 ``(H_out, W_out, C[+1])`` in [0, 1], or, with ``layout`` (from
    :func:`vitrail._pixels.to_working`), an array in that dtype and channel layout.
    """
    # render_mosaic reads only shape, ids, centres, colors and alpha of what it draws, so
    # it takes FrameSites as it takes a Pattern.
    color, alpha = render_mosaic(sites, params, params.output_scale)  # type: ignore[arg-type]
    if layout is None:
        return color if alpha is None else np.concatenate([color, alpha[..., None]], axis=2)
    return from_working(color, alpha, layout)


# --- tasks, run here or in worker processes ----------------------------------------------


def _optimize_task(image: np.ndarray, sites: np.ndarray, params: Params) -> Pattern:
    return optimize_key_frame(image, sites, params)


def _render_task(
    a: Pattern, b: Pattern | None, t: float, params: Params, layout: Layout
) -> np.ndarray:
    sites = FrameSites.from_pattern(a) if b is None else interpolate(a, b, t)
    return render_frame(sites, params, layout)


def _start_worker(log_level: int = logging.WARNING, threads: int = 0) -> None:
    """Set up a worker process: it ignores Ctrl-C, ends when its parent dies, logs as
    the parent's ``vitrail`` logger does (``vitrail animate -v`` says what each worker
    chose, the backend for one) and runs its compiled loops on ``threads`` threads (0:
    the default), so that the workers together do not ask for more than the cores."""
    if threads > 0:
        from . import _kernels

        _kernels.set_threads(threads)
    if log_level < logging.WARNING:
        logger = logging.getLogger("vitrail")
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
        logger.setLevel(log_level)
        logger.propagate = False
    # Ctrl-C reaches the whole process group; the parent handles it and stops the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()


def _die_with_parent() -> None:
    """End this worker as soon as the process that started the pool is gone.

    A worker waits on a queue whose other end it holds itself, so without this a parent
    killed with ``kill -9`` (or by the OOM killer) left its workers, and through them the
    forkserver and the resource tracker, running for good.  Two ways, so that it holds on
    every platform: a thread waits on multiprocessing's sentinel of the parent (the end of
    a pipe that only the parent holds open, on every start method and OS) and exits the
    process when it closes; on Linux the kernel also sends SIGKILL when the forkserver,
    this process's parent, ends (PR_SET_PDEATHSIG), which does not wait for the GIL.
    """
    parent = multiprocessing.parent_process()
    if parent is None:
        return
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            pr_set_pdeathsig = 1
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watching thread still ends the process

    def watch() -> None:
        multiprocessing.connection.wait([parent.sentinel])
        os._exit(1)  # nobody is left to take the results

    threading.Thread(target=watch, name="vitrail-parent-watch", daemon=True).start()


class _Inline:
    """Runs each task at once, in this process: ``workers=1``, no pool to start."""

    def submit(self, fn, *args) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args))
        except Exception as e:  # raised again by result(), in frame order
            future.set_exception(e)
        return future

    def close(self, *, abort: bool) -> None:
        pass


class _Pool:
    """A process pool for key frames and renders."""

    def __init__(self, workers: int) -> None:
        # forkserver: workers are forked from a clean process, never from one whose
        # threads (a video decoder's, a host's) might hold locks.
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
        level = logging.getLogger("vitrail").getEffectiveLevel()
        from . import _kernels

        threads = max(_kernels.threads() // max(workers, 1), 1)
        self.executor = ProcessPoolExecutor(
            workers, mp_context=context, initializer=_start_worker, initargs=(level, threads)
        )

    def submit(self, fn, *args) -> Future:
        return self.executor.submit(fn, *args)

    def close(self, *, abort: bool) -> None:
        if not abort:
            self.executor.shutdown(wait=True)
            return
        # Stop work in progress now rather than after the current key frames.
        stop = getattr(self.executor, "terminate_workers", None)  # Python 3.14+
        if stop is not None:
            stop()
        else:  # no public way before 3.14
            for process in list((getattr(self.executor, "_processes", None) or {}).values()):
                process.terminate()
        self.executor.shutdown(wait=True, cancel_futures=True)


class Animator:
    """Stained glass of an animation, one frame at a time, by key frames (section 6).

    Frames are pushed in order; :meth:`push` returns the output frames that can be
    drawn so far, in order, and :meth:`finish` the rest.  A frame between two key frames
    can only be drawn once the next key frame has been optimised, so output lags input
    by up to ``key_every`` frames.  Only key frames (and the latest frame) are kept until
    they are optimised, and with ``workers > 1`` at most ``workers + 1`` key frames are in
    flight (:meth:`push` waits), so memory stays bounded however long the animation is.

    Parameters
    ----------
    params : Params, optional
        Pattern, effect and animation parameters; ``key_every`` is the key frame
        interval K (1: optimise every frame).
    first, last : int
        The animation's frame range, e.g. Blender's ``scene.frame_start`` and
        ``scene.frame_end``.  Key frames are ``first + m * K`` and ``last``.  ``last``
        may be None when not known: the last frame pushed then becomes a key frame.
    start : int, optional
        The first frame this run is given (default ``first``); must be a key frame.  A run
        from key frame ``start`` to key frame ``stop`` returns exactly the frames that a
        run over the whole range returns there, so a render farm can split an animation
        into chunks that share their end key frames (0-16, 16-32, ...).
    workers : int
        Processes that optimise key frames and draw frames in parallel; 1 (default) does
        everything in the calling process, as a host like Blender may need.

    Raises
    ------
    ValueError
        If ``start`` is not a key frame, or ``workers`` < 1.
    ParamError
        If ``params.key_every`` < 1.

    Notes
    -----
    Host contract (Blender's render post-processing calls it this way):

    * create one ``Animator`` per render job, with the job's frame range;
    * after each frame is rendered, ``push(frame_number, pixels)`` with the frame as a
      numpy array (``(H, W, C)``, uint8, uint16 or float in [0, 1], C in 1..4; every
      frame the same size and layout).  The array is copied, so the caller may reuse it;
    * write each returned ``(frame_number, image)``: the image has the pushed frames'
      dtype and channel layout, sized ``output_scale`` times theirs;
    * call :meth:`finish` after the last frame, :meth:`close` (or leave the ``with``
      block) when the job is cancelled.  If frames stop before ``last`` (a cancelled
      render), :meth:`finish` makes the last frame pushed a key frame, so those final
      frames differ from a full run's.

    Examples
    --------
    >>> import numpy as np, vitrail
    >>> frames = [np.full((24, 32, 3), v, np.uint8) for v in (0, 40, 80, 120, 160)]
    >>> params = vitrail.Params(cell_size=8, key_every=2, global_iterations=2,
    ...                         local_sweeps=1)
    >>> out = []
    >>> with vitrail.Animator(params, first=1, last=5) as animator:
    ...     for number, frame in enumerate(frames, start=1):
    ...         out += animator.push(number, frame)
    ...     out += animator.finish()
    >>> [number for number, _ in out], out[0][1].shape
    ([1, 2, 3, 4, 5], (24, 32, 3))
    """

    def __init__(
        self,
        params: Params | None = None,
        *,
        first: int = 0,
        last: int | None = None,
        start: int | None = None,
        workers: int = 1,
    ) -> None:
        p = Params() if params is None else params
        if not isinstance(p, Params):
            raise TypeError(f"params must be a vitrail.Params, not {type(p).__name__}")
        self.params = p
        self.key_frames = KeyFrames(p.key_every, first, last)
        start = self.key_frames.first if start is None else int(start)
        self.key_frames.check_range(start, None)
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise ValueError(f"workers must be a whole number of at least 1, not {workers!r}")
        self.start = start
        self.workers = workers
        self._executor: _Inline | _Pool = _Inline() if workers == 1 else _Pool(workers)
        self._expected = start
        # Key frames not yet used up: (frame, Future[Pattern]), in frame order.
        self._keys: deque[tuple[int, Future]] = deque()
        # Frames submitted for drawing and not yet returned: (frame, Future[array]).
        self._out: deque[tuple[int, Future]] = deque()
        self._drawn_to = start - 1
        self._held: tuple[int, np.ndarray] | None = None
        self._shape: tuple[int, int] | None = None
        self._layout: Layout | None = None
        self._sites: np.ndarray | None = None
        self._closed = False

    # -- the host contract ----------------------------------------------------------------
    def push(self, index: int, image: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """Give the next frame; return the output frames ready so far, in order.

        Parameters
        ----------
        index : int
            The frame's number: ``start`` for the first call, then one more each call.
        image : (H, W) or (H, W, C) array
            The frame (copied; the caller may reuse the buffer).

        Returns
        -------
        list of (int, array)
            Finished output frames, by number, possibly none.

        Raises
        ------
        ValueError
            If frames arrive out of order or past ``last``.
        ImageError
            If the frame's size or channel layout differs from the first frame's.
        """
        self._check_open()
        index = int(index)
        if index != self._expected:
            raise ValueError(
                f"frame {index} was pushed but frame {self._expected} was expected next; "
                "push every frame once, in order"
            )
        if self.key_frames.last is not None and index > self.key_frames.last:
            raise ValueError(f"frame {index} is after the last frame, {self.key_frames.last}")
        self._check_frame(index, image)
        self._expected += 1
        frame = np.array(image, copy=True)
        if self.key_frames.is_key(index):
            self._held = None
            self._add_key(index, frame)
        else:
            # Only needed if it turns out to be the last frame, which is a key frame.
            self._held = (index, frame)
        return self._collect(block=False)

    def finish(self) -> list[tuple[int, np.ndarray]]:
        """Say no more frames come; return every remaining output frame, in order."""
        self._check_open()
        try:
            if self._held is not None:
                # The frames stopped between key frames: the last frame is a key frame.
                index, frame = self._held
                self._held = None
                self._add_key(index, frame)
            out = self._collect(block=True)
        except BaseException:
            self.close()
            raise
        self._closed = True
        self._executor.close(abort=False)
        return out

    def close(self) -> None:
        """Stop at once (after an error or a cancel): stop the workers, drop pending frames."""
        if self._closed:
            return
        self._closed = True
        self._keys.clear()
        self._out.clear()
        self._held = None
        self._executor.close(abort=True)

    def __enter__(self) -> Animator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the pipeline ---------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this Animator is finished or closed; make a new one")

    def _check_frame(self, index: int, image: np.ndarray) -> None:
        if not isinstance(image, np.ndarray):
            raise ImageError(f"frame {index} must be a numpy array, not {type(image).__name__}")
        _, _, layout = to_working(image[:1, :1] if image.ndim >= 2 else image)
        shape = tuple(image.shape[:2])
        if self._shape is None:
            self._shape, self._layout = shape, layout
            return
        if shape != self._shape:
            raise ImageError(
                f"frame {index} is {shape[1]}x{shape[0]} but frame {self.start} is "
                f"{self._shape[1]}x{self._shape[0]}; every frame must have the same size"
            )
        if (layout.channels, layout.has_alpha) != (self._layout.channels, self._layout.has_alpha):
            raise ImageError(
                f"frame {index} is {_describe(layout)} but frame {self.start} is "
                f"{_describe(self._layout)}; every frame must have the same channels"
            )

    def _add_key(self, index: int, frame: np.ndarray) -> None:
        if self._sites is None:
            self._sites = initial_sites(self._shape, self.params)
        future = self._executor.submit(_optimize_task, frame, self._sites, self.params)
        self._keys.append((index, future))

    def _schedule(self) -> None:
        """Submit the drawing of every frame whose key frames are optimised."""
        while self._keys:
            ka, fa = self._keys[0]
            if not fa.done():
                return
            if self._drawn_to < ka:  # the first key frame of the run
                self._draw(ka, fa.result(), None, 0.0)
            if len(self._keys) < 2 or not self._keys[1][1].done():
                return
            kb, fb = self._keys[1]
            a, b = fa.result(), fb.result()
            for i in range(ka + 1, kb):
                self._draw(i, a, b, (i - ka) / (kb - ka))
            self._draw(kb, b, None, 0.0)
            self._keys.popleft()

    def _draw(self, index: int, a: Pattern, b: Pattern | None, t: float) -> None:
        future = self._executor.submit(_render_task, a, b, t, self.params, self._layout)
        self._out.append((index, future))
        self._drawn_to = index

    def _collect(self, block: bool) -> list[tuple[int, np.ndarray]]:
        ready: list[tuple[int, np.ndarray]] = []
        # Back-pressure: at most workers + 1 key frames and a few intervals of drawing in
        # flight, so a fast source cannot fill memory.
        key_limit = self.workers + 1
        out_limit = 2 * self.key_frames.key_every + self.workers
        while True:
            self._schedule()
            while self._out and self._out[0][1].done():
                index, future = self._out.popleft()
                ready.append((index, future.result()))
            busy = [f for _, f in self._keys if not f.done()]
            if block:
                if not self._out and not busy:
                    return ready
            elif len(busy) < key_limit and len(self._out) <= out_limit:
                return ready
            # Wait for the oldest piece of work: results come back in frame order.
            oldest = self._out[0][1] if self._out else busy[0]
            wait([oldest])


def _describe(layout: Layout) -> str:
    kind = "grey" if layout.channels == 1 else "RGB"
    return kind + ("+alpha" if layout.has_alpha else "")


def animate(
    frames: Iterable[np.ndarray],
    params: Params | None = None,
    *,
    first: int = 0,
    last: int | None = None,
    start: int | None = None,
    workers: int = 1,
) -> Iterator[tuple[int, np.ndarray]]:
    """Stained glass of a sequence of frames by the key-frame method (section 6).

    Parameters
    ----------
    frames : iterable of arrays
        The frames, in order, numbered from ``start`` (default ``first``); read one at a
        time.
    params, first, last, start, workers
        As for :class:`Animator`.

    Yields
    ------
    (int, array)
        Each output frame's number and image, in order, in the input's dtype and layout.

    Examples
    --------
    >>> import numpy as np, vitrail
    >>> frames = (np.full((16, 16), v, np.uint8) for v in range(0, 250, 50))
    >>> params = vitrail.Params(cell_size=6, key_every=4, local_sweeps=1)
    >>> [i for i, _ in vitrail.animate(frames, params)]
    [0, 1, 2, 3, 4]
    """
    with Animator(params, first=first, last=last, start=start, workers=workers) as animator:
        index = animator.start
        for image in frames:
            yield from animator.push(index, image)
            index += 1
        yield from animator.finish()
