"""Several photos through the command line: one run each against one run for all.

    .venv/bin/python bench/bench_cli_batch.py [--photos 5] [--repeat 1]

Each run is a fresh process, as from a shell: ``vitrail mosaic a.png -o a-out.png`` once
a photo, against ``vitrail mosaic a.png b.png ... -o out/`` once.  A process pays
Python's start, the imports (numpy, scipy, numba's cached kernels) and the first call's
warm-up each time; a batch pays them once.  The photos are 512x512 crops of the bundled
ones (default parameters).  Writes bench/out/cli_batch.md.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from PIL import Image

HERE = Path(__file__).resolve().parent
OUT = HERE / "out" / "cli_batch.md"
VITRAIL = [sys.executable, "-m", "vitrail"]


def photos(folder: Path, count: int) -> list[Path]:
    """``count`` distinct 512x512 photos: the astronaut, and crops of the coffee cup."""
    astronaut = Image.open(HERE / "photos" / "astronaut.png").convert("RGB")
    coffee = Image.open(HERE / "photos" / "coffee.png").convert("RGB").resize((768, 512))
    made = []
    for k in range(count):
        if k % 2 == 0:
            im = astronaut.rotate(90 * (k // 2))
        else:
            x = (k // 2 * 64) % 256
            im = coffee.crop((x, 0, x + 512, 512))
        path = folder / f"photo{k + 1}.png"
        im.save(path)
        made.append(path)
    return made


def timed(cmd: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photos", type=int, default=5)
    parser.add_argument("--repeat", type=int, default=1, help="best of this many")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        inputs = photos(folder, args.photos)
        out = folder / "out"
        out.mkdir()
        timed([*VITRAIL, "mosaic", str(inputs[0]), "-o", str(folder / "warm.png"), "-q"])
        separate, batch = [], []
        for _ in range(args.repeat):
            separate.append(
                sum(
                    timed([*VITRAIL, "mosaic", str(p), "-o", str(out / f"one-{p.name}"), "-q"])
                    for p in inputs
                )
            )
            batch.append(timed([*VITRAIL, "mosaic", *map(str, inputs), "-o", f"{out}/", "-q"]))
        for p in inputs:  # the same pixels either way
            if (out / p.name).read_bytes() != (out / f"one-{p.name}").read_bytes():
                raise SystemExit(f"{p.name}: the batch's output differs from one run's")
    n = args.photos
    rows = [
        "| how | wall time | per photo |",
        "| --- | --- | --- |",
        f"| {n} runs, one photo each | {min(separate):.1f} s | {min(separate) / n:.2f} s |",
        f"| 1 run, {n} photos | {min(batch):.1f} s | {min(batch) / n:.2f} s |",
    ]
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    text = (
        f"# Several photos through the command line\n\n{n} photos of 512x512, default "
        f"parameters, {cores} cores, best of {args.repeat}.\n\n" + "\n".join(rows) + "\n"
    )
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
