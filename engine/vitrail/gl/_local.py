"""The local step (section 4.3) on the GPU: exact moves, independent groups in parallel."""

from __future__ import annotations

import math

import numpy as np

from .. import _optimize
from .._progress import Reporter
from ._context import Resources
from ._session import Session

__all__ = ["local_step"]

_NONE, _TAKE, _STALE, _APPLIED = 0, 1, 2, 3
_UNMARKED = np.int32(np.iinfo(np.int32).max).tobytes()


class _Groups:
    """The buffers of one group's four passes (``shaders/local_step.glsl``)."""

    def __init__(self, gpu: Session, res: Resources) -> None:
        n = gpu.n
        self.gpu = gpu
        self.group = res.buffer(reserve=4 * n)
        self.outcome = res.buffer(reserve=8 * n)
        self.gain = res.buffer(reserve=8 * n)
        self.first_mod = res.buffer(reserve=4 * n)
        self.first_mod.clear(chunk=_UNMARKED)
        self.active = res.buffer(reserve=4 * n)
        self.moved = res.buffer(reserve=8 * n)
        self.passes = [gpu.program("local_step", PASS=k) for k in range(4)]
        h, w = gpu.shape
        self.occupied = res.texture((w, h), 1, dtype="i4")

    def bind(self) -> None:
        g = self.gpu
        g.bind()
        g.cones.second.use(2)
        self.occupied.bind_to_image(0, read=True, write=True)
        for k, buf in enumerate(
            (self.group, self.outcome, self.gain, self.first_mod, self.active, self.moved),
            start=6,
        ):
            buf.bind_to_storage_buffer(k)

    def run(self, sites: np.ndarray, radius: int, threshold: float, tie: float):
        """The four passes over ``sites``; returns (best move, status, gain, limit).

        The sites before slot ``limit`` (the first stale one, or all) were committed where
        they gain; the others are to be evaluated again.
        """
        ctx = self.gpu.ctx
        nb = len(sites)
        self.group.write(sites.astype(np.int32).tobytes())
        ctx.copy_buffer(self.moved, self.gpu.cones.sites, size=8 * self.gpu.n)
        self.bind()
        for k, prog in enumerate(self.passes):
            prog["count"].value = nb
            prog["radius"].value = radius
            if k == 0:
                prog["threshold"].value = threshold
                prog["tie"].value = tie
                prog.run((nb + 7) // 8)
            else:
                if k == 3:
                    status = np.frombuffer(self.outcome.read(size=8 * nb), np.int32)[1::2]
                    stale = np.flatnonzero(status == _STALE)
                    limit = int(stale[0]) if len(stale) else nb
                    prog["limit"].value = limit
                prog.run((nb + 63) // 64)
            ctx.memory_barrier()
        out = np.frombuffer(self.outcome.read(size=8 * nb), np.int32).reshape(nb, 2)
        gain = np.frombuffer(self.gain.read(size=8 * nb), np.float64)
        self.first_mod.clear(chunk=_UNMARKED)
        return out[:, 0], out[:, 1], gain, limit


def local_step(
    backend,
    state,
    sweeps: int,
    tolerance: float,
    seed: int,
    report: Reporter,
    steadiness: float = 0.0,
):
    """:func:`vitrail._optimize.local_step` with the evaluation and the moves on the GPU.

    The groups are the CPU's (:class:`vitrail._optimize.Grouping`, same seed, same
    order), each evaluated in four passes; after a group's moves the labels and the
    second- nearest labels are redrawn by cones. Where a site is stale (an earlier site
    of its group changed a cell it read), the group's moves stop there and the rest of
    the group is evaluated again first, so the sites move as if taken one by one in the
    groups' order: the order of the CPU's compiled local step, which then ends with the
    same sites. Per group the CPU reads back 16 bytes a site and sends the next group's
    indices. ``state`` is updated in place and returned with the same record as the CPU
    version.
    """
    ref, rule = state.ref, state.rule
    h, w = state.labels.shape
    n = len(state.xy)
    xy = state.xy  # kept in step with the GPU's positions
    energy = state.energy
    moves = evaluations = conflicts = 0
    done = 0
    with Resources(backend.ctx) as res:
        gpu = Session(backend.dev, res, ref, n, rule)
        groups = _Groups(gpu, res)
        cones = gpu.cones
        cones.set_sites(xy)
        cones.labels.write((state.labels.astype(np.int32) + 1).tobytes())
        reach, uncovered = cones.reach()
        gpu.reach = reach
        cones.draw_second(math.ceil(reach) + 2)
        st = state.stats
        gpu.upload_stats(st.W, st.S, st.Q, state.colors, state.cell_e)
        occupied = np.zeros((h, w), np.int32)
        occupied[xy[:, 1], xy[:, 0]] = np.arange(1, n + 1, dtype=np.int32)
        groups.occupied.write(occupied.tobytes())
        active = np.ones(n, bool)
        rng = np.random.default_rng(seed)
        grouping = _optimize.Grouping(state.labels, n)
        tie = _optimize.tie_tolerance(ref, n)
        for sweep in range(sweeps):
            report("local step", sweep / max(sweeps, 1))
            start = energy
            floor = _optimize.move_floor(start, n, steadiness)
            groups.active.clear()
            pending = grouping.batches(active, rng)
            while pending:
                sites = pending.pop(0)
                best, status, gain, limit = groups.run(
                    sites, math.ceil(gpu.reach) + 3, -_optimize.min_gain(energy, floor), tie
                )
                evaluations += len(sites)
                applied = status == _APPLIED
                if applied.any():
                    energy += float(gain[applied].sum())
                    movers = sites[applied]
                    xy[movers] += _optimize.MOVES[best[applied]]
                    moves += len(movers)
                    backend.ctx.copy_buffer(cones.sites, groups.moved, size=8 * n)
                    # A move takes any pixel at most sqrt 2 farther from its site.
                    cones.draw_labels(math.ceil(gpu.reach) + 2)
                    gpu.reach, _ = cones.reach()
                    cones.draw_second(math.ceil(gpu.reach) + 2)
                # The rest of the group, from its first stale site on, goes again before
                # the next group: the sites keep their order, so the result is that of
                # taking them one by one.
                if limit < len(sites):
                    conflicts += 1
                    pending.insert(0, sites[limit:])
            done = sweep + 1
            active = np.frombuffer(groups.active.read(), np.int32) != 0
            if not active.any() or start <= 0 or (start - energy) / start < tolerance:
                break
        state.labels[...] = cones.read(cones.labels)
        st.W[...] = gpu.read(gpu.W)
        st.S[...] = gpu.read(gpu.S, cols=gpu.channels).reshape(st.S.shape)
        st.Q[...] = gpu.read(gpu.Q)
        state.colors[...] = gpu.read(gpu.colors, cols=gpu.channels).reshape(state.colors.shape)
        state.cell_e[...] = gpu.read(gpu.cell_e)
        backend._reach = (n, gpu.reach)
        backend.dev.check("the local step")
    report("local step", 1.0)
    return state, {
        "sweeps": done,
        "moves": moves,
        "evaluations": evaluations,
        "retried_stale": conflicts,
        "retried_grown": 0,
        "predicted_energy": energy,
    }
