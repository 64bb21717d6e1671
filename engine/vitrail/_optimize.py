"""Pattern generation (section 4): initial lattice, global step (4.2), local step (4.3).

Sites live at pixel centres and move one pixel (8-neighbourhood) per iteration.

*Global step* (4.2): from one scan of the boundary pixels with a 3x3 window, the
approximate change of E_color for every site and each of its 8 moves, assuming the cell
moves with its site without changing shape; then all sites move at once in their best
direction.  Repeated until E_color falls by less than ``global_tolerance``.

*Local step* (4.3): one site at a time, the *exact* change of E_color of each of its 8
moves.  A one-pixel move shifts each bisector by at most ~0.71 px, so only pixels within
two pixels of the cell's boundary can change owner; for them the nearest other site is
found among the labels of their 5x5 window.  Per-cell sums make each cell's error O(1).
Sites whose neighbourhoods do not overlap are evaluated together (a colouring of the
Delaunay graph's square gives the groups, and each group is checked for overlap before its
moves are applied), which gives exactly the result of moving them one after the other.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage, sparse

from ._energy import CellStats, Reference, cell_energy, mean_colors
from ._lattice import hex_lattice_sites
from ._pattern import Pattern
from ._progress import Reporter
from ._voronoi import KEY_SHIFT, _boundary, site_neighbours, tie_key

__all__ = ["generate", "refine", "State", "global_step", "local_step"]

# The 8 moves (dx, dy), counter-clockwise from +x.
MOVES = np.array([(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)], np.int64)
# Window margin around a cell's bounding box in the local step: pixels up to ~1.5 px
# outside the cell can join it, and its neighbours are looked for 2 px around it.  A cell
# that outgrows its window (candidates on the window's edge) is retried with a larger one.
MARGIN = 4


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
    """Approximate dE (N, 8) of every site's 8 moves from one 3x3 scan (section 4.2)."""
    ref, labels, xy = state.ref, state.labels, state.xy
    h, w = labels.shape
    n = len(xy)
    ys, xs = np.nonzero(_boundary(labels))
    own = labels[ys, xs]
    pix = ys * w + xs
    R = ref.color[pix].astype(np.float64)
    wt = ref.w[pix].astype(np.float64)
    c = state.colors
    e_own = wt * ((R - c[own]) ** 2).sum(axis=1)
    padded = np.pad(labels, 1, constant_values=-1)
    dE = np.zeros((n, 8))
    paper = state.rule == "paper"
    W, S, Q = state.stats.W, state.stats.S, state.stats.Q
    for j, (dx, dy) in enumerate(MOVES):
        # p joins site a when a moves by d if p - d was a's (the cell translates with it).
        src = padded[ys + 1 - dy, xs + 1 - dx]
        m = (src != own) & (src >= 0)
        s_, o_, Rm, wm = src[m], own[m], R[m], wt[m]
        if not paper:
            delta = wm * ((Rm - c[s_]) ** 2).sum(axis=1) - e_own[m]
            dE[:, j] = np.bincount(s_, delta, n) + np.bincount(o_, delta, n)
        else:
            # The moved site takes the colour under its new pixel, for its whole cell.
            tx = np.clip(xy[:, 0] + dx, 0, w - 1)
            ty = np.clip(xy[:, 1] + dy, 0, h - 1)
            cnew = ref.color[ty * w + tx].astype(np.float64)
            enter = wm * ((Rm - cnew[s_]) ** 2).sum(axis=1) - e_own[m]
            leave = wm * (((Rm - c[s_]) ** 2).sum(axis=1) - ((Rm - cnew[o_]) ** 2).sum(axis=1))
            recolor = cell_energy(W, S, Q, cnew) - state.cell_e
            dE[:, j] = np.bincount(s_, enter, n) + np.bincount(o_, leave, n) + recolor
    tx = xy[:, 0:1] + MOVES[None, :, 0]
    ty = xy[:, 1:2] + MOVES[None, :, 1]
    dE[(tx < 0) | (tx >= w) | (ty < 0) | (ty >= h)] = np.inf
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
    state: State, backend, iterations: int, tolerance: float, report: Reporter
) -> tuple[State, int]:
    """Move all sites at once until E_color stops falling (section 4.2).

    Returns the best state seen (the approximate estimate can make E_color rise: the
    paper notes the sites may oscillate) and the number of iterations run.
    """
    shape = state.labels.shape
    best_xy, best_e = state.xy.copy(), state.energy
    previous = best_e
    done = 0
    for it in range(iterations):
        report("global step", it / max(iterations, 1))
        dE = _estimate_moves(state)
        j = np.argmin(dE, axis=1)
        gain = dE[np.arange(len(j)), j]
        move = gain < -1e-12 * max(previous, 1e-12)
        if not move.any():
            break
        new = state.xy + np.where(move[:, None], MOVES[j], 0)
        new = _unique_positions(state.xy, new, shape[1])
        state = State(state.ref, new, backend.labels(new, shape, exact_ties=False), state.rule)
        done = it + 1
        energy = state.energy
        if energy < best_e:
            best_xy, best_e = state.xy.copy(), energy
        if previous <= 0 or (previous - energy) / previous < tolerance:
            break
        previous = energy
    report("global step", 1.0)
    return State(state.ref, best_xy, backend.labels(best_xy, shape), state.rule), done


# --- local step (4.3) --------------------------------------------------------------------


def _batches(xy: np.ndarray, active: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """Groups of active sites that are not within two Delaunay edges of each other.

    Greedy colouring of the squared Delaunay graph, visiting sites in a seeded random
    order; each colour is one group, in visiting order (which is also the order in which
    the overlap check takes them).
    """
    n = len(xy)
    idx = np.nonzero(active)[0]
    if len(idx) == 0:
        return []
    indptr, indices = site_neighbours(xy)
    a = sparse.csr_matrix((np.ones(len(indices), np.int8), indices, indptr), shape=(n, n))
    a = ((a + a.T) > 0).astype(np.int8)
    a2 = ((a @ a + a) > 0).tocsr()[idx][:, idx].tocsr()
    m = len(idx)
    order = rng.permutation(m)
    color = np.full(m, -1, np.int64)
    ptr, nbrs = a2.indptr, a2.indices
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
        groups.append(idx[members[np.argsort(rank[members])]])
    return groups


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
        self.moves = 0
        self.evaluations = 0
        self.conflicts = 0
        self.scratch = np.full(self.n, np.iinfo(np.int64).max, np.int64)
        self.grown = 0
        self.ring_px = self.win_px = self.inner_px = self.leav = 0

    def boxes(self) -> np.ndarray:
        """(N, 4) y0, y1, x0, x1 of each cell's bounding box."""
        out = np.zeros((self.n, 4), np.int64)
        for i, sl in enumerate(ndimage.find_objects(self.s.labels + 1, max_label=self.n)):
            if sl is None:  # cannot happen for unique sites; keep the site pixel
                x, y = self.s.xy[i]
                out[i] = (y, y + 1, x, x + 1)
            else:
                out[i] = (sl[0].start, sl[0].stop, sl[1].start, sl[1].stop)
        return out

    def run_group(self, sites: np.ndarray, boxes: np.ndarray, next_active: np.ndarray) -> np.ndarray:
        """Evaluate and apply the best move of each site; returns the sites to retry."""
        if len(sites) == 0:
            return sites
        extent = np.maximum(boxes[sites, 1] - boxes[sites, 0], boxes[sites, 3] - boxes[sites, 2])
        # Pad windows to a common size per size class, so big cells do not inflate small ones.
        size_class = np.ceil(np.log2(extent + 2 * MARGIN)).astype(np.int64)
        retry = []
        for cls in np.unique(size_class):
            part = sites[size_class == cls]
            retry.append(self._evaluate_and_apply(part, boxes, next_active))
        return np.concatenate(retry)

    def _evaluate_and_apply(self, sites, boxes, next_active):
        st, ref = self.s, self.s.ref
        h, w, n = self.h, self.w, self.n
        labels, xy = st.labels, st.xy
        nb = len(sites)
        self.evaluations += nb
        y0 = np.maximum(boxes[sites, 0] - MARGIN, 0)
        x0 = np.maximum(boxes[sites, 2] - MARGIN, 0)
        hb = int((np.minimum(boxes[sites, 1] + MARGIN, h) - y0).max())
        wb = int((np.minimum(boxes[sites, 3] + MARGIN, w) - x0).max())
        y0 = np.clip(y0, 0, max(h - hb, 0))
        x0 = np.clip(x0, 0, max(w - wb, 0))
        yw = y0[:, None] + np.arange(hb)
        xw = x0[:, None] + np.arange(wb)
        inside = (yw < h)[:, :, None] & (xw < w)[:, None, :]
        lw = labels[np.minimum(yw, h - 1)[:, :, None], np.minimum(xw, w - 1)[:, None, :]]
        lw[~inside] = -1
        inner = lw == sites[:, None, None]
        other = (lw >= 0) & ~inner
        sx, sy = xy[sites, 0], xy[sites, 1]
        # The cell's neighbours: labels within 2 px of it (its Voronoi neighbours own
        # pixels next to it).  The nearest other site of any pixel of the cell is one.
        touch = ndimage.maximum_filter(inner, (1, 5, 5), mode="constant") & other
        tk, tr, tc = np.nonzero(touch)
        pairs = np.unique(tk.astype(np.int64) * n + lw[tk, tr, tc])
        nbr_site, nbr = pairs // n, pairs % n
        # Pixels of the cell: exact nearest other site from the neighbour table.  A move
        # (|d| <= sqrt 2) changes |p - s| by at most sqrt 2, so only pixels with
        # |p - u| < |p - s| + sqrt 2 can leave.
        ki, ri, ci = np.nonzero(inner)
        pyi, pxi = yw[ki, ri], xw[ki, ci]
        best = np.full(len(ki), np.iinfo(np.int64).max)
        if len(pairs):
            counts = np.bincount(nbr_site, minlength=nb)
            table = np.full((nb, int(counts.max())), -1, np.int64)
            table[nbr_site, np.arange(len(pairs)) - np.repeat(np.cumsum(counts) - counts, counts)] = nbr
            for j in range(table.shape[1]):
                cand = table[ki, j]
                ok = cand >= 0
                cc = np.where(ok, cand, 0)
                key = tie_key((xy[cc, 0] - pxi) ** 2 + (xy[cc, 1] - pyi) ** 2, cc)
                best = np.where(ok & (key < best), key, best)
        d_other = np.sqrt((best >> KEY_SHIFT).astype(np.float64))
        d_own = np.sqrt(((pxi - sx[ki]) ** 2 + (pyi - sy[ki]) ** 2).astype(np.float64))
        leave = (d_other < d_own + 1.4143) & (best != np.iinfo(np.int64).max)
        # Pixels of other cells: they can only join s if |p - s| - sqrt 2 < |p - t|.
        # (Distances only prefilter candidates, with 0.08 px to spare: float32 will do.)
        gy = (yw - sy[:, None])[:, :, None]
        gx = (xw - sx[:, None])[:, None, :]
        ds = np.sqrt((gy * gy + gx * gx).astype(np.float32))
        lc = np.where(other, lw, 0)
        dl = np.sqrt(
            ((yw[:, :, None] - xy[lc, 1]) ** 2 + (xw[:, None, :] - xy[lc, 0]) ** 2).astype(
                np.float32
            )
        )
        joinable = other & (ds < dl + 1.5)
        del dl, lc, ds
        # Candidates on a window edge that is not the image border: the window is too small.
        cand = joinable | inner
        at_edge = (
            (cand[:, 0, :].any(axis=1) & (y0 > 0))
            | (cand[:, -1, :].any(axis=1) & (y0 + hb < h))
            | (cand[:, :, 0].any(axis=1) & (x0 > 0))
            | (cand[:, :, -1].any(axis=1) & (x0 + wb < w))
        )
        del cand
        kj, rj, cj = np.nonzero(joinable)
        self.ring_px += int(leave.sum()) + len(kj)
        self.win_px += lw.size
        k = np.r_[ki[leave], kj]
        py = np.r_[pyi[leave], yw[kj, rj]]
        px = np.r_[pxi[leave], xw[kj, cj]]
        lab = np.r_[sites[ki[leave]], lw[kj, rj, cj]].astype(np.int64)
        is_in = np.r_[np.ones(int(leave.sum()), bool), np.zeros(len(kj), bool)]
        # Nearest other site: inside the cell from the table, outside the pixel's owner.
        o = lab.copy()
        key_o = np.empty(len(k), np.int64)
        nl = int(leave.sum())
        key_o[:nl] = best[leave]
        o[:nl] = best[leave] & ((1 << KEY_SHIFT) - 1)
        oj = o[nl:]
        key_o[nl:] = tie_key((xy[oj, 0] - px[nl:]) ** 2 + (xy[oj, 1] - py[nl:]) ** 2, oj)
        # The 8 moves of each site.
        tx = xy[sites, 0][:, None] + MOVES[None, :, 0]
        ty = xy[sites, 1][:, None] + MOVES[None, :, 1]
        valid = (tx >= 0) & (tx < w) & (ty >= 0) & (ty < h)
        valid &= self.occ[np.clip(ty, 0, h - 1), np.clip(tx, 0, w - 1)] < 0
        me_all = sites[k]
        d2 = (px[None, :] - tx[k].T) ** 2 + (py[None, :] - ty[k].T) ** 2  # (8, nring)
        joins = tie_key(d2, np.broadcast_to(me_all, d2.shape)) < key_o[None, :]
        jj, pi = np.nonzero(joins != is_in[None, :])
        sign = np.where(joins[jj, pi], 1.0, -1.0)
        g = k[pi] * 8 + jj
        pix = py[pi] * w + px[pi]
        pwt = ref.w[pix] * sign
        pwc = ref.wc[pix] * sign[:, None]
        pq = ref.q[pix] * sign
        chan = ref.channels
        m8 = nb * 8
        W, S, Q = st.stats.W, st.stats.S, st.stats.Q
        dWs = np.bincount(g, pwt, m8)
        dSs = np.stack([np.bincount(g, pwc[:, ch], m8) for ch in range(chan)], axis=1)
        dQs = np.bincount(g, pq, m8)
        sg = np.repeat(sites, 8)
        Wn, Sn, Qn = W[sg] + dWs, S[sg] + dSs, Q[sg] + dQs
        if st.rule == "paper":
            cs = ref.color[np.clip(ty, 0, h - 1) * w + np.clip(tx, 0, w - 1)].reshape(m8, chan)
            es_new = cell_energy(Wn, Sn, Qn, cs.astype(np.float64))
        else:
            cs = None
            es_new = cell_energy(Wn, Sn, Qn)
        # The other cells: one group per (site, move, other cell).
        oc = o[pi]
        grp, inv = np.unique(g * n + oc, return_inverse=True)
        inv = inv.ravel()
        go, cell_o = grp // n, grp % n
        dWo = -np.bincount(inv, pwt, len(grp))
        dSo = -np.stack([np.bincount(inv, pwc[:, ch], len(grp)) for ch in range(chan)], axis=1)
        dQo = -np.bincount(inv, pq, len(grp))
        Wo, So, Qo = W[cell_o] + dWo, S[cell_o] + dSo, Q[cell_o] + dQo
        eo_new = st.energies(Wo, So, Qo, st.colors[cell_o])
        dE = es_new - st.cell_e[sg] + np.bincount(go, eo_new - st.cell_e[cell_o], m8)
        dE = dE.reshape(nb, 8)
        dE[~valid] = np.inf
        best_j = np.argmin(dE, axis=1)
        gain = dE[np.arange(nb), best_j]
        take = gain < -1e-12 * max(self.energy, 1e-12)

        # Window too small for the cell (it grew, or is long and thin): retry, larger.
        boxes[sites[at_edge]] += np.array([-MARGIN, MARGIN, -MARGIN, MARGIN])
        np.clip(boxes[:, 0:2], 0, h, out=boxes[:, 0:2])
        np.clip(boxes[:, 2:4], 0, w, out=boxes[:, 2:4])
        # Overlap check, as if the sites were taken one by one in priority order: a site's
        # evaluation stands unless a cell it read (its own, the owners of its candidate
        # pixels, its neighbours) is changed by an earlier site's move in this group.
        claim_cell = np.r_[sites, lab, nbr].astype(np.int64)
        claim_site = np.r_[np.arange(nb), k, nbr_site]
        movers = take & ~at_edge
        chosen = movers[k[pi]] & (jj == best_j[k[pi]])
        cp = pi[chosen]
        mod_cell = np.r_[sites[movers], o[cp]]
        mod_site = np.r_[np.nonzero(movers)[0], k[cp]]
        first_mod = self.scratch
        np.minimum.at(first_mod, mod_cell, mod_site)
        stale = np.zeros(nb, bool)
        stale[claim_site[first_mod[claim_cell] < claim_site]] = True
        first_mod[mod_cell] = np.iinfo(np.int64).max
        self.conflicts += int(stale.sum())
        self.grown += int(at_edge.sum())
        lost = stale | at_edge
        apply = movers & ~stale
        if apply.any():
            chosen = apply[k[pi]] & (jj == best_j[k[pi]])
            cp = pi[chosen]
            newlab = np.where(sign[chosen] > 0, sites[k[cp]], o[cp])
            labels.reshape(-1)[py[cp] * w + px[cp]] = newlab
            ga = np.nonzero(apply)[0] * 8 + best_j[apply]
            moved = sites[apply]
            W[moved], S[moved], Q[moved] = Wn[ga], Sn[ga], Qn[ga]
            st.cell_e[moved] = es_new[ga]
            gsel = np.isin(go, ga)
            co = cell_o[gsel]
            W[co], S[co], Q[co] = Wo[gsel], So[gsel], Qo[gsel]
            st.cell_e[co] = eo_new[gsel]
            self.energy += float(gain[apply].sum())
            old = xy[moved].copy()
            xy[moved, 0] = tx[apply, best_j[apply]]
            xy[moved, 1] = ty[apply, best_j[apply]]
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
            # Cells that changed may now have a better move; so may the mover's neighbours.
            next_active[mod_cell[apply[mod_site]]] = True
        return sites[lost]


def local_step(
    state: State, sweeps: int, tolerance: float, seed: int, report: Reporter
) -> tuple[State, dict]:
    """Move sites one at a time with the exact change of E_color (section 4.3).

    Returns the state and a record: sweeps run, moves made, site evaluations, and the
    energy the step predicted (which equals E_color recomputed from scratch).
    """
    step = _LocalStep(state)
    active = np.ones(step.n, bool)
    rng = np.random.default_rng(seed)
    done = 0
    for sweep in range(sweeps):
        report("local step", sweep / max(sweeps, 1))
        start = step.energy
        boxes = step.boxes()
        next_active = np.zeros(step.n, bool)
        pending = _batches(state.xy, active, rng)
        while pending:
            retry = step.run_group(pending.pop(0), boxes, next_active)
            if len(retry):
                # Retried sites join the next group; its overlap check keeps that exact.
                if pending:
                    pending[0] = np.r_[pending[0], retry]
                else:
                    pending.append(retry)
        done = sweep + 1
        active = next_active
        if not active.any() or start <= 0 or (start - step.energy) / start < tolerance:
            break
    report("local step", 1.0)
    return state, {
        "sweeps": done,
        "moves": step.moves,
        "evaluations": step.evaluations,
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
        tuple(state.labels.shape), ids, state.xy.copy(), colors, cell_alpha, params,
        state.energy, history,
    )


def coarse_levels(shape: tuple[int, int], n_sites: int) -> int:
    """How many times the image can be halved keeping cells of at least ~6 px spacing."""
    h, w = shape
    spacing = np.sqrt(h * w / max(n_sites, 1))
    levels = 0
    while levels < 3 and spacing / 2 ** (levels + 1) >= 6 and min(h, w) >> (levels + 1) >= 32:
        levels += 1
    return levels


def _unique_sites(xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Clip sites into the image and move any that share a pixel to the nearest free one."""
    h, w = shape
    xy = xy.copy()
    np.clip(xy[:, 0], 0, w - 1, out=xy[:, 0])
    np.clip(xy[:, 1], 0, h - 1, out=xy[:, 1])
    key = xy[:, 1] * w + xy[:, 0]
    _, first = np.unique(key, return_index=True)
    if len(first) == len(xy):
        return xy
    taken = set(key[first].tolist())
    dup = np.setdiff1d(np.arange(len(xy)), first)
    for i in dup:
        x, y = int(xy[i, 0]), int(xy[i, 1])
        for radius in range(1, max(h, w)):
            ring = [
                (x + dx, y + dy)
                for dy in range(-radius, radius + 1)
                for dx in range(-radius, radius + 1)
                if max(abs(dx), abs(dy)) == radius
            ]
            free = [(a, b) for a, b in ring if 0 <= a < w and 0 <= b < h and b * w + a not in taken]
            if free:
                xy[i] = free[0]
                taken.add(free[0][1] * w + free[0][0])
                break
    return xy


def generate(
    color, alpha, params, backend, report: Reporter, *, density=None, stages: bool = False
) -> Pattern:
    """Initial lattice (4.1), global step (4.2), local step (4.3).

    With ``multiscale`` the global and local steps first run on the image halved one or
    more times (sites at halved positions), then the local step refines each finer level
    up to full size; without it, the paper's single-scale method runs.  ``stages`` also
    records E_color at full size right after the global step (costs one more labelling).
    """
    ref = Reference.from_image(color, alpha)
    shape = ref.shape
    rule = params.color_rule
    report("initial sites", 0.0)
    t0 = time.perf_counter()
    xy = hex_lattice_sites(
        shape, interval=params.cell_size, cells=params.cells, jitter=params.jitter,
        seed=params.seed, density=density, density_strength=params.density_strength,
    )
    state = State(ref, xy, backend.labels(xy, shape), rule)
    history = {"initial": state.energy, "cells": len(xy), "time_initial": time.perf_counter() - t0}
    levels = coarse_levels(shape, len(xy)) if params.multiscale else 0
    history["levels"] = levels
    t0 = time.perf_counter()
    if levels:
        coarse = ref.halved(levels)
        cxy = _unique_sites(xy >> levels, coarse.shape)
        state = State(coarse, cxy, backend.labels(cxy, coarse.shape), rule)
    state, iters = global_step(
        state, backend, params.global_iterations, params.global_tolerance, report
    )
    history["global_iterations"] = iters
    history["time_global"] = time.perf_counter() - t0
    if levels and stages:
        gxy = _unique_sites(state.xy << levels, shape)
        history["global"] = State(ref, gxy, backend.labels(gxy, shape, exact_ties=False), rule).energy
    t0 = time.perf_counter()
    sweeps = moves = 0
    for level in range(levels, -1, -1):
        if level < levels:  # up one level: double the positions
            lref = ref if level == 0 else ref.halved(level)
            lxy = _unique_sites(state.xy << 1, lref.shape)
            state = State(lref, lxy, backend.labels(lxy, lref.shape), rule)
        if level == levels == 0:
            history["global"] = state.energy
        state, record = local_step(
            state, params.local_sweeps, params.local_tolerance, params.seed, report
        )
        sweeps += record["sweeps"]
        moves += record["moves"]
    history.update(local=state.energy, time_local=time.perf_counter() - t0,
                   local_sweeps=sweeps, local_moves=moves,
                   predicted=record["predicted_energy"])
    ids = np.arange(len(state.xy), dtype=np.int64)
    return _finish(state, ids, params, history, alpha)


def refine(color, alpha, pattern: Pattern, params, backend, report: Reporter) -> Pattern:
    """The local step from an edited pattern's sites (section 4.4); IDs are kept."""
    ref = Reference.from_image(color, alpha)
    xy = pattern.xy.copy()
    state = State(ref, xy, backend.labels(xy, ref.shape), params.color_rule)
    history = {"initial": state.energy, "cells": len(xy)}
    t0 = time.perf_counter()
    state, record = local_step(
        state, params.local_sweeps, params.local_tolerance, params.seed, report
    )
    history.update(local=state.energy, time_local=time.perf_counter() - t0,
                   local_sweeps=record["sweeps"], predicted=record["predicted_energy"])
    return _finish(state, pattern.ids.copy(), params, history, alpha)
