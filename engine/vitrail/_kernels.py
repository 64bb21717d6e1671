"""Compiled inner loops (numba), where a pixel-by-pixel loop beats numpy.

They serve five modules: :mod:`vitrail._voronoi` (``nearest_labels``),
:mod:`vitrail._energy` (``cell_sums``), :mod:`vitrail._optimize` (``local_sweep``,
``estimate_moves``, ``greedy_colouring``), :mod:`vitrail._relocate` (``second_nearest``,
``insertion_sums``, ``cell_candidates``) and :mod:`vitrail._lead` (``lead_blend``).  Each
of those keeps its numpy code and asks :data:`AVAILABLE` which to run.  They stay in one
module rather than beside the modules they serve, on purpose:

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
site is looked at.  In numpy that is one call per group of independent sites (see
:mod:`vitrail._optimize`); compiled, a whole sweep is one call and no grouping is needed.

Which pixels a move can change, per site ``s`` moving by one pixel to ``t``:

* a pixel ``p`` of another cell ``o`` joins ``s`` only if ``|p - s| < |p - o| + sqrt 2``;
* a pixel of ``s`` leaves only to its nearest other site ``u``, and only if
  ``|p - u| < |p - s| + sqrt 2``; every such ``u`` lies within ``2 R + sqrt 2`` of ``s``,
  ``R`` being the farthest pixel of ``s``, so a grid of sites finds them all.

Both tests keep a margin over sqrt 2; the owner after the move is then decided exactly,
with integer squared distances and the engine's tie rule (nearer, then lower index).  The
window scanned for a site is its cell's bounding box (kept as a superset while cells
change) plus a margin; when a pixel that could join lies on the window's edge, the window
grows and the site is evaluated again.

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
import importlib.metadata
import importlib.util
import logging
import math
import os
import threading

import numpy as np

log = logging.getLogger("vitrail")


def _numba_usable() -> bool:
    """Whether the compiled loops run, decided without importing numba (about 0.2 s):
    numba installed (its version from its metadata) and 0.59 or newer, and
    ``VITRAIL_NUMBA`` not 0."""
    if os.environ.get("VITRAIL_NUMBA", "1") == "0":
        return False
    try:
        if importlib.util.find_spec("numba") is None:
            return False
        version = importlib.metadata.version("numba")
    except (ImportError, ValueError, importlib.metadata.PackageNotFoundError):
        return False  # no numba, or one without metadata (not as pip installs it)
    try:
        return tuple(int(v) for v in version.split(".")[:2]) >= (0, 59)
    except ValueError:  # a version such as "0.60.0rc1" still parses; anything else: no
        return False


AVAILABLE = _numba_usable()

# Name -> Python function of every kernel, in definition order.  numba is imported, and
# every kernel becomes a numba dispatcher in this module's globals, on the first call of
# any kernel (_load): compiled code calls other kernels (_grid_query, _energy_of...) by
# the global name, which numba resolves when it compiles, so all must be dispatchers by
# then.  Until then each name holds a stand-in that loads, then calls the dispatcher.
_KERNELS: dict[str, object] = {}
_loaded = False
_load_lock = threading.Lock()


def _load() -> None:
    global _loaded, AVAILABLE
    with _load_lock:
        if _loaded:
            return
        try:
            import numba
        except ImportError as e:  # found but broken (e.g. a numpy it does not support)
            AVAILABLE = False
            log.warning("vitrail: numba does not load (%s); the numpy code runs instead", e)
        else:
            for name, fn in _KERNELS.items():
                globals()[name] = numba.njit(cache=True, nogil=True)(fn)
        _loaded = True


def _jit(fn):
    fn.py_func = fn
    if not AVAILABLE:
        return fn  # the numpy code runs; tests may still call py_func
    _KERNELS[fn.__name__] = fn

    @functools.wraps(fn)
    def first_call(*args):
        _load()
        compiled = globals()[fn.__name__]
        # numba did not load: this one call runs the Python source (the same results);
        # AVAILABLE is now False, so later calls take the numpy code.
        return (fn if compiled is first_call else compiled)(*args)

    first_call.py_func = fn
    return first_call


__all__ = [
    "AVAILABLE",
    "Grid",
    "local_sweep",
    "greedy_colouring",
    "nearest_labels",
    "cell_sums",
    "estimate_moves",
    "lead_blend",
    "second_nearest",
    "insertion_sums",
    "cell_candidates",
]

# The 8 moves, as in vitrail._optimize.MOVES (counter-clockwise from +x).
_DX = np.array([1, 1, 0, -1, -1, -1, 0, 1], np.int64)
_DY = np.array([0, 1, 1, 1, 0, -1, -1, -1], np.int64)
# sqrt 2 and a little: a one-pixel move changes a distance by at most sqrt 2.
_REACH = 1.41422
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
def _trade(s, t_x, t_y, n_cand, cands, width, refs, channels, acc, partner, part, apply, labels):
    """Sums traded when site ``s`` moves to (t_x, t_y); with ``apply``, relabel too.

    ``cands`` holds the candidate pixels (pixel, inside s, other cell, its squared
    distance) and ``refs`` the reference's per-pixel (w, w R, w |R|^2).  ``acc`` gets the
    moving cell's (dW, dS0..2, dQ); ``partner``/``part`` the other cells' (id, then dW,
    dS0..2, dQ).  Returns the number of partners.
    """
    c_pix, c_inner, c_other, c_d2o = cands
    wt, wc, q = refs
    for k in range(5):
        acc[k] = 0.0
    n_part = 0
    for c in range(n_cand):
        p = c_pix[c]
        py = p // width
        px = p - py * width
        ex = px - t_x
        ey = py - t_y
        d2t = ex * ex + ey * ey
        o = c_other[c]
        d2o = c_d2o[c]
        wins = d2t < d2o or (d2t == d2o and s < o)
        if c_inner[c]:
            if wins:
                continue
            sign = -1.0  # p leaves s for o
        else:
            if not wins:
                continue
            sign = 1.0  # p joins s from o
        if apply:
            labels[p] = s if sign > 0 else o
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
def local_sweep(
    order,
    labels,
    width,
    xy,
    occ,
    box,
    head,
    nxt,
    gsize,
    gw,
    gh,
    color,
    wt,
    wc,
    q,
    W,
    S,
    Q,
    colors,
    cell_e,
    paper,
    energy,
    tie,
    touched,
    floor,
):
    """One sweep of the local step over the sites in ``order``, each moved before the next.

    Updates ``labels`` (flat, H*W), ``xy``, ``occ`` (flat, site on a pixel or -1), ``box``
    (N, 4: y0, y1, x0, x1, a superset of each cell), the grid, the sums ``W, S, Q``, the
    ``colors`` and energies ``cell_e`` in place, and sets ``touched`` for every cell that
    changed.  Moves within ``tie`` of the best count as equal (the lowest direction wins);
    a site moves only if that lowers the energy by more than ``floor`` (and than 1e-12 of
    it: :func:`vitrail._optimize.min_gain`).
    Returns (energy, moves, evaluations, window regrowths).
    """
    channels = color.shape[1]
    height = labels.shape[0] // width
    cap = 4096
    c_pix = np.empty(cap, np.int64)
    c_inner = np.empty(cap, np.bool_)
    c_other = np.empty(cap, np.int64)
    c_d2o = np.empty(cap, np.int64)
    near = np.empty(256, np.int64)
    partner = np.empty(cap, np.int64)
    part = np.empty((cap, 5), np.float64)
    acc = np.empty(5, np.float64)
    dE = np.empty(8, np.float64)
    moves = 0
    evaluations = 0
    regrown = 0
    for idx in range(order.shape[0]):
        s = order[idx]
        sx = xy[s, 0]
        sy = xy[s, 1]
        evaluations += 1
        margin = _MARGIN
        while True:
            y0 = max(box[s, 0] - margin, 0)
            y1 = min(box[s, 1] + margin, height)
            x0 = max(box[s, 2] - margin, 0)
            x1 = min(box[s, 3] + margin, width)
            area = (y1 - y0) * (x1 - x0)
            if area > c_pix.shape[0]:
                cap = 2 * area
                c_pix = np.empty(cap, np.int64)
                c_inner = np.empty(cap, np.bool_)
                c_other = np.empty(cap, np.int64)
                c_d2o = np.empty(cap, np.int64)
                partner = np.empty(cap, np.int64)
                part = np.empty((cap, 5), np.float64)
            # The farthest pixel of s, then every site that may take a pixel of s.
            r2 = 0
            for y in range(y0, y1):
                row = y * width
                for x in range(x0, x1):
                    if labels[row + x] == s:
                        d2 = (x - sx) * (x - sx) + (y - sy) * (y - sy)
                        if d2 > r2:
                            r2 = d2
            reach = 2.0 * math.sqrt(r2) + _REACH + 0.01
            while True:
                n_near = _grid_query(head, nxt, gsize, gw, gh, xy, sx, sy, reach, s, near)
                if n_near >= 0:
                    break
                near = np.empty(2 * near.shape[0], np.int64)
            # Nearest first: a pixel p of s can only go to u if |s - u| < 2 |p - s| + sqrt 2.
            near_d2 = np.empty(n_near, np.int64)
            for m in range(n_near):
                u = near[m]
                near_d2[m] = (xy[u, 0] - sx) ** 2 + (xy[u, 1] - sy) ** 2
            by_distance = np.argsort(near_d2)
            near[:n_near] = near[:n_near][by_distance]
            near_d2 = near_d2[by_distance]
            # Candidate pixels: those that can change owner under some move.
            n_cand = 0
            edge = False
            for y in range(y0, y1):
                row = y * width
                on_y_edge = (y == y0 and y0 > 0) or (y == y1 - 1 and y1 < height)
                for x in range(x0, x1):
                    p = row + x
                    own = labels[p]
                    ds2 = (x - sx) * (x - sx) + (y - sy) * (y - sy)
                    if own == s:
                        bo = -1
                        bd = 0
                        bound = 2.0 * math.sqrt(ds2) + _REACH + 0.01
                        for m in range(n_near):
                            if near_d2[m] > bound * bound:
                                break  # no farther site can take p
                            u = near[m]
                            ux = xy[u, 0] - x
                            uy = xy[u, 1] - y
                            d2 = ux * ux + uy * uy
                            if bo < 0 or d2 < bd or (d2 == bd and u < bo):
                                bo = u
                                bd = d2
                        if bo < 0 or not math.sqrt(bd) < math.sqrt(ds2) + _REACH:
                            continue
                        c_inner[n_cand] = True
                        c_other[n_cand] = bo
                        c_d2o[n_cand] = bd
                    else:
                        ox = xy[own, 0] - x
                        oy = xy[own, 1] - y
                        do2 = ox * ox + oy * oy
                        if not math.sqrt(ds2) < math.sqrt(do2) + _REACH:
                            continue
                        c_inner[n_cand] = False
                        c_other[n_cand] = own
                        c_d2o[n_cand] = do2
                    c_pix[n_cand] = p
                    n_cand += 1
                    if on_y_edge or (x == x0 and x0 > 0) or (x == x1 - 1 and x1 < width):
                        edge = True
            if not edge:
                break
            margin += _MARGIN
            regrown += 1
        # The exact change of E_color of each move.
        cands = (c_pix, c_inner, c_other, c_d2o)
        refs = (wt, wc, q)
        best = -1
        for j in range(8):
            tx = sx + _DX[j]
            ty = sy + _DY[j]
            dE[j] = np.inf
            if tx < 0 or tx >= width or ty < 0 or ty >= height or occ[ty * width + tx] >= 0:
                continue
            n_part = _trade(
                s, tx, ty, n_cand, cands, width, refs, channels, acc, partner, part, False, labels
            )
            d = _moved_energy(s, ty * width + tx, acc, W, S, Q, color, channels, paper)
            d -= cell_e[s]
            for k in range(n_part):
                o = partner[k]
                d += _partner_energy(o, k, part, W, S, Q, colors, channels, paper) - cell_e[o]
            dE[j] = d
        # vitrail._optimize.best_moves: the lowest direction within ``tie`` of the smallest.
        low = np.inf
        for j in range(8):
            low = min(low, dE[j])
        for j in range(8):
            if dE[j] < np.inf and dE[j] <= low + tie:
                best = j
                break
        if best < 0 or not dE[best] < -max(1e-12 * max(energy, 1e-12), floor):
            continue
        # Apply the best move: labels, sums, energies, colours, position, grid, boxes.
        tx = sx + _DX[best]
        ty = sy + _DY[best]
        t = ty * width + tx
        n_part = _trade(
            s, tx, ty, n_cand, cands, width, refs, channels, acc, partner, part, True, labels
        )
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
        energy += dE[best]
        occ[sy * width + sx] = -1
        occ[t] = s
        _grid_move(head, nxt, gsize, gw, s, sx, sy, tx, ty)
        xy[s, 0] = tx
        xy[s, 1] = ty
        # Boxes stay supersets of their cells: grow them by the pixels they gained.
        for c in range(n_cand):
            p = c_pix[c]
            o = labels[p]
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
        moves += 1
    return energy, moves, evaluations, regrown


# --- global step (4.2): labels, per-cell sums, the 3x3 estimate --------------------------


@_jit
def nearest_labels(xy, height, width, head, nxt, gsize, gw, gh, out):
    """Exact discrete Voronoi labels: per pixel the nearest site, ties to the lowest index.

    Per grid bucket (centre c, half-diagonal r): with d the distance from c to its nearest
    site, every pixel of the bucket has a site within d + r, so its nearest site lies
    within d + 2r of c; only those sites are compared, with integer squared distances.
    """
    cand = np.empty(256, np.int64)
    half = 0.5 * gsize
    r = half * math.sqrt(2.0)
    for by in range(gh):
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


@_jit
def cell_sums(labels, wt, wc, q, n, W, S, Q):
    """W, S, Q per cell from the flat labels (pixel order, as numpy's bincount adds)."""
    channels = wc.shape[0]
    for i in range(n):
        W[i] = 0.0
        Q[i] = 0.0
        for ch in range(channels):
            S[i, ch] = 0.0
    for p in range(labels.shape[0]):
        k = labels[p]
        W[k] += wt[p]
        Q[k] += q[p]
        for ch in range(channels):
            S[k, ch] += wc[ch, p]


@_jit
def estimate_moves(labels, width, color, wt, colors32, into_src, into_own):
    """The global step's 3x3 estimate (vitrail._optimize._estimate_moves), compiled.

    ``into_src`` and ``into_own`` (N, 8) get the changes summed per joining cell and per
    left cell, in float64 over float32 terms in pixel order, as the numpy code's two
    bincounts do; their sum is dE.
    """
    height = labels.shape[0] // width
    channels = color.shape[1]
    for p in range(labels.shape[0]):
        y = p // width
        x = p - y * width
        own = labels[p]
        e_own = np.float32(-1.0)
        for j in range(8):
            sx = x - _DX[j]
            sy = y - _DY[j]
            if sx < 0 or sx >= width or sy < 0 or sy >= height:
                continue
            src = labels[sy * width + sx]
            if src == own:
                continue
            if e_own < 0:
                e_own = np.float32(0.0)
                for ch in range(channels):
                    d = color[p, ch] - colors32[own, ch]
                    e_own += d * d
                e_own = wt[p] * e_own
            e_src = np.float32(0.0)
            for ch in range(channels):
                d = color[p, ch] - colors32[src, ch]
                e_src += d * d
            delta = wt[p] * e_src - e_own
            into_src[src, j] += np.float64(delta)
            into_own[own, j] += np.float64(delta)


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
def lead_blend(start, length, pcell, prow, w_out, counts, nx, ny, cc, half, lead, glass):
    """Blend the lead into ``glass`` ((pixels, C) float32, in place), piece by piece.

    Piece k covers pixels ``start[k]`` to ``start[k] + length[k]`` of cell ``pcell[k]`` on
    output row ``prow[k]``.  A pixel's coverage is the largest over the cell's edges of the
    overlap of its one-pixel box with the band of half-width ``half`` along the edge
    (normal ``nx, ny``, offset ``cc``), clipped to [0, 1]; in float32 with the very
    operations of :func:`vitrail._lead.draw_lead`, so both give the same pixels.
    """
    channels = glass.shape[1]
    cap = nx.shape[1]
    a = np.empty(cap, np.float32)
    b = np.empty(cap, np.float32)
    hw = np.empty(cap, np.float32)
    h = np.float32(0.5)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for k in range(start.shape[0]):
        ce = pcell[k]
        m = counts[ce]
        yc = prow[k] + 0.5
        for t in range(m):
            a[t] = np.float32(nx[ce, t])
            b[t] = np.float32(ny[ce, t] * yc - cc[ce, t])
            hw[t] = np.float32(half[ce, t])
        for pix in range(start[k], start[k] + length[k]):
            x = np.float32((pix % w_out) + 0.5)
            cov = -np.inf
            for t in range(m):
                d = a[t] * x + b[t]
                c = min(d + h, hw[t]) - max(d - h, -hw[t])
                if c > cov:
                    cov = c
            cov = np.float32(min(max(cov, zero), one))
            for ch in range(channels):
                g = glass[pix, ch]
                glass[pix, ch] = g + (lead[ch] - g) * cov


@_jit
def second_nearest(labels, width, xy, table, slot, d2):
    """For every pixel, the slot (in its site's row of ``table``, -1 padded) of its nearest
    other site, by squared distance then lower index, and that squared distance: the
    relocation's deletion costs (:mod:`vitrail._relocate`)."""
    for p in range(labels.shape[0]):
        own = labels[p]
        px = p % width
        py = p // width
        best = -1
        best_d = 0
        best_j = 0
        for k in range(table.shape[1]):
            j = table[own, k]
            if j < 0:
                continue
            dx = px - xy[j, 0]
            dy = py - xy[j, 1]
            d = dx * dx + dy * dy
            if best < 0 or d < best_d or (d == best_d and j < best_j):
                best, best_d, best_j = k, d, j
        slot[p] = best
        d2[p] = best_d


@_jit
def insertion_sums(points, index, ox, oy, labels, width, height, xy, wt, wc, q, new_w, new_s,
                   new_q, pair_cell, pair_w, pair_s, pair_q, pair_count):  # fmt: skip
    """The sums of the pixels a site inserted at each of ``points`` would take (nearer than
    their own site, or as near with a lower ``index``), in all and per cell they come from:
    the relocation's insertions (:mod:`vitrail._relocate`).  Pixels are visited in the
    order of the offsets ``(ox, oy)``, as the numpy code adds them.  A candidate that
    takes from more cells than ``pair_cell`` has columns gets ``pair_count`` -1."""
    channels = wc.shape[0]
    cap = pair_cell.shape[1]
    for m in range(points.shape[0]):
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
def cell_candidates(labels, err, race, chosen, best, best_at, centre):
    """One pass over the pixels for the relocation's candidates: in each ``chosen`` cell
    the first pixel of largest ``err``, the ``err``-weighted sums of x and y with the total
    (``centre`` columns), and per ``race`` row the first pixel of smallest race value."""
    width = err.shape[1]
    samples = race.shape[0]
    for y in range(err.shape[0]):
        for x in range(width):
            k = labels[y, x]
            if not chosen[k]:
                continue
            e = err[y, x]
            p = y * width + x
            if best_at[k, 0] < 0 or e > best[k, 0]:
                best[k, 0] = e
                best_at[k, 0] = p
            centre[k, 0] += e * x
            centre[k, 1] += e * y
            centre[k, 2] += e
            for r in range(samples):
                v = race[r, y, x]
                if best_at[k, 1 + r] < 0 or v < best[k, 1 + r]:
                    best[k, 1 + r] = v
                    best_at[k, 1 + r] = p
