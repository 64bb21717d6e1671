"""What a job will cost, known before it starts: memory, and roughly how long.

The figures are fitted to measured runs of the CPU engine (peak RSS, ``bench`` machine,
RGB 8-bit input): about 100 bytes per input pixel for the optimiser's arrays, 4 KB per
cell (its polygons, neighbours and statistics), and 50 bytes per output pixel for the
render; time grows with the cells (about 0.5 ms each, mostly the local step) and the
pixels (about 1 us each).  They are rough on purpose: the point is to refuse a job that
cannot fit *before* it spends the memory, and to warn of one that will run for long.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Budget", "available_memory", "estimate", "format_bytes"]

_PER_PIXEL = 100
_PER_CELL = 4096
_PER_OUTPUT_PIXEL = 50
#: A worker process's own memory: Python, numpy, scipy and numba's compiled kernels.
WORKER_BASE = 260 * 1024**2
_SECONDS_PER_CELL = 5e-4
_SECONDS_PER_PIXEL = 1e-6
#: Jobs estimated to run longer than this get a note beforehand.
LONG_JOB_SECONDS = 300.0


@dataclass(frozen=True)
class Budget:
    """The estimated cost of one mosaic (one key frame, for an animation).

    Attributes
    ----------
    pixels, cells, output_pixels : int
        Input pixels, cells and output pixels (``output_scale`` squared times the input's).
    input_bytes, cell_bytes, output_bytes : int
        Their shares of the peak memory.
    seconds : float
        A rough running time on one core.
    """

    pixels: int
    cells: int
    output_pixels: int
    input_bytes: int
    cell_bytes: int
    output_bytes: int
    seconds: float

    @property
    def bytes(self) -> int:
        """Peak memory of the job, beyond what the process already holds."""
        return self.input_bytes + self.cell_bytes + self.output_bytes

    def biggest(self) -> str:
        """Which share dominates: ``input``, ``cells`` or ``output``."""
        shares = {"input": self.input_bytes, "cells": self.cell_bytes, "output": self.output_bytes}
        return max(shares, key=shares.__getitem__)


def estimate(
    width: int, height: int, params, *, decoded_bytes: int = 0, cells: int | None = None
) -> Budget:
    """The :class:`Budget` of a mosaic of a ``width`` x ``height`` image with ``params``.

    ``decoded_bytes`` is what the decoded input itself takes (the header tells it);
    ``cells`` overrides the count the parameters give (a site layout's).
    """
    from .._lattice import cells_for_interval

    pixels = int(width) * int(height)
    if cells is None:
        cells = params.cells or cells_for_interval(params.cell_size, (height, width))
    scale = float(params.output_scale)
    output_pixels = max(1, round(width * scale)) * max(1, round(height * scale))
    return Budget(
        pixels=pixels,
        cells=int(cells),
        output_pixels=output_pixels,
        input_bytes=_PER_PIXEL * pixels + int(decoded_bytes),
        cell_bytes=_PER_CELL * int(cells),
        output_bytes=_PER_OUTPUT_PIXEL * output_pixels,
        seconds=_SECONDS_PER_CELL * cells + _SECONDS_PER_PIXEL * pixels,
    )


def available_memory() -> int | None:
    """Bytes this process can still allocate without swapping, or None when unknown.

    Linux: ``MemAvailable``, lowered to the cgroup's limit (containers, systemd slices);
    elsewhere the physical memory (macOS, BSD) or the free physical memory (Windows).
    """
    found = None
    meminfo = Path("/proc/meminfo")
    if meminfo.exists():
        try:
            for line in meminfo.read_text().splitlines():
                if line.startswith("MemAvailable:"):
                    found = int(line.split()[1]) * 1024
                    break
        except (OSError, ValueError, IndexError):
            found = None
        limit = _cgroup_room()
        if limit is not None:
            found = limit if found is None else min(found, limit)
        return found
    if sys.platform == "win32":
        return _windows_free()
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _cgroup_room() -> int | None:
    base = Path("/sys/fs/cgroup")
    try:
        own = Path("/proc/self/cgroup").read_text().strip().splitlines()
        rel = next((line.split(":", 2)[2] for line in own if line.startswith("0::")), None)
        if rel is None:
            return None
        folder = base / rel.lstrip("/")
        limit = (folder / "memory.max").read_text().strip()
        if limit == "max":
            return None
        used = int((folder / "memory.current").read_text().strip())
        return max(0, int(limit) - used)
    except (OSError, ValueError, StopIteration):
        return None


def _windows_free() -> int | None:  # pragma: no cover - Windows only
    import ctypes

    class MemoryStatus(ctypes.Structure):
        _fields_ = [
            ("length", ctypes.c_ulong),
            ("load", ctypes.c_ulong),
            ("total_phys", ctypes.c_ulonglong),
            ("avail_phys", ctypes.c_ulonglong),
            ("total_page", ctypes.c_ulonglong),
            ("avail_page", ctypes.c_ulonglong),
            ("total_virtual", ctypes.c_ulonglong),
            ("avail_virtual", ctypes.c_ulonglong),
            ("avail_extended", ctypes.c_ulonglong),
        ]

    status = MemoryStatus()
    status.length = ctypes.sizeof(MemoryStatus)
    if not ctypes.windll.kernel32.GlobalMemoryStatusEx(ctypes.byref(status)):
        return None
    return int(status.avail_phys)


def format_bytes(n: float) -> str:
    """``5.9 GB``, ``260 MB``: decimal units, as file managers show them."""
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("KB", 1e3)):
        if n >= size:
            value = n / size
            return f"{value:.1f} {unit}" if value < 10 else f"{value:.0f} {unit}"
    return f"{int(n)} bytes"


def format_seconds(seconds: float) -> str:
    """``about 12 minutes``, ``about 2 hours``."""
    minutes = seconds / 60
    if minutes < 90:
        return f"about {max(1, math.ceil(minutes))} minutes"
    return f"about {minutes / 60:.0f} hours"
