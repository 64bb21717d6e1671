"""The global step (section 4.2) on the GPU: estimate, choose, move, redraw, repeat."""

from __future__ import annotations

import numpy as np

from .. import _optimize
from .._progress import Reporter
from ._context import Resources
from ._session import Session

__all__ = ["global_step"]


def global_step(
    backend, state, iterations: int, tolerance: float, report: Reporter, steadiness: float = 0.0
):
    """:func:`vitrail._optimize.global_step` with the labels, sums and estimate on the GPU.

    Per iteration the CPU gets back only each site's best move and gain (N ints and N
    doubles) and the cell energies (N doubles), and sends the new site positions.
    Returns ``(State, iterations run)`` like the CPU version.
    """
    shape = state.labels.shape
    ref, rule = state.ref, state.rule
    n = len(state.xy)
    xy = state.xy.copy()
    best_xy, best_e = xy.copy(), state.energy
    previous = best_e
    done = 0
    with Resources(backend.ctx) as res:
        gpu = Session(backend.dev, res, ref, n, rule)
        best = res.buffer(reserve=4 * n)
        gain = res.buffer(reserve=8 * n)
        estimate = gpu.program("estimate")
        estimate["count"].value = n
        estimate["tie"].value = _optimize.tie_tolerance(ref, n)
        gpu.draw(xy, backend.guess_reach(shape, n))
        gpu.cell_sums()
        for it in range(iterations):
            report("global step", it / max(iterations, 1))
            gpu.bind()
            best.bind_to_storage_buffer(6)
            gain.bind_to_storage_buffer(7)
            estimate.run(n)
            backend.ctx.memory_barrier()
            j = np.frombuffer(best.read(), np.int32)
            g = np.frombuffer(gain.read(), np.float64)
            move = (j >= 0) & (g < -_optimize.global_min_gain(previous, n, steadiness))
            if not move.any():
                break
            new = xy + np.where(move[:, None], _optimize.MOVES[np.maximum(j, 0)], 0)
            xy = _optimize._unique_positions(xy, new, shape[1])
            gpu.draw(xy, gpu.reach + 1.5)
            gpu.cell_sums()
            done = it + 1
            energy = gpu.energy()
            if energy < best_e:
                best_xy, best_e = xy.copy(), energy
            if previous <= 0 or (previous - energy) / previous < tolerance:
                break
            previous = energy
        backend._reach = (n, gpu.reach)
        backend.dev.check("the global step")
    report("global step", 1.0)
    return _optimize.State(ref, best_xy, backend.labels(best_xy, shape), rule), done
