"""Whole-process speed: ``vitrail mosaic`` against G'MIC's ``stained_glass``, and start-up.

    .venv/bin/python bench/bench_speed.py                 # 512x512, 2 Mpx and 12 Mpx
    .venv/bin/python bench/bench_speed.py --quick         # 512x512 and 2 Mpx only
    .venv/bin/python bench/bench_speed.py --sizes 512 12mpx --runs 5

Each row is a whole process, as a user runs it: reading the PNG, the work, writing the PNG.
Its time is the median wall time of ``--runs`` runs (3), its peak memory the largest max RSS
of those runs (``os.wait4``: that process's own, children it waited for included; this
process imports neither numpy nor PIL, so that it does not inflate them, see
:func:`write_input`).  The cases of a size run in rounds, one run of each a round, so that
a slow spell of a shared machine hits them alike.  The rows per size:

* ``vitrail mosaic IN -o OUT.png`` with the default options;
* the same with the paper's settings (``--color-rule paper --detail 0 --relocation 0``,
  the ``paper`` preset of :mod:`vitrail.schema`);
* G'MIC's ``stained_glass 40%,0.2,1`` (its defaults) through its Python bindings (PyPI
  ``gmic``), in a Python of its own (``--gmic-python``, ``make bench`` makes
  ``bench/.venv-gmic``): load the same PNG, run the command, save a PNG.  G'MIC is no
  dependency of vitrail; without that Python its rows are left out.

Before the timed runs each command runs once on a small image, so that numba's on-disk
cache of the compiled loops is written (a fresh install compiles them once), Python's
bytecode cache of every module a run imports is written (a user's ``pip install`` writes it;
this warm-up runs without ``PYTHONDONTWRITEBYTECODE``, which an editable install on a
machine that sets it would otherwise never get past: vitrail's modules alone took about
0.1 s a process to compile) and both tools' files are in the page cache.  Start-up rows
come first: ``vitrail --help`` and ``--version`` as processes, and the import time
(``python -X importtime``: the cumulative time of the top-level imports the code makes,
less Python's own start-up) of what a still image needs.  The table is printed and
written to bench/out/speed.md.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

# Name -> (photo, width, height).
SIZES = {
    "512": ("astronaut", 512, 512),
    "2mpx": ("path", 1792, 1120),
    "12mpx": ("path", 4380, 2740),
}
QUICK = ("512", "2mpx")
PAPER = ("--color-rule", "paper", "--detail", "0", "--relocation", "0")
GMIC_COMMAND = "stained_glass 40%,0.2,1"
# Run by --gmic-python: the input, the command, the output (G'MIC's own PNG writer).
GMIC_CODE = (
    "import sys, gmic\n"
    "gmic.run(f'\"{sys.argv[1]}\" ' + sys.argv[2] + f' output \"{sys.argv[3]}\"')\n"
)
# Start-up rows: what a still image imports, what the package alone costs.
IMPORTS = {
    "import vitrail; vitrail.Params": "import vitrail; vitrail.Params",
    "from vitrail import _mosaic": "from vitrail import _mosaic",
}


def cached_bytecode_env() -> dict:
    """This environment, less ``PYTHONDONTWRITEBYTECODE``: a child run with it writes the
    ``__pycache__`` of what it imports, as Python does by default."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def run_process(argv: list[str], env: dict | None = None) -> tuple[float, float]:
    """Wall seconds and peak RSS (MB) of one process; raises if it fails."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            err.seek(0)
            raise RuntimeError(f"{argv} failed ({proc.returncode}): {err.read().decode()}")
    return seconds, usage.ru_maxrss / 1024


def summary(results: list[tuple[float, float]]) -> dict:
    """The median seconds and the largest peak of ``run_process`` results."""
    times, peaks = zip(*results, strict=True)
    return {"seconds": statistics.median(times), "peak_mb": max(peaks), "times": times}


def measure(argv: list[str], runs: int) -> dict:
    return summary([run_process(argv) for _ in range(runs)])


def top_level_imports(argv: list[str]) -> dict[str, int]:
    """Top-level module -> cumulative import microseconds, from ``-X importtime``."""
    out = subprocess.run(
        [sys.executable, "-X", "importtime", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        check=True,
    )
    found = {}
    for line in out.stderr.splitlines():
        parts = line.split("|")
        if not line.startswith("import time:") or len(parts) != 3:
            continue
        name, cumulative = parts[2][1:], parts[1].strip()
        if name.startswith(" ") or not cumulative.isdigit():
            continue  # a nested import (counted in its parent's time), or the header
        found[name] = int(cumulative)
    return found


def import_seconds(argv: list[str], runs: int) -> float:
    """Median over ``runs`` of the import time ``argv`` adds to Python's own start-up."""
    startup = set(top_level_imports(["-c", "pass"]))
    totals = []
    for _ in range(runs):
        found = top_level_imports(argv)
        totals.append(sum(us for name, us in found.items() if name not in startup) / 1e6)
    return statistics.median(totals)


def write_input(name: str, width: int, height: int, folder: Path) -> Path:
    """The input PNG (``name`` a bench photo, or ``flat``: one colour), made once.

    It is made by a child process: this one stays small (no numpy, no PIL) because a
    child's max RSS starts at its parent's (fork and exec keep the old high-water mark),
    which would overstate the small processes' peaks (``--help``: 40 MB instead of 18).
    """
    path = folder / f"in-{width}x{height}.png"
    if not path.exists():
        argv = [sys.executable, __file__, "--write-input", name, str(width), str(height)]
        subprocess.run([*argv, str(path)], check=True)
    return path


def _write_input(name: str, width: int, height: int, path: str) -> None:
    import numpy as np
    import photos
    from PIL import Image

    if name == "flat":
        pixels = np.full((height, width, 3), (200, 40, 40), np.uint8)
    else:
        pixels = photos.fit(photos.load(name), width, height)
    Image.fromarray(pixels).save(path)


def gmic_version(python: str) -> str:
    code = "import gmic; print(gmic.__version__)"
    return subprocess.run([python, "-c", code], capture_output=True, text=True).stdout.strip()


def startup_rows(vitrail: list[str], runs: int, folder: Path) -> list[dict]:
    tiny = write_input("flat", 64, 64, folder)
    rows = []
    for label, argv in (
        ("vitrail --help", [*vitrail, "--help"]),
        ("vitrail --version", [*vitrail, "--version"]),
        ("vitrail mosaic, first mosaic of 64x64", [*vitrail, "mosaic", str(tiny), "-q", "-o",
                                                   str(folder / "out-64x64.png")]),
    ):  # fmt: skip
        m = measure(argv, max(runs, 5))
        rows.append({"case": label, "size": "", **m, "imports": import_seconds(argv[1:], runs)})
    for label, code in IMPORTS.items():
        rows.append({"case": label, "size": "", "imports": import_seconds(["-c", code], runs)})
    return rows


def mosaic_rows(size: str, vitrail: list[str], gmic: str | None, runs: int, folder: Path):
    name, width, height = SIZES[size]
    src = write_input(name, width, height, folder)
    label = f"{width}x{height} ({width * height / 1e6:.1f} Mpx, {name})"
    # Case -> (its command up to the output file, the output's name).
    cases = {
        "vitrail default": ([*vitrail, "mosaic", str(src), "-q", "-o"], "default"),
        "vitrail paper": ([*vitrail, "mosaic", str(src), "-q", *PAPER, "-o"], "paper"),
    }
    if gmic:
        cases["G'MIC stained_glass"] = ([gmic, "-c", GMIC_CODE, str(src), GMIC_COMMAND], "gmic")
    argvs = {case: [*argv, str(folder / f"out-{width}x{height}-{tag}.png")]
             for case, (argv, tag) in cases.items()}  # fmt: skip
    # Round after round of one run of each case, so that a slow spell of a shared machine
    # hits every case alike.
    runs_of = {case: [] for case in cases}
    for _ in range(runs):
        for case, argv in argvs.items():
            runs_of[case].append(run_process(argv))
    rows = []
    for case, results in runs_of.items():
        rows.append({"case": case, "size": label, **summary(results)})
        print(f"  {label}: {case}: {rows[-1]['seconds']:.2f} s", file=sys.stderr)
    if gmic:
        base = rows[-1]["seconds"]
        for row in rows[:-1]:
            row["ratio"] = row["seconds"] / base
    return rows


def table(rows: list[dict], runs: int, gmic: str) -> str:
    lines = [
        "| case | size | seconds (median) | vitrail / G'MIC | peak MB | imports (s) |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        seconds = f"{r['seconds']:.2f}" if "seconds" in r else ""
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else ""
        peak = f"{r['peak_mb']:.0f}" if "peak_mb" in r else ""
        imports = f"{r['imports']:.3f}" if r.get("imports") is not None else ""
        lines.append(f"| {r['case']} | {r['size']} | {seconds} | {ratio} | {peak} | {imports} |")
    lines += [
        "",
        f"Whole processes, median of {runs} runs (5 for the start-up rows); peak MB is the "
        "largest max RSS of those runs.  imports: `python -X importtime`, cumulative time of "
        f"the top-level imports beyond Python's own start-up, median of {runs}.  "
        f"G'MIC: {gmic}, `{GMIC_COMMAND}`.  "
        f"Machine: {os.cpu_count()} CPUs, Python {sys.version.split()[0]}.",
        "",
        "vitrail runs with its default backend (auto: the GPU where OpenGL 4.5 runs on "
        "graphics hardware, else the CPU) and optimises its cells (sections 3-4); G'MIC's "
        "`stained_glass` is one pass that seeds its cells from the picture's edges, so the "
        "ratio compares the time of a run, not two equal pictures.",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="512x512 and 2 Mpx only")
    ap.add_argument("--sizes", nargs="+", choices=sorted(SIZES), help="sizes to run")
    ap.add_argument("--runs", type=int, default=3, help="runs per row (median) [3]")
    ap.add_argument(
        "--gmic-python",
        default=str(HERE / ".venv-gmic" / "bin" / "python"),
        help="a Python with the gmic package [bench/.venv-gmic/bin/python]",
    )
    ap.add_argument("--output", type=Path, default=HERE / "out" / "speed.md")
    ap.add_argument("--write-input", nargs=4, help=argparse.SUPPRESS)  # see write_input
    args = ap.parse_args()
    if args.write_input:
        name, width, height, path = args.write_input
        _write_input(name, int(width), int(height), path)
        return
    sizes = args.sizes or (QUICK if args.quick else tuple(SIZES))

    gmic = args.gmic_python if Path(args.gmic_python).exists() else None
    version = gmic_version(gmic) if gmic else ""
    if not gmic:
        print(f"bench_speed: no {args.gmic_python}: the G'MIC rows are left out", file=sys.stderr)
    # The console script, run by this Python so that -X importtime can look inside it.
    vitrail = [sys.executable, str(Path(sys.executable).with_name("vitrail"))]
    folder = HERE / "out" / "speed"
    folder.mkdir(parents=True, exist_ok=True)

    # Warm-up, untimed: numba's cache of the compiled loops, both tools' files.
    small = write_input("astronaut", 128, 128, folder)
    env = cached_bytecode_env()
    warm = folder / "warm.png"
    run_process([*vitrail, "mosaic", str(small), "-q", "-o", str(warm)], env)
    run_process([*vitrail, "--help"], env)
    if gmic:
        run_process([gmic, "-c", GMIC_CODE, str(small), GMIC_COMMAND, str(warm)], env)

    rows = startup_rows(vitrail, args.runs, folder)
    for size in sizes:
        rows += mosaic_rows(size, vitrail, gmic, args.runs, folder)
    text = table(rows, args.runs, f"gmic {version}" if gmic else "not installed")
    print(text)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text("# Speed: vitrail against G'MIC, and start-up\n\n" + text)


if __name__ == "__main__":
    main()
