"""Reliability: the bad inputs and faults of issue 16, each run as a new user would.

    .venv/bin/python bench/bench_reliability.py [--only SUBSTRING] [--timeout 90]

Every case runs the real command line in a process of its own (plus a few cases of the
Python API, in-process) inside a fresh folder, and is judged from the outside:

- **outcome**: the exit code and the first line on stderr;
- **traceback**: whether a Python traceback reached the user;
- **hang**: whether it ran past the timeout (it is then killed);
- **lost or half-written**: whether a file that was there before changed or went away
  (an input, an earlier output) other than the outputs the case asks for, whether a
  temporary file (``*.part``, ``*.probe``) was left behind, whether an output that exists
  does not decode, and, for ``kill -9``, whether any process of the run outlived it.

Target: no traceback, no hang, nothing lost or half-written in any case.  Writes
bench/out/reliability.md.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
OUT = HERE / "out" / "reliability.md"
VITRAIL = [sys.executable, "-m", "vitrail.cli"]
FAST = ["--cell-size", "8", "--global-iterations", "3", "--local-sweeps", "2", "-q"]


@dataclass
class Case:
    name: str
    argv: list[str]  # after "vitrail"; {d} is the case's folder
    setup: object = None  # callable(folder) making the inputs
    outputs: tuple[str, ...] = ()  # files the case may write (relative to the folder)
    expect: tuple[int, ...] = (2,)
    signal_after: tuple | None = None  # (signal, seconds or callable(folder, proc) -> bool)
    check: object = None  # callable(folder, stderr) -> str problem or ""
    api: object = None  # an in-process case: callable(folder) -> (code, first line)


@dataclass
class Row:
    name: str
    outcome: str
    traceback: bool
    hang: bool
    lost: list[str] = field(default_factory=list)
    intended: bool = True


# --- inputs ----------------------------------------------------------------------------------


def photo(d: Path, name="in.png", size=(64, 64), mode="RGB") -> Path:
    rng = np.random.default_rng(0)
    h, w = size
    tile = rng.integers(0, 255, (h // 8 + 1, w // 8 + 1, 3), endpoint=True).astype(np.uint8)
    a = tile.repeat(8, 0).repeat(8, 1)[:h, :w]
    Image.fromarray(a).convert(mode).save(d / name)
    return d / name


def layout(d: Path, edit) -> None:
    from vitrail import Params, Pattern

    photo(d)
    xy = [[x, y] for y in range(4, 64, 16) for x in range(4, 64, 16)]
    grey = [[0.5, 0.5, 0.5]] * len(xy)
    data = Pattern((64, 64), list(range(len(xy))), xy, grey, None, Params()).to_dict()
    text = edit(data)
    (d / "sites.json").write_bytes(text if isinstance(text, bytes) else json.dumps(data).encode())


def _set(key, value, site=None):
    def edit(data):
        (data["sites"][site] if site is not None else data)[key] = value

    return edit


def deep16_corrupt(d: Path) -> None:
    import struct
    import zlib

    from vitrail.cli._io import write_image

    write_image(d / "in.png", np.arange(64 * 64 * 3, dtype=np.uint16).reshape(64, 64, 3))
    data = bytearray((d / "in.png").read_bytes())
    pos = 8
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        if data[pos + 4 : pos + 8] == b"IDAT":
            body = bytes(data[pos + 8 : pos + 10]) + bytes(
                b ^ 0x5A for b in data[pos + 10 : pos + 8 + n]
            )
            data[pos + 8 : pos + 8 + n] = body
            crc = zlib.crc32(b"IDAT" + body) & 0xFFFFFFFF
            data[pos + 8 + n : pos + 12 + n] = struct.pack(">I", crc)
        pos += 12 + n
    (d / "in.png").write_bytes(bytes(data))


def huge_flat_png(d: Path) -> None:
    # 15000x15000 of one grey: a small file that passes the 250-megapixel guard.
    Image.new("L", (15000, 15000), 128).save(d / "in.png", optimize=True)


def exif_photo(d: Path) -> None:
    a = np.zeros((40, 24, 3), np.uint8)
    a[:, :12] = 255
    exif = Image.Exif()
    exif[0x0112] = 6
    Image.fromarray(a).save(d / "in.jpg", exif=exif, quality=95, icc_profile=_icc())


def _icc() -> bytes:
    import struct

    profile = bytearray(128)
    profile[:4] = struct.pack(">I", 128)
    profile[16:20] = b"RGB "
    profile[36:40] = b"acsp"
    return bytes(profile)


def tiff16(d: Path) -> None:
    from vitrail.cli._io import write_image

    rng = np.random.default_rng(1)
    a = rng.integers(0, 65535, (8, 8, 3), endpoint=True).astype(np.uint16)
    write_image(d / "in.tif", a.repeat(8, 0).repeat(8, 1))


def frames(d: Path, n=12, deep_at=None, size=(40, 64)) -> None:
    from vitrail.cli._io import write_image

    (d / "in").mkdir()
    rng = np.random.default_rng(2)
    h, w = size
    scene = rng.integers(0, 255, (h // 8 + 1, w // 4 + 1, 3), endpoint=True).astype(np.uint8)
    scene = scene.repeat(8, 0).repeat(8, 1)
    for i in range(1, n + 1):
        f = np.roll(scene, 2 * i, axis=1)[:h, :w].copy()
        if i == deep_at:
            f = f.astype(np.uint16) * 257
        write_image(d / "in" / f"f{i:02d}.png", f)


# --- checks ---------------------------------------------------------------------------------


def upright_with_profile(d: Path, err: str) -> str:
    with Image.open(d / "out.png") as im:
        if im.size != (40, 24):
            return f"output is {im.size}, not upright (40, 24)"
        if im.info.get("icc_profile") != _icc():
            return "ICC profile dropped"
    return ""


def sixteen_bit(d: Path, err: str) -> str:
    from vitrail.cli._io import read_image

    return "" if read_image(d / "out.tif").dtype == np.uint16 else "output came out 8-bit"


def has_resume(d: Path, err: str) -> str:
    return "" if "to go on from there: vitrail animate" in err or "nothing" in err else "no resume"


def capped(d: Path, err: str) -> str:
    return "" if "vitrail: note: --workers 64: using" in err else "no note of the cap"


def long_note(d: Path, err: str) -> str:
    return "" if "is a long job" in err else "no note beforehand"


def part_appeared(d: Path, proc) -> bool:
    return any(".part" in p.name for p in d.iterdir())


def one_worker_busy(d: Path, proc) -> bool:
    """Once a worker runs, kill it as the OOM killer would (the case's fault)."""
    workers = [p for p in _descendants(proc.pid) if _is_worker(p)]
    if len(workers) >= 2 and (d / "o").exists() and any((d / "o").glob("frame_*.png")):
        os.kill(workers[-1], signal.SIGKILL)
        return True
    return False


def _is_worker(pid: int) -> bool:
    """A pool worker: forked by the forkserver, so it and its parent run forkserver code."""
    parent = _parent(pid)
    return parent is not None and _runs_forkserver(pid) and _runs_forkserver(parent)


def _runs_forkserver(pid: int) -> bool:
    try:
        return b"forkserver" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def _parent(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return None


def _descendants(pid: int) -> list[int]:
    """Pids of every process below ``pid``: the helper tests/test_reliability.py uses."""
    sys.path.insert(0, str(HERE.parent / "tests"))
    from test_reliability import _descendants as below

    return below(pid)


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


# --- API cases -------------------------------------------------------------------------------


def api_short_colours(d: Path):
    from vitrail import Params, Pattern

    Pattern((8, 8), [0, 1], [[1, 1], [5, 5]], [[0.5]], None, Params())


def api_nan_colours(d: Path):
    import vitrail

    pattern = vitrail.Pattern((8, 8), [0, 1], [[1, 1], [5, 5]], [[np.nan], [1]], None, None)
    vitrail.mosaic_svg(pattern)


def api_misspelt(d: Path):
    import vitrail

    vitrail.Params(cell_sise=10)


def api_gl_thread(d: Path):
    import vitrail

    try:
        from vitrail import gl

        gl.device()
    except Exception as e:
        return f"skipped: no GL here ({type(e).__name__})"
    img = np.zeros((48, 48, 3), np.uint8)
    img[:, 24:] = 255
    params = vitrail.Params(cell_size=8, global_iterations=2, local_sweeps=1, backend="gl")
    errors = []

    def work():
        try:
            vitrail.optimize(img, params)
        except Exception as e:  # the thread's failure is the case's outcome
            errors.append(f"{type(e).__name__}: {e}")

    threads = [threading.Thread(target=work) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise RuntimeError(errors[0])
    return "ok in 2 threads"


def api_extra_fails(d: Path):
    """--svg fails after -o was written (a full disk), in-process."""
    from vitrail import _pattern
    from vitrail.cli import main

    photo(d)
    real = _pattern.write_atomic

    def full(path, data):
        if str(path).endswith("extra.svg"):
            raise OSError(28, "No space left on device", str(path))
        return real(path, data)

    import vitrail._svg

    vitrail._svg.write_atomic = full
    try:
        import contextlib
        import io

        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(
                [
                    "mosaic",
                    str(d / "in.png"),
                    "-o",
                    str(d / "out.png"),
                    "--svg",
                    str(d / "extra.svg"),
                    *FAST,
                ]
            )
    finally:
        vitrail._svg.write_atomic = real
    return code, next((line for line in err.getvalue().splitlines() if line.strip()), "")


# --- the battery -----------------------------------------------------------------------------


def cases() -> list[Case]:
    m = ["mosaic", "{d}/in.png", "-o", "{d}/out.png", *FAST]
    sites = [*m, "--sites", "{d}/sites.json"]
    return [
        Case("mosaic, ordinary run", m, photo, ("out.png",), (0,)),
        Case("-o names the input", ["mosaic", "{d}/in.png", "-o", "{d}/in.png", *FAST], photo),
        Case(
            "-o names the density map",
            [*m[:3], "{d}/d.png", *FAST, "--density", "{d}/d.png"],
            lambda d: (photo(d), photo(d, "d.png")),
        ),
        Case(
            "--svg names the density map",
            [*m, "--density", "{d}/d.png", "--svg", "{d}/d.png"],
            lambda d: (photo(d), photo(d, "d.png")),
        ),
        Case("--save-sites names -o", [*m, "--save-sites", "{d}/out.png"], photo),
        Case("--max-megapixels nan", [*m, "--max-megapixels", "nan"], photo),
        Case("--max-megapixels inf", [*m, "--max-megapixels", "inf"], photo),
        Case("layout: Infinity", sites, lambda d: layout(d, _set("x", float("inf"), 0))),
        Case("layout: integer beyond int64", sites, lambda d: layout(d, _set("x", 10**30, 0))),
        Case('layout: "energy": "high"', sites, lambda d: layout(d, _set("energy", "high"))),
        Case(
            "layout: non-UTF-8 bytes",
            sites,
            lambda d: layout(d, lambda x: json.dumps(x).encode().replace(b"mean", b"m\xe9an")),
        ),
        Case(
            "layout: nested 100000 deep",
            sites,
            lambda d: layout(d, lambda x: b"[" * 100000 + b"]" * 100000),
        ),
        Case("layout: float coordinate", sites, lambda d: layout(d, _set("x", 3.7, 0))),
        Case("layout: string coordinate", sites, lambda d: layout(d, _set("y", "3", 0))),
        Case("layout: boolean coordinate", sites, lambda d: layout(d, _set("x", True, 0))),
        Case("layout: version true", sites, lambda d: layout(d, _set("version", True))),
        Case("16-bit PNG, corrupt deflate data", m, deep16_corrupt),
        Case("input is a FIFO", m, lambda d: os.mkfifo(d / "in.png")),
        Case("input is /dev/zero", ["mosaic", "/dev/zero", "-o", "{d}/out.png", *FAST]),
        Case(
            "input is 200 MB of zeros",
            m,
            lambda d: open(d / "in.png", "wb").truncate(200 * 1024 * 1024),
        ),
        Case("15000x15000 PNG of a few hundred KB", m, huge_flat_png),
        Case(
            "--output-scale 16 on 2000x2000",
            [*m, "--output-scale", "16"],
            lambda d: photo(d, size=(2000, 2000)),
        ),
        Case(
            "--cell-size 2 on 2000x2000 (SIGTERM after 8 s)",
            ["mosaic", "{d}/in.png", "-o", "{d}/out.png", "--cell-size", "2"],
            lambda d: photo(d, size=(2000, 2000)),
            expect=(130,),
            signal_after=(signal.SIGTERM, 8.0),
            check=long_note,
        ),
        Case("-o with an unknown suffix", [*m[:3], "{d}/out.xyz", *FAST], photo),
        Case("-o in a missing folder", [*m[:3], "{d}/no/out.png", *FAST], photo),
        Case("-o under a file", [*m[:3], "{d}/in.png/out.png", *FAST], photo),
        Case("grey+alpha to BMP", [*m[:3], "{d}/out.bmp", *FAST], lambda d: photo(d, mode="LA")),
        Case(
            "--svg fails after -o was written (API, full disk)",
            [],
            outputs=("out.png",),
            expect=(1,),
            api=api_extra_fails,
        ),
        Case(
            "SIGTERM during the work",
            ["mosaic", "{d}/in.png", "-o", "{d}/out.png", "--cell-size", "4"],
            lambda d: photo(d, size=(2000, 2000)),
            expect=(130,),
            signal_after=(signal.SIGTERM, 4.0),
        ),
        Case(
            "SIGINT during the work",
            ["mosaic", "{d}/in.png", "-o", "{d}/out.png", "--cell-size", "4"],
            lambda d: photo(d, size=(2000, 2000)),
            expect=(130,),
            signal_after=(signal.SIGINT, 4.0),
        ),
        Case(
            "--density with --sites",
            [*sites, "--density", "{d}/in.png"],
            lambda d: layout(d, lambda x: None),
        ),
        Case(
            "density map of the wrong size, strength 1",
            [*m, "--density", "{d}/d.png", "--density-strength", "1"],
            lambda d: (photo(d), photo(d, "d.png", size=(20, 30))),
        ),
        Case("3x3 image, default border lead", m, lambda d: photo(d, size=(3, 3))),
        Case(
            "phone photo: EXIF orientation and ICC profile",
            ["mosaic", "{d}/in.jpg", "-o", "{d}/out.png", *FAST],
            exif_photo,
            ("out.png",),
            (0,),
            check=upright_with_profile,
        ),
        Case(
            "16-bit RGB TIFF",
            ["mosaic", "{d}/in.tif", "-o", "{d}/out.tif", *FAST],
            tiff16,
            ("out.tif",),
            (0,),
            check=sixteen_bit,
        ),
        Case(
            "animate: kill -9 with --workers 2, video out",
            [
                "animate",
                "{d}/in",
                "-o",
                "{d}/out.mp4",
                "--workers",
                "2",
                "--key-every",
                "2",
                "--cell-size",
                "3",
                "-q",
            ],
            frames,
            expect=(-9,),
            signal_after=(signal.SIGKILL, part_appeared),
        ),
        Case(
            "animate: a worker killed (OOM killer)",
            [
                "animate",
                "{d}/in",
                "-o",
                "{d}/o/",
                "--workers",
                "2",
                "--key-every",
                "2",
                "--cell-size",
                "4",
                "-q",
            ],
            frames,
            ("o",),
            (1,),
            signal_after=(None, one_worker_busy),
            check=has_resume,
        ),
        Case(
            "animate: --workers 64",
            [
                "animate",
                "{d}/in",
                "-o",
                "{d}/o/",
                "--workers",
                "64",
                "--key-every",
                "4",
                *FAST[:-1],
            ],
            frames,
            ("o",),
            (0,),
            check=capped,
        ),
        Case(
            "animate: --frames 1-100 on 12 frames",
            ["animate", "{d}/in", "-o", "{d}/o/", "--frames", "1-100", *FAST],
            frames,
        ),
        Case(
            "animate: mixed 8- and 16-bit frames",
            ["animate", "{d}/in", "-o", "{d}/o/", *FAST],
            lambda d: frames(d, deep_at=5),
        ),
        Case("API: Pattern with fewer colours than sites", [], api=api_short_colours),
        Case("API: mosaic_svg of NaN colours", [], api=api_nan_colours),
        Case("API: Params(cell_sise=10)", [], api=api_misspelt),
        Case("API: GL backend from two threads", [], expect=(0,), api=api_gl_thread),
    ]


# --- running ---------------------------------------------------------------------------------


def snapshot(d: Path) -> dict[str, str]:
    out = {}
    for p in d.rglob("*"):
        if p.is_file() and not p.is_symlink():
            out[str(p.relative_to(d))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def leftovers(d: Path) -> list[str]:
    return [str(p.relative_to(d)) for p in d.rglob("*") if ".part" in p.name or ".probe" in p.name]


def undecodable(d: Path, outputs: tuple[str, ...]) -> list[str]:
    bad = []
    for name in outputs:
        for p in [d / name] if (d / name).is_file() else sorted((d / name).glob("*")):
            if not p.is_file():
                continue
            try:
                if p.suffix in (".json",):
                    json.loads(p.read_text())
                elif p.suffix in (".svg",):
                    import xml.etree.ElementTree as ET

                    ET.parse(p)
                elif p.suffix not in (".mp4",):
                    with Image.open(p) as im:
                        im.load()
            except Exception as e:  # a half-written output is what this looks for
                bad.append(f"{p.name} does not decode ({type(e).__name__})")
    return bad


def first_line(text: str) -> str:
    """vitrail's own first line (an error, a note); else the first line of stderr."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    own = [line for line in lines if line.startswith("vitrail") and ": " in line]
    return (own or lines or [""])[0]


def run_case(case: Case, timeout: float) -> Row:
    with tempfile.TemporaryDirectory(prefix="vitrail-rel-") as tmp:
        d = Path(tmp)
        if case.api is not None:
            return run_api(case, d)
        if case.setup is not None:
            case.setup(d)
        before = snapshot(d)
        argv = [a.replace("{d}", tmp) for a in case.argv]
        env = dict(os.environ, PYTHONPATH=str(HERE.parent / "engine"))
        proc = subprocess.Popen(
            [*VITRAIL, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp
        )
        hang, below = False, []
        if case.signal_after is not None:
            sig, when = case.signal_after
            end = time.monotonic() + timeout
            while time.monotonic() < end and proc.poll() is None:
                ready = when(d, proc) if callable(when) else time.monotonic() > end - timeout + when
                if ready:
                    below = _descendants(proc.pid)
                    if sig is not None:
                        proc.send_signal(sig)
                    break
                time.sleep(0.1)
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            hang = True
            for pid in _descendants(proc.pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
            proc.kill()
            out, err = proc.communicate()
        code = proc.returncode
        err = err.decode(errors="replace")
        lost = []
        if case.signal_after and case.signal_after[0] == signal.SIGKILL:
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and any(_alive(p) for p in below):
                time.sleep(0.2)
            lost += [f"process {p} outlived the run" for p in below if _alive(p)]
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and leftovers(d):
                time.sleep(0.2)
        after = snapshot(d)
        for name, digest in before.items():
            if any(name == o or name.startswith(o + "/") for o in case.outputs):
                continue
            if after.get(name) != digest:
                lost.append(f"{name} {'changed' if name in after else 'went away'}")
        lost += [f"{name} left behind" for name in leftovers(d)]
        lost += undecodable(d, case.outputs)
        if case.check is not None and code in case.expect:
            problem = case.check(d, err)
            if problem:
                lost.append(problem)
        outcome = f"exit {code}: {first_line(err).replace(tmp, '…')}"[:150]
        return Row(case.name, outcome, "Traceback" in err, hang, lost, code in case.expect)


def run_api(case: Case, d: Path) -> Row:
    import traceback

    try:
        result = case.api(d)
    except Exception as e:
        where = traceback.extract_tb(e.__traceback__)[-1]
        inside_vitrail = "vitrail" in where.filename
        kind = type(e).__name__
        clear = kind in ("SiteError", "ParamError", "ImageError")
        return Row(
            case.name,
            f"raises {kind}: {e}"[:150],
            not clear and inside_vitrail,
            False,
            [],
            clear and 0 not in case.expect,
        )
    if isinstance(result, tuple):
        code, line = result
        lost = [f"{n} left behind" for n in leftovers(d)]
        if not (d / "out.png").exists():
            lost.append("out.png lost")
        return Row(
            case.name,
            f"exit {code}: {line.replace(str(d), '…')}"[:150],
            False,
            False,
            lost,
            code in case.expect,
        )
    return Row(case.name, str(result), False, False, [], 0 in case.expect)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="run the cases whose name holds this")
    parser.add_argument("--timeout", type=float, default=90.0, help="seconds a case may take")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE.parent / "engine"))
    rows = []
    for case in cases():
        if args.only and args.only not in case.name:
            continue
        started = time.perf_counter()
        row = run_case(case, args.timeout)
        rows.append(row)
        mark = "ok " if not (row.traceback or row.hang or row.lost) and row.intended else "BAD"
        print(f"{mark} {time.perf_counter() - started:5.1f} s  {row.name}: {row.outcome}")
        for problem in row.lost:
            print(f"        {problem}")
    clean = [r for r in rows if not (r.traceback or r.hang or r.lost)]
    lines = [
        "# Reliability (issue 16)",
        "",
        f"{len(rows)} cases: {len(clean)} clean (no traceback, no hang, nothing lost or "
        f"half-written); {sum(r.traceback for r in rows)} tracebacks, "
        f"{sum(r.hang for r in rows)} hangs, {sum(bool(r.lost) for r in rows)} with something "
        f"lost or half-written; {sum(not r.intended for r in rows)} with another exit code "
        "than intended. `bench/bench_reliability.py`, this machine.",
        "",
        "| case | outcome (exit code: vitrail's first line on stderr) | traceback | hang "
        "| lost or half-written |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        outcome = r.outcome.replace("|", "\\|")
        lost = "; ".join(r.lost).replace("|", "\\|") or "no"
        lines.append(
            f"| {r.name} | {outcome} | {'yes' if r.traceback else 'no'} "
            f"| {'yes' if r.hang else 'no'} | {lost} |"
        )
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT}")
    return 0 if len(clean) == len(rows) and all(r.intended for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
