"""Error-driven relocation at a fixed count (beyond the paper).

After the paper's global and local steps (sections 4.2-4.3) the sites sit in a local
minimum of E_color: no one-pixel move helps, yet some cells are nearly free to lose (their
neighbours would cover their pixels almost as well) while others hold far too much error.
A relocation round moves sites from the first kind to the second, in the spirit of the
incremental/decremental point replacement used for image meshes (Adams, Signal Processing
93, 2013), keeping the number of cells:

1. the exact cost of deleting each site: its pixels go to their nearest remaining site
   (a Delaunay neighbour; the tie rule of the labels decides equal distances);
2. for the cells with the most error, a few candidate positions (the pixel of largest
   error, the error-weighted centroid, seeded samples weighted by error squared) and the
   exact change of inserting a site there (it takes every pixel nearer to it);
3. cheapest deletions are paired with best insertions, greedily, where the cells they
   change are disjoint and no pixel of a deleted cell would go to an inserted site instead
   of its neighbour, so each pair's change adds up exactly; a pair is taken only if it
   lowers E_color.  The deleted site *moves* to the inserted position (its index and ID
   stay, so ties are decided with that index);
4. the batch is applied, the labels recomputed, and the exact local step (4.3) runs on the
   changed cells only; the round is kept only if E_color fell.

The predicted E_color of step 3 equals the one recomputed from the new labels (tested).
Everything is numpy over the state's labels, so the compiled and numpy paths, and the GL
backend (whose labels are the CPU's), relocate alike; the local step after it is the CPU's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _kernels
from ._voronoi import site_neighbours, tie_key

__all__ = ["relocation_round", "Plan"]

_NO_KEY = np.iinfo(np.int64).max
#: Candidate positions are looked for in this fraction of the cells, those of most error.
CANDIDATE_CELLS = 1 / 3
#: Seeded error-squared samples per candidate cell (besides the maximum and the centroid).
SAMPLES = 1
#: Deletions tried for each insertion before it is given up.
TRIES = 24
_CHUNK = 1 << 18
#: With relocation, the local steps stop at this times ``local_tolerance``.
FIRST_LOCAL_TOLERANCE = 2.5


def _neighbour_table(xy: np.ndarray) -> np.ndarray:
    """(N, K) Delaunay neighbours of each site, padded with -1."""
    indptr, indices = site_neighbours(xy)
    n = len(xy)
    deg = np.diff(indptr)
    table = np.full((n, max(int(deg.max(initial=1)), 1)), -1, np.int64)
    rows = np.repeat(np.arange(n), deg)
    cols = np.arange(len(indices)) - np.repeat(indptr[:-1], deg)
    table[rows, cols] = indices
    table[table == np.arange(n)[:, None]] = -1  # never one's own neighbour
    return table


def _second(labels: np.ndarray, xy: np.ndarray, table: np.ndarray, width: int):
    """For every pixel: the slot (in its site's row of ``table``) of its nearest other site,
    and that site's squared distance (compiled: :func:`vitrail._kernels.deletion_slots`)."""
    n_pixels = len(labels)
    slot = np.empty(n_pixels, np.int64)
    d2 = np.empty(n_pixels, np.int64)
    for start in range(0, n_pixels, _CHUNK):
        idx = np.arange(start, min(n_pixels, start + _CHUNK))
        own = labels[idx]
        cand = table[own]
        valid = cand >= 0
        c = np.where(valid, cand, 0)
        dx = (idx % width)[:, None] - xy[c, 0]
        dy = (idx // width)[:, None] - xy[c, 1]
        dist = dx * dx + dy * dy
        key = np.where(valid, tie_key(dist, c), _NO_KEY)
        best = key.argmin(axis=1)
        slot[idx] = best
        d2[idx] = dist[np.arange(len(idx)), best]
    return slot, d2


@dataclass
class Deletions:
    """What deleting each site alone would do: the change of E_color, and which cells
    get its pixels (``receives[i, k]``: slot k of ``table[i]`` gets some)."""

    cost: np.ndarray  # (N,)
    table: np.ndarray  # (N, K)
    receives: np.ndarray  # (N, K) bool
    slot: np.ndarray  # (P,) slot of each pixel's nearest other site
    d2: np.ndarray  # (P,) its squared distance


def deletion_costs(state, table: np.ndarray, boxes: np.ndarray | None = None) -> Deletions:
    """The cost of deleting each site alone (``boxes``: the cells' bounding boxes, as
    :func:`vitrail._optimize._cell_boxes` gives them, if known)."""
    ref, st = state.ref, state.stats
    n, k = table.shape
    width = ref.shape[1]
    if _kernels.AVAILABLE:  # cell by cell, in parallel: the same slots, the same sums
        if boxes is None:
            from ._optimize import _cell_boxes

            boxes = _cell_boxes(state.labels, state.xy)
        # The smallest integers that hold them: these passes are memory-bound.
        h, w = ref.shape
        slot = np.empty(state.labels.size, np.int8 if k < 128 else np.int64)
        d2 = np.empty(state.labels.size, np.int32 if h * h + w * w < 2**31 else np.int64)
        count = np.zeros((n, k), np.int64)
        dW, dQ, dS = np.zeros((n, k)), np.zeros((n, k)), np.zeros((n, k, ref.channels))
        _kernels.deletion_slots(state.labels, state.xy, table, boxes, slot, d2)
        parts = max(1, min(_kernels.threads(), 8))  # each scans every pixel
        _kernels.deletion_sums(
            state.labels.reshape(-1), slot, ref.w, ref.wc, ref.q, parts, count, dW, dS, dQ
        )
    else:
        labels = state.labels.reshape(-1).astype(np.int64)
        slot, d2 = _second(labels, state.xy, table, width)
        code = labels * k + slot
        count = np.bincount(code, minlength=n * k).reshape(n, k)
        dW = np.bincount(code, weights=ref.w, minlength=n * k).reshape(n, k)
        dQ = np.bincount(code, weights=ref.q, minlength=n * k).reshape(n, k)
        dS = np.stack(
            [np.bincount(code, weights=ref.wc[c], minlength=n * k) for c in range(ref.channels)],
            axis=1,
        ).reshape(n, k, ref.channels)
    receives = count > 0
    # The cells that would receive pixels, each valued alone (element by element, as on
    # the whole (N, K) table), then their changes added along the rows of the table.
    rows, cols = np.nonzero(receives)
    j = table[rows, cols]
    new = state.energies(
        st.W[j] + dW[rows, cols], st.S[j] + dS[rows, cols], st.Q[j] + dQ[rows, cols],
        state.colors[j],
    )  # fmt: skip
    change = np.zeros((n, k))
    change[rows, cols] = new - state.cell_e[j]
    return Deletions(change.sum(axis=1) - state.cell_e, table, receives, slot, d2)


def _candidates(state, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Candidate positions (M, 2) int64 and the cell each lies in, for the cells of most
    error: each cell's largest-error pixel, its error-weighted centroid and ``SAMPLES``
    seeded samples weighted by error squared (the pixel of least ``exponential / err^2``,
    a weighted draw)."""
    ref = state.ref
    h, w = ref.shape
    n = len(state.xy)
    labels = state.labels
    many = max(1, int(math.ceil(n * CANDIDATE_CELLS)))
    chosen = np.zeros(n, bool)
    chosen[np.argsort(-state.cell_e, kind="stable")[:many]] = True
    best = np.zeros((n, 1 + SAMPLES))
    best_at = np.full((n, 1 + SAMPLES), -1, np.int64)
    centre = np.zeros((n, 3))
    if _kernels.AVAILABLE:  # one pass over the chosen cells' pixels, the same numbers
        draws = rng.exponential(size=(SAMPLES, h, w))
        _kernels.race_candidates(
            labels, ref.color, ref.w, state.colors, draws, chosen, best, best_at, centre
        )
    else:
        diff = ref.color.astype(np.float64) - state.colors[labels.reshape(-1)]
        err = (ref.w * (diff * diff).sum(axis=1)).reshape(h, w)
        with np.errstate(divide="ignore"):
            race = rng.exponential(size=(SAMPLES, h, w)) / (err * err)[None]
        _cell_candidates_numpy(labels, err, race, chosen, best_at, centre)
    cells = np.nonzero(chosen)[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = np.floor(centre[cells, 0] / centre[cells, 2])
        cy = np.floor(centre[cells, 1] / centre[cells, 2])
    ok = np.isfinite(cx) & np.isfinite(cy)
    centroid = np.where(ok, np.nan_to_num(cy) * w + np.nan_to_num(cx), -1).astype(np.int64)
    flat = np.concatenate([best_at[cells, 0], centroid, best_at[cells, 1:].T.reshape(-1)])
    owner = np.tile(cells, 2 + SAMPLES)
    valid = flat >= 0
    flat, owner = flat[valid], owner[valid]
    # A candidate must lie in its cell (a centroid may not) and not on a site.
    occupied = np.zeros(h * w, bool)
    occupied[state.xy[:, 1] * w + state.xy[:, 0]] = True
    ok = (labels.reshape(-1)[flat] == owner) & ~occupied[flat]
    flat, owner = flat[ok], owner[ok]
    _, first = np.unique(flat, return_index=True)
    first = np.sort(first)
    return np.stack([flat[first] % w, flat[first] // w], axis=1), owner[first]


def _cell_candidates_numpy(labels, err, race, chosen, best_at, centre) -> None:
    """The candidates of :func:`vitrail._kernels.race_candidates` in numpy (the first
    pixel wins ties)."""
    lab = labels.reshape(-1)
    pix = np.nonzero(chosen[lab])[0]
    cell = lab[pix]
    h, w = err.shape
    e = err.reshape(-1)[pix]
    for column, values, sign in [(0, e, -1.0)] + [
        (1 + r, race[r].reshape(-1)[pix], 1.0) for r in range(race.shape[0])
    ]:
        order = np.lexsort((pix, sign * values, cell))  # per cell: best value, first pixel
        first = order[np.r_[True, cell[order][1:] != cell[order][:-1]]]
        best_at[cell[first], column] = pix[first]
    x, y = (pix % w).astype(np.float64), (pix // w).astype(np.float64)
    n = len(centre)
    centre[:, 0] = np.bincount(cell, weights=e * x, minlength=n)
    centre[:, 1] = np.bincount(cell, weights=e * y, minlength=n)
    centre[:, 2] = np.bincount(cell, weights=e, minlength=n)


@dataclass
class Insertions:
    """The change of E_color of inserting a site at each candidate, and the cells it takes
    pixels from (``loser_idx[loser_ptr[m] : loser_ptr[m + 1]]``, ascending)."""

    gain: np.ndarray  # (M,)
    loser_ptr: np.ndarray  # (M + 1,) int64
    loser_idx: np.ndarray  # int64

    def losers(self, m: int) -> np.ndarray:
        return self.loser_idx[self.loser_ptr[m] : self.loser_ptr[m + 1]]


def _offsets(radius2: int) -> tuple[np.ndarray, np.ndarray]:
    r = int(math.isqrt(radius2))
    oy, ox = np.mgrid[-r : r + 1, -r : r + 1]
    keep = ox * ox + oy * oy <= radius2
    return ox[keep].astype(np.int64), oy[keep].astype(np.int64)


def _insertion_sums_numpy(state, points, index, ox, oy):
    """Per candidate: the sums of the pixels it takes; per (candidate, cell it takes them
    from), sorted so: what that cell loses."""
    ref = state.ref
    h, w = ref.shape
    n = len(state.xy)
    labels = state.labels.reshape(-1)
    d2new = ox * ox + oy * oy
    qx = points[:, 0][:, None] + ox[None, :]
    qy = points[:, 1][:, None] + oy[None, :]
    inside = (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h)
    flat = np.where(inside, qy * w + qx, 0)
    own = labels[flat].astype(np.int64)
    dx, dy = qx - state.xy[own, 0], qy - state.xy[own, 1]
    d2old = dx * dx + dy * dy
    takes = inside & (
        (d2new[None, :] < d2old) | ((d2new[None, :] == d2old) & (index[:, None] < own))
    )
    row, col = np.nonzero(takes)
    pix = flat[row, col]
    m = len(points)
    W = np.bincount(row, weights=ref.w[pix], minlength=m)
    Q = np.bincount(row, weights=ref.q[pix], minlength=m)
    S = np.stack(
        [np.bincount(row, weights=ref.wc[c][pix], minlength=m) for c in range(ref.channels)],
        axis=1,
    )
    pairs, inverse = np.unique(row * n + own[row, col], return_inverse=True)
    dW = np.bincount(inverse, weights=ref.w[pix])
    dQ = np.bincount(inverse, weights=ref.q[pix])
    dS = np.stack(
        [np.bincount(inverse, weights=ref.wc[c][pix]) for c in range(ref.channels)], axis=1
    ).reshape(len(pairs), ref.channels)
    return (W, S, Q), (pairs // n, pairs % n, dW, dS, dQ)


def _insertion_sums(state, points, index, ox, oy, parallel=True):
    """:func:`_insertion_sums_numpy`, compiled where numba is (the same sums, added in the
    same order; on numba's threads if ``parallel``); a candidate taking from very many
    cells falls back to numpy."""
    if not _kernels.AVAILABLE:
        return _insertion_sums_numpy(state, points, index, ox, oy)
    ref = state.ref
    h, w = ref.shape
    m, channels, cap = len(points), ref.channels, 32
    W, Q, S = np.zeros(m), np.zeros(m), np.zeros((m, channels))
    cell = np.full((m, cap), -1, np.int64)
    dW, dQ, dS = np.zeros((m, cap)), np.zeros((m, cap)), np.zeros((m, cap, channels))
    count = np.zeros(m, np.int64)
    order = np.argsort(points[:, 1] * w + points[:, 0], kind="stable")  # raster order
    kernel = _kernels.insertion_sums_parallel if parallel else _kernels.insertion_sums_in
    kernel(
        order, points, index, ox, oy, state.labels.reshape(-1), w, h, state.xy, ref.w,
        ref.wc, ref.q, W, S, Q, cell, dW, dS, dQ, count,
    )  # fmt: skip
    over = np.nonzero(count < 0)[0]
    count[over] = 0
    mm = np.repeat(np.arange(m), count)
    slot = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    jj = cell[mm, slot]
    order = np.lexsort((jj, mm))  # (candidate, cell), as numpy's unique sorts them
    mm, jj, slot = mm[order], jj[order], slot[order]
    pairs = [mm, jj, dW[mm, slot], dS[mm, slot], dQ[mm, slot]]
    if len(over):  # rare: recompute those candidates in numpy and merge them in
        (w2, s2, q2), extra = _insertion_sums_numpy(state, points[over], index[over], ox, oy)
        W[over], S[over], Q[over] = w2, s2, q2
        extra = (over[extra[0]], *extra[1:])
        pairs = [np.concatenate([a, b]) for a, b in zip(pairs, extra, strict=True)]
        order = np.lexsort((pairs[1], pairs[0]))
        pairs = [a[order] for a in pairs]
    return (W, S, Q), tuple(pairs)


def insertion_changes(
    state, points: np.ndarray, index: np.ndarray, radius2: int, parallel: bool = True
) -> Insertions:
    """Exact change of E_color of inserting, alone, a site of index ``index[m]`` (for the
    tie rule) at each of ``points`` (M, 2).  A pixel joins it when strictly nearer than
    its own site, or as near with a lower index.  ``radius2`` bounds the squared distance
    of every pixel to its site, so the pixels that can join lie within it.  ``parallel``:
    on numba's threads (the same numbers)."""
    ref, st = state.ref, state.stats
    w = ref.shape[1]
    ox, oy = _offsets(radius2)
    gains = np.zeros(len(points))
    counts = np.zeros(len(points), np.int64)
    pieces = [np.zeros(0, np.int64)]
    # The numpy code holds (candidates, offsets) arrays: it goes a chunk at a time.  The
    # compiled code takes them all at once (each candidate's numbers are its own).
    per = max(1, _CHUNK // max(len(ox), 1)) if not _kernels.AVAILABLE else len(points)
    for start in range(0, len(points), max(per, 1)):
        m = np.arange(start, min(len(points), start + per))
        (W, S, Q), (pair_m, pair_j, dW, dS, dQ) = _insertion_sums(
            state, points[m], index[m], ox, oy, parallel
        )
        # The new cell: every pixel it takes ...
        site_color = ref.color[points[m, 1] * w + points[m, 0]].astype(np.float64)
        gains[m] = state.energies(W, S, Q, site_color)
        # ... and the cells it takes them from, each losing what it gave.
        new = state.energies(
            st.W[pair_j] - dW, st.S[pair_j] - dS, st.Q[pair_j] - dQ, state.colors[pair_j]
        )
        np.add.at(gains, m[pair_m], new - state.cell_e[pair_j])
        counts[m] = np.bincount(pair_m, minlength=len(m))
        pieces.append(pair_j)
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return Insertions(gains, ptr, np.concatenate(pieces).astype(np.int64))


@dataclass
class Plan:
    """The pairs of a round: site ``sites[k]`` moves to ``points[k]``; ``predicted`` is the
    change of E_color they make together (exact), ``zones`` the cells they change."""

    sites: np.ndarray
    points: np.ndarray
    predicted: float
    zones: np.ndarray


def _cell_reach(labels: np.ndarray, reach: np.ndarray, n: int) -> np.ndarray:
    """(N,) largest squared distance of a pixel of each cell to its site."""
    out = np.zeros(n, np.int64)
    np.maximum.at(out, labels, reach)
    return out


def _reach(state) -> tuple[np.ndarray, int, np.ndarray]:
    """Each cell's largest squared distance of a pixel to its site (N,), the largest of
    all, and the cells' boxes (:func:`vitrail._optimize._cell_boxes`)."""
    xy = state.xy
    n = len(xy)
    if _kernels.AVAILABLE:  # one pass over the labels, without whole-image temporaries
        cells = np.zeros(n, np.int64)
        boxes = np.zeros((n, 4), np.int64)
        radius2 = _kernels.cell_reach(state.labels, xy, cells, boxes)
        return cells, int(radius2), boxes
    from ._optimize import _cell_boxes

    h, w = state.ref.shape
    labels = state.labels.reshape(-1)
    pix = np.arange(h * w)
    dx = pix % w - xy[labels, 0]
    dy = pix // w - xy[labels, 1]
    reach = dx * dx + dy * dy
    # No pixel is farther from its site: an exact bound.
    return _cell_reach(labels, reach, n), int(reach.max()), _cell_boxes(state.labels, xy)


def _cell_pixels(labels, i: int, box) -> tuple[np.ndarray, np.ndarray]:
    y0, y1, x0, x1 = box
    ys, xs = np.nonzero(labels[y0:y1, x0:x1] == i)
    return ys + y0, xs + x0


def _ranking(state, points: np.ndarray, reach=None):
    """The ranking pass of :func:`plan_round`: the insertions at ``points`` valued within a
    typical cell's reach (a few wide cells reach further; the pairs are valued exactly,
    within the largest reach, at the end), losing every tie (the pair's own index is used
    then too).  Returns them and that largest squared reach (``reach``: :func:`_reach`'s,
    if known)."""
    n = len(state.xy)
    cells, radius2, _ = _reach(state) if reach is None else reach
    typical = int(np.percentile(cells, 95))
    # On one thread: it runs beside the triangulation, which takes a core of its own.
    index = np.full(len(points), n, np.int64)
    found = insertion_changes(state, points, index, typical, parallel=False)
    return found, radius2


def _keep_pairs_numpy(sites, cost, gain, table, receives, loser_ptr, loser_idx, used, keep):
    """:func:`vitrail._kernels.keep_pairs` in numpy."""
    kept = 0
    predicted = 0.0
    for k, i in enumerate(sites.tolist()):
        change = cost[i] + gain[k]
        losers = loser_idx[loser_ptr[k] : loser_ptr[k + 1]]
        zone = np.concatenate([[i], table[i][receives[i]], losers])
        if change >= 0 or used[zone].any() or len(np.unique(zone)) != len(zone):
            continue
        used[zone] = True
        keep[kept] = k
        kept += 1
        predicted += change
    return kept, predicted


def plan_round(state, rng: np.random.Generator, neighbours=None) -> Plan:
    """The pairs (deletion, insertion) of one relocation round (see the module docstring).
    ``neighbours``: a future of :func:`_neighbour_table` of the sites, if one was started."""
    xy = state.xy
    n = len(xy)
    if n < 3:
        return Plan(np.zeros(0, np.int64), np.zeros((0, 2), np.int64), 0.0, np.zeros(n, bool))
    # The triangulation (qhull releases the GIL) runs beside the candidates and the
    # ranking pass, which do not need it.
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1, thread_name_prefix="vitrail-delaunay") as pool:
        if neighbours is None:
            neighbours = pool.submit(_neighbour_table, xy.copy())
        points, cells = _candidates(state, rng)
        reach = _reach(state)
        found, radius2 = _ranking(state, points, reach)
        boxes = reach[2]
        table = neighbours.result()
    deletions = deletion_costs(state, table, boxes)
    # The best candidate of each cell, best first.
    order = np.lexsort((found.gain, cells))
    best_of_cell = order[np.r_[True, cells[order][1:] != cells[order][:-1]]]
    best_of_cell = best_of_cell[found.gain[best_of_cell] < 0]
    best_of_cell = best_of_cell[np.argsort(found.gain[best_of_cell], kind="stable")]
    by_cost = np.argsort(deletions.cost, kind="stable")
    used = np.zeros(n, bool)
    sites = np.zeros(n, np.int64)
    cand = np.zeros(n, np.int64)
    pair_args = (
        best_of_cell, by_cost, deletions.cost, found.gain, found.loser_ptr, found.loser_idx,
        table, deletions.receives, boxes, state.labels, deletions.d2, deletions.slot, xy,
        points, TRIES, used, sites, cand,
    )  # fmt: skip
    if _kernels.AVAILABLE:
        count = _kernels.relocation_pairs(*pair_args)
    else:
        count = _relocation_pairs_numpy(*pair_args)
    sites, cand = sites[:count], cand[:count]
    if not count:
        return Plan(np.zeros(0, np.int64), np.zeros((0, 2), np.int64), 0.0, used)
    # The insertions were valued losing every tie; with the moved site's own index they
    # may win some, and take pixels from one more cell.  Value them exactly, all at once,
    # and keep the pairs that still lower E_color and still change disjoint cells.
    exact = insertion_changes(state, points[cand], sites, radius2)
    used = np.zeros(n, bool)
    keep = np.zeros(count, np.int64)
    keep_args = (
        sites, deletions.cost, exact.gain, table, deletions.receives, exact.loser_ptr,
        exact.loser_idx, used, keep,
    )  # fmt: skip
    if _kernels.AVAILABLE:
        kept, predicted = _kernels.keep_pairs(*keep_args)
    else:
        kept, predicted = _keep_pairs_numpy(*keep_args)
    keep = keep[:kept]
    return Plan(sites[keep], points[cand[keep]], np.float64(predicted), used)


def _relocation_pairs_numpy(best_of_cell, by_cost, cost, gain, loser_ptr, loser_idx, table,
                            receives, boxes, labels, d2, slot, xy, points, tries_max, used,
                            sites, cands) -> int:  # fmt: skip
    """:func:`vitrail._kernels.relocation_pairs` in numpy: the same pairs, in the same order.

    A deletion once taken, or whose cells meet ``used`` (which only grows), is dropped from
    the list that later insertions walk; the walk still stops where it would have, as the
    costs along it never fall."""
    n = len(xy)
    w = labels.shape[1]
    taken = np.zeros(n, bool)  # deleted sites
    # The pairs taken so far: inserted points with their site's index, and deleted cells'
    # pixels with each cell's reach (no point farther than it from the deleted site can
    # take one of its pixels: |q - p| >= |i - p| - |q - i| > sqrt(d2 of q's neighbour)).
    inserted = np.zeros((n, 2), np.int64)
    inserted_index = np.zeros(n, np.int64)
    deleted_at = np.zeros((n, 2), np.int64)
    deleted_reach = np.zeros(n)
    deleted_pixels = []
    cost, gain = cost.tolist(), gain.tolist()
    live = by_cost.tolist()
    count = 0
    for m in best_of_cell.tolist():
        zone_in = loser_idx[loser_ptr[m] : loser_ptr[m + 1]]
        if used[zone_in].any():
            continue
        p = points[m]
        tries = 0
        dead = []
        for pos, i in enumerate(live):
            if cost[i] + gain[m] >= 0 or tries >= tries_max:
                break
            if taken[i] or used[i]:
                dead.append(pos)
                continue
            zone_del = np.concatenate([[i], table[i][receives[i]]])
            if used[zone_del].any():
                dead.append(pos)
                continue
            if np.isin(zone_del, zone_in).any():
                continue
            tries += 1
            ys, xs = _cell_pixels(labels, i, boxes[i])
            flat = ys * w + xs
            pixels_i = (xs, ys, d2[flat], table[i][slot[flat]])
            reach = float(
                (np.sqrt((xs - xy[i, 0]) ** 2 + (ys - xy[i, 1]) ** 2) + np.sqrt(pixels_i[2])).max()
            )
            # This deletion's pixels against every point inserted so far and this one ...
            near = np.nonzero(((inserted[:count] - xy[i]) ** 2).sum(axis=1) <= reach * reach)[0]
            points_i = np.vstack([inserted[near], p[None, :]])
            if _conflicts(pixels_i, points_i, np.r_[inserted_index[near], i]):
                continue
            # ... and this insertion against the pixels of every cell deleted so far.
            far = ((deleted_at[:count] - p) ** 2).sum(axis=1) > deleted_reach[:count] ** 2
            if any(
                _conflicts(deleted_pixels[k], p[None, :], np.array([i]))
                for k in np.nonzero(~far)[0]
            ):
                continue
            used[zone_del] = True
            used[zone_in] = True
            taken[i] = True
            sites[count], cands[count] = i, m
            inserted[count], inserted_index[count] = p, i
            deleted_at[count], deleted_reach[count] = xy[i], reach
            deleted_pixels.append(pixels_i)
            count += 1
            break
        for pos in reversed(dead):
            del live[pos]
    return count


def _conflicts(pixels, points: np.ndarray, indices: np.ndarray) -> bool:
    """Whether a pixel of a deleted cell would go to one of the inserted ``points`` (K, 2)
    instead of its nearest remaining site (distance, then the lower index)."""
    if not len(points):
        return False
    xs, ys, d2, second = pixels
    pts, idx = points, indices
    dx = xs[:, None] - pts[None, :, 0]
    dy = ys[:, None] - pts[None, :, 1]
    dist = dx * dx + dy * dy
    d2 = d2[:, None]
    return bool(((dist < d2) | ((dist == d2) & (idx[None, :] < second[:, None]))).any())


def relocation_round(state, backend, rng: np.random.Generator):
    """Plan and apply one round (without the local step); returns the plan.  ``state`` is
    changed in place.  Its sums are recomputed first, so the plan depends only on the sites
    and their labels, not on the rounding of the steps before (the GL backend's sums
    differ from the CPU's in the last bits, and flat pictures have many equal costs)."""
    from concurrent.futures import ThreadPoolExecutor

    # The triangulation only needs the sites: it starts before the sums are recomputed.
    with ThreadPoolExecutor(1, thread_name_prefix="vitrail-delaunay") as pool:
        neighbours = pool.submit(_neighbour_table, state.xy.copy()) if len(state.xy) >= 3 else None
        state.refresh()
        plan = plan_round(state, rng, neighbours)
    if len(plan.sites):
        state.xy[plan.sites] = plan.points
        state.labels = backend.labels(state.xy, state.ref.shape)
        state.refresh()
    return plan
