"""Pattern generation (section 4): initial lattice, global step (4.2), local step (4.3).

Sites live at pixel centres and move one pixel (8-neighbourhood) per iteration.

*Global step* (4.2): from one scan of the boundary pixels with a 3x3 window, the
approximate change of E_color for every site and each of its 8 moves, assuming the cell
moves with its site without changing its shape or colour; then all sites move at once in
their best direction. Repeated until E_color falls by less than ``global_tolerance``.

*Local step* (4.3): one site at a time, the *exact* change of E_color of each of its 8
moves. A one-pixel move shifts each bisector by at most ~0.71 px, so only pixels near the
cell's boundary can change owner. Per-cell sums make each cell's error O(1).

One order for every path (the canonical order): each sweep, the sites in the groups of
:class:`Grouping` (a seeded colouring of the square of the Delaunay graph, so that a
group's sites are rarely near each other), group after group, each site moved before the
next is evaluated, as in the paper.  Every path evaluates a group's sites at once against
the state before the group and then applies them in order, evaluating a site again where
an earlier move of the group changed what its evaluation read: compiled
(:mod:`vitrail._kernels`) on all threads; in numpy by arrays (for the pixels of a cell the
nearest other site is found among the labels of their 5x5 window); on the GPU by the GL
backend.  So the same seed gives the same sites with or without numba and on any number
of threads.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import _kernels, _relocate
from ._detail import detail_density
from ._energy import CellStats, Reference, cell_energy, mean_colors
from ._lattice import cells_for_interval, density_map, hex_lattice_sites
from ._pattern import Pattern
from ._progress import Reporter
from ._voronoi import KEY_SHIFT, _boundary, tie_key

__all__ = ["generate", "generate_from", "refine", "State", "global_step", "local_step"]

# The 8 moves (dx, dy), counter-clockwise from +x.
MOVES = np.array([(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)], np.int64)
MOVES32 = MOVES.astype(np.int32)
# Window margin around a cell's bounding box in the local step: pixels up to ~1.5 px
# outside the cell can join it, and its neighbours are looked for 2 px around it.  A cell
# that outgrows its window (candidates on the window's edge) is retried with a larger one.
MARGIN = 4
# Window pixels evaluated at once in the local step (bounds its memory, ~100 B a pixel).
WINDOW_PIXELS = 1_000_000


# Moves whose changes of E_color differ by less than TIE times a cell's mean Q (sum of
# w |R|^2) count as equal, and the lowest direction wins: rounding, which differs with the
# order of additions (the GPU's), is far smaller, and a real difference far larger.
TIE = 1e-9


# A site of a steady optimisation (animation key frames) moves only for a gain of more than
# ``steadiness`` times the mean cell energy; the global step's 3x3 estimate is approximate,
# so there it must promise this many times as much.
GLOBAL_STEADINESS = 5.0


def move_floor(energy: float, n: int, steadiness: float) -> float:
    """The least gain that moves a site: ``steadiness`` times the mean cell energy."""
    return float(steadiness) * max(float(energy), 0.0) / max(n, 1)


def min_gain(energy: float, floor: float = 0.0) -> float:
    """The least fall of E_color that moves a site: ``floor``, but at least 1e-12 of E.

    The relative 1e-12 keeps rounding from moving sites; ``floor`` (from
    :func:`move_floor`) is 0 unless the optimisation is steadied.
    """
    return max(1e-12 * max(energy, 1e-12), floor)


def global_min_gain(energy: float, n: int, steadiness: float) -> float:
    """:func:`min_gain` of the global step, whose floor is ``GLOBAL_STEADINESS`` times higher."""
    return min_gain(energy, GLOBAL_STEADINESS * move_floor(energy, n, steadiness))


def tie_tolerance(ref: Reference, n: int) -> float:
    """The absolute tolerance of :func:`best_moves` for ``n`` sites (constant for a run)."""
    return TIE * float(ref.q.sum()) / max(n, 1)


def best_moves(dE: np.ndarray, tie: float) -> tuple[np.ndarray, np.ndarray]:
    """Per row of ``dE`` (N, 8): the chosen move and its change of E_color.

    The lowest direction whose change is within ``tie`` of the smallest; rows with no
    finite entry give an infinite change.
    """
    low = dE.min(axis=1, keepdims=True)
    j = np.argmax(dE <= low + tie, axis=1)
    return j, dE[np.arange(len(dE)), j]


@dataclass
class State:
    """The optimiser's working state: sites, their labels, per-cell sums and energies."""

    ref: Reference
    xy: np.ndarray  # (N, 2) int64
    labels: np.ndarray  # (H, W) int32
    rule: str
    stats: CellStats = field(init=False)
    colors: np.ndarray = field(init=False)  # (N, C) float64
    cell_e: np.ndarray = field(init=False)  # (N,) float64

    def __post_init__(self) -> None:
        self.refresh()

    def refresh(self) -> None:
        """Recompute sums, colours and energies from the labels."""
        self.stats = CellStats.from_labels(self.ref, self.labels, len(self.xy))
        self.colors = self.colors_now()
        self.cell_e = self.energies(self.stats.W, self.stats.S, self.stats.Q, self.colors)

    def colors_now(self) -> np.ndarray:
        site = self.ref.site_colors(self.xy)
        if self.rule == "paper":
            return site
        return mean_colors(self.stats.W, self.stats.S, fallback=site)

    def energies(self, W, S, Q, colors):
        return cell_energy(W, S, Q, None if self.rule == "mean" else colors)

    @property
    def energy(self) -> float:
        return float(self.cell_e.sum())


# --- global step (4.2) -------------------------------------------------------------------


def _estimate_moves(state: State) -> np.ndarray:
    """Approximate dE (N, 8) of every site's 8 moves from one 3x3 scan (section 4.2).

    The paper's assumption: a cell moves with its site without changing its shape or its
    colour, so a pixel that joins or leaves it only trades the error against its old
    cell's colour for the error against its new cell's colour.  Under the paper rule the
    moved cell also takes the colour under its new site pixel; the estimate leaves that
    out, as the paper's does, and the exact local step (4.3) accounts for it.  (Adding it
    here made the global step chase single pixels' colours: the global step gained more,
    but global + local ended lower, and the local step found little left to do.)
    """
    ref, labels, xy = state.ref, state.labels, state.xy
    h, w = labels.shape
    n = len(xy)
    if _kernels.AVAILABLE:  # the moves in groups on all threads, each sum in pixel order
        into_src, into_own = np.zeros((8, n)), np.zeros((8, n))
        _kernels.estimate_moves(
            labels.reshape(-1), w, ref.color, ref.w, state.colors.astype(np.float32),
            into_src, into_own, min(_kernels.threads(), 8),
        )  # fmt: skip
        return _outside_moves_barred(np.ascontiguousarray((into_src + into_own).T), xy, w, h)
    # Only boundary pixels have a differently labelled pixel in their 3x3 window.  An
    # estimate needs no float64: float32 halves the memory traffic of this scan.
    pix = np.flatnonzero(_boundary(labels))
    own = labels.reshape(-1)[pix]
    R = ref.color[pix]
    wt = ref.w[pix]
    c = state.colors.astype(np.float32)
    e_own = wt * ((R - c[own]) ** 2).sum(axis=1)
    padded = np.pad(labels, 1, constant_values=-1).reshape(-1)
    at = (pix // w + 1) * (w + 2) + pix % w + 1  # the boundary pixels in the padded image
    dE = np.zeros((n, 8))
    for j, (dx, dy) in enumerate(MOVES):
        # p joins site a when a moves by d if p - d was a's (the cell translates with it).
        src = padded[at - (dy * (w + 2) + dx)]
        m = np.flatnonzero((src != own) & (src >= 0))
        s_, o_ = src[m], own[m]
        # p goes from its own cell to src's: the same change whichever of the two moves.
        delta = wt[m] * ((R[m] - c[s_]) ** 2).sum(axis=1) - e_own[m]
        dE[:, j] = np.bincount(s_, delta, n) + np.bincount(o_, delta, n)
    return _outside_moves_barred(dE, xy, w, h)


def _outside_moves_barred(dE: np.ndarray, xy: np.ndarray, w: int, h: int) -> np.ndarray:
    """dE with moves that leave the image set to infinity (sites on its edge only)."""
    x, y = xy[:, 0], xy[:, 1]
    edge = np.flatnonzero((x <= 0) | (x >= w - 1) | (y <= 0) | (y >= h - 1))
    tx = xy[edge, 0:1] + MOVES[None, :, 0]
    ty = xy[edge, 1:2] + MOVES[None, :, 1]
    dE[edge] = np.where((tx < 0) | (tx >= w) | (ty < 0) | (ty >= h), np.inf, dE[edge])
    return dE


def _unique_positions(old: np.ndarray, new: np.ndarray, width: int) -> np.ndarray:
    """Cancel moves until no two sites share a pixel."""
    new = new.copy()
    while True:
        key = new[:, 1] * width + new[:, 0]
        order = np.argsort(key, kind="stable")
        dup = np.zeros(len(key), bool)
        same = key[order][1:] == key[order][:-1]
        dup[order[1:][same]] = True
        dup[order[:-1][same]] = True
        clash = dup & np.any(new != old, axis=1)
        if not clash.any():
            return new
        new[clash] = old[clash]


def global_step(
    state: State,
    backend,
    iterations: int,
    tolerance: float,
    report: Reporter,
    steadiness: float = 0.0,
) -> tuple[State, int]:
    """Move all sites at once until E_color stops falling (section 4.2).

    Returns the best state seen (the approximate estimate can make E_color rise: the
    paper notes the sites may oscillate) and the number of iterations run.  With
    ``steadiness`` > 0 a site moves only where its estimated gain is at least
    ``GLOBAL_STEADINESS * steadiness`` times the mean cell energy.
    """
    if hasattr(backend, "global_step"):  # the GL backend runs the whole step on the GPU
        return backend.global_step(state, iterations, tolerance, report, steadiness)
    n = len(state.xy)
    shape = state.labels.shape
    start = state
    best, best_e = state, state.energy
    previous = best_e
    tie = tie_tolerance(state.ref, n)
    done = 0
    for it in range(iterations):
        report("global step", it / max(iterations, 1))
        dE = _estimate_moves(state)
        j, gain = best_moves(dE, tie)
        move = gain < -global_min_gain(previous, n, steadiness)
        if not move.any():
            break
        new = state.xy + np.where(move[:, None], MOVES[j], 0)
        new = _unique_positions(state.xy, new, shape[1])
        state = State(state.ref, new, backend.labels(new, shape, exact_ties=False), state.rule)
        done = it + 1
        energy = state.energy
        if energy < best_e:
            best, best_e = state, energy
        if previous <= 0 or (previous - energy) / previous < tolerance:
            break
        previous = energy
    report("global step", 1.0)
    if best is not start and getattr(backend, "exact_ties_always", False):
        return best, done  # its labels are exact already, and nothing else holds it
    xy = best.xy.copy()
    return State(state.ref, xy, backend.labels(xy, shape), state.rule), done


# --- local step (4.3) --------------------------------------------------------------------


class Grouping:
    """The groups of a local step: sites not within two edges of each other in the graph
    of touching cells (the discrete Voronoi diagram's Delaunay graph).

    The graph is that of the labels when the step starts, kept for all its sweeps: sites
    move a pixel at a time, and the groups only need to make conflicts rare (every path
    checks each evaluation against the moves before it), so one graph serves the step.
    """

    def __init__(self, labels: np.ndarray, n: int) -> None:
        from scipy import sparse  # on first use: a still's import stays light

        found = _neighbour_table(labels, n) if _kernels.AVAILABLE else None
        if found is not None and len(found[2]) == 0:  # every pair in the table
            ptr, nbrs = _kernels.square_of_table(found[0], found[1])
            self.square = sparse.csr_matrix((np.ones(len(nbrs), bool), nbrs, ptr), (n, n))
        else:
            codes = _touching(labels, n, found)
            u, v = codes // n, codes % n
            ones = np.ones(2 * len(codes), np.int8)
            a = sparse.csr_matrix((ones, (np.r_[u, v], np.r_[v, u])), shape=(n, n))
            self.square = ((a @ a + a) > 0).tocsr()
        # The compiled colouring walks the whole graph, uncoloured (inactive) sites
        # counting as no colour: the colours of the graph of the active sites alone.
        self._ptr = self.square.indptr.astype(np.int64)
        self._nbrs = self.square.indices.astype(np.int64)

    def batches(self, active: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
        """The active sites in groups: a greedy colouring of the squared graph, visiting
        sites in a seeded random order; each colour is one group, in visiting order (the
        order in which every path takes them)."""
        idx = np.nonzero(active)[0]
        if len(idx) == 0:
            return []
        m = len(idx)
        order = rng.permutation(m)
        if _kernels.AVAILABLE:
            every = np.full(len(self._ptr) - 1, -1, np.int64)
            _kernels.greedy_colouring(idx[order], self._ptr, self._nbrs, every)
            color = every[idx]
        else:
            a2 = self.square[idx][:, idx].tocsr()
            color = np.full(m, -1, np.int64)
            ptr, nbrs = a2.indptr.astype(np.int64), a2.indices.astype(np.int64)
            for v in order.tolist():
                used = color[nbrs[ptr[v] : ptr[v + 1]]]
                used = used[used >= 0]
                if len(used) == 0:
                    color[v] = 0
                    continue
                free = np.ones(len(used) + 1, bool)
                free[used[used <= len(used)]] = False
                color[v] = int(np.argmax(free))
        rank = np.empty(m, np.int64)
        rank[order] = np.arange(m)
        groups = []
        for c in range(int(color.max()) + 1):
            members = np.nonzero(color == c)[0]
            members = idx[members[np.argsort(rank[members])]]
            groups.append(members)
        return groups


def _neighbour_table(labels: np.ndarray, n: int):
    """:func:`vitrail._kernels.label_neighbours` of ``labels``: (table (N, 16), count (N,),
    extra pairs (E, 2)), or None where the extra pairs overflowed."""
    h, w = labels.shape
    table = np.empty((n, 16), np.int64)
    count = np.zeros(n, np.int64)
    extra = np.empty((4 * n + 64, 2), np.int64)
    m = _kernels.label_neighbours(labels.reshape(-1), w, table, count, extra)
    return None if m < 0 else (table, count, extra[:m])


def _touching(labels: np.ndarray, n: int, found=None) -> np.ndarray:
    """Sorted codes ``a * n + b`` (a < b) of the pairs of cells that touch: a pixel of one
    beside or below a pixel of the other.  ``found``: :func:`_neighbour_table`'s, if
    already called."""
    if _kernels.AVAILABLE:
        if found is None:
            found = _neighbour_table(labels, n)
        if found is not None:
            table, count, extra = found
            rows = np.repeat(np.arange(n), np.minimum(count, 16))
            cols = table[np.arange(16)[None, :] < count[:, None]]
            u, v = np.r_[rows, extra[:, 0]], np.r_[cols, extra[:, 1]]
            return np.unique(np.minimum(u, v) * n + np.maximum(u, v))
    u = np.r_[labels[:, :-1].ravel(), labels[:-1, :].ravel()].astype(np.int64)
    v = np.r_[labels[:, 1:].ravel(), labels[1:, :].ravel()].astype(np.int64)
    d = u != v
    return np.unique(np.minimum(u[d], v[d]) * n + np.maximum(u[d], v[d]))


@dataclass
class _Moves:
    """One group's evaluation: per site its best move, per candidate pixel its change.

    ``k`` is each candidate pixel's site (position in ``sites``), ``px, py`` its pixel and
    ``slot`` its other cell's column in ``table`` (nb, kk); ``jj, pi`` list the (move,
    candidate) pairs whose owner changes, with ``sign`` +1 where the pixel joins the site.
    """

    sites: np.ndarray
    best_j: np.ndarray
    gain: np.ndarray
    tx: np.ndarray
    ty: np.ndarray
    k: np.ndarray
    pi: np.ndarray
    jj: np.ndarray
    sign: np.ndarray
    px: np.ndarray
    py: np.ndarray
    slot: np.ndarray
    table: np.ndarray
    kk: int


@dataclass
class _Evaluation:
    """A chunk of a group evaluated by :meth:`_LocalStep._evaluate`.

    ``pos`` are its sites' places in the group; ``window`` (nb, 4) their windows (y0, y1,
    x0, x1); ``read_site, read_cell`` pair a site (index in the chunk) with a cell its
    evaluation read, ``mod_site, mod_cell`` with a cell its best move changes and
    ``chg_site, chg_pix`` with a pixel it relabels.
    """

    pos: np.ndarray
    gain: np.ndarray
    at_edge: np.ndarray
    window: np.ndarray
    read_site: np.ndarray
    read_cell: np.ndarray
    mod_site: np.ndarray
    mod_cell: np.ndarray
    chg_site: np.ndarray
    chg_pix: np.ndarray
    moves: _Moves
    mover_sums: tuple
    other_sums: tuple
    cs: np.ndarray | None

    def first_dirty(self, dirty: np.ndarray) -> np.ndarray:
        """Per site, the least of ``dirty`` (H, W) over its window."""
        y0, y1, x0, x1 = self.window.T
        h, w = int((y1 - y0).max()), int((x1 - x0).max())
        yw = np.minimum(y0[:, None] + np.arange(h), dirty.shape[0] - 1)
        xw = np.minimum(x0[:, None] + np.arange(w), dirty.shape[1] - 1)
        return dirty[yw[:, :, None], xw[:, None, :]].min(axis=(1, 2))


class _LocalStep:
    """Exact one-site-at-a-time optimisation, evaluated for independent groups together."""

    def __init__(self, state: State) -> None:
        self.s = state
        h, w = state.labels.shape
        self.h, self.w = h, w
        self.n = len(state.xy)
        self.occ = np.full((h, w), -1, np.int32)
        self.occ[state.xy[:, 1], state.xy[:, 0]] = np.arange(self.n, dtype=np.int32)
        self.energy = state.energy
        self.tie = tie_tolerance(state.ref, self.n)
        self.floor = 0.0  # move_floor, set per sweep
        self.moves = 0
        self.evaluations = 0
        self.conflicts = 0
        self.grow = np.zeros(self.n, np.int64)  # extra window margin, per site
        self.scratch = np.full(self.n, np.iinfo(np.int64).max, np.int64)
        self.dirty = np.full((h, w), np.iinfo(np.int64).max, np.int64)
        self.grown = 0

    def boxes(self) -> np.ndarray:
        """(N, 4) y0, y1, x0, x1 of each cell's bounding box, grown where it was too small."""
        out = _cell_boxes(self.s.labels, self.s.xy)
        g = self.grow[:, None]
        out += np.c_[-g, g, -g, g]
        np.clip(out[:, 0:2], 0, self.h, out=out[:, 0:2])
        np.clip(out[:, 2:4], 0, self.w, out=out[:, 2:4])
        return out

    def run_group(self, sites: np.ndarray, boxes: np.ndarray, next_active: np.ndarray) -> None:
        """Move the sites of a group as if one by one, in order (the canonical order of
        :func:`vitrail._kernels.local_sweep`).

        All are evaluated at once; then, in order, each evaluation stands unless an
        earlier move changed what it read: a pixel of its window, or a cell in its table
        (its own, its neighbours, the owners of pixels it may claim).  The first site whose
        evaluation fell is evaluated again alone, and so on.
        """
        if len(sites) == 0:
            return
        g = len(sites)
        self.evaluations += g  # as the compiled path counts: re-evaluations are conflicts
        big = np.iinfo(np.int64).max
        chunks = self._evaluate_group(sites, boxes)
        gain = np.empty(g)
        at_edge = np.zeros(g, bool)
        win = np.empty((g, 4), np.int64)  # y0, y1, x0, x1 of each site's window
        for c in chunks:
            gain[c.pos], at_edge[c.pos], win[c.pos] = c.gain, c.at_edge, c.window
        movers = (gain < -min_gain(self.energy, self.floor)) & ~at_edge
        read_pos = np.concatenate([c.pos[c.read_site] for c in chunks])
        read_cell = np.concatenate([c.read_cell for c in chunks])
        mod_pos = np.concatenate([c.pos[c.mod_site] for c in chunks])
        mod_cell = np.concatenate([c.mod_cell for c in chunks])
        chg_pos = np.concatenate([c.pos[c.chg_site] for c in chunks])
        chg_pix = np.concatenate([c.chg_pix for c in chunks])
        keep, keep_chg = movers[mod_pos], movers[chg_pos]
        mod_pos, mod_cell = mod_pos[keep], mod_cell[keep]
        chg_pos, chg_pix = chg_pos[keep_chg], chg_pix[keep_chg]
        # Stale if an earlier mover (as first evaluated) changes a cell it read ...
        first = self.scratch
        np.minimum.at(first, mod_cell, mod_pos)
        bad = at_edge.copy()
        bad[read_pos[first[read_cell] < read_pos]] = True
        first[mod_cell] = big
        # ... or a pixel of its window.
        dirty = self.dirty
        np.minimum.at(dirty.reshape(-1), chg_pix, chg_pos)
        for c in chunks:
            bad[c.pos[c.first_dirty(dirty) < c.pos]] = True
        dirty.reshape(-1)[chg_pix] = big
        self.conflicts += int(bad.sum())
        cur = 0
        while True:
            rest = np.flatnonzero(bad[cur:])
            stop = cur + int(rest[0]) if len(rest) else g
            for c in chunks:
                apply = movers[c.pos] & (c.pos >= cur) & (c.pos < stop)
                if apply.any():
                    next_active[self._apply(c, apply)] = True
            if stop == g:
                return
            done = self._alone(sites[stop], boxes, next_active)
            if done is not None:  # later sites that read what it changed go again
                cells, (y0, y1, x0, x1) = done
                later = read_pos > stop
                bad[read_pos[later & np.isin(read_cell, cells)]] = True
                overlap = (win[:, 0] < y1) & (win[:, 1] > y0) & (win[:, 2] < x1) & (win[:, 3] > x0)
                overlap[: stop + 1] = False
                bad |= overlap
            cur = stop + 1

    def _evaluate_group(self, sites: np.ndarray, boxes: np.ndarray) -> list[_Evaluation]:
        """Evaluations of the sites, in chunks of similar window sizes (``pos``: their
        places in ``sites``)."""
        extent = np.maximum(boxes[sites, 1] - boxes[sites, 0], boxes[sites, 3] - boxes[sites, 2])
        # Pad windows to a common size per size class, so big cells do not inflate small ones.
        size_class = np.ceil(np.log2(extent + 2 * MARGIN)).astype(np.int64)
        chunks = []
        for cls in np.unique(size_class):
            pos = np.flatnonzero(size_class == cls)
            # Bound the memory of one evaluation: about WINDOW_PIXELS window pixels.
            chunk = max(1, int(WINDOW_PIXELS // float(2.0**cls) ** 2))
            for start in range(0, len(pos), chunk):
                part = pos[start : start + chunk]
                chunks.append(self._evaluate(sites[part], boxes, part))
        return chunks

    def _alone(self, s: int, boxes: np.ndarray, next_active: np.ndarray):
        """Evaluate site ``s`` alone (its window grown until it holds the cell) and apply
        its move; returns the cells and the box of pixels it changed, or None."""
        one = np.array([s], np.int64)
        while True:
            c = self._evaluate(one, boxes, np.zeros(1, np.int64))
            if not c.at_edge[0]:
                break
            self._grow(one, boxes)
        if not c.gain[0] < -min_gain(self.energy, self.floor):
            return None
        cells = self._apply(c, np.ones(1, bool))
        next_active[cells] = True
        pix = c.chg_pix
        py, px = pix // self.w, pix % self.w
        if len(pix) == 0:
            return cells, (0, 0, 0, 0)
        return cells, (int(py.min()), int(py.max()) + 1, int(px.min()), int(px.max()) + 1)

    def _grow(self, sites: np.ndarray, boxes: np.ndarray) -> None:
        """Windows too small for their cells (grown, or long and thin): larger ones."""
        boxes[sites] += np.array([-MARGIN, MARGIN, -MARGIN, MARGIN])
        self.grow[sites] += MARGIN  # long thin cells stay so: keep it next sweep
        np.clip(boxes[:, 0:2], 0, self.h, out=boxes[:, 0:2])
        np.clip(boxes[:, 2:4], 0, self.w, out=boxes[:, 2:4])
        self.grown += len(sites)

    def _evaluate(self, sites: np.ndarray, boxes: np.ndarray, pos: np.ndarray) -> _Evaluation:
        """Every site's best move against the current state, which it leaves unchanged."""
        st, ref = self.s, self.s.ref
        h, w, n = self.h, self.w, self.n
        labels, xy = st.labels, st.xy
        xy32 = xy.astype(np.int32)
        nb = len(sites)
        big = np.iinfo(np.int64).max
        # One window per site: its cell's bounding box plus a margin, padded to a common size.
        y0 = np.maximum(boxes[sites, 0] - MARGIN, 0)
        x0 = np.maximum(boxes[sites, 2] - MARGIN, 0)
        hb = int((np.minimum(boxes[sites, 1] + MARGIN, h) - y0).max())
        wb = int((np.minimum(boxes[sites, 3] + MARGIN, w) - x0).max())
        y0 = np.clip(y0, 0, max(h - hb, 0))
        x0 = np.clip(x0, 0, max(w - wb, 0))
        # int32 coordinates: int64 arithmetic over whole windows costs twice as much.
        yw = (y0[:, None] + np.arange(hb)).astype(np.int32)
        xw = (x0[:, None] + np.arange(wb)).astype(np.int32)
        lw = labels[np.minimum(yw, h - 1)[:, :, None], np.minimum(xw, w - 1)[:, None, :]]
        lw[~((yw < h)[:, :, None] & (xw < w)[:, None, :])] = -1
        inner = lw == sites[:, None, None]
        other = (lw >= 0) & ~inner
        sx, sy = xy32[sites, 0], xy32[sites, 1]

        # Pixels of other cells can only join s if |p - s| - sqrt 2 < |p - t| (a move
        # changes |p - s| by at most sqrt 2).  Distances here only prefilter, with 0.08 px
        # to spare, so float32 will do.
        gy = (yw - sy[:, None])[:, :, None]
        gx = (xw - sx[:, None])[:, None, :]
        ds = np.sqrt((gy * gy + gx * gx).astype(np.float32))
        lc = np.where(other, lw, 0)
        dl2 = (yw[:, :, None] - xy32[lc, 1]) ** 2 + (xw[:, None, :] - xy32[lc, 0]) ** 2
        dl = np.sqrt(dl2.astype(np.float32))
        joinable = other & (ds < dl + 1.5)
        # An earlier site's move in the same group can move a pixel's owner by sqrt 2 and
        # so make it joinable: the owners of those pixels count as read (see
        # :meth:`run_group`), with the margin and sqrt 2 more.
        claimable = other & (ds < dl + 3.0)
        del ds, lc, dl2, dl
        # Candidates on a window edge that is not the image border: the window is too small.
        cand = claimable | inner
        at_edge = (
            (cand[:, 0, :].any(axis=1) & (y0 > 0))
            | (cand[:, -1, :].any(axis=1) & (y0 + hb < h))
            | (cand[:, :, 0].any(axis=1) & (x0 > 0))
            | (cand[:, :, -1].any(axis=1) & (x0 + wb < w))
        )
        del cand

        # The cells a site deals with, in a table (nb, K): labels within 2 px of its cell
        # (its Voronoi neighbours own pixels next to it, so the nearest other site of any
        # pixel of the cell is among them) and the owners of its joinable pixels.
        from scipy import ndimage

        touch = (ndimage.maximum_filter(inner, (1, 5, 5), mode="constant") & other) | joinable
        tk, tr, tc = np.nonzero(touch)
        pairs = np.unique(tk.astype(np.int64) * n + lw[tk, tr, tc])
        nbr_site, nbr = pairs // n, pairs % n
        counts = np.bincount(nbr_site, minlength=nb)
        row_start = np.cumsum(counts) - counts
        kk = max(int(counts.max()) if len(pairs) else 1, 1)
        table = np.full((nb, kk), -1, np.int64)
        table[nbr_site, np.arange(len(pairs)) - row_start[nbr_site]] = nbr
        tsafe = np.maximum(table, 0)

        # Pixels of the cell: exact nearest other site (key and table slot).  Only those
        # with |p - u| < |p - s| + sqrt 2 can leave.
        ki, ri, ci = np.nonzero(inner)
        pyi, pxi = yw[ki, ri], xw[ki, ci]
        # Table rows hold labels in increasing order, so argmin's first minimum is also
        # the tie rule's lowest index; int32 squared distances suffice inside a window.
        cand = tsafe[ki]
        cx = xy32[cand, 0] - pxi.astype(np.int32)[:, None]
        cy = xy32[cand, 1] - pyi.astype(np.int32)[:, None]
        d2i = cx * cx + cy * cy
        d2i[table[ki] < 0] = np.iinfo(np.int32).max
        slot_i = np.argmin(d2i, axis=1)
        rows_i = np.arange(len(ki))
        key_i = tie_key(d2i[rows_i, slot_i], cand[rows_i, slot_i])
        key_i[table[ki, slot_i] < 0] = big
        del cand, cx, cy, d2i
        d_other = np.sqrt((key_i >> KEY_SHIFT).astype(np.float64))
        d_own = np.sqrt(((pxi - sx[ki]) ** 2 + (pyi - sy[ki]) ** 2).astype(np.float64))
        leave = (key_i != big) & (d_other < d_own + 1.4143)
        kj, rj, cj = np.nonzero(joinable)
        lab_j = lw[kj, rj, cj].astype(np.int64)
        slot_j = np.searchsorted(pairs, kj * n + lab_j) - row_start[kj]
        # All candidate pixels: site slot k, position, nearest-other key, its table slot.
        k = np.r_[ki[leave], kj]
        py = np.r_[pyi[leave], yw[kj, rj]]
        px = np.r_[pxi[leave], xw[kj, cj]]
        slot = np.r_[slot_i[leave], slot_j]
        is_in = np.r_[np.ones(int(leave.sum()), bool), np.zeros(len(kj), bool)]
        key_o = np.r_[
            key_i[leave],
            tie_key((xy[lab_j, 0] - xw[kj, cj]) ** 2 + (xy[lab_j, 1] - yw[kj, rj]) ** 2, lab_j),
        ]

        # The 8 moves of each site; which candidate pixels change owner under each.
        tx = sx[:, None] + MOVES32[None, :, 0]
        ty = sy[:, None] + MOVES32[None, :, 1]
        valid = (tx >= 0) & (tx < w) & (ty >= 0) & (ty < h)
        valid &= self.occ[np.clip(ty, 0, h - 1), np.clip(tx, 0, w - 1)] < 0
        d2 = (px[None, :] - tx[k].T) ** 2 + (py[None, :] - ty[k].T) ** 2  # (8, ncand)
        # "Nearer, or as near with a lower index" without 64-bit keys.
        d2o = (key_o >> KEY_SHIFT).astype(np.int32)
        lower = sites[k] < (key_o & ((1 << KEY_SHIFT) - 1))
        joins = (d2 < d2o[None, :]) | ((d2 == d2o[None, :]) & lower[None, :])
        jj, pi = np.nonzero(joins != is_in[None, :])
        sign = np.where(is_in[pi], -1.0, 1.0)
        pix = py[pi] * w + px[pi]
        pwt = ref.w[pix] * sign
        pwc = ref.wc[:, pix].T * sign[:, None]
        pq = ref.q[pix] * sign
        chan = ref.channels
        W, S, Q = st.stats.W, st.stats.S, st.stats.Q

        def sums(index, size):
            return (
                np.bincount(index, pwt, size),
                np.stack([np.bincount(index, pwc[:, ch], size) for ch in range(chan)], axis=1),
                np.bincount(index, pq, size),
            )

        # The moving cell, per (site, move).
        m8 = nb * 8
        g = k[pi] * 8 + jj
        dWs, dSs, dQs = sums(g, m8)
        sg = np.repeat(sites, 8)
        Wn, Sn, Qn = W[sg] + dWs, S[sg] + dSs, Q[sg] + dQs
        cs = None
        if st.rule == "paper":
            cs = ref.color[np.clip(ty, 0, h - 1) * w + np.clip(tx, 0, w - 1)].reshape(m8, chan)
            cs = cs.astype(np.float64)
        es_new = cell_energy(Wn, Sn, Qn, cs)
        # The other cells, per (site, move, table slot): they get what s gives up.
        go = g * kk + slot[pi]
        touched = np.bincount(go, minlength=m8 * kk) > 0
        dWo, dSo, dQo = sums(go, m8 * kk)
        cell_o = np.repeat(table, 8, axis=0).reshape(-1)
        co_safe = np.maximum(cell_o, 0)
        Wo, So, Qo = W[co_safe] - dWo, S[co_safe] - dSo, Q[co_safe] - dQo
        eo_new = st.energies(Wo, So, Qo, st.colors[co_safe])
        eo_change = np.where(touched, eo_new - st.cell_e[co_safe], 0.0)
        dE = es_new - st.cell_e[sg] + eo_change.reshape(m8, kk).sum(axis=1)
        dE = dE.reshape(nb, 8)
        dE[~valid] = np.inf
        best_j, gain = best_moves(dE, self.tie)
        # What each site's evaluation read (cells), and what its move would change.
        ck, cr, cc = np.nonzero(claimable & ~touch)
        chosen = jj == best_j[k[pi]]
        cp = pi[chosen]
        return _Evaluation(
            pos=pos,
            gain=gain,
            at_edge=at_edge,
            window=np.c_[y0, y0 + hb, x0, x0 + wb],
            read_site=np.r_[np.arange(nb), nbr_site, ck],
            read_cell=np.r_[sites, nbr, lw[ck, cr, cc]],
            mod_site=np.r_[np.arange(nb), k[cp]],
            mod_cell=np.r_[sites, table[k[cp], slot[cp]]],
            chg_site=k[cp],
            chg_pix=(py[cp] * w + px[cp]).astype(np.int64),
            moves=_Moves(sites, best_j, gain, tx, ty, k, pi, jj, sign, px, py, slot, table, kk),
            mover_sums=(Wn, Sn, Qn, es_new),
            other_sums=(Wo, So, Qo, eo_new, touched),
            cs=cs,
        )

    def _apply(self, ev: _Evaluation, apply: np.ndarray) -> np.ndarray:
        """Commit the chosen moves of the sites ``apply`` of ``ev``: labels, sums, energies,
        positions, colours, boxes.  Returns the cells that changed."""
        mv, cs = ev.moves, ev.cs
        st, ref = self.s, self.s.ref
        W, S, Q = st.stats.W, st.stats.S, st.stats.Q
        xy = st.xy
        k = mv.k
        chosen = apply[k[mv.pi]] & (mv.jj == mv.best_j[k[mv.pi]])
        cp = mv.pi[chosen]
        newlab = np.where(mv.sign[chosen] > 0, mv.sites[k[cp]], mv.table[k[cp], mv.slot[cp]])
        st.labels.reshape(-1)[mv.py[cp] * self.w + mv.px[cp]] = newlab
        ga = np.nonzero(apply)[0] * 8 + mv.best_j[apply]
        moved = mv.sites[apply]
        Wn, Sn, Qn, es_new = ev.mover_sums
        W[moved], S[moved], Q[moved] = Wn[ga], Sn[ga], Qn[ga]
        st.cell_e[moved] = es_new[ga]
        Wo, So, Qo, eo_new, touched = ev.other_sums
        go = (ga[:, None] * mv.kk + np.arange(mv.kk)[None, :]).reshape(-1)
        go = go[touched[go]]
        co = np.repeat(mv.table, 8, axis=0).reshape(-1)[go]
        W[co], S[co], Q[co] = Wo[go], So[go], Qo[go]
        st.cell_e[co] = eo_new[go]
        self.energy += float(mv.gain[apply].sum())
        old = xy[moved].copy()
        xy[moved, 0] = mv.tx[apply, mv.best_j[apply]]
        xy[moved, 1] = mv.ty[apply, mv.best_j[apply]]
        self.occ[old[:, 1], old[:, 0]] = -1
        self.occ[xy[moved, 1], xy[moved, 0]] = moved.astype(np.int32)
        if cs is not None:
            st.colors[moved] = cs[ga]
        else:
            changed = np.r_[moved, co]
            st.colors[changed] = mean_colors(
                W[changed], S[changed], fallback=ref.site_colors(xy[changed])
            )
        self.moves += len(moved)
        return np.r_[moved, co]


def local_step(
    state: State,
    sweeps: int,
    tolerance: float,
    seed: int,
    report: Reporter,
    steadiness: float = 0.0,
    active: np.ndarray | None = None,
) -> tuple[State, dict]:
    """Move sites one at a time with the exact change of E_color (section 4.3).

    Returns the state and a record: sweeps run, moves made, site evaluations, and the
    energy the step predicted (which equals E_color recomputed from scratch).  Compiled
    (:mod:`vitrail._kernels`) where numba is installed, else in numpy, by groups.  With
    ``steadiness`` > 0 a site moves only for a gain of more than that times the mean cell
    energy at the start of the sweep (:func:`move_floor`).  ``active`` (N,) bool limits
    the first sweep to those sites (default all); later sweeps take the sites whose cells
    changed.
    """
    if _kernels.AVAILABLE:
        return _local_compiled(state, sweeps, tolerance, seed, report, steadiness, active)
    return _local_numpy(state, sweeps, tolerance, seed, report, steadiness, active)


def _cell_boxes(labels: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N, 4) int64 y0, y1, x0, x1 of each cell's bounding box (the site's pixel if empty)."""
    n = len(xy)
    out = np.zeros((n, 4), np.int64)
    if _kernels.AVAILABLE:  # one pass over the labels, without find_objects' copy
        _kernels.cell_boxes(labels, np.asarray(xy, np.int64), out)
        return out
    from scipy import ndimage

    for i, sl in enumerate(ndimage.find_objects(labels + 1, max_label=n)):
        if sl is None:  # cannot happen for unique sites; keep the site pixel
            x, y = xy[i]
            out[i] = (y, y + 1, x, x + 1)
        else:
            out[i] = (sl[0].start, sl[0].stop, sl[1].start, sl[1].stop)
    return out


def _local_compiled(
    state: State,
    sweeps: int,
    tolerance: float,
    seed: int,
    report: Reporter,
    steadiness: float = 0.0,
    active: np.ndarray | None = None,
) -> tuple[State, dict]:
    """The local step with the compiled loops of :mod:`vitrail._kernels`.

    Each sweep takes the sites whose cells changed in the last one (all, at first) and
    moves each before the next is evaluated, in the order of the groups of
    :class:`Grouping` (seeded): the canonical order, which the numpy code and the GL
    backend follow too.  A group's sites are evaluated at once on all threads
    (:func:`vitrail._kernels.evaluate_sites`), then applied in order
    (:func:`vitrail._kernels.walk_group`), a site whose evaluation an earlier move made
    stale being evaluated again: the result is that of :func:`vitrail._kernels.local_sweep`
    whatever the number of threads.
    """
    h, w = state.labels.shape
    xy = state.xy
    n = len(xy)
    labels = state.labels.reshape(-1)  # a view: the sweep relabels in place
    occ = np.full(h * w, -1, np.int32)
    occ[xy[:, 1] * w + xy[:, 0]] = np.arange(n, dtype=np.int32)
    box = _cell_boxes(state.labels, xy)
    grid = _kernels.Grid(xy, (h, w), np.sqrt(h * w / max(n, 1)))
    ref, st = state.ref, state.stats
    energy = state.energy
    tie = tie_tolerance(ref, n)
    active = np.ones(n, bool) if active is None else active.copy()
    rng = np.random.default_rng(seed)
    grouping = Grouping(state.labels, n)
    changed = np.zeros(n, np.int64)  # the group (stamp) that last changed a cell ...
    moved = np.zeros(n, np.int64)  # ... or moved a site, or relabelled a pixel
    before = xy.copy()  # where a site moved by the stamp's group was
    dirty, dirty_blocks = _kernels.dirty_maps(h, w)
    stamp = 0
    paper = state.rule == "paper"
    shared = (
        labels, w, xy, occ, box, grid.head, grid.nxt, grid.size, grid.gw, grid.gh,
        ref.color, ref.w, ref.wc, ref.q, st.W, st.S, st.Q, state.colors, state.cell_e,
        paper,
    )  # fmt: skip
    moves = evaluations = again = regrown = spared = done = 0
    results = _GroupResults(0)
    for sweep in range(sweeps):
        report("local step", sweep / max(sweeps, 1))
        start = energy
        floor = move_floor(start, n, steadiness)
        touched = np.zeros(n, bool)
        for sites in grouping.batches(active, rng):
            # A stamp used again marks as changed what an earlier group changed: a
            # needless re-evaluation at worst, never a missed one.
            stamp = stamp % _kernels.STAMPS + 1
            results = results.room(len(sites))
            out = results.first(len(sites))

            visit = np.argsort(xy[sites, 1] * w + xy[sites, 0])  # by rows: fewer cache misses

            def task(a, b, sites=sites, visit=visit, out=out):
                _kernels.evaluate_sites(
                    sites, visit, a, b, *shared, tie, *out.arrays(), out.regrown
                )

            _kernels.in_parallel(task, len(sites))
            energy, m, e, g, k = _kernels.walk_group(
                sites, *out.arrays(), stamp, changed, moved, before, dirty, dirty_blocks,
                *shared,
                energy, tie, touched, floor,
            )  # fmt: skip
            moves, evaluations, again = moves + m, evaluations + len(sites), again + e
            spared += k
            regrown += g + int(out.regrown.sum())
        done = sweep + 1
        active = touched
        if not active.any() or start <= 0 or (start - energy) / start < tolerance:
            break
    report("local step", 1.0)
    return state, {
        "sweeps": done,
        "moves": moves,
        "evaluations": evaluations,
        "retried_stale": again,
        "retried_grown": regrown,
        "kept_moved": spared,
        "predicted_energy": energy,
    }


class _GroupResults:
    """What :func:`vitrail._kernels.evaluate_sites` leaves per site of a group.

    One set serves every group of a local step (:meth:`room`, :meth:`first`): fresh
    arrays for each group, some 8 KB a site, cost more in page faults than the kernels
    spend writing them (about 0.3-1 s of a 12 Mpx optimisation)."""

    def __init__(self, nb: int) -> None:
        keep, reads = _kernels._KEEP_CHANGES, _kernels._KEEP_READS
        self.best = np.empty(nb, np.int64)
        self.gain = np.empty(nb)
        self.n_chg = np.empty(nb, np.int64)
        self.chg_pix = np.empty((nb, keep), np.int64)
        self.chg_other = np.empty((nb, keep), np.int64)
        self.n_pos = np.empty(nb, np.int64)
        self.pos = np.empty((nb, reads), np.int64)
        self.n_sums = np.empty(nb, np.int64)
        self.sums = np.empty((nb, reads), np.int64)
        self.window = np.empty((nb, 4), np.int64)
        self.n_keep = np.empty(nb, np.int64)
        self.keep_acc = np.empty((nb, 5))
        self.keep_partner = np.empty((nb, _kernels._KEEP_PARTNERS), np.int64)
        self.keep_part = np.empty((nb, _kernels._KEEP_PARTNERS, 5))
        self.regrown = np.zeros(nb, np.int64)

    def room(self, nb: int) -> _GroupResults:
        """These results if they hold ``nb`` sites, else new ones that do (with room to
        spare, so that a few larger groups do not each allocate)."""
        if nb <= len(self.best):
            return self
        return _GroupResults(max(nb, 2 * len(self.best)))

    def first(self, nb: int) -> _GroupResults:
        """The first ``nb`` sites' rows (views; ``regrown`` zeroed)."""
        out = object.__new__(_GroupResults)
        for name, array in vars(self).items():
            setattr(out, name, array[:nb])
        out.regrown[:] = 0
        return out

    def arrays(self) -> tuple:
        """Everything but ``regrown``, in the kernels' order."""
        return (
            self.best, self.gain, self.n_chg, self.chg_pix, self.chg_other, self.n_pos,
            self.pos, self.n_sums, self.sums, self.window, self.n_keep, self.keep_acc,
            self.keep_partner, self.keep_part,
        )  # fmt: skip


def _local_numpy(
    state: State,
    sweeps: int,
    tolerance: float,
    seed: int,
    report: Reporter,
    steadiness: float = 0.0,
    active: np.ndarray | None = None,
) -> tuple[State, dict]:
    """The local step in numpy: independent groups of sites evaluated together."""
    step = _LocalStep(state)
    active = np.ones(step.n, bool) if active is None else active.copy()
    rng = np.random.default_rng(seed)
    grouping = Grouping(state.labels, step.n)
    done = 0
    for sweep in range(sweeps):
        report("local step", sweep / max(sweeps, 1))
        start = step.energy
        step.floor = move_floor(start, step.n, steadiness)
        boxes = step.boxes()
        next_active = np.zeros(step.n, bool)
        for sites in grouping.batches(active, rng):
            step.run_group(sites, boxes, next_active)
        done = sweep + 1
        active = next_active
        if not active.any() or start <= 0 or (start - step.energy) / start < tolerance:
            break
    report("local step", 1.0)
    return state, {
        "sweeps": done,
        "moves": step.moves,
        "evaluations": step.evaluations,
        "retried_stale": step.conflicts,
        "retried_grown": step.grown,
        "predicted_energy": step.energy,
    }


# --- whole runs --------------------------------------------------------------------------


def _finish(state: State, ids: np.ndarray, params, history: dict, alpha) -> Pattern:
    """Recompute everything from scratch and package the result."""
    state.refresh()
    colors = state.colors.astype(np.float32)
    cell_alpha = None
    if alpha is not None:
        count = np.bincount(state.labels.reshape(-1), minlength=len(state.xy))
        cell_alpha = (state.stats.W / np.maximum(count, 1)).astype(np.float32)
    return Pattern(
        tuple(state.labels.shape),
        ids,
        state.xy.copy(),
        colors,
        cell_alpha,
        params,
        state.energy,
        history,
    )


def initial_sites(color, params, density=None) -> np.ndarray:
    """The initial sites (4.1): the jittered lattice, denser where the user's ``density``
    map is bright and, with ``params.detail`` > 0, where the picture has detail."""
    detail = None
    if params.detail > 0:
        cells = params.cells or cells_for_interval(params.cell_size, color.shape[:2])
        detail = detail_density(color, cells)
    return hex_lattice_sites(
        color.shape[:2],
        interval=params.cell_size,
        cells=params.cells,
        jitter=params.jitter,
        seed=params.seed,
        density=density,
        density_strength=params.density_strength,
        detail=detail,
        detail_strength=params.detail,
    )


def generate(color, alpha, params, backend, report: Reporter, *, density=None) -> Pattern:
    """Initial lattice (4.1), global step (4.2), local step (4.3), then relocation rounds
    (beyond the paper, :mod:`vitrail._relocate`)."""
    report("initial sites", 0.0)
    if params.relocation > 0 and _coarse_fits(color.shape[:2], params):
        return _coarse_to_fine(color, alpha, params, backend, report, density)
    xy = initial_sites(color, params, density)
    return generate_from(color, alpha, xy, params, backend, report, relocation=params.relocation)


#: With relocation, a picture is optimised halved first (:func:`_coarse_to_fine`) when it
#: is at least this many pixels on each side ...
COARSE_FROM = 64
#: ... and its cells have at least this many pixels each on the halved picture.
COARSE_CELL_PIXELS = 16


def _coarse_fits(shape: tuple[int, int], params) -> bool:
    """Whether the halved picture still holds the cells well (see the constants above);
    small cells are relocated at full size."""
    h, w = shape
    cells = params.cells or cells_for_interval(params.cell_size, shape)
    return min(h, w) >= COARSE_FROM and cells * COARSE_CELL_PIXELS <= (h // 2) * (w // 2)


def _halve(a: np.ndarray | None) -> np.ndarray | None:
    """2x2 box mean (a last odd row or column is dropped)."""
    if a is None:
        return None
    h, w = a.shape[0] // 2, a.shape[1] // 2
    if _kernels.AVAILABLE:  # one parallel pass, the same float32 means
        full = np.ascontiguousarray(a, np.float32)
        out = np.empty((h, w, *full.shape[2:]), np.float32)
        _kernels.halve(full.reshape(*full.shape[:2], -1), out.reshape(h, w, -1))
        return out
    b = np.asarray(a[: 2 * h, : 2 * w], np.float32)
    halved = b.reshape(h, 2, w, 2, *b.shape[2:]).mean(axis=(1, 3), dtype=np.float64)
    return halved.astype(np.float32)


def _coarse_to_fine(color, alpha, params, backend, report: Reporter, density) -> Pattern:
    """The whole optimisation, relocation included, on the picture halved (2x2 box mean,
    the same number of cells), then the sites doubled and one exact local step on the
    full picture: relocation's quality at a quarter of its cost."""
    small_params = params.replace(cell_size=params.cell_size / 2.0)
    small = _halve(color)
    if density is not None:
        density = _halve(density_map(density, color.shape[:2]))
    xy = initial_sites(small, small_params, density)
    # The halved run's sites and figures only: no pattern of its own (_finish's sums).
    coarse, coarse_history = _steps(
        small, _halve(alpha), xy, small_params, backend, report, relocation=params.relocation
    )
    coarse_xy = coarse.xy
    del coarse  # its reference and labels go before the full-size ones come
    h, w = color.shape[:2]
    xy = np.stack(
        [np.minimum(coarse_xy[:, 0] * 2 + 1, w - 1), np.minimum(coarse_xy[:, 1] * 2 + 1, h - 1)],
        axis=1,
    )
    ref = Reference.from_image(color, alpha)
    state = State(ref, xy, backend.labels(xy, ref.shape), params.color_rule)
    # The steps' figures are those of the full picture, from the doubled sites on (the
    # global step ran on the halved one only); the halved run's own are under "coarse".
    history = {
        "cells": len(xy),
        "coarse": coarse_history,
        "initial": state.energy,
        "global": state.energy,
        "global_iterations": 0,
        "time_initial": coarse_history["time_initial"],
        "time_global": coarse_history["time_global"],
        "time_relocation": coarse_history.get("time_relocation", 0.0),
        "relocation": coarse_history.get("relocation", []),
    }

    def full_size(stage, fraction):  # its own stage, so a progress bar never runs back
        report("full-size local step", fraction)

    state = _local(state, params, backend, Reporter(full_size), history)
    return _finish(state, np.arange(len(xy), dtype=np.int64), params, history, alpha)


def generate_from(
    color,
    alpha,
    xy: np.ndarray,
    params,
    backend,
    report: Reporter,
    *,
    ids=None,
    steadiness=0.0,
    relocation: int = 0,
) -> Pattern:
    """Global step (4.2) and local step (4.3) from the initial sites ``xy`` (N, 2), then
    ``relocation`` rounds.

    Site i gets ID ``ids[i]`` (default i, the lattice order).  Animation key frames
    (section 6) all start from the same ``xy``, so a site keeps its ID in every frame, and
    are steadied (``steadiness``, see :func:`local_step`) so that they agree more; they
    are not relocated (a site that jumps across the picture would flicker).
    """
    state, history = _steps(color, alpha, xy, params, backend, report, steadiness, relocation)
    if ids is None:
        ids = np.arange(len(state.xy), dtype=np.int64)
    return _finish(state, np.array(ids, np.int64), params, history, alpha)


def _steps(
    color, alpha, xy, params, backend, report: Reporter, steadiness=0.0, relocation: int = 0
) -> tuple[State, dict]:
    """:func:`generate_from`'s steps: the state they end in, and their record."""
    ref = Reference.from_image(color, alpha)
    shape = ref.shape
    rule = params.color_rule
    t0 = time.perf_counter()
    xy = np.array(xy, np.int64).reshape(-1, 2)  # a copy: the steps move sites in place
    # The global step relabels with the exact tie rule when it ends, so the start can
    # skip it (a tie only moves a pixel between equidistant sites).
    state = State(ref, xy, backend.labels(xy, shape, exact_ties=False), rule)
    history = {"initial": state.energy, "cells": len(xy), "time_initial": time.perf_counter() - t0}
    t0 = time.perf_counter()
    state, iters = global_step(
        state, backend, params.global_iterations, params.global_tolerance, report, steadiness
    )
    history.update(global_iterations=iters, time_global=time.perf_counter() - t0)
    history["global"] = state.energy
    # With relocation rounds to come (each with a local step of its own), the local steps
    # may stop sooner: what one would still gain, the next round gains anyway.
    first = params
    if relocation > 0:
        first = params.replace(
            local_tolerance=params.local_tolerance * _relocate.FIRST_LOCAL_TOLERANCE
        )
    state = _local(state, first, backend, report, history, steadiness)
    if relocation > 0:
        state = _relocation(state, params, backend, report, history, relocation)
    return state, history


def _local(
    state: State, params, backend, report: Reporter, history: dict, steadiness: float = 0.0
) -> State:
    """The local step (on the backend's own, if it has one), recorded in ``history``."""
    t0 = time.perf_counter()
    state, record = getattr(backend, "local_step", local_step)(
        state, params.local_sweeps, params.local_tolerance, params.seed, report, steadiness
    )
    history.update(
        local=state.energy,
        time_local=time.perf_counter() - t0,
        local_sweeps=record["sweeps"],
        local_moves=record["moves"],
        local_evaluations=record["evaluations"],
        predicted=record["predicted_energy"],
    )
    return state


def _relocation(state: State, params, backend, report: Reporter, history: dict, rounds: int):
    """Relocation rounds (:mod:`vitrail._relocate`), each followed by the exact local step
    on the cells it changed, each kept only if E_color fell.  Recorded in ``history``."""
    t0 = time.perf_counter()
    rng = np.random.default_rng([params.seed, 7])
    record = []
    for r in range(rounds):

        def inner(stage, fraction, r=r):
            report("relocation", (r + 0.5 + 0.5 * fraction) / rounds)

        report("relocation", r / rounds)
        before = (state.xy.copy(), state.labels.copy(), state.energy)
        plan = _relocate.relocation_round(state, backend, rng)
        if not len(plan.sites):
            break
        moved = state.energy
        active = plan.zones.copy()
        active[plan.sites] = True
        state, _ = local_step(
            state,
            params.local_sweeps,
            params.local_tolerance * _relocate.FIRST_LOCAL_TOLERANCE,
            params.seed + 1 + r,
            Reporter(inner),
            active=active,
        )
        record.append(
            {
                "pairs": len(plan.sites),
                "predicted": before[2] + plan.predicted,
                "recomputed": moved,
                "after_local": state.energy,
            }
        )
        if not state.energy < before[2]:  # the round did not pay: undo it, and stop
            state.xy[:] = before[0]
            state.labels = before[1]
            state.refresh()
            record[-1]["kept"] = False
            break
        record[-1]["kept"] = True
    report("relocation", 1.0)
    history.update(relocation=record, time_relocation=time.perf_counter() - t0)
    history["local"] = state.energy
    return state


def refine(color, alpha, pattern: Pattern, params, backend, report: Reporter) -> Pattern:
    """The local step from an edited pattern's sites (section 4.4); IDs are kept."""
    ref = Reference.from_image(color, alpha)
    xy = pattern.xy.copy()
    state = State(ref, xy, backend.labels(xy, ref.shape), params.color_rule)
    history = {"initial": state.energy, "cells": len(xy)}
    state = _local(state, params, backend, report, history)
    return _finish(state, pattern.ids.copy(), params, history, alpha)
