"""CPU vs GL backend: the same cases, both backends in the same run, one table.

    .venv/bin/python bench/bench_gpu.py               # 512x512, 12 Mpx, 3840x2160
    .venv/bin/python bench/bench_gpu.py --quick       # 512x512 only (what llvmpipe can do)
    .venv/bin/python bench/bench_gpu.py --sizes 512x512:1278 1024x1024:5000

Ready to run as it is on a machine with a real GPU (the GL backend then uses it through
EGL; on a machine without one, Mesa's llvmpipe renders on the CPU cores).  Per case and
backend: the labels of the initial lattice (median of 3 draws, read back included), the
global and local steps, the whole optimisation, the effects at scale 1, E_color as PSNR,
whether the local step's predicted E_color equals the recomputed one, and whether GL ends
with the very sites the CPU does.  Each backend's first run is preceded by an untimed
warm-up (shader compilation; loading numba's compiled loops).  The table is
printed and written to bench/out/gpu.md.
"""

from __future__ import annotations

import argparse
import hashlib
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

# (width, height, cells): the paper's Table 1 size, 12 megapixels, a 4K video frame.
CASES = [(512, 512, 1278), (4380, 2740, 30000), (3840, 2160, 20000)]
TARGETS = {(512, 512): 0.1, (4380, 2740): 2.0}  # the real-GPU targets, seconds


def device_name(backend: str) -> str:
    if backend == "cpu":
        return platform.processor() or platform.machine()
    from vitrail.gl import device

    return device().ctx.info["GL_RENDERER"]


def run_case(img: np.ndarray, cells: int, backend: str, rule: str) -> dict:
    from vitrail import Params, _mosaic
    from vitrail._lattice import hex_lattice_sites
    from vitrail._optimize import generate
    from vitrail._pixels import to_working
    from vitrail._progress import Reporter
    from vitrail._render import render_mosaic
    from vitrail.gl import render_mosaic as render_gl

    color, alpha, _ = to_working(img)
    h, w = color.shape[:2]
    params = Params(cells=cells, color_rule=rule, backend=backend)
    b = _mosaic._backend(params)  # the engine's own choice, as vitrail.optimize makes it
    xy = hex_lattice_sites(
        (h, w),
        interval=params.cell_size,
        cells=cells,
        jitter=params.jitter,
        seed=params.seed,
        density=None,
        density_strength=params.density_strength,
    )
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        b.labels(xy, (h, w))
        times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    pattern = generate(color, alpha, params, b, Reporter(None))
    t_total = time.perf_counter() - t0
    t0 = time.perf_counter()
    (render_gl if backend == "gl" else render_mosaic)(pattern, params, 1.0)
    t_render = time.perf_counter() - t0
    hist = pattern.history
    return {
        "backend": backend,
        "cells": hist["cells"],
        "t_labels": statistics.median(times),
        "t_global": hist["time_global"],
        "t_local": hist["time_local"],
        "t_total": t_total,
        "t_render": t_render,
        "psnr": 10 * np.log10(color.size / pattern.energy),
        "exact": abs(hist["predicted"] - pattern.energy) <= 1e-9 * max(pattern.energy, 1.0),
        "iters": hist["global_iterations"],
        "sweeps": hist["local_sweeps"],
        "sites": hashlib.sha256(np.ascontiguousarray(pattern.xy).tobytes()).hexdigest(),
    }


def table(rows: list[dict]) -> str:
    head = (
        "| size | cells | backend | device | labels | global (iters) | local (sweeps) | "
        "optimise | render | PSNR | predicted = recomputed | same sites as cpu |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    cpu = {r["size"]: r["sites"] for r in rows if r["backend"] == "cpu"}

    def same(r: dict) -> str:
        if r["backend"] == "cpu" or r["size"] not in cpu:
            return "-"
        return "yes" if cpu[r["size"]] == r["sites"] else "no"

    return head + "".join(
        f"| {r['size']} | {r['cells']} | {r['backend']} | {r['device']} | "
        f"{r['t_labels'] * 1e3:.1f} ms | {r['t_global']:.2f} s ({r['iters']}) | "
        f"{r['t_local']:.2f} s ({r['sweeps']}) | {r['t_total']:.2f} s | {r['t_render']:.2f} s | "
        f"{r['psnr']:.2f} dB | {'yes' if r['exact'] else 'NO'} | {same(r)} |\n"
        for r in rows
    )


def main() -> None:
    import photos

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="512x512 only")
    ap.add_argument("--sizes", nargs="*", metavar="WxH:CELLS", help="other cases")
    ap.add_argument("--backends", nargs="*", default=["cpu", "gl"])
    ap.add_argument("--rule", default="mean", choices=["mean", "paper"])
    args = ap.parse_args()
    cases = CASES[:1] if args.quick else CASES
    if args.sizes:
        cases = [
            (int(s.split("x")[0]), int(s.split("x")[1].split(":")[0]), int(s.split(":")[1]))
            for s in args.sizes
        ]
    source = photos.load("astronaut")
    rows = []
    for w, h, cells in cases:
        img = photos.fit(source, w, h)
        for backend in args.backends:
            # Compile the shaders (GL) or load the compiled loops (CPU) outside the timings.
            run_case(photos.fit(source, 64, 64), 40, backend, args.rule)
            r = run_case(img, cells, backend, args.rule)
            r.update(size=f"{w}x{h}", device=device_name(backend))
            rows.append(r)
            print(f"{r['size']} {backend}: {r['t_total']:.2f} s", file=sys.stderr, flush=True)
    text = table(rows)
    for (w, h), target in TARGETS.items():
        for r in rows:
            if r["size"] == f"{w}x{h}" and r["backend"] == "gl":
                verdict = "meets" if r["t_total"] < target else "misses"
                text += f"\n- {r['size']} on {r['device']}: {r['t_total']:.2f} s, {verdict} "
                text += f"the real-GPU target of {target} s"
    print(text)
    (HERE / "out").mkdir(exist_ok=True)
    (HERE / "out" / "gpu.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
