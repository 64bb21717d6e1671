"""The optimiser on all cores, the same everywhere: the figures of issue 15.

    .venv/bin/python bench/bench_threads.py            # 2 Mpx and 12 Mpx, photos at 512x512
    .venv/bin/python bench/bench_threads.py --quick    # 2 Mpx only, photos at 256x256

Three tables, printed and written to bench/out/threads.md:

* **Local step, 1 and 2 threads** (``vitrail._kernels.set_threads``): from the sites after
  the global step (default options), the local step alone, on one thread and on two, the
  best of ``--runs`` runs each (the two alternating); the speed-up and whether both ended
  with the same sites.
* **Whole optimisation at 12 Mpx** (path, 4380x2740, 30,000 cells, default options: the
  mean rule, detail, relocation), in a process of its own: seconds per stage and peak
  memory (max RSS).
* **Without numba**: ``vitrail.optimize`` on the bench photos with the default options and
  with the paper's, once compiled and once with ``VITRAIL_NUMBA=0`` (each in a process of
  its own): whether the sites are the same (SHA-256 of the positions), and the times.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

PAPER = {"color_rule": "paper", "detail": 0.0, "relocation": 0}


def _digest(xy) -> str:
    import numpy as np

    return hashlib.sha256(np.ascontiguousarray(xy, np.int64).tobytes()).hexdigest()[:16]


def local_step_threads(width: int, height: int, cells: int, runs: int) -> dict:
    """The local step on 1 and 2 threads from the same sites."""
    import photos

    from vitrail import Params, _kernels, _mosaic
    from vitrail import _optimize as opt
    from vitrail._energy import Reference
    from vitrail._pixels import to_working
    from vitrail._progress import Reporter

    color, alpha, _ = to_working(photos.fit(photos.load("path"), width, height))
    params = Params(cells=cells)
    backend = _mosaic._backend(params.replace(backend="cpu"))
    ref = Reference.from_image(color, alpha)
    xy = opt.initial_sites(color, params)
    state = opt.State(ref, xy, backend.labels(xy, ref.shape), params.color_rule)
    state, _ = opt.global_step(
        state, backend, params.global_iterations, params.global_tolerance, Reporter(None)
    )
    start = state.xy.copy()

    def run() -> tuple[float, str, dict]:
        s = opt.State(ref, start.copy(), backend.labels(start, ref.shape), params.color_rule)
        t0 = time.perf_counter()
        s, record = opt.local_step(
            s, params.local_sweeps, params.local_tolerance, params.seed, Reporter(None)
        )
        return time.perf_counter() - t0, _digest(s.xy), record

    run()  # loads the compiled loops
    out = {"size": f"{width}x{height}", "cells": len(start)}
    times = {1: [], 2: []}
    digests = {1: set(), 2: set()}
    try:
        # Alternating, so that a slow spell of a shared machine hits both counts alike.
        for _ in range(runs):
            for threads in (1, 2):
                _kernels.set_threads(threads)
                t, digest, record = run()
                times[threads].append(t)
                digests[threads].add(digest)
                out[threads] = {"s": min(times[threads]), "sites": digests[threads]}
                out[threads]["record"] = record
    finally:
        _kernels.set_threads(None)
    return out


def whole_12mpx() -> dict:
    """``generate`` at 12 Mpx with the default options, in this (fresh) process."""
    import resource

    import numpy as np
    import photos

    from vitrail import Params, _mosaic
    from vitrail._optimize import generate
    from vitrail._pixels import to_working
    from vitrail._progress import Reporter

    color, alpha, _ = to_working(photos.fit(photos.load("path"), 4380, 2740))
    params = Params(cells=30000)
    backend = _mosaic._backend(params.replace(backend="cpu"))
    tiny = np.random.default_rng(0).random((24, 24, 3)).astype(np.float32)
    generate(tiny, None, params.replace(cell_size=6, cells=0), backend, Reporter(None))
    t0 = time.perf_counter()
    pattern = generate(color, alpha, params, backend, Reporter(None))
    total = time.perf_counter() - t0
    h, coarse = pattern.history, pattern.history.get("coarse", {})
    return {
        "total": total,
        "coarse global": coarse.get("time_global", 0.0),
        "coarse local": coarse.get("time_local", 0.0),
        "relocation": h.get("time_relocation", 0.0),
        "full-size local": h["time_local"],
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "sites": _digest(pattern.xy),
    }


def optimize_case(name: str, size: int, setting: str) -> dict:
    """``vitrail.optimize`` on one photo, in this process (compiled or not, as launched)."""
    import photos

    import vitrail
    from vitrail import _kernels

    image = photos.fit(photos.load(name), size, size)
    params = vitrail.Params(
        cells=max(size * size // 205, 1), **(PAPER if setting == "paper" else {})
    )
    vitrail.optimize(image[:32, :32], params.replace(cells=0, cell_size=8))  # warm
    t0 = time.perf_counter()
    pattern = vitrail.optimize(image, params)
    return {
        "s": time.perf_counter() - t0,
        "sites": _digest(pattern.xy),
        "compiled": _kernels.AVAILABLE,
        "energy": pattern.energy,
    }


def _in_process(call: str, *args, numba: bool = True) -> dict:
    env = dict(os.environ)
    if not numba:
        env["VITRAIL_NUMBA"] = "0"
    out = subprocess.run(
        [sys.executable, __file__, "--call", call, *map(str, args)],
        env=env, capture_output=True, text=True, check=True,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 Mpx only, photos at 256x256")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--output", default=str(HERE / "out" / "threads.md"))
    ap.add_argument("--call", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.call:
        fn, rest = args.call[0], args.call[1:]
        result = {"whole_12mpx": whole_12mpx, "optimize_case": optimize_case}[fn](
            *[int(v) if v.isdigit() else v for v in rest]
        )
        print(json.dumps(result))
        return 0

    lines = ["# The optimiser on all cores, the same everywhere (issue 15)", ""]
    lines += [
        "## Local step, 1 and 2 threads (path photo, default options, from the global step)",
        "",
        "| size | cells | 1 thread s | 2 threads s | speed-up | same sites | re-evaluated |",
        "| --- | ---: | ---: | ---: | ---: | --- | ---: |",
    ]
    sizes = [(1792, 1120, 5751)] + ([] if args.quick else [(4380, 2740, 30000)])
    for w, h, cells in sizes:
        r = local_step_threads(w, h, cells, args.runs)
        one, two = r[1], r[2]
        same = len(one["sites"] | two["sites"]) == 1
        rec = two["record"]
        lines.append(
            f"| {r['size']} | {r['cells']} | {one['s']:.2f} | {two['s']:.2f} | "
            f"{one['s'] / two['s']:.2f}x | {'yes' if same else 'NO'} | "
            f"{rec['retried_stale']} of {rec['evaluations']} |"
        )
        print(lines[-1], flush=True)
    if not args.quick:
        big = _in_process("whole_12mpx")
        lines += [
            "",
            "## Whole optimisation, 12 Mpx (path, 4380x2740), 30,000 cells, default options",
            "",
            "| total s | coarse global s | coarse local s | relocation s | full-size local s "
            "| peak MB |",
            "| ---: | ---: | ---: | ---: | ---: | ---: |",
            f"| {big['total']:.2f} | {big['coarse global']:.2f} | {big['coarse local']:.2f} "
            f"| {big['relocation']:.2f} | {big['full-size local']:.2f} | {big['peak_mb']:.0f} |",
        ]
        print(lines[-1], flush=True)
    size = 256 if args.quick else 512
    lines += [
        "",
        f"## Without numba: the same sites ({size}x{size} photos, {size * size // 205} cells)",
        "",
        "| photo | options | compiled s | numpy s | same sites |",
        "| --- | --- | ---: | ---: | --- |",
    ]
    for name in ("astronaut", "coffee", "path", "ladybird"):
        for setting in ("default", "paper"):
            c = _in_process("optimize_case", name, size, setting)
            p = _in_process("optimize_case", name, size, setting, numba=False)
            assert c["compiled"] and not p["compiled"]
            lines.append(
                f"| {name} | {setting} | {c['s']:.2f} | {p['s']:.2f} | "
                f"{'yes' if c['sites'] == p['sites'] else 'NO'} |"
            )
            print(lines[-1], flush=True)
    lines += [
        "",
        f"Machine: {os.cpu_count()} cores; times are wall seconds; the local step's are the "
        f"best of {args.runs} runs each, 1 and 2 threads alternating.",
        "",
    ]
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
