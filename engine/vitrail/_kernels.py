"""Compiled inner loops (numba), where a pixel-by-pixel loop beats numpy.

They serve :mod:`vitrail._voronoi` (``nearest_labels``),
:mod:`vitrail._energy` (``cell_sums``, ``reference_sums``), :mod:`vitrail._optimize`
(``local_sweep``, ``evaluate_sites``, ``walk_group``, ``estimate_moves``,
``greedy_colouring``, ``cell_boxes``, ``label_neighbours``, ``square_of_table``,
``halve``), :mod:`vitrail._detail` (``sobel_magnitude``),
:mod:`vitrail._relocate`
(``relocation_pairs`` and, at the end, ``cell_reach``, ``race_candidates``,
``deletion_slots``, ``deletion_sums``, ``insertion_sums_in``, ``insertion_sums_parallel``,
``keep_pairs``) and the renderer:
:mod:`vitrail._diagram` (``nearest_first``, ``voronoi_cells``, ``pad_polygons``,
``shared_edges``, ``polygon_lines``, ``clip_polygons``), :mod:`vitrail._raster`
(``scan_rows``, ``scan_edges``), :mod:`vitrail._cells` (``bucket_spans``, ``sort_rows``,
``tie_candidates``), :mod:`vitrail._render` (``corner_exponents``, ``corner_weights``,
``draw_rows``) and :mod:`vitrail._lead` (``edge_half_widths``, ``inset_rows``,
``glass_columns``).  Each of those keeps its numpy code and asks :data:`AVAILABLE` which
to run.  They stay in one module rather than beside the modules they serve, on purpose:

* one place chooses compiled or numpy (numba present, new enough, ``VITRAIL_NUMBA`` not
  0): the tests switch every kernel off at once with ``monkeypatch.setattr(_kernels,
  "AVAILABLE", False)``, and hosts report that one flag (the GIMP installer, the engine
  process);
* numba is imported (about 0.2 s), and its on-disk cache (``cache=True``: ``*.nbi``/
  ``*.nbc`` files in ``__pycache__``, left out of the sdist) is looked up, from one source
  file, only when the first kernel is called: importing this module, or any that uses
  it, does not import numba;
* compiled functions share compiled helpers (:class:`Grid`, used by ``nearest_labels``
  and ``local_sweep``; ``_energy_of``), which numba can only call as compiled functions.

The local step (section 4.3) is the paper's method taken literally: one site at a time,
the exact change of E_color of each of its 8 moves, the best one applied before the next
site is looked at, in the canonical order of :mod:`vitrail._optimize` (``local_sweep``
runs it as written).  ``evaluate_sites`` evaluates a group's sites at once, on all
threads (:func:`in_parallel`), recording what each evaluation read; ``walk_group`` then
applies them in order, evaluating a site again where an earlier move changed what it
read, so the result is ``local_sweep``'s whatever the number of threads.  No pixel of
``s`` within (D - sqrt 2) / 2 of it (D: the distance to its nearest other site) can leave
under any move, so that disk is not scanned.  At 12 megapixels an evaluation touches a
few hundred cache lines spread over the image-sized arrays, and spent about half its time
waiting for them: ``evaluate_sites`` and ``walk_group`` prefetch the next site's lines
(:func:`_prefetch`, ``llvm.prefetch``) while working on one, and ``_scan`` each
candidate's sums as it finds it.

Which pixels a move can change, per site ``s`` moving by one pixel to ``t``:

* a pixel ``p`` of another cell ``o`` joins ``s`` only if ``|p - s| < |p - o| + sqrt 2``;
* a pixel of ``s`` leaves only to its nearest other site ``u``, and only if
  ``|p - u| < |p - s| + sqrt 2``; every such ``u`` lies within ``2 R + sqrt 2`` of ``s``,
  ``R`` being the farthest pixel of ``s``, so a grid of sites finds them all.

The candidates are the pixels that change owner under at least one of the 8 moves, tested
exactly in integers with the engine's tie rule (nearer, then lower index): ``p`` joins if
``s`` moved as near to it as a move goes wins against ``o``, and leaves if ``u`` wins
against ``s`` moved as far from it as a move goes.  Every candidate passes the sqrt 2
tests above, and a pixel that no move changes adds nothing to a move's sums, so the sums
are those of any larger set taken in the same (raster) order.  The window scanned for a
site is its cell's bounding box (kept as a superset while cells change) plus a margin;
when a pixel on the window's edge passes the first sqrt 2 test (with a margin over
sqrt 2), the window grows and the site is evaluated again.

numba (0.59 or newer) is optional: without it, or with ``VITRAIL_NUMBA=0``,
:data:`AVAILABLE` is False and the optimiser runs its numpy code (GIMP's and Blender's
Python may lack numba).  :data:`AVAILABLE` is decided from numba's package metadata; a
numba that is installed but fails to import (say, built for another numpy) is found on
the first call, which then runs the Python source and sets :data:`AVAILABLE` to False,
logging a warning.  Each compiled function keeps its Python source as ``py_func``;
the tests run both and compare.
"""

from __future__ import annotations

import functools
import importlib.util
import logging
import math
import os
import threading

import numpy as np

log = logging.getLogger("vitrail")


def _numba_version() -> str | None:
    """numba's installed version, or None: from the name of the ``numba-<version>.dist-info``
    folder beside the package (where pip, uv and conda put it), else from its metadata by
    :mod:`importlib.metadata`, whose import alone costs more than all of this (15-40 ms on
    this project's machine, with the email parser it pulls in; a still's import skips it)."""
    spec = importlib.util.find_spec("numba")
    if spec is None:
        return None
    for folder in spec.submodule_search_locations or ():
        parent = os.path.dirname(os.path.abspath(folder))
        try:
            names = sorted(os.listdir(parent))
        except OSError:
            continue
        for name in names:
            if name.startswith("numba-") and name.endswith(".dist-info"):
                return name[len("numba-") : -len(".dist-info")]
    from importlib import metadata

    try:
        return metadata.version("numba")
    except metadata.PackageNotFoundError:
        return None  # one without metadata (not as pip installs it)


def _numba_usable() -> bool:
    """Whether the compiled loops run, decided without importing numba (about 0.2 s):
    numba installed (see :func:`_numba_version`) and 0.59 or newer, and ``VITRAIL_NUMBA``
    not 0."""
    if os.environ.get("VITRAIL_NUMBA", "1") == "0":
        return False
    try:
        version = _numba_version()
    except (ImportError, ValueError):
        return False
    if version is None:
        return False
    try:
        return tuple(int(v) for v in version.split(".")[:2]) >= (0, 59)
    except ValueError:  # a version such as "0.60.0rc1" still parses; anything else: no
        return False


AVAILABLE = _numba_usable()

# Name -> (Python function, runs on numba's threads) of every kernel, in definition order.
# numba is imported, and every kernel becomes a numba dispatcher in this module's
# globals, on the first call of any kernel (_load): compiled code calls other kernels
# (_grid_query, _energy_of...) by the global name, which numba resolves when it compiles,
# so all must be dispatchers by then.  Until then each name holds a stand-in that loads,
# then calls the dispatcher.
_KERNELS: dict[str, tuple[object, bool]] = {}
_loaded = False
_load_lock = threading.Lock()
_prange = range  # numba.prange once numba is loaded (the Python source runs either)


def _load() -> None:
    global _loaded, AVAILABLE, _prange
    with _load_lock:
        if _loaded:
            return
        try:
            import numba
        except ImportError as e:  # found but broken (e.g. a numpy it does not support)
            AVAILABLE = False
            log.warning("vitrail: numba does not load (%s); the numpy code runs instead", e)
        else:
            _prange = numba.prange
            globals()["_prefetch_hint"] = _prefetch_intrinsic()
            for name, (fn, parallel) in _KERNELS.items():
                if parallel:
                    compiled = numba.njit(parallel=True, cache=True, nogil=True)(fn)
                    globals()[name] = _one_at_a_time(numba, compiled, fn)
                else:
                    globals()[name] = numba.njit(cache=True, nogil=True)(fn)
        _loaded = True


def _prefetch_hint(a, i):
    """Nothing, in the Python source; :func:`_load` puts ``llvm.prefetch`` here."""


def _prefetch_intrinsic():
    """``llvm.prefetch`` (read, keep in every cache level) of the address of ``a[i]``, for a
    1-d array ``a``: compiled code's :func:`_prefetch_hint`."""
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def prefetch(typingctx, a, i):
        def codegen(context, builder, signature, args):
            aryty = signature.args[0]
            ary = context.make_array(aryty)(context, builder, args[0])
            ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1]],
                                           wraparound=False)  # fmt: skip
            i32 = ir.IntType(32)
            byte_ptr = ir.IntType(8).as_pointer()
            fnty = ir.FunctionType(ir.VoidType(), [byte_ptr, i32, i32, i32])
            fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")
            at = builder.bitcast(ptr, byte_ptr)
            builder.call(fn, [at, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
            return context.get_dummy_value()

        return types.void(a, i), codegen

    return prefetch


def _one_at_a_time(numba, compiled, fn):
    """A kernel on numba's threads, called from Python only: one call at a time (numba's
    default threading layer aborts the process on calls from two threads at once, as a
    host's preview thread could make), on :func:`threads` threads."""

    @functools.wraps(fn)
    def run(*args):
        with _PARALLEL:
            numba.set_num_threads(min(threads(), numba.config.NUMBA_NUM_THREADS))
            return compiled(*args)

    run.py_func = fn
    return run


def _register(fn, parallel: bool):
    fn.py_func = fn
    if not AVAILABLE:
        return fn  # the numpy code runs; tests may still call py_func
    _KERNELS[fn.__name__] = (fn, parallel)

    @functools.wraps(fn)
    def first_call(*args):
        _load()
        compiled = globals()[fn.__name__]
        # numba did not load: this one call runs the Python source (the same results);
        # AVAILABLE is now False, so later calls take the numpy code.
        return (fn if compiled is first_call else compiled)(*args)

    first_call.py_func = fn
    return first_call


def _jit(fn):
    """A compiled kernel (numba, ``cache=True, nogil=True``), loaded on first use."""
    return _register(fn, False)


def _pjit(fn):
    """A compiled kernel that runs its ``_prange`` loops on numba's threads."""
    return _register(fn, True)


__all__ = [
    "AVAILABLE",
    "Grid",
    "threads",
    "set_threads",
    "in_parallel",
    "local_sweep",
    "evaluate_sites",
    "walk_group",
    "greedy_colouring",
    "nearest_labels",
    "cell_sums",
    "estimate_moves",
    "halve",
    "square_of_table",
    "sobel_magnitude",
    "scan_rows",
    "scan_edges",
    "clip_polygons",
    "nearest_first",
    "voronoi_cells",
    "pad_polygons",
    "shared_edges",
    "edge_half_widths",
    "polygon_lines",
    "corner_exponents",
    "corner_weights",
    "bucket_spans",
    "sort_rows",
    "tie_candidates",
    "inset_rows",
    "glass_columns",
    "draw_rows",
    "relocation_pairs",
    "cell_reach",
    "race_candidates",
    "deletion_slots",
    "deletion_sums",
    "insertion_sums_in",
    "insertion_sums_parallel",
    "keep_pairs",
    "reference_sums",
    "cell_boxes",
    "label_neighbours",
]


def threads() -> int:
    """Threads the compiled loops run on: ``VITRAIL_THREADS``, else the cores this process
    may run on.  No result depends on it (see :func:`evaluate_sites`)."""
    if _THREADS is not None:
        return _THREADS
    value = os.environ.get("VITRAIL_THREADS", "")
    if value.strip().isdigit() and int(value) > 0:
        return int(value)
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # macOS, Windows
        return max(os.cpu_count() or 1, 1)


def set_threads(count: int | None) -> None:
    """Use ``count`` threads from now on (None: back to :func:`threads`' default)."""
    global _THREADS, _POOL
    if count is not None and count < 1:
        raise ValueError(f"threads: {count} is not a positive whole number")
    _THREADS = count
    with _POOL_LOCK:
        if _POOL is not None:
            _POOL.shutdown()
            _POOL = None


_THREADS: int | None = None
_POOL = None
_PARALLEL = threading.Lock()
_POOL_LOCK = threading.Lock()
#: Sites evaluated per task: fewer, and handing tasks to threads costs more than it saves.
_TASK_SITES = 8
#: Pieces per thread: the threads wait for the last piece at the end of each call, on
#: average half a piece, so a call is cut finer than one piece a thread (8 pieces a thread
#: left a core idle for 5-7% of a parallel evaluation; 32 leave about 3%).
_PIECES_PER_THREAD = 32


def in_parallel(task, count: int) -> None:
    """Run ``task(start, stop)`` over ``range(count)`` in pieces, on :func:`threads` threads
    (the compiled loops release the GIL); each piece must write only its own part.

    The calling thread works too: it and ``threads() - 1`` pool threads take the pieces
    one after the other from a shared counter, so a slow piece does not hold the others.
    """
    n = threads()
    if n == 1 or count < 2 * _TASK_SITES:
        task(0, count)
        return
    global _POOL
    with _POOL_LOCK:  # two host threads may start the first parallel step at once
        if _POOL is None:
            from concurrent.futures import ThreadPoolExecutor

            _POOL = ThreadPoolExecutor(n - 1, thread_name_prefix="vitrail")
        pool = _POOL
    pieces = min(_PIECES_PER_THREAD * n, max(count // _TASK_SITES, 1))
    bounds = [count * k // pieces for k in range(pieces + 1)]
    taken = iter(range(pieces))
    lock = threading.Lock()

    def work() -> None:
        while True:
            with lock:
                k = next(taken, None)
            if k is None:
                return
            task(bounds[k], bounds[k + 1])

    helpers = [pool.submit(work) for _ in range(n - 1)]
    try:
        work()
    finally:  # never return while a helper still writes
        for future in helpers:
            future.result()


# The 8 moves, as in vitrail._optimize.MOVES (counter-clockwise from +x).
_DX = np.array([1, 1, 0, -1, -1, -1, 0, 1], np.int64)
_DY = np.array([0, 1, 1, 1, 0, -1, -1, -1], np.int64)
# sqrt 2 and a little: a one-pixel move changes a distance by at most sqrt 2.
_REACH = 1.41422
_NO_SITE = np.iinfo(np.int64).max
# Window margin around a cell's bounding box, and its growth when too small.
_MARGIN = 4


class Grid:
    """Sites bucketed on a square grid (linked lists), for "every site within r" queries.

    ``head[b]`` is the first site of bucket ``b`` (-1: none) and ``nxt[i]`` the next site
    after site ``i`` in its bucket; :func:`local_sweep` keeps them up to date as sites move.
    """

    def __init__(self, xy: np.ndarray, shape: tuple[int, int], spacing: float) -> None:
        h, w = shape
        self.size = max(int(math.ceil(spacing)), 4)
        self.gw = (w + self.size - 1) // self.size
        self.gh = (h + self.size - 1) // self.size
        self.head = np.full(self.gw * self.gh, -1, np.int64)
        self.nxt = np.full(len(xy), -1, np.int64)
        _grid_fill(self.head, self.nxt, np.asarray(xy, np.int64), self.size, self.gw)


@_jit
def _prefetch(a, i):
    """Ask for the cache line of ``a[i]`` (1-d) ahead of its use: a hint, no result
    changes.  The local step reads and writes a few hundred scattered lines per site, in
    arrays of the image's size, and waited for most of them one after the other."""
    _prefetch_hint(a, i)


@_jit
def _grid_fill(head, nxt, xy, size, gw):
    for i in range(xy.shape[0] - 1, -1, -1):
        b = (xy[i, 1] // size) * gw + xy[i, 0] // size
        nxt[i] = head[b]
        head[b] = i


@_jit
def _grid_move(head, nxt, size, gw, i, old_x, old_y, new_x, new_y):
    a = (old_y // size) * gw + old_x // size
    b = (new_y // size) * gw + new_x // size
    if a == b:
        return
    # Unlink i from bucket a, then push it onto bucket b.
    if head[a] == i:
        head[a] = nxt[i]
    else:
        k = head[a]
        while nxt[k] != i:
            k = nxt[k]
        nxt[k] = nxt[i]
    nxt[i] = head[b]
    head[b] = i


@_jit
def _grid_query(head, nxt, size, gw, gh, xy, cx, cy, r, skip, out):
    """Sites within ``r`` of (cx, cy), ``skip`` left out, into ``out``; returns the count."""
    r2 = r * r
    bx0 = max(int((cx - r) // size), 0)
    bx1 = min(int((cx + r) // size), gw - 1)
    by0 = max(int((cy - r) // size), 0)
    by1 = min(int((cy + r) // size), gh - 1)
    m = 0
    for by in range(by0, by1 + 1):
        for bx in range(bx0, bx1 + 1):
            k = head[by * gw + bx]
            while k >= 0:
                if k != skip:
                    dx = xy[k, 0] - cx
                    dy = xy[k, 1] - cy
                    if dx * dx + dy * dy <= r2:
                        if m == out.shape[0]:
                            return -1  # out is full: the caller grows it
                        out[m] = k
                        m += 1
                k = nxt[k]
    return m


@_jit
def _energy_of(w, s0, s1, s2, q, c0, c1, c2, channels, paper):
    """E_k from the sums (vitrail._energy.cell_energy): the mean rule, or colour c."""
    # Channels added in order, as numpy's sum over three elements does.
    if paper:
        dot_cs = c0 * s0
        dot_cc = c0 * c0
        if channels == 3:
            dot_cs += c1 * s1
            dot_cs += c2 * s2
            dot_cc += c1 * c1
            dot_cc += c2 * c2
        return q - 2.0 * dot_cs + w * dot_cc
    if not w > 0.0:
        return 0.0
    ss = s0 * s0
    if channels == 3:
        ss += s1 * s1
        ss += s2 * s2
    return q - ss / w


@_jit
def _scan(s, labels, width, height, xy, box, head, nxt, gsize, gw, gh, cands, near, reads,
          win, refs):  # fmt: skip
    """Candidate pixels of site ``s`` (see the module docstring), into ``cands``.

    ``cands`` is (pixel, inside s, other cell, its squared distance, x, y) and ``near``
    gets the sites within reach and 1.5 px more (a site farther away cannot come within
    reach in one move), nearest first.  With ``reads`` (a (cells,) array; length 0 for
    none) it also gets every label of the window, whose sites' positions the evaluation
    reads too, and ``win`` the window (y0, y1, x0, x1).  Returns (candidates, sites near,
    labels, window regrowths); a negative count means its array was too small
    (candidates: minus the pixels needed; the others: -1), and nothing else is valid.

    ``box[s]`` becomes the cell's bounding box (moves only grow boxes; no result depends
    on one, only the pixels scanned), and the reference sums ``refs`` (w, w R, w |R|^2)
    of each candidate are prefetched as it is found, for :func:`_best_move`.
    """
    c_pix, c_inner, c_other, c_d2o, c_x, c_y = cands
    r_wt, r_wc, r_q = refs
    sx = xy[s, 0]
    sy = xy[s, 1]
    # The farthest pixel of s (within its box, which holds the cell), then every site
    # that may take a pixel of s, nearest first: a pixel p of s can only go to u if
    # |s - u| < 2 |p - s| + sqrt 2.
    # The box shrinks to the cell's own on the way: a box grown over several sweeps made
    # windows a quarter larger than the cells need.
    r2 = 0
    y_lo, y_hi, x_lo, x_hi = height, 0, width, 0
    for y in range(box[s, 0], box[s, 1]):
        row = y * width
        for x in range(box[s, 2], box[s, 3]):
            if labels[row + x] == s:
                d2 = (x - sx) * (x - sx) + (y - sy) * (y - sy)
                if d2 > r2:
                    r2 = d2
                y_lo = min(y_lo, y)
                y_hi = y + 1
                x_lo = min(x_lo, x)
                x_hi = max(x_hi, x + 1)
    box[s, 0], box[s, 1], box[s, 2], box[s, 3] = y_lo, y_hi, x_lo, x_hi
    reach = 2.0 * math.sqrt(r2) + _REACH + 0.01
    n_near = _grid_query(head, nxt, gsize, gw, gh, xy, sx, sy, reach + 1.5, s, near)
    if n_near < 0:
        return 0, -1, 0, 0
    # Nearest first, by insertion (a few dozen sites; the order of equal distances does
    # not matter: ties between sites are decided by index below).
    # Rows: squared distance to s, x, y, and (per window row) squared y distance.
    nb = np.empty((4, n_near), np.int64)
    near_d2, near_x, near_y, near_dy2 = nb[0], nb[1], nb[2], nb[3]
    for m in range(n_near):
        u = near[m]
        d2 = (xy[u, 0] - sx) ** 2 + (xy[u, 1] - sy) ** 2
        k = m
        while k > 0 and near_d2[k - 1] > d2:
            near_d2[k] = near_d2[k - 1]
            near[k] = near[k - 1]
            k -= 1
        near_d2[k] = d2
        near[k] = u
    for m in range(n_near):
        near_x[m] = xy[near[m], 0]
        near_y[m] = xy[near[m], 1]
    margin = _MARGIN
    regrown = 0
    while True:
        y0 = max(box[s, 0] - margin, 0)
        y1 = min(box[s, 1] + margin, height)
        x0 = max(box[s, 2] - margin, 0)
        x1 = min(box[s, 3] + margin, width)
        area = (y1 - y0) * (x1 - x0)
        if area > c_pix.shape[0]:
            return -area, 0, 0, regrown
        # No pixel of s within (D - sqrt 2) / 2 of it can leave, D being the distance to
        # the nearest other site: |p - u| >= D - |p - s| >= |p - s| + sqrt 2.  That disk
        # (all of it s's) is skipped, row by row.
        safe = -1.0
        if n_near > 0:
            safe = 0.5 * (math.sqrt(near_d2[0]) - _REACH) - 1e-6
        safe2 = safe * safe if safe > 0.0 else -1.0
        # Candidate pixels: those that can change owner under some move.
        n_cand = 0
        n_read = 0
        fetched = -1
        if reads.shape[0] > 0:
            n_read = _note(reads, 0, s)
        last = s
        last_own = -1
        own_x = 0
        own_y = 0
        edge = False
        for y in range(y0, y1):
            row = y * width
            for m in range(n_near):
                near_dy2[m] = (near_y[m] - y) * (near_y[m] - y)
            on_y_edge = (y == y0 and y0 > 0) or (y == y1 - 1 and y1 < height)
            skip_a = x1
            skip_b = x1
            dy2 = (y - sy) * (y - sy)
            if dy2 <= safe2:
                half = int(math.sqrt(safe2 - dy2))
                while half * half > safe2 - dy2:  # rounding: keep (x - sx)^2 <= safe2 - dy2
                    half -= 1
                skip_a = max(sx - half, x0)
                skip_b = min(sx + half + 1, x1)
            for x in range(x0, x1):
                if skip_a <= x < skip_b:
                    continue
                p = row + x
                own = labels[p]
                if reads.shape[0] > 0 and own != last and n_read >= 0:
                    n_read = _note(reads, n_read, own)
                    last = own
                ax = abs(x - sx)
                ay = abs(y - sy)
                ds2 = ax * ax + ay * ay
                if own == s:
                    # The nearest other site, the lower index on equal distances: the
                    # least d2 * 2^31 + index (as vitrail._voronoi.tie_key), branch-free.
                    bound = 2.0 * math.sqrt(ds2) + _REACH + 0.01
                    within = int(math.floor(bound * bound))
                    best = _NO_SITE
                    for m in range(n_near):
                        if near_d2[m] > within:
                            break  # no farther site can take p
                        ux = near_x[m] - x
                        key = ((ux * ux + near_dy2[m]) << 31) | near[m]
                        best = min(best, key)
                    if best == _NO_SITE:
                        continue
                    bo = best & 0x7FFFFFFF
                    bd = best >> 31
                    # p leaves s under some move iff bo wins against s moved as far
                    # from p as a move goes, (|bx| + 1, |by| + 1) away.
                    far = (ax + 1) * (ax + 1) + (ay + 1) * (ay + 1)
                    if far < bd or (far == bd and s < bo):
                        continue
                    c_inner[n_cand] = True
                    c_other[n_cand] = bo
                    c_d2o[n_cand] = bd
                else:
                    if own != last_own:
                        last_own = own
                        own_x = xy[own, 0]
                        own_y = xy[own, 1]
                    ox = own_x - x
                    oy = own_y - y
                    do2 = ox * ox + oy * oy
                    # A pixel on the window's edge within reach grows the window (the
                    # reach bounds every move) ...
                    if (on_y_edge or (x == x0 and x0 > 0) or (x == x1 - 1 and x1 < width)) and (
                        math.sqrt(ds2) < math.sqrt(do2) + _REACH
                    ):
                        edge = True
                    # ... and p is a candidate iff it joins s under some move: s moved
                    # as near to p as a move goes, (max(|bx| - 1, 0), max(|by| - 1, 0))
                    # away, wins against own.
                    nx = max(ax - 1, 0)
                    ny = max(ay - 1, 0)
                    near2 = nx * nx + ny * ny
                    if not (near2 < do2 or (near2 == do2 and s < own)):
                        continue
                    c_inner[n_cand] = False
                    c_other[n_cand] = own
                    c_d2o[n_cand] = do2
                c_pix[n_cand] = p
                c_x[n_cand] = x
                c_y[n_cand] = y
                n_cand += 1
                if (p >> 3) != fetched:  # the sums the moves will read, asked for now
                    fetched = p >> 3
                    _prefetch(r_wt, p)
                    _prefetch(r_q, p)
                    for ch in range(r_wc.shape[0]):
                        _prefetch(r_wc[ch], p)
        if not edge:
            win[0], win[1], win[2], win[3] = y0, y1, x0, x1
            return n_cand, n_near, n_read, regrown
        margin += _MARGIN
        regrown += 1


@_jit
def _note(reads, n, cell):
    """Add ``cell`` to the first ``n`` entries of ``reads`` unless there; -1 when full."""
    for k in range(n):
        if reads[k] == cell:
            return n
    if n == reads.shape[0]:
        return -1
    reads[n] = cell
    return n + 1


@_jit
def _changes(s, t_x, t_y, n_cand, cands, pix, other):
    """The candidate pixels that change owner when ``s`` moves to (t_x, t_y), in candidate
    order, into ``pix`` with their other cell in ``other`` (as ``-1 - o`` for a pixel that
    leaves s for o).  Returns their number, or -1 if ``pix`` is too small."""
    c_pix, c_inner, c_other, c_d2o, c_x, c_y = cands
    n = 0
    for c in range(n_cand):
        ex = c_x[c] - t_x
        ey = c_y[c] - t_y
        d2t = ex * ex + ey * ey
        o = c_other[c]
        d2o = c_d2o[c]
        wins = d2t < d2o or (d2t == d2o and s < o)
        if c_inner[c] == wins:
            continue  # stays where it is
        if n == pix.shape[0]:
            return -1
        pix[n] = c_pix[c]
        other[n] = -1 - o if c_inner[c] else o
        n += 1
    return n


@_jit
def _trade(n, pix, other, refs, channels, acc, partner, part):
    """Sums traded by the changes ``pix, other`` (from :func:`_changes`) of a move of s.

    ``refs`` holds the reference's per-pixel (w, w R, w |R|^2).  ``acc`` gets the moving
    cell's (dW, dS0..2, dQ); ``partner``/``part`` the other cells' (id, then dW, dS0..2,
    dQ).  Returns the number of partners.
    """
    wt, wc, q = refs
    for k in range(5):
        acc[k] = 0.0
    n_part = 0
    for c in range(n):
        p = pix[c]
        code = other[c]
        if code >= 0:
            o = code
            sign = 1.0  # p joins s from o
        else:
            o = -1 - code
            sign = -1.0  # p leaves s for o
        pw = wt[p]
        pq = q[p]
        k = 0
        while k < n_part and partner[k] != o:
            k += 1
        if k == n_part:
            partner[k] = o
            for m in range(5):
                part[k, m] = 0.0
            n_part += 1
        acc[0] += sign * pw
        part[k, 0] -= sign * pw
        for ch in range(channels):
            v = wc[ch, p]
            acc[1 + ch] += sign * v
            part[k, 1 + ch] -= sign * v
        acc[4] += sign * pq
        part[k, 4] -= sign * pq
    return n_part


@_jit
def _moved_energy(s, t, acc, W, S, Q, color, channels, paper):
    """E of the moving cell after the move: its sums plus ``acc``, its colour at ``t``."""
    w = W[s] + acc[0]
    s0 = S[s, 0] + acc[1]
    s1 = S[s, 1] + acc[2] if channels == 3 else 0.0
    s2 = S[s, 2] + acc[3] if channels == 3 else 0.0
    qq = Q[s] + acc[4]
    c0 = np.float64(color[t, 0])
    c1 = np.float64(color[t, 1]) if channels == 3 else 0.0
    c2 = np.float64(color[t, 2]) if channels == 3 else 0.0
    return _energy_of(w, s0, s1, s2, qq, c0, c1, c2, channels, paper)


@_jit
def _partner_energy(o, k, part, W, S, Q, colors, channels, paper):
    """E of partner cell ``o`` after the move: its sums plus ``part[k]``, its own colour."""
    w = W[o] + part[k, 0]
    s0 = S[o, 0] + part[k, 1]
    s1 = S[o, 1] + part[k, 2] if channels == 3 else 0.0
    s2 = S[o, 2] + part[k, 3] if channels == 3 else 0.0
    qq = Q[o] + part[k, 4]
    c0 = colors[o, 0]
    c1 = colors[o, 1] if channels == 3 else 0.0
    c2 = colors[o, 2] if channels == 3 else 0.0
    return _energy_of(w, s0, s1, s2, qq, c0, c1, c2, channels, paper)


@_jit
def _mean_color(k, W, S, colors, color, site_pixel, channels):
    """The mean rule's colour S / W, or the colour under the site for an empty cell."""
    if W[k] > 0.0:
        for ch in range(channels):
            colors[k, ch] = S[k, ch] / W[k]
    else:
        for ch in range(channels):
            colors[k, ch] = np.float64(color[site_pixel, ch])


@_jit
def _best_move_by_move(s, n_cand, cands, work, width, height, occ, xy, refs, color, W, S, Q, colors,
               cell_e, paper, tie):  # fmt: skip
    """:func:`_best_move` one move at a time, for a cell with very many partners."""
    pix, other, acc, partner, part, dE = work[:6]
    channels = color.shape[1]
    sx = xy[s, 0]
    sy = xy[s, 1]
    for j in range(8):
        tx = sx + _DX[j]
        ty = sy + _DY[j]
        dE[j] = np.inf
        if tx < 0 or tx >= width or ty < 0 or ty >= height or occ[ty * width + tx] >= 0:
            continue
        n = _changes(s, tx, ty, n_cand, cands, pix, other)
        n_part = _trade(n, pix, other, refs, channels, acc, partner, part)
        d = _moved_energy(s, ty * width + tx, acc, W, S, Q, color, channels, paper)
        d -= cell_e[s]
        for k in range(n_part):
            o = partner[k]
            d += _partner_energy(o, k, part, W, S, Q, colors, channels, paper) - cell_e[o]
        dE[j] = d
    return _chosen(dE, tie)


@_jit
def _best_move(s, n_cand, cands, work, width, height, occ, xy, refs, color, W, S, Q, colors,
               cell_e, paper, tie):  # fmt: skip
    """The exact change of E_color of each of the 8 moves of ``s``; returns the chosen
    move (the lowest direction within ``tie`` of the smallest, as
    :func:`vitrail._optimize.best_moves`; -1: none possible) and its change.

    One pass over the candidates adds each to the sums of the moves that change its
    owner, in candidate order per move and per partner cell, as :func:`_trade` adds a
    move's changes: the very same sums (and partners in the order they come), read once.
    """
    dE = work[5]
    slot, acc8, part8, first8, plist = work[6], work[7], work[8], work[9], work[10]
    work[11][0] = -1  # no sums to keep, unless the one pass below runs
    c_pix, c_inner, c_other, c_d2o, c_x, c_y = cands
    wt, wc, q = refs
    channels = color.shape[1]
    sx = xy[s, 0]
    sy = xy[s, 1]
    # The partner cells, and each candidate's.
    n_p = 0
    last = -1
    last_k = -1
    for c in range(n_cand):
        o = c_other[c]
        if o != last:
            k = 0
            while k < n_p and plist[k] != o:
                k += 1
            if k == n_p:
                if n_p == plist.shape[0]:
                    return _best_move_by_move(s, n_cand, cands, work, width, height, occ, xy,
                                              refs, color, W, S, Q, colors, cell_e, paper,
                                              tie)  # fmt: skip
                plist[k] = o
                n_p += 1
            last = o
            last_k = k
        slot[c] = last_k
    work[11][0] = n_p
    valid = np.zeros(8, np.bool_)
    for j in range(8):
        tx = sx + _DX[j]
        ty = sy + _DY[j]
        valid[j] = 0 <= tx < width and 0 <= ty < height and occ[ty * width + tx] < 0
        for m in range(5):
            acc8[j, m] = 0.0
        for k in range(n_p):
            first8[j, k] = n_cand
            for m in range(5):
                part8[j, k, m] = 0.0
    three = channels == 3
    for c in range(n_cand):
        p = c_pix[c]
        o = c_other[c]
        d2o = c_d2o[c]
        inner = c_inner[c]
        k = slot[c]
        bx = c_x[c] - sx
        by = c_y[c] - sy
        # The values are loaded once, and with the sign folded in, as sign * v.
        sign = -1.0 if inner else 1.0
        pw = sign * wt[p]
        pq = sign * q[p]
        v0 = sign * wc[0, p]
        v1 = sign * wc[1, p] if three else 0.0
        v2 = sign * wc[2, p] if three else 0.0
        for j in range(8):
            ex = bx - _DX[j]
            ey = by - _DY[j]
            d2t = ex * ex + ey * ey
            wins = d2t < d2o or (d2t == d2o and s < o)
            if inner == wins or not valid[j]:
                continue
            if first8[j, k] == n_cand:
                first8[j, k] = c
            a = acc8[j]
            b = part8[j, k]
            a[0] += pw
            b[0] -= pw
            a[1] += v0
            b[1] -= v0
            if three:
                a[2] += v1
                b[2] -= v1
                a[3] += v2
                b[3] -= v2
            a[4] += pq
            b[4] -= pq
    for j in range(8):
        dE[j] = np.inf
        if not valid[j]:
            continue
        t = (sy + _DY[j]) * width + sx + _DX[j]
        d = _moved_energy(s, t, acc8[j], W, S, Q, color, channels, paper)
        d -= cell_e[s]
        # Partners in the order of their first change, as _trade lists them.
        after = -1
        while True:
            k_next = -1
            for k in range(n_p):
                f = first8[j, k]
                if f < n_cand and f > after and (k_next < 0 or f < first8[j, k_next]):
                    k_next = k
            if k_next < 0:
                break
            after = first8[j, k_next]
            o = plist[k_next]
            d += _partner_energy(o, k_next, part8[j], W, S, Q, colors, channels, paper)
            d -= cell_e[o]
        dE[j] = d
    return _chosen(dE, tie)


@_jit
def _chosen(dE, tie):
    """The lowest direction within ``tie`` of the smallest finite change (-1: none)."""
    low = np.inf
    for j in range(8):
        low = min(low, dE[j])
    for j in range(8):
        if dE[j] < np.inf and dE[j] <= low + tie:
            return j, dE[j]
    return -1, np.inf


#: Partner cells :func:`_best_move` handles in one pass (more: one move at a time).
_PARTNERS = 48


@_jit
def _work(cap):
    """Scratch arrays for candidates (``cap`` pixels) and for one move's changes."""
    cands = (
        np.empty(cap, np.int64),
        np.empty(cap, np.bool_),
        np.empty(cap, np.int64),
        np.empty(cap, np.int64),
        np.empty(cap, np.int64),
        np.empty(cap, np.int64),
    )
    work = (
        np.empty(cap, np.int64),
        np.empty(cap, np.int64),
        np.empty(5, np.float64),
        np.empty(cap, np.int64),
        np.empty((cap, 5), np.float64),
        np.empty(8, np.float64),
        np.empty(cap, np.int64),  # _best_move: each candidate's partner slot ...
        np.empty((8, 5), np.float64),  # ... the moving cell's sums per move ...
        np.empty((8, _PARTNERS, 5), np.float64),  # ... the partners' ...
        np.empty((8, _PARTNERS), np.int64),  # ... their first change per move ...
        np.empty(_PARTNERS, np.int64),  # ... and the partner cells ...
        np.empty(1, np.int64),  # ... and how many
    )
    return cands, work


@_jit
def _apply(s, j, n, pix, other, work, labels, width, xy, occ, box, head, nxt, gsize, gw,
           color, refs, W, S, Q, colors, cell_e, paper, touched):  # fmt: skip
    """Move ``s`` by move ``j`` whose changes are ``pix, other`` (from :func:`_changes`):
    labels, sums, energies, colours, position, occupancy, grid and boxes.  Returns the
    number of partners, left in ``work``'s partner array."""
    acc, partner, part = work[2], work[3], work[4]
    n_part = _trade(n, pix, other, refs, color.shape[1], acc, partner, part)
    _commit(s, j, n, pix, other, n_part, acc, partner, part, labels, width, xy, occ, box,
            head, nxt, gsize, gw, color, W, S, Q, colors, cell_e, paper, touched)  # fmt: skip
    return n_part


@_jit
def _commit(s, j, n, pix, other, n_part, acc, partner, part, labels, width, xy, occ, box,
            head, nxt, gsize, gw, color, W, S, Q, colors, cell_e, paper, touched):  # fmt: skip
    """:func:`_apply` once the sums are traded: ``acc`` the moving cell's, ``part[k]`` its
    ``n_part`` partners' (``partner[k]``)."""
    channels = color.shape[1]
    sx = xy[s, 0]
    sy = xy[s, 1]
    tx = sx + _DX[j]
    ty = sy + _DY[j]
    t = ty * width + tx
    e_s = _moved_energy(s, t, acc, W, S, Q, color, channels, paper)
    for k in range(n_part):
        o = partner[k]
        e_o = _partner_energy(o, k, part, W, S, Q, colors, channels, paper)
        W[o] += part[k, 0]
        for ch in range(channels):
            S[o, ch] += part[k, 1 + ch]
        Q[o] += part[k, 4]
        cell_e[o] = e_o
        if not paper:
            _mean_color(o, W, S, colors, color, xy[o, 1] * width + xy[o, 0], channels)
        touched[o] = True
    W[s] += acc[0]
    for ch in range(channels):
        S[s, ch] += acc[1 + ch]
    Q[s] += acc[4]
    cell_e[s] = e_s
    if paper:
        for ch in range(channels):
            colors[s, ch] = color[t, ch]
    else:
        _mean_color(s, W, S, colors, color, t, channels)
    touched[s] = True
    occ[sy * width + sx] = -1
    occ[t] = s
    _grid_move(head, nxt, gsize, gw, s, sx, sy, tx, ty)
    xy[s, 0] = tx
    xy[s, 1] = ty
    # Relabel; boxes stay supersets of their cells: grow them by the pixels they gained.
    for c in range(n):
        p = pix[c]
        code = other[c]
        o = s if code >= 0 else -1 - code
        labels[p] = o
        py = p // width
        px = p - py * width
        box[o, 0] = min(box[o, 0], py)
        box[o, 1] = max(box[o, 1], py + 1)
        box[o, 2] = min(box[o, 2], px)
        box[o, 3] = max(box[o, 3], px + 1)
    box[s, 0] = min(box[s, 0], ty)
    box[s, 1] = max(box[s, 1], ty + 1)
    box[s, 2] = min(box[s, 2], tx)
    box[s, 3] = max(box[s, 3], tx + 1)


@_jit
def _evaluate(s, cands, work, near, reads, win, labels, width, height, xy, occ, box, head,
              nxt, gsize, gw, gh, color, refs, W, S, Q, colors, cell_e, paper,
              tie):  # fmt: skip
    """Scan and evaluate site ``s``, growing the scratch arrays as needed.

    Returns (move, its change, changes of that move in ``work``'s first two arrays or -1,
    candidates, sites near, labels of the window or -1, regrowths, cands, work, near): the
    arrays may be new.
    """
    while True:
        n_cand, n_near, n_read, regrown = _scan(
            s, labels, width, height, xy, box, head, nxt, gsize, gw, gh, cands, near, reads,
            win, refs,
        )  # fmt: skip
        if n_cand < 0:
            cands, work = _work(-2 * n_cand)
        elif n_near < 0:
            near = np.empty(2 * near.shape[0], np.int64)
        else:
            break
    j, d = _best_move(s, n_cand, cands, work, width, height, occ, xy, refs, color, W, S, Q,
                      colors, cell_e, paper, tie)  # fmt: skip
    n = -1
    if j >= 0:
        n = _changes(s, xy[s, 0] + _DX[j], xy[s, 1] + _DY[j], n_cand, cands, work[0],
                     work[1])  # fmt: skip
    return j, d, n, n_cand, n_near, n_read, regrown, cands, work, near


@_jit
def _scratch():
    """Fresh scratch arrays for :func:`_evaluate` (which grows them as needed)."""
    cands, work = _work(4096)
    return cands, work, np.empty(256, np.int64), np.empty(0, np.int64), np.empty(4, np.int64)


@_jit
def local_sweep(order, labels, width, xy, occ, box, head, nxt, gsize, gw, gh, color, wt,
                wc, q, W, S, Q, colors, cell_e, paper, energy, tie, touched, floor):  # fmt: skip
    """One sweep of the local step over the sites in ``order``, each moved before the next.

    Updates ``labels`` (flat, H*W), ``xy``, ``occ`` (flat, site on a pixel or -1), ``box``
    (N, 4: y0, y1, x0, x1, a superset of each cell), the grid, the sums ``W, S, Q``, the
    ``colors`` and energies ``cell_e`` in place, and sets ``touched`` for every cell that
    changed.  Moves within ``tie`` of the best count as equal (the lowest direction wins);
    a site moves only if that lowers the energy by more than ``floor`` (and than 1e-12 of
    it: :func:`vitrail._optimize.min_gain`).  This is the canonical order, which
    :func:`evaluate_sites` with :func:`walk_group` reproduce exactly on several threads.
    Returns (energy, moves, evaluations, window regrowths).
    """
    height = labels.shape[0] // width
    cands, work, near, no_reads, win = _scratch()
    refs = (wt, wc, q)
    moves = 0
    evaluations = 0
    regrown = 0
    for idx in range(order.shape[0]):
        s = order[idx]
        evaluations += 1
        j, d, n, _, _, _, g, cands, work, near = _evaluate(
            s, cands, work, near, no_reads, win, labels, width, height, xy, occ, box, head,
            nxt, gsize, gw, gh, color, refs, W, S, Q, colors, cell_e, paper, tie,
        )  # fmt: skip
        regrown += g
        if j < 0 or not d < -max(1e-12 * max(energy, 1e-12), floor):
            continue
        _apply(s, j, n, work[0], work[1], work, labels, width, xy, occ, box, head, nxt, gsize,
               gw, color, refs, W, S, Q, colors, cell_e, paper, touched)  # fmt: skip
        energy += d
        moves += 1
    return energy, moves, evaluations, regrown


#: Per site of a group, the most changed pixels, sites and cells read the parallel
#: evaluation keeps; a site with more is evaluated again when its turn comes.
_KEEP_CHANGES = 384
_KEEP_READS = 96
_KEEP_PARTNERS = 16


@_jit
def _prefetch_window(s, box, xy, labels, occ, width, height):
    """Prefetch the labels of site ``s``'s window (its box and margin) and of one margin
    more, where about one window in four grows, and the occupancy around the site, which
    :func:`_evaluate` reads."""
    y0 = max(box[s, 0] - 2 * _MARGIN, 0)
    y1 = min(box[s, 1] + 2 * _MARGIN, height)
    x0 = max(box[s, 2] - 2 * _MARGIN, 0)
    x1 = min(box[s, 3] + 2 * _MARGIN, width)
    for y in range(y0, y1):
        row = y * width
        for x in range(row + x0, row + x1, 16):
            _prefetch(labels, x)
        _prefetch(labels, row + x1 - 1)
    for y in range(max(xy[s, 1] - 1, 0), min(xy[s, 1] + 2, height)):
        _prefetch(occ, y * width + xy[s, 0])


@_jit
def _prefetch_record(i, chg_pix, chg_other, pos_out, sums_out, win_out, keep_partner,
                     keep_part):  # fmt: skip
    """Prefetch the first lines of site ``i``'s record (:func:`evaluate_sites` writes it,
    :func:`walk_group` reads it)."""
    for c in range(0, 64, 8):
        _prefetch(chg_pix[i], c)
        _prefetch(chg_other[i], c)
    for c in range(0, 48, 8):
        _prefetch(pos_out[i], c)
    _prefetch(sums_out[i], 0)
    _prefetch(win_out[i], 0)
    _prefetch(keep_partner[i], 0)
    for c in range(0, 40, 8):
        _prefetch(keep_part[i].reshape(-1), c)


@_jit
def _prefetch_move(s, n, pix, xy, labels, occ, dirty, width):
    """Prefetch what applying the move of ``s`` that changes ``pix[:n]`` writes: their
    labels and dirty marks, and the occupancy at ``s``."""
    _prefetch(occ, xy[s, 1] * width + xy[s, 0])
    line = -1
    for c in range(n):
        p = pix[c]
        if (p >> 4) != line:
            line = p >> 4
            _prefetch(labels, p)
            _prefetch(dirty, p)


@_jit
def _prefetch_cells(s, n, partners, W, S, Q, colors, cell_e, box):
    """Prefetch the sums, colours, energies and boxes of ``s`` and ``partners[:n]``, the
    cells a move of ``s`` changes."""
    for k in range(-1, n):
        o = s if k < 0 else partners[k]
        _prefetch(W, o)
        _prefetch(Q, o)
        _prefetch(cell_e, o)
        _prefetch(S[o], 0)
        _prefetch(colors[o], 0)
        _prefetch(box[o], 0)


@_jit
def evaluate_sites(sites, visit, start, stop, labels, width, xy, occ, box, head, nxt, gsize, gw, gh,
                   color, wt, wc, q, W, S, Q, colors, cell_e, paper, tie, best, gain, n_chg,
                   chg_pix, chg_other, n_pos, pos_out, n_sums, sums_out, win_out,
                   n_keep, keep_acc, keep_partner, keep_part, regrown):  # fmt: skip
    """Evaluate ``sites[visit[start:stop]]`` against the current state, changing nothing in
    it but the boxes of the sites evaluated, each shrunk to its cell's (see :func:`_scan`)
    (``visit``: a permutation, say by position, so that neighbouring windows follow each
    other in memory).  The next site's window and record are prefetched while one is
    evaluated.

    Per site i: its move ``best[i]`` (-1: none) and change ``gain[i]``, that move's
    changed pixels (``n_chg[i]`` of ``chg_pix[i], chg_other[i]``; -1: too many), and what
    the evaluation read: the sites whose positions it used (``n_pos``, ``pos_out``: those
    near it and those of its window's labels), the cells whose sums it used (``n_sums``,
    ``sums_out``: its own and those a move trades pixels with) and the pixels of its
    window (``win_out``); -1: too many to keep.  And the sums that move trades, for the
    moving cell (``keep_acc[i]``) and its ``n_keep[i]`` partners (``keep_partner[i]``,
    ``keep_part[i]``; -1: not kept), so that applying it reads no pixel again.  A site's
    evaluation reads no other site's box, so ranges may run on several threads at once.
    """
    height = labels.shape[0] // width
    cands, work = _work(4096)
    near = np.empty(256, np.int64)
    reads = np.empty(pos_out.shape[1], np.int64)
    win = np.empty(4, np.int64)
    refs = (wt, wc, q)
    for t in range(start, stop):
        i = visit[t]
        s = sites[i]
        if t + 1 < stop:  # the next site's window and record, asked for now
            k = visit[t + 1]
            _prefetch_window(sites[k], box, xy, labels, occ, width, height)
            _prefetch_record(k, chg_pix, chg_other, pos_out, sums_out, win_out, keep_partner,
                             keep_part)  # fmt: skip
        j, d, n, nc, nn, nr, g, cands, work, near = _evaluate(
            s, cands, work, near, reads, win, labels, width, height, xy, occ, box, head, nxt,
            gsize, gw, gh, color, refs, W, S, Q, colors, cell_e, paper, tie,
        )  # fmt: skip
        best[i] = j
        gain[i] = d
        regrown[i] = g
        n_chg[i] = n if n <= chg_pix.shape[1] else -1
        for c in range(max(n_chg[i], 0)):
            chg_pix[i, c] = work[0][c]
            chg_other[i, c] = work[1][c]
        # Positions: the sites near, then the window's labels.
        m = 0
        if nr < 0 or nn + nr > pos_out.shape[1]:
            m = -1
        else:
            for c in range(nn):
                pos_out[i, m] = near[c]
                m += 1
            for c in range(nr):
                pos_out[i, m] = reads[c]
                m += 1
        n_pos[i] = m
        # Sums: its own cell's and those of the cells some move trades pixels with (the
        # others' sums are not read); the candidates' other cells where _best_move went
        # move by move.
        m = 1
        sums_out[i, 0] = s
        n_p = work[11][0]
        if n_p >= 0:
            first8, plist = work[9], work[10]
            for k in range(n_p):
                for jj in range(8):
                    if first8[jj, k] < nc:
                        if m >= 0:
                            m = _note(sums_out[i], m, plist[k])
                        break
        else:
            c_other = cands[2]
            last = s
            for c in range(nc):
                o = c_other[c]
                if o != last and m >= 0:
                    m = _note(sums_out[i], m, o)
                    last = o
        n_sums[i] = m
        for c in range(4):
            win_out[i, c] = win[c]
        # The chosen move's sums, as _best_move added them.
        m = -1
        if j >= 0 and n_p >= 0 and n >= 0:
            acc8, part8, first8, plist = work[7], work[8], work[9], work[10]
            m = 0
            for k in range(n_p):
                if first8[j, k] >= nc:
                    continue  # not a partner of this move
                if m == keep_partner.shape[1]:
                    m = -1
                    break
                keep_partner[i, m] = plist[k]
                for c in range(5):
                    keep_part[i, m, c] = part8[j, k, c]
                m += 1
            for c in range(5):
                keep_acc[i, c] = acc8[j, c]
        n_keep[i] = m


#: Blocks of 2^_BLOCK_SHIFT pixels square mark where pixels were relabelled.
_BLOCK_SHIFT = 3
_BLOCK = 1 << _BLOCK_SHIFT


#: The stamps :func:`walk_group` marks with run from 1 to this, then again from 1.
STAMPS = 32767


def dirty_maps(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Zeroed ``dirty`` (per pixel) and ``dirty_blocks`` arrays for :func:`walk_group`:
    16-bit, for stamps up to :data:`STAMPS` (a quarter of the memory of 64-bit stamps,
    fewer cache lines written per move)."""
    blocks = ((height + _BLOCK - 1) >> _BLOCK_SHIFT) * ((width + _BLOCK - 1) >> _BLOCK_SHIFT)
    return np.zeros(height * width, np.int16), np.zeros(blocks, np.int16)


@_jit
def _window_dirty(win, dirty, dirty_blocks, width, stamp):
    """Whether a pixel of the window ``win`` (y0, y1, x0, x1) has ``dirty == stamp``:
    blocks first, then the pixels of the marked blocks."""
    blocks_w = (width + _BLOCK - 1) >> _BLOCK_SHIFT
    y0, y1, x0, x1 = win[0], win[1], win[2], win[3]
    for by in range(y0 >> _BLOCK_SHIFT, ((y1 - 1) >> _BLOCK_SHIFT) + 1):
        for bx in range(x0 >> _BLOCK_SHIFT, ((x1 - 1) >> _BLOCK_SHIFT) + 1):
            if dirty_blocks[by * blocks_w + bx] != stamp:
                continue
            for y in range(max(by << _BLOCK_SHIFT, y0), min((by + 1) << _BLOCK_SHIFT, y1)):
                row = y * width
                for x in range(max(bx << _BLOCK_SHIFT, x0), min((bx + 1) << _BLOCK_SHIFT, x1)):
                    if dirty[row + x] == stamp:
                        return True
    return False


@_jit
def _move_reaches(s, u, win, labels, width, xy, before):
    """Whether the move of site ``u`` (from ``before[u]`` to ``xy[u]``), made after site
    ``s`` was evaluated, can change that evaluation, the window ``win`` being unchanged
    (:func:`_window_dirty` says): if ``u`` owns a pixel of the window (whose joining
    tests read its position), or if it could, before or after, be as near to a pixel
    ``p`` of ``s`` as ``s`` moved as far from ``p`` as a move goes.  Otherwise ``u`` is
    nearer than that to no pixel of ``s``: it neither is nor becomes any pixel's nearest
    other site that some move of ``s`` could lose it to (:func:`_scan`'s test), and the
    disk that test skips, nearer ``s`` than any other site, is among those pixels."""
    sx = xy[s, 0]
    sy = xy[s, 1]
    ax_, ay_ = before[u, 0], before[u, 1]
    bx_, by_ = xy[u, 0], xy[u, 1]
    for y in range(win[0], win[1]):
        row = y * width
        dy = abs(y - sy) + 1
        for x in range(win[2], win[3]):
            own = labels[row + x]
            if own == u:
                return True
            if own != s:
                continue
            dx = abs(x - sx) + 1
            far = dx * dx + dy * dy
            if (x - ax_) * (x - ax_) + (y - ay_) * (y - ay_) <= far:
                return True
            if (x - bx_) * (x - bx_) + (y - by_) * (y - by_) <= far:
                return True
    return False


@_jit
def walk_group(sites, best, gain, n_chg, chg_pix, chg_other, n_pos, pos_out, n_sums,
               sums_out, win_out, n_keep, keep_acc, keep_partner, keep_part, stamp, changed,
               moved, before, dirty, dirty_blocks, labels, width,
               xy, occ, box, head, nxt, gsize, gw, gh, color, wt, wc, q, W, S, Q, colors,
               cell_e, paper, energy, tie, touched, floor):  # fmt: skip
    """Apply the moves of a group evaluated by :func:`evaluate_sites`, in order, exactly
    as :func:`local_sweep` would: a site is evaluated again first where an earlier move
    of the group changed what its evaluation read, a cell's sums (``changed``), a pixel's
    label in its window (``dirty``, flat H*W, and ``dirty_blocks``, the same per block of
    pixels, see :func:`_window_dirty`) or the position of a site it read (``moved[u] ==
    stamp``, ``before[u]`` where it was) in a way that can matter (:func:`_move_reaches`).
    Returns (energy, moves, re-evaluations, regrowths of those, evaluations kept although
    a site they read moved).
    """
    height = labels.shape[0] // width
    cands, work, near, no_reads, win = _scratch()
    refs = (wt, wc, q)
    moves = 0
    again = 0
    regrown = 0
    spared = 0
    for i in range(sites.shape[0]):
        s = sites[i]
        # Asked for ahead: the record of the site after next, and what the next site's
        # move writes (its pixels' labels and dirty marks, the occupancy, its cells).
        if i + 2 < sites.shape[0]:
            _prefetch_record(i + 2, chg_pix, chg_other, pos_out, sums_out, win_out,
                             keep_partner, keep_part)  # fmt: skip
        if i + 1 < sites.shape[0] and best[i + 1] >= 0:
            _prefetch_move(sites[i + 1], max(n_chg[i + 1], 0), chg_pix[i + 1], xy, labels, occ,
                           dirty, width)  # fmt: skip
            _prefetch_cells(sites[i + 1], max(n_keep[i + 1], 0), keep_partner[i + 1], W, S, Q,
                            colors, cell_e, box)  # fmt: skip
        fresh = (n_chg[i] < 0 and best[i] >= 0) or n_pos[i] < 0 or n_sums[i] < 0
        for c in range(max(n_sums[i], 0)):
            if fresh:
                break
            fresh = changed[sums_out[i, c]] == stamp
        passed = False  # a site it read moved, too far away to matter
        for c in range(max(n_pos[i], 0)):
            if fresh:
                break
            u = pos_out[i, c]
            if moved[u] == stamp:
                fresh = _move_reaches(s, u, win_out[i], labels, width, xy, before)
                passed = not fresh
        if not fresh:
            fresh = _window_dirty(win_out[i], dirty, dirty_blocks, width, stamp)
        if passed and not fresh:
            spared += 1
        if fresh:
            again += 1
            j, d, n, _, _, _, g, cands, work, near = _evaluate(
                s, cands, work, near, no_reads, win, labels, width, height, xy, occ, box,
                head, nxt, gsize, gw, gh, color, refs, W, S, Q, colors, cell_e, paper, tie,
            )  # fmt: skip
            regrown += g
            pix, other = work[0], work[1]
        else:
            j, d, n = best[i], gain[i], n_chg[i]
            pix, other = chg_pix[i], chg_other[i]
        if j < 0 or not d < -max(1e-12 * max(energy, 1e-12), floor):
            continue
        before[s, 0] = xy[s, 0]
        before[s, 1] = xy[s, 1]
        if not fresh and n_keep[i] >= 0:  # the sums as evaluated: no pixel read again
            n_part = n_keep[i]
            partner = keep_partner[i]
            _commit(s, j, n, pix, other, n_part, keep_acc[i], partner, keep_part[i], labels,
                    width, xy, occ, box, head, nxt, gsize, gw, color, W, S, Q, colors,
                    cell_e, paper, touched)  # fmt: skip
        else:
            n_part = _apply(s, j, n, pix, other, work, labels, width, xy, occ, box, head,
                            nxt, gsize, gw, color, refs, W, S, Q, colors, cell_e, paper,
                            touched)  # fmt: skip
            partner = work[3]
        changed[s] = stamp
        moved[s] = stamp
        for k in range(n_part):
            changed[partner[k]] = stamp
        blocks_w = (width + _BLOCK - 1) >> _BLOCK_SHIFT
        for c in range(n):
            p = pix[c]
            dirty[p] = stamp
            py = p // width
            dirty_blocks[(py >> _BLOCK_SHIFT) * blocks_w + ((p - py * width) >> _BLOCK_SHIFT)] = (
                stamp
            )
        energy += d
        moves += 1
    return energy, moves, again, regrown, spared


# --- global step (4.2): per-cell sums, the 3x3 estimate (labels: at the end) ------------


@_jit
def cell_sums(labels, wt, wc, q, n, W, S, Q):
    """W, S, Q per cell from the flat labels (pixel order, as numpy's bincount adds)."""
    channels = wc.shape[0]
    for i in range(n):
        W[i] = 0.0
        Q[i] = 0.0
        for ch in range(channels):
            S[i, ch] = 0.0
    m = labels.shape[0]
    if channels == 3:  # a run of one cell's pixels adds in registers: the same sums
        p = 0
        while p < m:
            k = labels[p]
            w_, q_, s0, s1, s2 = W[k], Q[k], S[k, 0], S[k, 1], S[k, 2]
            while p < m and labels[p] == k:
                w_ += wt[p]
                q_ += q[p]
                s0 += wc[0, p]
                s1 += wc[1, p]
                s2 += wc[2, p]
                p += 1
            W[k], Q[k], S[k, 0], S[k, 1], S[k, 2] = w_, q_, s0, s1, s2
        return
    for p in range(m):
        k = labels[p]
        W[k] += wt[p]
        Q[k] += q[p]
        for ch in range(channels):
            S[k, ch] += wc[ch, p]


@_pjit
def estimate_moves(labels, width, color, wt, colors32, into_src, into_own, groups):
    """The global step's 3x3 estimate (vitrail._optimize._estimate_moves), compiled.

    ``into_src`` and ``into_own`` (8, N) get the changes summed per move and joining
    cell, and per move and left cell, in float64 over float32 terms in pixel order, as
    the numpy code's two bincounts do; their sum is dE (transposed).  First, on all
    threads by rows, which of each pixel's 8 neighbours lie in another cell; then the 8
    moves in ``groups`` groups, a group per thread, each adding its moves' sums over all
    the pixels in order: so the sums are the same for any ``groups``.
    """
    height = labels.shape[0] // width
    channels = color.shape[1]
    other = np.empty(labels.shape[0], np.uint8)  # bit j: p - d_j is in another cell
    for y in _prange(height):
        for x in range(width):
            p = y * width + x
            own = labels[p]
            m = 0
            for j in range(8):
                sx = x - _DX[j]
                sy = y - _DY[j]
                if 0 <= sx < width and 0 <= sy < height and labels[sy * width + sx] != own:
                    m |= 1 << j
            other[p] = m
    step = np.empty(8, np.int64)  # p - d_j
    for j in range(8):
        step[j] = -(_DY[j] * width + _DX[j])
    per = (8 + groups - 1) // groups
    for g in _prange(groups):
        j0 = min(g * per, 8)
        j1 = min(j0 + per, 8)
        bits = ((1 << j1) - 1) ^ ((1 << j0) - 1)
        for p in range(labels.shape[0]):
            m = other[p] & bits
            if m == 0:
                continue
            own = labels[p]
            e_own = wt[p] * _error32(color, p, colors32, own, channels)
            last = -1
            delta = np.float32(0.0)
            for j in range(j0, j1):
                if m & (1 << j):
                    src = labels[p + step[j]]
                    if src != last:  # the same cell as the last neighbour: the same change
                        delta = wt[p] * _error32(color, p, colors32, src, channels) - e_own
                        last = src
                    into_src[j, src] += np.float64(delta)
                    into_own[j, own] += np.float64(delta)


@_jit
def _error32(color, p, colors32, k, channels):
    """The float32 squared distance from pixel ``p``'s colour to cell ``k``'s."""
    e = np.float32(0.0)
    for ch in range(channels):
        d = color[p, ch] - colors32[k, ch]
        e += d * d
    return e


@_jit
def greedy_colouring(order, ptr, nbrs, color):
    """Colour the graph (CSR ``ptr``, ``nbrs``) visiting ``order``: each vertex gets the
    smallest colour none of its already coloured neighbours has (``color`` -1 = none)."""
    used = np.zeros(ptr.shape[0] + 1, np.int64)  # used[c] == stamp: c is taken
    for stamp in range(1, order.shape[0] + 1):
        v = order[stamp - 1]
        for k in range(ptr[v], ptr[v + 1]):
            c = color[nbrs[k]]
            if c >= 0:
                used[c] = stamp
        c = 0
        while used[c] == stamp:
            c += 1
        color[v] = c


@_jit
def scan_rows(vertices, counts, height, r0, rows):
    """The first row and row count of each convex polygon, as
    :func:`vitrail._raster.scan_convert` has them: the rows whose centre is in
    [y_min, y_max), none for fewer than 3 vertices."""
    for i in range(counts.shape[0]):
        ymin = 0.0
        ymax = 0.0
        if counts[i] >= 3:
            ymin = np.inf
            ymax = -np.inf
            for t in range(counts[i]):
                ymin = min(ymin, vertices[i, t, 1])
                ymax = max(ymax, vertices[i, t, 1])
        r0[i] = np.int64(min(max(np.ceil(ymin - 0.5), 0.0), float(height)))
        r1 = np.int64(min(max(np.ceil(ymax - 0.5), 0.0), float(height)))
        rows[i] = max(r1 - r0[i], 0)


@_jit
def scan_edges(vertices, counts, height, offset, r0, corner, xl, xr, al, ar):
    """The span ends of convex polygons at pixel-centre rows, edge by edge: the loop of
    :func:`vitrail._raster.scan_convert` (see there), with its very operations, edges in
    its order (polygon, then slot), so a slot two edges reach gets the same last value.
    ``corner`` (N, V, C) corner colours, or (0, V, C) for none (``al``, ``ar`` unused)."""
    shade = corner.shape[0] > 0
    channels = corner.shape[2]
    for i in range(counts.shape[0]):
        m = counts[i]
        if m < 3:
            continue
        for t in range(m):
            tn = t + 1 if t + 1 < m else 0
            x0 = vertices[i, t, 0]
            y0 = vertices[i, t, 1]
            x1 = vertices[i, tn, 0]
            y1 = vertices[i, tn, 1]
            a = min(max(math.ceil(min(y0, y1) - 0.5), 0), height)
            b = min(max(math.ceil(max(y0, y1) - 0.5), 0), height)
            lo = min(x0, x1)
            hi = max(x0, x1)
            right = y1 > y0
            for r in range(a, b):
                u = (r + 0.5 - y0) / (y1 - y0)
                x = min(max(x0 + (x1 - x0) * u, lo), hi)
                slot = offset[i] + r - r0[i]
                if right:
                    xr[slot] = x
                else:
                    xl[slot] = x
                if shade:
                    for ch in range(channels):
                        c0 = corner[i, t, ch]
                        v = c0 + (corner[i, tn, ch] - c0) * u
                        if right:
                            ar[slot, ch] = v
                        else:
                            al[slot, ch] = v


@_jit
def clip_polygons(sub, lab, cnt, normal, offset, label, on_line, out, out_lab, new_cnt):
    """One Sutherland-Hodgman step per polygon: the loop of
    :func:`vitrail._diagram.clip_convex` (see there), with its very operations, into
    ``out``/``out_lab`` ((M, 2 V, 2) zeros / (M, 2 V) padding) and ``new_cnt``."""
    for k in range(cnt.shape[0]):
        new_cnt[k] = _clip_core(sub[k], lab[k], cnt[k], normal[k, 0], normal[k, 1],
                                offset[k], label[k], on_line, out[k], out_lab[k], True)  # fmt: skip


@_jit
def _numpy_sum(a, n):
    """``a[:n].sum()`` (float64) in numpy's order, as its add.reduce runs along a contiguous
    axis: 0.0 plus the pairwise sum (one by one below 8 values, else 8 partial sums, then
    the rest); for n <= 128 (numpy splits longer runs in halves first)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return 0.0 + res
    r0 = a[0]
    r1 = a[1]
    r2 = a[2]
    r3 = a[3]
    r4 = a[4]
    r5 = a[5]
    r6 = a[6]
    r7 = a[7]
    i = 8
    stop = n - n % 8
    while i < stop:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return 0.0 + res


@_jit
def _divide(a, b):
    """``a / b`` as numpy divides floats: inf or nan for b == 0, no exception."""
    if b == 0.0:
        if a == 0.0 or a != a:
            return np.nan
        return math.copysign(np.inf, a) * math.copysign(1.0, b)
    return a / b


@_jit
def _clip_step(src, c, nx, ny, off, on_line, dst):
    """One Sutherland-Hodgman step of the convex polygon ``src[:c]`` by the half-plane
    ``nx x + ny y - off <= on_line`` into ``dst``; returns the new count, or -1 when every
    vertex is inside (the step would copy the polygon).  The very operations of
    :func:`clip_polygons` (labels aside)."""
    if not _cuts(src, c, nx, ny, off, on_line):
        return -1
    none = np.empty(0, np.int64)  # no labels (a global array would be read-only)
    return _clip_core(src, none, c, nx, ny, off, 0, on_line, dst, none, False)


@_jit
def _cuts(src, c, nx, ny, off, on_line):
    """Whether a vertex of ``src[:c]`` lies outside the half-plane of :func:`_clip_step`."""
    for t in range(c):
        if not src[t, 0] * nx + src[t, 1] * ny - off <= on_line:
            return True
    return False


@_jit
def _clip_step_labelled(src, src_lab, c, nx, ny, off, label, on_line, dst, dst_lab):
    """:func:`_clip_step` carrying the edge labels as :func:`clip_polygons` does (without
    the test for no cut: a Delaunay neighbour's bisector nearly always cuts)."""
    return _clip_core(src, src_lab, c, nx, ny, off, label, on_line, dst, dst_lab, True)


@_jit
def _clip_core(src, src_lab, c, nx, ny, off, label, on_line, dst, dst_lab, labelled):
    """The Sutherland-Hodgman step of :func:`_clip_step` and :func:`clip_polygons`: the
    vertices inside, and a cut point where an edge crosses the line, in order; with
    ``labelled``, the edge labels too (the new edge along the line gets ``label``)."""
    m = 0
    for t in range(c):
        tn = t + 1 if t + 1 < c else 0
        side = src[t, 0] * nx + src[t, 1] * ny - off
        side_n = src[tn, 0] * nx + src[tn, 1] * ny - off
        inside = side <= on_line
        if inside:
            dst[m, 0] = src[t, 0]
            dst[m, 1] = src[t, 1]
            if labelled:
                dst_lab[m] = src_lab[t]
            m += 1
        if inside != (side_n <= on_line):
            frac = side / (side - side_n)
            for d in range(2):
                dst[m, d] = src[t, d] + (src[tn, d] - src[t, d]) * frac
            if labelled:
                dst_lab[m] = label if inside else src_lab[t]
            m += 1
    return m


@_jit
def _room(buf, used, need):
    """``buf`` with room for ``need`` rows, its first ``used`` rows kept."""
    if need <= buf.shape[0]:
        return buf
    grown = np.empty((max(need, 2 * buf.shape[0]),) + buf.shape[1:], buf.dtype)
    grown[:used] = buf[:used]
    return grown


@_jit
def nearest_first(sites, cand):
    """``cand`` (N, K) sorted per row by distance from the row's site, stably, padding (-1)
    last: :func:`vitrail._diagram._candidates`' sort, with its very ``hypot``."""
    n, k = cand.shape
    out = np.empty((n, k), np.int64)
    dist = np.empty(k)
    for i in range(n):
        _sort_by_distance(sites, cand, i, dist, out)
    return out


@_jit
def _sort_by_distance(sites, cand, i, dist, out):
    """Row ``i`` of :func:`nearest_first` (insertion sort: K is small)."""
    for q in range(cand.shape[1]):
        j = cand[i, q]
        s = max(j, 0)
        d = math.hypot(sites[s, 0] - sites[i, 0], sites[s, 1] - sites[i, 1])
        if j < 0:
            d = np.inf
        # Insertion: after every equal distance, so equal ones keep their order.
        p = q
        while p > 0 and dist[p - 1] > d:
            dist[p] = dist[p - 1]
            out[i, p] = out[i, p - 1]
            p -= 1
        dist[p] = d
        out[i, p] = j


@_jit
def voronoi_cells(lo, hi, sites, candidates, width, height, on_line, merge, poly, lab, counts):
    """Cells [lo, hi) of :func:`vitrail._diagram.voronoi_diagram`: the image rectangle
    clipped by the bisector of each candidate in turn, then vertices closer than
    ``merge`` to the next one dropped (:func:`vitrail._diagram._merge_close`), with the
    numpy code's very operations, into ``poly``/``lab`` (N, R); ``counts[i]`` gets the
    vertex count, more than R when the cell did not fit (then try again with more room:
    a clip adds at most one vertex to a convex polygon, so R = 4 + K do).  Each cell on
    its own: pieces of cells may run on several threads."""
    k_max = candidates.shape[1]
    cap = poly.shape[1]
    work = max(cap, 4)
    a = np.empty((work, 2))
    a_lab = np.empty(work, np.int64)
    b = np.empty((work, 2))
    b_lab = np.empty(work, np.int64)
    keep = np.empty(work, np.bool_)
    for i in range(lo, hi):
        a[0, 0] = 0.0
        a[0, 1] = 0.0
        a[1, 0] = width
        a[1, 1] = 0.0
        a[2, 0] = width
        a[2, 1] = height
        a[3, 0] = 0.0
        a[3, 1] = height
        a_lab[0] = -1
        a_lab[1] = -2
        a_lab[2] = -3
        a_lab[3] = -4
        c = 4
        for k in range(k_max):
            j = candidates[i, k]
            if j < 0:
                continue
            d0 = sites[j, 0] - sites[i, 0]
            d1 = sites[j, 1] - sites[i, 1]
            length = math.hypot(d0, d1)
            n0 = d0 / length
            n1 = d1 / length
            p0 = n0 * (sites[j, 0] + sites[i, 0]) * 0.5
            p1 = n1 * (sites[j, 1] + sites[i, 1]) * 0.5
            off = 0.0 + ((0.0 + p0) + p1)
            if 2 * c > b.shape[0]:  # a step makes at most two vertices of each
                a = _room(a, c, 2 * c)
                a_lab = _room(a_lab, c, 2 * c)
                b = _room(b, 0, 2 * c)
                b_lab = _room(b_lab, 0, 2 * c)
            c = _clip_step_labelled(a, a_lab, c, n0, n1, off, j, on_line, b, b_lab)
            a, b = b, a
            a_lab, b_lab = b_lab, a_lab
        # _merge_close: drop a vertex on top of the next (keep all if < 3 would remain).
        keep = _room(keep, 0, c)
        kept = 0
        for t in range(c):
            tn = t + 1 if t + 1 < c else 0
            keep[t] = math.hypot(a[tn, 0] - a[t, 0], a[tn, 1] - a[t, 1]) >= merge
            if keep[t]:
                kept += 1
        m = 0
        for t in range(c):
            if keep[t] or kept < 3:
                if m < cap:
                    poly[i, m, 0] = a[t, 0]
                    poly[i, m, 1] = a[t, 1]
                    lab[i, m] = a_lab[t]
                m += 1
        counts[i] = m


@_jit
def pad_polygons(poly, lab, counts, pad):
    """``poly``/``lab`` (N, R) cut to the widest polygon, the slots after each one's last
    vertex filled as :func:`vitrail._diagram._pad_last` fills them (its last vertex,
    zeros for none; ``pad`` labels)."""
    n = counts.shape[0]
    new_cap = 1
    for i in range(n):
        new_cap = max(new_cap, counts[i])
    vertices = np.zeros((n, new_cap, 2))
    across = np.full((n, new_cap), pad, np.int64)
    for i in range(n):
        m = counts[i]
        for t in range(new_cap):
            q = min(t, m - 1)
            if m > 0:
                vertices[i, t, 0] = poly[i, q, 0]
                vertices[i, t, 1] = poly[i, q, 1]
            if t < m:
                across[i, t] = lab[i, q]
    return vertices, across


@_jit
def shared_edges(vertices, across, counts):
    """:func:`vitrail._diagram._shared_edges`: each edge between two cells once, ordered
    by (lower, higher) cell, taken from the lower cell where it lists it (else the other),
    the first such listing in (cell, slot) order, as the numpy code's stable sort picks."""
    n = across.shape[0]
    start = np.zeros(n + 1, np.int64)
    for i in range(n):
        for s in range(counts[i]):
            j = across[i, s]
            if j >= 0:
                start[min(i, j) + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:n].copy()
    ent_i = np.empty(start[n], np.int64)
    ent_s = np.empty(start[n], np.int64)
    for i in range(n):
        for s in range(counts[i]):
            j = across[i, s]
            if j >= 0:
                lo = min(i, j)
                ent_i[fill[lo]] = i
                ent_s[fill[lo]] = s
                fill[lo] += 1
    # Per lower cell: by higher cell, then listed by the lower first (stable).
    rank = np.empty(start[n], np.int64)
    n_edges = 0
    for lo in range(n):
        for q in range(start[lo], start[lo + 1]):
            i = ent_i[q]
            j = across[i, ent_s[q]]
            rank[q] = 2 * max(i, j) + (1 if i != lo else 0)
        for q in range(start[lo] + 1, start[lo + 1]):
            r = rank[q]
            ei = ent_i[q]
            es = ent_s[q]
            p = q
            while p > start[lo] and rank[p - 1] > r:
                rank[p] = rank[p - 1]
                ent_i[p] = ent_i[p - 1]
                ent_s[p] = ent_s[p - 1]
                p -= 1
            rank[p] = r
            ent_i[p] = ei
            ent_s[p] = es
        for q in range(start[lo], start[lo + 1]):
            if q == start[lo] or rank[q] // 2 != rank[q - 1] // 2:
                n_edges += 1
    edges = np.empty((n_edges, 2), np.int64)
    points = np.empty((n_edges, 2, 2))
    e = 0
    for lo in range(n):
        for q in range(start[lo], start[lo + 1]):
            if q > start[lo] and rank[q] // 2 == rank[q - 1] // 2:
                continue
            i = ent_i[q]
            s = ent_s[q]
            sn = s + 1 if s + 1 < counts[i] else 0
            edges[e, 0] = lo
            edges[e, 1] = rank[q] // 2
            swap = i != lo
            for d in range(2):
                points[e, 0, d] = vertices[i, sn, d] if swap else vertices[i, s, d]
                points[e, 1, d] = vertices[i, s, d] if swap else vertices[i, sn, d]
            e += 1
    return edges, points


@_jit
def edge_half_widths(across, counts, colors, half_scale, lead_width, lead_contrast,
                     on_border, border, half):  # fmt: skip
    """:func:`vitrail._lead.half_widths` into ``half`` (N, V) zeros, with its very
    operations: ``half_scale * (lead_width + lead_contrast * D_color)`` on shared edges,
    and ``border`` on the image border if ``on_border``."""
    channels = colors.shape[1]
    diff = np.empty(channels)
    for i in range(across.shape[0]):
        for t in range(counts[i]):
            j = across[i, t]
            if j >= 0:
                for ch in range(channels):
                    d = colors[i, ch] - colors[j, ch]
                    diff[ch] = d * d
                dc = math.sqrt(_numpy_sum(diff, channels))
                half[i, t] = half_scale * (lead_width + lead_contrast * dc)
            elif on_border:
                half[i, t] = border


@_jit
def polygon_lines(vertices, counts, inward, offset):
    """:func:`vitrail._diagram.edge_lines` into ``inward`` (N, V, 2) and ``offset`` (N, V),
    with its very operations (padding slots included)."""
    n, cap = counts.shape[0], vertices.shape[1]
    for i in range(n):
        for t in range(cap):
            tn = t + 1 if t + 1 < counts[i] else 0
            e0 = vertices[i, tn, 0] - vertices[i, t, 0]
            e1 = vertices[i, tn, 1] - vertices[i, t, 1]
            length = math.hypot(e0, e1)
            div = length if length > 0 else 1.0
            a = -e1 / div
            b = e0 / div
            inward[i, t, 0] = a
            inward[i, t, 1] = b
            offset[i, t] = 0.0 + ((0.0 + a * vertices[i, t, 0]) + b * vertices[i, t, 1])


@_jit
def _mix(z):
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@_jit
def _identity(code, ids):
    if code >= 0:
        return np.uint64(ids[code])
    return np.uint64((1 << 62) - code)


@_jit
def corner_exponents(vertices, counts, across, ids, z0, u):
    """The hashes and Gaussian exponents of :func:`vitrail._render._corner_noise`, with its
    very operations: ``u`` (N, V) per corner, and the exponents ``-d2 / scale2`` of the
    corner pairs it weighs (see :func:`corner_weights` for which), for numpy's ``exp``."""
    n, cap = across.shape
    cross = np.empty(cap)
    size = 0
    for i in range(n):
        size += _pairs(vertices, counts, i, cap)
    arg = np.empty(size)
    p = 0
    for i in range(n):
        k = counts[i]
        zi = _mix(z0 ^ np.uint64(ids[i]))
        for t in range(cap):
            prev = k - 1 if t == 0 else t - 1
            if prev < 0:
                prev += cap
            z = _mix(zi ^ _identity(across[i, prev], ids))
            z = _mix(z ^ _identity(across[i, t], ids))
            u[i, t] = 2.0 * (np.float64(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)) - 1.0
        for t in range(cap):
            if t < k:
                tn = t + 1 if t + 1 < k else 0
                cross[t] = (
                    vertices[i, t, 0] * vertices[i, tn, 1] - vertices[i, t, 1] * vertices[i, tn, 0]
                )
            else:
                cross[t] = 0.0
        scale2 = 0.0625 * max(0.5 * _numpy_sum(cross, cap), 1e-12)
        for a in range(cap):
            if _same_row(vertices, k, i, a):
                continue
            for b in range(k):
                if a < k and b < a:
                    continue  # d2 is symmetric: taken from (b, a)
                d0 = vertices[i, a, 0] - vertices[i, b, 0]
                d1 = vertices[i, a, 1] - vertices[i, b, 1]
                arg[p] = -(0.0 + ((0.0 + d0**2) + d1**2)) / scale2
                p += 1
    return arg


@_jit
def _same_row(vertices, k, i, a):
    """Whether padding slot ``a`` of cell ``i`` repeats its last vertex (then its corner
    weights are those of the last corner)."""
    return (
        a >= k
        and k > 0
        and vertices[i, a, 0] == vertices[i, k - 1, 0]
        and vertices[i, a, 1] == vertices[i, k - 1, 1]
    )


@_jit
def _pairs(vertices, counts, i, cap):
    k = counts[i]
    m = 0
    for a in range(cap):
        if not _same_row(vertices, k, i, a):
            m += k - a if a < k else k
    return m


@_jit
def corner_weights(vertices, counts, u, e, noise):
    """:func:`vitrail._render._corner_noise` from :func:`corner_exponents`' ``u`` and
    ``e = exp(arg)``: per corner, the weighted mean of ``u`` over the cell's corners, sums
    in numpy's order over all V slots (the padding weighs 0)."""
    n, cap = u.shape
    w = np.empty((cap, cap))
    wu = np.empty(cap)
    wrow = np.empty(cap)
    p = 0
    for i in range(n):
        k = counts[i]
        for a in range(cap):
            if _same_row(vertices, k, i, a):
                noise[i, a] = noise[i, k - 1]
                continue
            for b in range(k):
                if a < k and b < a:
                    continue
                w[a, b] = e[p]
                if b < k and a < k:
                    w[b, a] = e[p]
                p += 1
            for b in range(cap):
                wrow[b] = w[a, b] * 1.0 if b < k else 0.0
                wu[b] = wrow[b] * u[i, b]
            noise[i, a] = _divide(_numpy_sum(wu, cap), _numpy_sum(wrow, cap))


@_jit
def _owns(centres, x, y, a, b):
    """:func:`vitrail._cells._owns` at the point (x, y), with its very operations."""
    xa = x - centres[a, 0]
    ya = y - centres[a, 1]
    xb = x - centres[b, 0]
    yb = y - centres[b, 1]
    da = xa * xa + ya * ya
    db = xb * xb + yb * yb
    return da < db or (da == db and a < b)


@_jit
def _sort_stably(key, m, perm, tmp, runs):
    """``0..m-1`` ordered by ``key`` as a stable sort orders them (equal keys keep their
    order), by merging the ascending runs: a row's spans come in a few runs (cells are
    numbered along the rows), so this is about linear.  Returns the array holding it."""
    n_runs = 0
    runs[0] = 0
    for q in range(1, m):
        if key[q] < key[q - 1]:
            n_runs += 1
            runs[n_runs] = q
    n_runs += 1
    runs[n_runs] = m
    for q in range(m):
        perm[q] = q
    src = perm
    dst = tmp
    while n_runs > 1:
        k = 0
        done = 0
        while k < n_runs:
            lo = runs[k]
            mid = runs[k + 1]
            hi = runs[k + 2] if k + 1 < n_runs else mid
            i = lo
            j = mid
            for o in range(lo, hi):
                if j < hi and (i >= mid or key[src[j]] < key[src[i]]):
                    dst[o] = src[j]
                    j += 1
                else:
                    dst[o] = src[i]
                    i += 1
            runs[done] = lo
            done += 1
            k += 2
        runs[done] = m
        n_runs = done
        src, dst = dst, src
    return src


@_jit
def _pixel_runs(lo, hi, y, cell, xl, xs, centres, width, first, count):
    """:func:`vitrail._cells._pixel_runs` for the sorted spans [lo, hi) of one row (pixel
    centres at y and ``xs``): the seam pixel between two spans goes to the nearer site."""
    prev = 0
    for q in range(lo, hi):
        f = 0
        if q > lo:
            j = np.int64(min(max(np.ceil(xl[q] - 0.5), 0.0), float(width)))
            left = cell[q - 1]
            right = cell[q]
            for _ in range(2):
                fwd = j < width and not _owns(centres, xs[j], y, right, left)
                back = (not fwd) and j > 0 and _owns(centres, xs[j - 1], y, right, left)
                j = j + (1 if fwd else 0) - (1 if back else 0)
            f = min(max(j, 0), width)
        f = max(f, prev)  # never before the previous span (a sliver gets no pixel)
        first[q] = f
        prev = f
    for q in range(lo, hi):
        count[q] = (first[q + 1] if q + 1 < hi else width) - first[q]


@_jit
def bucket_spans(offset, r0, rows, xl, xr, height):
    """The slots of :func:`vitrail._cells.cell_spans` that make spans (longer than 1e-9 px),
    bucketed by row in slot order: ``start`` (H_out + 1), ``slot`` and ``cell``, for
    :func:`sort_rows`."""
    n = rows.shape[0]
    start = np.zeros(height + 1, np.int64)
    for i in range(n):
        for p in range(rows[i]):
            s = offset[i] + p
            if xr[s] - xl[s] > 1e-9:
                start[r0[i] + p + 1] += 1
    for r in range(height):
        start[r + 1] += start[r]
    fill = start[:height].copy()
    slot = np.empty(start[height], np.int64)
    cell = np.empty(start[height], np.int64)
    for i in range(n):
        for p in range(rows[i]):
            s = offset[i] + p
            if xr[s] - xl[s] > 1e-9:
                slot[fill[r0[i] + p]] = s
                cell[fill[r0[i] + p]] = i
                fill[r0[i] + p] += 1
    return start, slot, cell


@_jit
def sort_rows(lo, hi, start, slot, cell, xl, xr, width, centres, sx, sy, al, ar, row, first,
              count, s_xl, s_xr, a, b):  # fmt: skip
    """Rows [lo, hi) of :func:`vitrail._cells.cell_spans`, with the numpy code's very
    operations: each row's spans (from :func:`bucket_spans`) sorted by their middle
    (stable, as ``np.lexsort``), reordering ``slot`` and ``cell`` in place, with their
    ``row``, ends ``s_xl``, ``s_xr``, pixel runs (:func:`vitrail._cells._pixel_runs`) and,
    for ``al``/``ar`` with rows (else (0, 1)), their Gouraud ``a``, ``b`` (float32).  Each
    row on its own: pieces of rows may run on several threads."""
    longest = 0
    for r in range(lo, hi):
        longest = max(longest, start[r + 1] - start[r])
    key = np.empty(longest)
    perm = np.empty(longest, np.int64)
    tmp = np.empty(longest, np.int64)
    runs = np.empty(longest + 1, np.int64)
    got = np.empty(longest, np.int64)
    got_cell = np.empty(longest, np.int64)
    xs = np.empty(width + 1)  # pixel centres in input coordinates, as _owns has them
    for col in range(width + 1):
        xs[col] = (col + 0.5) / sx
    channels = al.shape[1]
    shade = al.shape[0] > 0
    for r in range(lo, hi):
        s0 = start[r]
        m = start[r + 1] - s0
        if m == 0:
            continue
        for q in range(m):
            got[q] = slot[s0 + q]
            got_cell[q] = cell[s0 + q]
            key[q] = 0.5 * (xl[got[q]] + xr[got[q]])
        order = _sort_stably(key, m, perm, tmp, runs)
        for q in range(m):
            s = got[order[q]]
            slot[s0 + q] = s
            cell[s0 + q] = got_cell[order[q]]
            row[s0 + q] = r
            s_xl[s0 + q] = xl[s]
            s_xr[s0 + q] = xr[s]
        _pixel_runs(s0, s0 + m, (r + 0.5) / sy, cell, s_xl, xs, centres, width, first, count)
        if shade:
            for q in range(s0, s0 + m):
                length = s_xr[q] - s_xl[q]
                div = length if length > 0 else 1.0
                for ch in range(channels):
                    cl = al[slot[q], ch]
                    b64 = (ar[slot[q], ch] - cl) / div
                    a[q, ch] = np.float32(cl - b64 * s_xl[q])
                    b[q, ch] = np.float32(b64)


@_jit
def _near_int(x, tie):
    """Whether ``x`` lies within ``tie`` of an integer (as ``|x - round(x)| < tie``)."""
    return abs(x - float(round(x))) < tie


@_jit
def tie_candidates(vertices, counts, across, height, width, tie):
    """The candidate (pixel, cell) pairs of :func:`vitrail._cells.tie_pixels`, with its
    very tests: every cell's vertices on a pixel centre, and on each horizontal edge on a
    row of centres (running right to left), the cells on both sides at each centre."""
    pix = np.empty(16, np.int64)
    cand = np.empty(16, np.int64)
    m = 0
    for i in range(counts.shape[0]):
        k = counts[i]
        for t in range(k):
            px = vertices[i, t, 0] - 0.5
            py = vertices[i, t, 1] - 0.5
            if _near_int(px, tie) and _near_int(py, tie):
                col = round(px)
                row = round(py)
                if 0 <= col < width and 0 <= row < height:
                    pix = _room(pix, m, m + 1)
                    cand = _room(cand, m, m + 1)
                    pix[m] = row * width + col
                    cand[m] = i
                    m += 1
        for t in range(k):
            j = across[i, t]
            if j < 0:
                continue
            tn = t + 1 if t + 1 < k else 0
            ax = vertices[i, t, 0]
            ay = vertices[i, t, 1]
            bx = vertices[i, tn, 0]
            by = vertices[i, tn, 1]
            if not (abs(ay - by) < tie and _near_int(ay - 0.5, tie) and bx < ax):
                continue
            r = round(ay - 0.5)
            c0 = np.int64(math.ceil(bx - 0.5 + tie))
            c1 = np.int64(math.floor(ax - 0.5 - tie)) + 1
            if not 0 <= r < height:
                continue
            for col in range(max(c0, 0), min(c1, width)):
                pix = _room(pix, m, m + 2)
                cand = _room(cand, m, m + 2)
                pix[m] = r * width + col
                cand[m] = i
                pix[m + 1] = r * width + col
                cand[m + 1] = j
                m += 2
    return pix[:m].copy(), cand[:m].copy()


@_jit
def _scan_polygon(poly, c, height, xl, xr):
    """:func:`scan_edges` for the one polygon ``poly[:c]`` (fewer than 3 vertices: none),
    span ends into ``xl``/``xr`` from index 0; returns its first row and row count."""
    if c < 3:
        return 0, 0
    ymin = np.inf
    ymax = -np.inf
    for t in range(c):
        ymin = min(ymin, poly[t, 1])
        ymax = max(ymax, poly[t, 1])
    r0 = np.int64(min(max(np.ceil(ymin - 0.5), 0.0), float(height)))
    r1 = np.int64(min(max(np.ceil(ymax - 0.5), 0.0), float(height)))
    rows = max(r1 - r0, 0)
    for p in range(rows):
        xl[p] = 0.0
        xr[p] = 0.0
    no_shade = np.empty((0, 1), np.float64)
    scan_edges(poly[:c].reshape(1, c, 2), np.full(1, c), height, np.zeros(1, np.int64),
               np.full(1, r0), np.empty((0, 1, 1), np.float64), xl, xr, no_shade,
               no_shade)  # fmt: skip
    return r0, rows


@_jit
def inset_rows(lo, hi, vertices, counts, inward, line_offset, half, height, on_line, offset,
               r0, rows, glass_l, glass_r):  # fmt: skip
    """Cells [lo, hi) of :func:`vitrail._lead.glass_runs`, with the numpy code's very
    operations: each cell clipped, edge by edge, by its edge's line moved in by the
    half-width plus half a pixel, and scan-converted; the ends of its rows go to its slots
    of ``glass_l``/``glass_r``.  Each cell on its own: pieces may run on several threads."""
    cap = vertices.shape[1]
    size = 2 * cap + 1
    a = np.empty((size, 2))
    b = np.empty((size, 2))
    gl = np.empty(height + 1)
    gr = np.empty(height + 1)
    for i in range(lo, hi):
        c = counts[i]
        for t in range(c):
            a[t, 0] = vertices[i, t, 0]
            a[t, 1] = vertices[i, t, 1]
        for t in range(counts[i]):
            inset = half[i, t] + 0.5 if half[i, t] > 0 else 0.0
            if inset > 0 and c >= 3:
                off = line_offset[i, t] + inset
                if 2 * c > b.shape[0]:  # a step makes at most two vertices of each
                    a = _room(a, c, 2 * c)
                    b = _room(b, 0, 2 * c)
                cut = _clip_step(a, c, -inward[i, t, 0], -inward[i, t, 1], -off, on_line, b)
                if cut >= 0:
                    c = cut
                    a, b = b, a
        g_r0, g_rows = _scan_polygon(a, c, height, gl, gr)
        for p in range(g_rows):
            rel = g_r0 + p - r0[i]
            if 0 <= rel < rows[i]:
                glass_l[offset[i] + rel] = gl[p]
                glass_r[offset[i] + rel] = gr[p]


@_jit
def glass_columns(slot, first, count, glass_l, glass_r):
    """Per span, the columns [g0, g1) between its slot's inset ends (pure glass), as
    :func:`vitrail._lead.glass_runs` rounds and clips them."""
    m = slot.shape[0]
    g0 = np.empty(m, np.int64)
    g1 = np.empty(m, np.int64)
    for q in range(m):
        f = first[q]
        end = f + count[q]
        lo = glass_l[slot[q]]
        hi = glass_r[slot[q]]
        if hi > lo:
            g0[q] = np.int64(min(max(np.ceil(lo - 0.5), float(f)), float(end)))
            g1[q] = np.int64(min(max(np.ceil(hi - 0.5), float(g0[q])), float(end)))
        else:
            g0[q] = end
            g1[q] = end
    return g0, g1


@_jit
def _glass_rows(first, count, cell, a, b, colors, row_start, y0, y1, w_out, glass):
    """The glass of rows [y0, y1) at each span's pixels of ``glass``: Gouraud,
    ``clip(a + b * (column + 0.5), 0, 1)`` in float32 (``a`` with rows), or the flat
    ``colors`` of the cells, with the very operations of
    :func:`vitrail._render._draw_band`'s numpy code."""
    channels = glass.shape[1]
    zero = np.float32(0.0)
    one = np.float32(1.0)
    shaded = a.shape[0] > 0
    for r in range(y0, y1):
        for k in range(row_start[r], row_start[r + 1]):
            f = first[k]
            p = r * w_out + f
            if not shaded:
                c = cell[k]
                for i in range(count[k]):
                    for ch in range(channels):
                        glass[p + i, ch] = colors[c, ch]
            elif channels == 3:  # unrolled (RGB), the same operations
                a0, a1, a2 = a[k, 0], a[k, 1], a[k, 2]
                b0, b1, b2 = b[k, 0], b[k, 1], b[k, 2]
                for i in range(count[k]):
                    x = np.float32(f + i) + np.float32(0.5)
                    glass[p + i, 0] = min(max(a0 + b0 * x, zero), one)
                    glass[p + i, 1] = min(max(a1 + b1 * x, zero), one)
                    glass[p + i, 2] = min(max(a2 + b2 * x, zero), one)
            else:
                for i in range(count[k]):
                    x = np.float32(f + i) + np.float32(0.5)
                    for ch in range(channels):
                        v = a[k, ch] + b[k, ch] * x
                        glass[p + i, ch] = min(max(v, zero), one)


@_jit
def _lead_rows(first, count, g0, g1, cell, row_start, y0, y1, w_out, counts, nx, ny, cc, half,
               lead, glass):  # fmt: skip
    """The lead of :func:`vitrail._lead.draw_lead` over the spans of rows [y0, y1) of the
    whole ``glass``: each span's pixels outside its pure-glass run [g0, g1) get the
    coverage of the numpy code (per pixel, the largest over the cell's edges of the
    overlap of its one-pixel box with the band of half-width ``half`` along the edge,
    normal ``nx, ny``, offset ``cc``, clipped to [0, 1]) and its blend, with its very
    float32 operations."""
    channels = glass.shape[1]
    cap = nx.shape[1]
    a = np.empty(cap, np.float32)
    b = np.empty(cap, np.float32)
    hw = np.empty(cap, np.float32)
    h = np.float32(0.5)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for r in range(y0, y1):
        yc = r + 0.5
        base = r * w_out
        for k in range(row_start[r], row_start[r + 1]):
            f = first[k]
            end = f + count[k]
            if g0[k] == f and g1[k] == end:
                continue
            ce = cell[k]
            m = counts[ce]
            for t in range(m):
                a[t] = np.float32(nx[ce, t])
                b[t] = np.float32(ny[ce, t] * yc - cc[ce, t])
                hw[t] = np.float32(half[ce, t])
            for piece in range(2):
                c0 = f if piece == 0 else g1[k]
                c1 = g0[k] if piece == 0 else end
                for col in range(c0, c1):
                    x = np.float32(col + 0.5)
                    cov = -np.inf
                    for t in range(m):
                        d = a[t] * x + b[t]
                        c = min(d + h, hw[t]) - max(d - h, -hw[t])
                        if c > cov:
                            cov = c
                    cov = np.float32(min(max(cov, zero), one))
                    pix = base + col
                    for ch in range(channels):
                        g = glass[pix, ch]
                        glass[pix, ch] = g + (lead[ch] - g) * cov


@_jit
def draw_rows(lo, hi, row_start, first, count, cell, a, b, colors, tie_pixel, tie_color,
              tie_cell, alpha, g0, g1, counts, nx, ny, cc, half, lead, glass,
              alpha_out):  # fmt: skip
    """Output rows [lo, hi) as :func:`vitrail._render._draw_band` draws them: the glass of
    their spans (Gouraud from ``a``, ``b`` (S, C), or flat ``colors`` when they are
    (0, C)), their tie pixels, the lead (:func:`_lead_rows` with ``g0``, ``g1``; none when
    (0,)), and the opacity (``alpha`` (N,); none when (0,)).  ``glass`` is
    (H_out * W_out, C), ``alpha_out`` (H_out * W_out,) or unused, ``row_start``
    (H_out + 1,) indexes the spans of each row.  Every pixel with the numpy code's very
    float32 operations, in blocks of 8 rows (the lead reads the glass just drawn); each
    row on its own: pieces of rows may run on several threads."""
    height = row_start.shape[0] - 1
    w_out = glass.shape[0] // max(height, 1)
    for y0 in range(lo, hi, 8):
        y1 = min(y0 + 8, hi)
        _glass_rows(first, count, cell, a, b, colors, row_start, y0, y1, w_out, glass)
        t0 = np.searchsorted(tie_pixel, y0 * w_out)
        t1 = np.searchsorted(tie_pixel, y1 * w_out)
        for t in range(t0, t1):
            for ch in range(glass.shape[1]):
                glass[tie_pixel[t], ch] = tie_color[t, ch]
        if g0.shape[0] > 0:
            _lead_rows(first, count, g0, g1, cell, row_start, y0, y1, w_out, counts, nx, ny,
                       cc, half, lead, glass)  # fmt: skip
        if alpha.shape[0] > 0:
            for r in range(y0, y1):
                for k in range(row_start[r], row_start[r + 1]):
                    p = r * w_out + first[k]
                    v = alpha[cell[k]]
                    for i in range(count[k]):
                        alpha_out[p + i] = v
            for t in range(t0, t1):
                alpha_out[tie_pixel[t]] = alpha[tie_cell[t]]


@_jit
def label_neighbours(labels, width, table, count, extra):
    """The pairs of cells that touch (a pixel beside or below one of the other), as rows
    of ``table`` (N, K: ``count[i]`` neighbours of cell i, both ways) and, past K, as
    pairs in ``extra`` (E, 2).  Returns the number of extra pairs, or -1 if ``extra`` is
    full.  The local step's groups (:class:`vitrail._optimize.Grouping`)."""
    height = labels.shape[0] // width
    k_max = table.shape[1]
    n_extra = 0
    last_a = -1
    last_b = -1
    for y in range(height):
        row = y * width
        for x in range(width):
            a = labels[row + x]
            for side in range(2):
                if side == 0:
                    if x + 1 >= width:
                        continue
                    b = labels[row + x + 1]
                else:
                    if y + 1 >= height:
                        continue
                    b = labels[row + width + x]
                if a == b or (a == last_a and b == last_b):
                    continue
                last_a = a
                last_b = b
                for u, v in ((a, b), (b, a)):
                    m = count[u]
                    k = 0
                    while k < m and k < k_max and table[u, k] != v:
                        k += 1
                    if k < m and k < k_max:
                        continue  # known
                    if m < k_max:
                        table[u, m] = v
                        count[u] = m + 1
                        continue
                    # Row full: the pair goes to extra (duplicates there are removed later).
                    if n_extra == extra.shape[0]:
                        return -1
                    extra[n_extra, 0] = u
                    extra[n_extra, 1] = v
                    n_extra += 1
    return n_extra


# --- relocation and labels, parallel -----------------------------------------------------


@_jit
def _cell_conflicts(s, box, labels, d2, slot, table, xs, ys, idx, count):
    """Whether a pixel of cell ``s`` (within ``box``) would go to one of the ``count``
    points ``(xs, ys)`` of indices ``idx`` instead of its nearest other site (squared
    distance ``d2``, index ``table[s, slot]``): nearer, or as near with a lower index."""
    width = labels.shape[1]
    for y in range(box[0], box[1]):
        for x in range(box[2], box[3]):
            if labels[y, x] != s:
                continue
            p = y * width + x
            dp = d2[p]
            second = table[s, slot[p]]
            for k in range(count):
                dx = x - xs[k]
                dy = y - ys[k]
                dist = dx * dx + dy * dy
                if dist < dp or (dist == dp and idx[k] < second):
                    return True
    return False


@_jit
def relocation_pairs(best_of_cell, by_cost, cost, gain, loser_ptr, loser_idx, table,
                     receives, boxes, labels, d2, slot, xy, points, tries_max, used, sites,
                     cands):  # fmt: skip
    """The greedy pairing of a relocation round (:func:`vitrail._relocate.plan_round`):
    per insertion ``m`` of ``best_of_cell`` (best first), the first of at most
    ``tries_max`` cheapest deletions ``i`` (``by_cost``) that pays, changes cells disjoint
    from every pair taken, and whose pixels no inserted point would take (nor this point
    the pixels of a deleted cell).  Fills ``sites``, ``cands`` (and ``used``, the changed
    cells); returns the number of pairs.

    A deletion once taken, or whose cells meet ``used``, can never be taken later:
    ``used`` only grows, so it is unlinked from the list that later insertions walk (its
    cost is no lower than the one before it, so the walk stops where it would have)."""
    n = xy.shape[0]
    kk = table.shape[1]
    taken = np.zeros(n, np.bool_)
    link = np.arange(1, by_cost.shape[0] + 2)  # link[pos + 1]: the next live position
    inserted_x = np.empty(n, np.int64)
    inserted_y = np.empty(n, np.int64)
    inserted_index = np.empty(n, np.int64)
    deleted_reach = np.empty(n)
    near_x = np.empty(n + 1, np.int64)
    near_y = np.empty(n + 1, np.int64)
    near_i = np.empty(n + 1, np.int64)
    one_x = np.empty(1, np.int64)
    one_y = np.empty(1, np.int64)
    one_i = np.empty(1, np.int64)
    count = 0
    for m in best_of_cell:
        z0 = loser_ptr[m]
        z1 = loser_ptr[m + 1]
        busy = False
        for z in range(z0, z1):
            if used[loser_idx[z]]:
                busy = True
                break
        if busy:
            continue
        px = points[m, 0]
        py = points[m, 1]
        tries = 0
        prev = 0  # link slot of the last live position (0: the list's head)
        pos = link[0] - 1
        while pos < by_cost.shape[0]:
            i = by_cost[pos]
            if cost[i] + gain[m] >= 0 or tries >= tries_max:
                break
            nxt = link[pos + 1] - 1
            dead = taken[i] or used[i]
            if not dead:
                for k in range(kk):
                    if receives[i, k] and used[table[i, k]]:
                        dead = True
                        break
            if dead:
                link[prev] = nxt + 1
                pos = nxt
                continue
            prev = pos + 1
            pos = nxt
            meets = False
            for z in range(z0, z1):
                j = loser_idx[z]
                if j == i:
                    meets = True
                    break
                for k in range(kk):
                    if receives[i, k] and table[i, k] == j:
                        meets = True
                        break
                if meets:
                    break
            if meets:
                continue
            tries += 1
            # The deleted cell's reach: no point farther than it can take its pixels.
            box = boxes[i]
            reach = -np.inf
            for y in range(box[0], box[1]):
                for x in range(box[2], box[3]):
                    if labels[y, x] != i:
                        continue
                    dx = x - xy[i, 0]
                    dy = y - xy[i, 1]
                    r = math.sqrt(dx * dx + dy * dy) + math.sqrt(d2[y * labels.shape[1] + x])
                    if r > reach:
                        reach = r
            # This deletion's pixels against every point inserted so far and this one ...
            c = 0
            for k in range(count):
                dx = inserted_x[k] - xy[i, 0]
                dy = inserted_y[k] - xy[i, 1]
                if dx * dx + dy * dy <= reach * reach:
                    near_x[c] = inserted_x[k]
                    near_y[c] = inserted_y[k]
                    near_i[c] = inserted_index[k]
                    c += 1
            near_x[c] = px
            near_y[c] = py
            near_i[c] = i
            if _cell_conflicts(i, box, labels, d2, slot, table, near_x, near_y, near_i, c + 1):
                continue
            # ... and this insertion against the pixels of every cell deleted so far.
            one_x[0] = px
            one_y[0] = py
            one_i[0] = i
            clash = False
            for k in range(count):
                s = sites[k]
                dx = xy[s, 0] - px
                dy = xy[s, 1] - py
                if dx * dx + dy * dy > deleted_reach[k] * deleted_reach[k]:
                    continue
                if _cell_conflicts(s, boxes[s], labels, d2, slot, table, one_x, one_y, one_i, 1):
                    clash = True
                    break
            if clash:
                continue
            used[i] = True
            for k in range(kk):
                if receives[i, k]:
                    used[table[i, k]] = True
            for z in range(z0, z1):
                used[loser_idx[z]] = True
            taken[i] = True
            sites[count] = i
            cands[count] = m
            inserted_x[count] = px
            inserted_y[count] = py
            inserted_index[count] = i
            deleted_reach[count] = reach
            count += 1
            break
    return count


#: Above every key of :func:`nearest_labels` (its keys stay below 2^62).
_KEY_TOP = 1 << 62


@_pjit
def nearest_labels(xy, height, width, head, nxt, gsize, gw, gh, out):
    """Exact discrete Voronoi labels: per pixel the nearest site, ties to the lowest index.

    Per grid bucket (centre c, half-diagonal r): with d the distance from c to its nearest
    site, every pixel of the bucket has a site within d + r, so its nearest site lies
    within d + 2r of c; only those sites are compared, with integer squared distances.

    Rows of buckets run in parallel (numba's threads): each pixel is written by its own
    bucket alone, from the inputs alone, so the labels are the same for any thread count.
    """
    half = 0.5 * gsize
    r = half * math.sqrt(2.0)
    # Squared distance and index in one int64 key, where every key fits (a million sites on
    # a picture under a million pixels a side do): one branch-free minimum per candidate;
    # else the comparisons one by one.
    shift = 1
    while (1 << shift) <= xy.shape[0]:
        shift += 1
    mask = (1 << shift) - 1
    top = _KEY_TOP
    far = 0
    for k in range(xy.shape[0]):
        ex = max(abs(xy[k, 0]), abs(xy[k, 0] - width + 1))
        ey = max(abs(xy[k, 1]), abs(xy[k, 1] - height + 1))
        far = max(far, ex, ey)
    keys = far < 1 << 24 and 2 * far * far < top >> shift
    for by in _prange(gh):
        cand = np.empty(256, np.int64)
        kx = np.empty(256, np.int64)
        ky = np.empty(256, np.int64)
        dy2 = np.empty(256, np.int64)
        for bx in range(gw):
            cx = bx * gsize + half - 0.5
            cy = by * gsize + half - 0.5
            # The nearest site to the bucket's centre: rings of buckets until none can hold
            # a nearer one.
            best = np.inf
            ring = 0
            while True:
                for yy in range(by - ring, by + ring + 1):
                    if yy < 0 or yy >= gh:
                        continue
                    step = 1 if yy == by - ring or yy == by + ring else 2 * ring
                    for xx in range(bx - ring, bx + ring + 1, max(step, 1)):
                        if xx < 0 or xx >= gw:
                            continue
                        k = head[yy * gw + xx]
                        while k >= 0:
                            dx = xy[k, 0] - cx
                            dy = xy[k, 1] - cy
                            d = math.sqrt(dx * dx + dy * dy)
                            if d < best:
                                best = d
                            k = nxt[k]
                # Buckets of the next ring lie at least (ring + 0.5) buckets away.
                if best <= (ring + 0.5) * gsize or (ring > gw and ring > gh):
                    break
                ring += 1
            reach = best + 2.0 * r + 1e-6
            while True:
                m = _grid_query(head, nxt, gsize, gw, gh, xy, cx, cy, reach, -1, cand)
                if m >= 0:
                    break
                cand = np.empty(2 * cand.shape[0], np.int64)
            if keys:  # the least key d2 * 2^shift + k: the nearest, then the lowest index
                if kx.shape[0] < m:
                    kx = np.empty(cand.shape[0], np.int64)
                    ky = np.empty(cand.shape[0], np.int64)
                    dy2 = np.empty(cand.shape[0], np.int64)
                for i in range(m):
                    kx[i] = xy[cand[i], 0]
                    ky[i] = xy[cand[i], 1]
                for y in range(by * gsize, min((by + 1) * gsize, height)):
                    for i in range(m):
                        dy2[i] = (ky[i] - y) * (ky[i] - y)
                    for x in range(bx * gsize, min((bx + 1) * gsize, width)):
                        bk = top
                        for i in range(m):
                            ex = kx[i] - x
                            bk = min(bk, ((ex * ex + dy2[i]) << shift) | cand[i])
                        out[y * width + x] = bk & mask
                continue
            # Candidates by index, so the first of equal distances is the lowest index.
            cand[:m].sort()
            for y in range(by * gsize, min((by + 1) * gsize, height)):
                for x in range(bx * gsize, min((bx + 1) * gsize, width)):
                    bi = -1
                    bd = 0
                    for i in range(m):
                        k = cand[i]
                        ex = xy[k, 0] - x
                        ey = xy[k, 1] - y
                        d2 = ex * ex + ey * ey
                        if bi < 0 or d2 < bd:
                            bi = k
                            bd = d2
                    out[y * width + x] = bi


@_pjit
def reference_sums(flat, weight, wc, q):
    """Per pixel ``p``: ``wc[c, p] = weight[p] * flat[p, c]`` and ``q[p]``, the sum over
    the channels, in order, of ``wc[c, p] * flat[p, c]``, in float64 as numpy's code
    (:meth:`vitrail._energy.Reference.from_image`) adds them; pixels run in parallel."""
    channels = flat.shape[1]
    for p in _prange(flat.shape[0]):
        wp = np.float64(weight[p])
        f = np.float64(flat[p, 0])
        v = f * wp
        wc[0, p] = v
        acc = v * f
        for c in range(1, channels):
            f = np.float64(flat[p, c])
            v = f * wp
            wc[c, p] = v
            acc += v * f
        q[p] = acc


@_jit
def cell_boxes(labels, xy, out):
    """(N, 4) y0, y1, x0, x1 of each cell's bounding box in one pass over the labels
    (:func:`vitrail._optimize._cell_boxes`); a cell with no pixel gets its site's pixel.
    The pass of :func:`cell_reach`, its reaches left unused."""
    cell_reach(labels, xy, np.zeros(xy.shape[0], np.int64), out)


# --- relocation ---
#
# The relocation round's passes (:func:`vitrail._relocate.plan_round`), each the numpy code
# of :mod:`vitrail._relocate` in one loop: the same integers, and every float sum added in
# pixel order (as numpy's bincount adds) or in the order of the numpy code's offsets.


@_jit
def cell_reach(labels, xy, reach, boxes):
    """Per cell ``k``: ``reach[k]``, the largest squared distance of its pixels to its site,
    and ``boxes[k]`` as :func:`cell_boxes` gives it; returns the largest reach of all (one
    pass over the labels, for :func:`vitrail._relocate._ranking`)."""
    n = xy.shape[0]
    height = labels.shape[0]
    width = labels.shape[1]
    for i in range(n):
        reach[i] = 0
        boxes[i, 0] = height
        boxes[i, 1] = -1
        boxes[i, 2] = width
        boxes[i, 3] = -1
    top = 0
    for y in range(height):
        for x in range(width):
            k = labels[y, x]
            dx = x - xy[k, 0]
            dy = y - xy[k, 1]
            d = dx * dx + dy * dy
            if d > reach[k]:
                reach[k] = d
                if d > top:
                    top = d
            if y < boxes[k, 0]:
                boxes[k, 0] = y
            if y + 1 > boxes[k, 1]:
                boxes[k, 1] = y + 1
            if x < boxes[k, 2]:
                boxes[k, 2] = x
            if x + 1 > boxes[k, 3]:
                boxes[k, 3] = x + 1
    for i in range(n):
        if boxes[i, 1] < 0:
            boxes[i, 0] = xy[i, 1]
            boxes[i, 1] = xy[i, 1] + 1
            boxes[i, 2] = xy[i, 0]
            boxes[i, 3] = xy[i, 0] + 1
    return top


@_jit
def race_candidates(labels, color, wt, colors, race, chosen, best, best_at, centre):
    """Each pixel's error (its weight times its squared distance to its cell's colour) and
    the candidate cells' best pixels, in one pass over the ``chosen`` cells' pixels only
    (:func:`vitrail._relocate._cell_candidates_numpy`), with ``race`` (S, H, W) the
    exponential draws: a pixel's race value is its draw over its error squared (over 0:
    infinity, or NaN for a draw of 0, as numpy divides)."""
    height = labels.shape[0]
    width = labels.shape[1]
    channels = color.shape[1]
    samples = race.shape[0]
    for y in range(height):
        for x in range(width):
            k = labels[y, x]
            if not chosen[k]:
                continue
            p = y * width + x
            d = np.float64(color[p, 0]) - colors[k, 0]
            acc = d * d
            for c in range(1, channels):
                d = np.float64(color[p, c]) - colors[k, c]
                acc += d * d
            e = wt[p] * acc
            if best_at[k, 0] < 0 or e > best[k, 0]:
                best[k, 0] = e
                best_at[k, 0] = p
            centre[k, 0] += e * x
            centre[k, 1] += e * y
            centre[k, 2] += e
            ee = e * e
            for r in range(samples):
                draw = race[r, y, x]
                if ee != 0.0:
                    v = draw / ee
                elif draw > 0.0:
                    v = np.inf
                else:
                    v = np.nan
                if best_at[k, 1 + r] < 0 or v < best[k, 1 + r]:
                    best[k, 1 + r] = v
                    best_at[k, 1 + r] = p


@_pjit
def deletion_slots(labels, xy, table, boxes, slot, d2):
    """Cell by cell within each cell's box (cells run in parallel;
    each writes its own pixels only): per pixel the slot, in its cell's row of ``table``,
    of its nearest other site (squared distance, then the lower index) and that squared
    distance; -1 and 0 for a cell without neighbours."""
    n = xy.shape[0]
    kk = table.shape[1]
    width = labels.shape[1]
    bits = 1
    while (1 << bits) < kk:
        bits += 1
    mask = (1 << bits) - 1
    chunk = 64
    for c0 in _prange((n + chunk - 1) // chunk):
        # A cell's neighbours by index, so the least (distance << bits | rank) is the
        # nearest, then the lowest index.
        ks = np.empty(kk, np.int64)
        js = np.empty(kk, np.int64)
        xs = np.empty(kk, np.int64)
        ys = np.empty(kk, np.int64)
        for i in range(c0 * chunk, min(n, (c0 + 1) * chunk)):
            m = 0
            for k in range(kk):
                j = table[i, k]
                if j < 0:
                    continue
                a = m
                while a > 0 and js[a - 1] > j:
                    js[a] = js[a - 1]
                    ks[a] = ks[a - 1]
                    xs[a] = xs[a - 1]
                    ys[a] = ys[a - 1]
                    a -= 1
                js[a] = j
                ks[a] = k
                xs[a] = xy[j, 0]
                ys[a] = xy[j, 1]
                m += 1
            for y in range(boxes[i, 0], boxes[i, 1]):
                for x in range(boxes[i, 2], boxes[i, 3]):
                    if labels[y, x] != i:
                        continue
                    p = y * width + x
                    if m == 0:
                        slot[p] = -1
                        d2[p] = 0
                        continue
                    dx = x - xs[0]
                    dy = y - ys[0]
                    best = (dx * dx + dy * dy) << bits
                    for a in range(1, m):
                        dx = x - xs[a]
                        dy = y - ys[a]
                        best = min(best, ((dx * dx + dy * dy) << bits) | a)
                    slot[p] = ks[best & mask]
                    d2[p] = best >> bits


@_pjit
def deletion_sums(labels, slot, wt, wc, q, parts, count, dW, dS, dQ):
    """Per (cell, slot): the count and sums W, S, Q of the pixels that would go to that
    neighbour (pixels of slot -1 add to none), in pixel order as numpy's bincount adds:
    ``parts`` ranges of cells run in parallel, each scanning every pixel for its own."""
    n = count.shape[0]
    channels = wc.shape[0]
    for t in _prange(parts):
        lo = n * t // parts
        hi = n * (t + 1) // parts
        for p in range(labels.shape[0]):
            i = labels[p]
            s = slot[p]
            if i < lo or i >= hi or s < 0:
                continue
            count[i, s] += 1
            dW[i, s] += wt[p]
            dQ[i, s] += q[p]
            for ch in range(channels):
                dS[i, s, ch] += wc[ch, p]


@_jit
def _insertion_one(m, points, index, ox, oy, labels, width, height, xy, wt, wc, q, new_w, new_s,
                   new_q, pair_cell, pair_w, pair_s, pair_q, pair_count):  # fmt: skip
    """Candidate ``m`` of :func:`insertion_sums` (the same loop)."""
    channels = wc.shape[0]
    cap = pair_cell.shape[1]
    px = points[m, 0]
    py = points[m, 1]
    count = 0
    for k in range(ox.shape[0]):
        qx = px + ox[k]
        qy = py + oy[k]
        if qx < 0 or qx >= width or qy < 0 or qy >= height:
            continue
        p = qy * width + qx
        own = labels[p]
        dx = qx - xy[own, 0]
        dy = qy - xy[own, 1]
        d_old = dx * dx + dy * dy
        d_new = ox[k] * ox[k] + oy[k] * oy[k]
        if not (d_new < d_old or (d_new == d_old and index[m] < own)):
            continue
        new_w[m] += wt[p]
        new_q[m] += q[p]
        for c in range(channels):
            new_s[m, c] += wc[c, p]
        if count < 0:
            continue
        slot = -1
        for j in range(count):
            if pair_cell[m, j] == own:
                slot = j
                break
        if slot < 0:
            if count == cap:
                count = -1
                continue
            slot = count
            pair_cell[m, slot] = own
            count += 1
        pair_w[m, slot] += wt[p]
        pair_q[m, slot] += q[p]
        for c in range(channels):
            pair_s[m, slot, c] += wc[c, p]
    pair_count[m] = count


@_jit
def insertion_sums_in(order, points, index, ox, oy, labels, width, height, xy, wt, wc, q, new_w,
                      new_s, new_q, pair_cell, pair_w, pair_s, pair_q, pair_count):  # fmt: skip
    """:func:`insertion_sums`, the candidates taken in ``order`` (a raster order reads the
    picture's arrays in far fewer cache lines; each candidate's sums are its own)."""
    for t in range(order.shape[0]):
        _insertion_one(
            order[t], points, index, ox, oy, labels, width, height, xy, wt, wc, q, new_w,
            new_s, new_q, pair_cell, pair_w, pair_s, pair_q, pair_count,
        )  # fmt: skip


@_pjit
def insertion_sums_parallel(order, points, index, ox, oy, labels, width, height, xy, wt, wc, q,
                            new_w, new_s, new_q, pair_cell, pair_w, pair_s, pair_q,
                            pair_count):  # fmt: skip
    """:func:`insertion_sums_in`, the candidates in parallel (each writes its own rows
    only, so the sums are the same for any number of threads)."""
    for t in _prange(order.shape[0]):
        _insertion_one(
            order[t], points, index, ox, oy, labels, width, height, xy, wt, wc, q, new_w,
            new_s, new_q, pair_cell, pair_w, pair_s, pair_q, pair_count,
        )  # fmt: skip


@_jit
def keep_pairs(sites, cost, gain, table, receives, loser_ptr, loser_idx, used, keep):
    """The last check of :func:`vitrail._relocate.plan_round`: in order, each pair ``k``
    that still lowers E_color and whose cells (the site's, its receivers', its insertion's
    losers) are distinct and meet no pair kept before is kept (``keep``, ``used``).
    Returns the number kept and their summed change, added in order."""
    n = used.shape[0]
    kk = table.shape[1]
    stamp = np.full(n, -1, np.int64)
    kept = 0
    predicted = 0.0
    for k in range(sites.shape[0]):
        i = sites[k]
        change = cost[i] + gain[k]
        if change >= 0:
            continue
        ok = True
        stamp[i] = k
        if used[i]:
            ok = False
        for a in range(kk):
            if not ok:
                break
            if receives[i, a]:
                j = table[i, a]
                if used[j] or stamp[j] == k:
                    ok = False
                stamp[j] = k
        for z in range(loser_ptr[k], loser_ptr[k + 1]):
            if not ok:
                break
            j = loser_idx[z]
            if used[j] or stamp[j] == k:
                ok = False
            stamp[j] = k
        if not ok:
            continue
        used[i] = True
        for a in range(kk):
            if receives[i, a]:
                used[table[i, a]] = True
        for z in range(loser_ptr[k], loser_ptr[k + 1]):
            used[loser_idx[z]] = True
        keep[kept] = k
        kept += 1
        predicted += change
    return kept, predicted


# --- global step and set-up --------------------------------------------------------------


@_pjit
def halve(a, out):
    """2x2 box mean of ``a`` (H, W, C) float32 into ``out`` (H // 2, W // 2, C) float32, as
    :func:`vitrail._optimize._halve` (four float32 added in float64 are exact, so any
    order; then / 4, rounded to float32); rows run in parallel."""
    h, w, channels = out.shape
    for y in _prange(h):
        for x in range(w):
            for c in range(channels):
                s = (
                    np.float64(a[2 * y, 2 * x, c])
                    + np.float64(a[2 * y, 2 * x + 1, c])
                    + np.float64(a[2 * y + 1, 2 * x, c])
                    + np.float64(a[2 * y + 1, 2 * x + 1, c])
                )
                out[y, x, c] = np.float32(s / 4.0)


@_jit
def square_of_table(table, count):
    """The square of the graph of touching cells, where every pair is in the table of
    :func:`label_neighbours` (``count[i]`` neighbours of cell i in ``table[i]``), as the
    CSR (ptr (N+1,), sorted indices) of ``(a @ a + a) > 0``: a cell's neighbours, theirs,
    and itself if it has any (:class:`vitrail._optimize.Grouping`)."""
    n = table.shape[0]
    mark = np.full(n, -1, np.int64)
    ptr = np.zeros(n + 1, np.int64)
    none = np.empty(0, np.int64)
    for i in range(n):
        ptr[i + 1] = _square_row(i, table, count, mark, none, ptr[i])
    nbrs = np.empty(ptr[n], np.int64)
    mark[:] = -1
    for i in range(n):
        c = _square_row(i, table, count, mark, nbrs, ptr[i])
        for a in range(ptr[i] + 1, c):  # insertion sort: a row holds some twenty
            v = nbrs[a]
            b = a - 1
            while b >= ptr[i] and nbrs[b] > v:
                nbrs[b + 1] = nbrs[b]
                b -= 1
            nbrs[b + 1] = v
    return ptr, nbrs


@_jit
def _square_row(i, table, count, mark, out, c):
    """Row ``i`` of :func:`square_of_table`'s graph, unsorted (i if it has neighbours,
    its neighbours and theirs, each once: ``mark[v] == i`` once taken), into ``out`` from
    ``c`` (only counted where ``out`` is empty); returns the row's end."""
    if count[i] > 0:
        c = _take(i, i, mark, out, c)
    for a in range(count[i]):
        u = table[i, a]
        c = _take(u, i, mark, out, c)
        for b in range(count[u]):
            c = _take(table[u, b], i, mark, out, c)
    return c


@_jit
def _take(v, i, mark, out, c):
    """:func:`_square_row`: cell ``v`` into row ``i`` at ``c`` unless there already."""
    if mark[v] == i:
        return c
    mark[v] = i
    if out.shape[0] > 0:
        out[c] = v
    return c + 1


@_pjit
def sobel_magnitude(color, out):
    """Per pixel of ``color`` (H, W, C) float32, into ``out`` (H, W) float32: the root of
    the sum, over channels then axes 0 and 1, of the squared Sobel derivatives, as
    :func:`vitrail._detail.detail_density` computes them with scipy (mode ``nearest``):
    each 1-D pass in float64 with scipy's terms in scipy's order, rounded to float32; the
    sum in float32.  Rows run in parallel, each from the derivatives of its 3 rows."""
    h, w, channels = color.shape
    flat = color.reshape(h, w * channels)
    n = w * channels
    for y in _prange(h):
        ya = max(y - 1, 0)
        yb = min(y + 1, h - 1)
        down = np.empty(n, np.float32)  # the derivative along axis 0, on row y
        across = np.empty((3, n), np.float32)  # along axis 1, on rows y - 1, y, y + 1
        for i in range(n):
            down[i] = _derivative(flat[y, i], flat[ya, i], flat[yb, i])
        _across(flat[ya], across[0], channels)
        _across(flat[y], across[1], channels)
        _across(flat[yb], across[2], channels)
        for x in range(w):
            xa = max(x - 1, 0) * channels
            xb = min(x + 1, w - 1) * channels
            i = x * channels
            m = np.float32(0.0)
            for c in range(channels):
                d = _smoothed(down[i + c], down[xa + c], down[xb + c])
                m += d * d
                d = _smoothed(across[1, i + c], across[0, i + c], across[2, i + c])
                m += d * d
            out[y, x] = np.sqrt(m)


@_jit
def _across(row, out, channels):
    """:func:`_derivative` along a row of pixels of ``channels`` values each (``nearest``
    at the ends)."""
    n = row.shape[0]
    last = n - channels
    for i in range(channels):
        out[i] = _derivative(row[i], row[i], row[i + channels] if n > channels else row[i])
    for i in range(channels, last):
        out[i] = _derivative(row[i], row[i - channels], row[i + channels])
    for i in range(max(last, channels), n):
        out[i] = _derivative(row[i], row[i - channels], row[i])


@_jit
def _derivative(centre, before, after):
    """scipy's correlate1d with [-1, 0, 1] (an antisymmetric filter) at one point."""
    acc = np.float64(centre) * 0.0
    acc += (np.float64(before) - np.float64(after)) * -1.0
    return np.float32(acc)


@_jit
def _smoothed(centre, before, after):
    """scipy's correlate1d with [1, 2, 1] (a symmetric filter) at one point."""
    acc = np.float64(centre) * 2.0
    acc += (np.float64(before) + np.float64(after)) * 1.0
    return np.float32(acc)
