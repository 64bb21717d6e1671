"""The GL backend: the :class:`~vitrail._voronoi.VoronoiBackend` interface on the GPU."""

from __future__ import annotations

import logging
import math

import numpy as np

from .. import _optimize
from .._voronoi import CpuBackend
from . import _global, _local
from ._cones import Cones, TooFar
from ._context import Resources
from ._device import Device, device

__all__ = ["GlBackend"]

log = logging.getLogger("vitrail.gl")


class GlBackend:
    """Discrete Voronoi images, the global step and the local step with OpenGL 4.5.

    Labels follow the engine's tie rule exactly (nearest, then lowest index), so they
    equal :class:`~vitrail._voronoi.CpuBackend`'s.  Where a pixel is farther than
    :data:`~vitrail.gl._cones.MAX_REACH` (about 1024 px) from every site, or the image is
    larger than the GPU's textures, that call runs on the CPU instead (logged once).

    Parameters
    ----------
    dev : Device, optional
        Default: the process's shared device (:func:`~vitrail.gl._device.device`).

    Raises
    ------
    GlUnavailable
        If no OpenGL 4.5 context can be made.
    """

    name = "gl"

    def __init__(self, dev: Device | None = None) -> None:
        self.dev = device() if dev is None else dev
        self.ctx = self.dev.ctx
        self._reach: tuple[int, float] | None = None  # (sites, reach) of the last draw
        self._warned = False

    def _cpu(self, why: str) -> CpuBackend:
        if not self._warned:
            log.info("vitrail: GL backend: %s; this step runs on the CPU", why)
            self._warned = True
        return CpuBackend()

    def guess_reach(self, shape: tuple[int, int], n: int) -> float:
        """Quad half-size to try first: the last reach for as many sites, or from density."""
        if self._reach is not None and self._reach[0] == n:
            return self._reach[1] + 1.5
        # Hexagonal lattice: farthest pixel about 0.66 spacing; 1.5x covers jitter.
        return 1.0 * math.sqrt(shape[0] * shape[1] / max(n, 1)) + 2.0

    def labels(self, xy: np.ndarray, shape: tuple[int, int], exact_ties: bool = True) -> np.ndarray:
        """``(H, W) int32`` index of the nearest site of ``xy`` ``(N, 2)`` per pixel.

        Ties go to the lowest index whatever ``exact_ties`` says (it costs nothing here).
        """
        xy = np.asarray(xy, np.int64)
        h, w = int(shape[0]), int(shape[1])
        try:
            with Resources(self.ctx) as res:
                cones = Cones(self.dev, res, (h, w), len(xy))
                cones.set_sites(xy)
                reach = cones.nearest(self.guess_reach((h, w), len(xy)))
                self._reach = (len(xy), reach)
                out = cones.read(cones.labels)
            self.dev.check("drawing the Voronoi labels")
            return out.copy()
        except TooFar as e:
            return self._cpu(str(e)).labels(xy, (h, w), exact_ties)

    def global_step(self, state, iterations: int, tolerance: float, report, steadiness=0.0):
        """The global step (4.2) on the GPU; see :func:`vitrail._optimize.global_step`."""
        try:
            return _global.global_step(self, state, iterations, tolerance, report, steadiness)
        except TooFar as e:
            cpu = self._cpu(str(e))
            return _optimize.global_step(state, cpu, iterations, tolerance, report, steadiness)

    def local_step(self, state, sweeps: int, tolerance: float, seed: int, report, steadiness=0.0):
        """The local step (4.3) on the GPU; see :func:`vitrail._optimize.local_step`."""
        try:
            return _local.local_step(self, state, sweeps, tolerance, seed, report, steadiness)
        except TooFar as e:
            self._cpu(str(e))
            return _optimize.local_step(state, sweeps, tolerance, seed, report, steadiness)
