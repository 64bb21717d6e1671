"""Time and peak memory of the cutting pattern's palette (weighted k-means of cell colours).

Run as ``.venv/bin/python bench/bench_palette.py``.  Compares :func:`vitrail._svg.
quantise_palette` (the assignment step by ``scipy.cluster.vq.vq``) with the same weighted
Lloyd loop assigning by broadcasting (``before``, the engine's code until scipy did it),
on seeded 8-bit cell colours with cell areas as weights, and checks both give the same
weighted error.  Each case runs in a fresh process, so ``peak`` is that process's peak RSS
above what it held before the call.  Writes ``bench/out/palette.md``.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "out"
# (distinct-ish cell colours, palette size): a big cutting pattern at the schema's largest
# palette, and one far beyond, where broadcasting needs gigabytes.
CASES = ((30_000, 256), (200_000, 256))


def colours(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (n, 3)) / 255.0, rng.uniform(20, 400, n)


def quantise_before(colors, size, weights, seed=0, iterations=50):
    """The weighted Lloyd loop as it was (all (N, K, C) differences at once): the same
    function tests/test_svg.py keeps as its oracle."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_svg import _hand_assigned_kmeans

    return _hand_assigned_kmeans(colors, size, weights, seed, iterations)


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def one_case(which: str, n: int, size: int) -> dict:
    """Run one case in this process; the caller runs each in a fresh one."""
    from vitrail._svg import quantise_palette

    colors, weights = colours(n)
    import scipy.cluster.vq  # noqa: F401  (imported before the baseline, as the engine does)

    base = _rss_mb()
    t = time.perf_counter()
    if which == "vq":
        palette, index = quantise_palette(colors, size, weights=weights)
        quantised = palette[index]
    else:
        quantised = quantise_before(colors, size, weights)
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - base
    error = float((weights * ((colors - quantised) ** 2).sum(axis=1)).sum())
    return {"seconds": seconds, "peak_mb": peak, "error": error}


def main() -> int:
    if len(sys.argv) == 4:  # a child: one case
        print(json.dumps(one_case(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))))
        return 0
    rows = [
        "| colours x palette | before: time | before: peak | vq: time | vq: peak | same error |",
        "|---|---|---|---|---|---|",
    ]
    for n, size in CASES:
        got = {}
        for which in ("before", "vq"):
            done = subprocess.run(
                [sys.executable, __file__, which, str(n), str(size)],
                capture_output=True, text=True, check=True,
            )  # fmt: skip
            got[which] = json.loads(done.stdout)
        same = abs(got["vq"]["error"] - got["before"]["error"]) <= 1e-9 * got["before"]["error"]
        b, v = got["before"], got["vq"]
        rows.append(
            f"| {n:,} x {size} | {b['seconds']:.2f} s | {b['peak_mb']:.0f} MB "
            f"| {v['seconds']:.2f} s | {v['peak_mb']:.0f} MB | {'yes' if same else 'NO'} |"
        )
        print(rows[-1], flush=True)
    OUT.mkdir(exist_ok=True)
    (OUT / "palette.md").write_text("\n".join(rows) + "\n")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
