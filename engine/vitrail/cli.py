"""The ``vitrail`` command line: one more host of the engine.

Every parameter option is generated from :data:`vitrail.SCHEMA`.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from importlib import resources
from pathlib import Path

from . import _mosaic
from ._budget import (
    LONG_JOB_SECONDS,
    Budget,
    available_memory,
    estimate,
    format_bytes,
    format_seconds,
)
from ._io import (
    DEFAULT_MAX_MEGAPIXELS,
    RASTER_SUFFIXES,
    check_encodable,
    check_output_path,
    load_image,
    probe_image,
    read_image,
    write_image,
)
from ._pattern import Pattern, SiteError
from ._pixels import ImageError
from ._progress import Cancelled
from ._render import check_glass_shows
from ._schema import SCHEMA, Param, ParamError, Params

__all__ = ["main", "build_parser"]


class CliError(Exception):
    """A problem the user can fix; printed without a traceback."""


def _option(p: Param) -> str:
    return "--" + p.name.replace("_", "-")


def _describe(p: Param) -> str:
    text = f"{p.label}: {p.help}"
    if p.kind in ("int", "float"):
        unit = f" {p.unit}" if p.unit else ""
        text += f" [{p.minimum:g} to {p.maximum:g}{unit}; default {p.default:g}]"
    elif p.kind == "choice":
        text += " " + "; ".join(f"{c.nick}: {c.help}" for c in p.choices)
        text += f" [default {p.default}]"
    else:
        text += f" [default {p.default}]"
    return text.replace("%", "%%")


def add_schema_options(
    parser: argparse.ArgumentParser, *, skip_groups: tuple[str, ...] = ()
) -> None:
    """One option per schema parameter; unset options stay unset (SUPPRESS).

    ``skip_groups`` leaves out parameters that mean nothing for the command (a still
    image has no key frames).
    """
    groups = {}
    for p in SCHEMA:
        if p.group in skip_groups:
            continue
        if p.group not in groups:
            groups[p.group] = parser.add_argument_group(f"{p.group} options")
        g = groups[p.group]
        kw = {"dest": p.name, "default": argparse.SUPPRESS, "help": _describe(p)}
        if p.kind == "bool":
            g.add_argument(_option(p), action=argparse.BooleanOptionalAction, **kw)
        elif p.kind == "choice":
            g.add_argument(_option(p), choices=p.nicks, **kw)
        elif p.kind == "int":
            g.add_argument(_option(p), type=int, metavar="N", **kw)
        elif p.kind == "float":
            g.add_argument(_option(p), type=float, metavar="X", **kw)
        else:
            g.add_argument(_option(p), metavar="#RRGGBB", **kw)


def _given(args: argparse.Namespace) -> dict:
    return {p.name: getattr(args, p.name) for p in SCHEMA if hasattr(args, p.name)}


class ProgressBar:
    """A one-line progress bar on stderr (stage lines only when stderr is not a terminal)."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.stage = None
        self.start = time.perf_counter()

    def __call__(self, stage: str, fraction: float) -> None:
        if self.quiet:
            return
        if self.tty:
            bar = "#" * int(fraction * 30)
            sys.stderr.write(f"\r{stage:<14} [{bar:<30}] {fraction * 100:5.1f}%")
            sys.stderr.flush()
        elif stage != self.stage:
            sys.stderr.write(f"{stage}...\n")
        self.stage = stage

    def done(self) -> None:
        if not self.quiet and self.tty:
            elapsed = time.perf_counter() - self.start
            sys.stderr.write(f"\rdone in {elapsed:.1f} s" + " " * 40 + "\n")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _check_output(path: Path, inputs: list[Path], suffixes: set[str] | None = None) -> None:
    """Refuse an output that names an input, has an unknown suffix (``suffixes``; None:
    any) or cannot be written where it is: all before any work."""
    for src in inputs:
        if _same_file(path, src) or path.resolve() == src.resolve():
            raise CliError(f"refusing to overwrite the input file {src}; choose another output")
    check_output_path(path, suffixes)


def _check_distinct(outputs: dict[str, Path]) -> None:
    """Two outputs with one name would leave only the last one written, under a name
    that promises the other."""
    flags = list(outputs)
    for k, a in enumerate(flags):
        for b in flags[k + 1 :]:
            pa, pb = outputs[a], outputs[b]
            if _same_file(pa, pb) or pa.resolve() == pb.resolve():
                raise CliError(f"{a} and {b} both name {pa}; give each its own name")


def finite_positive(text: str) -> float:
    """argparse type: a finite number above 0 (``nan`` and ``inf`` are no limit at all)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text} is not a finite number above 0")
    return value


def check_memory(budget: Budget, max_memory: float | None, workers: int = 1) -> None:
    """Refuse a job whose estimated memory exceeds what is available, before it starts,
    naming the option that brings it down (see :mod:`vitrail._budget`)."""
    room = available_memory() if max_memory is None else int(max_memory * 1e9)
    if room is None:
        return
    need = budget.bytes * workers
    if need <= room:
        return
    where = "--max-memory" if max_memory is not None else "available"
    head = (
        f"this job needs about {format_bytes(need)} of memory but {format_bytes(room)} is "
        f"{'allowed (--max-memory)' if where == '--max-memory' else 'available'}"
    )
    fixed = budget.bytes - {"input": budget.input_bytes, "cells": budget.cell_bytes,
                            "output": budget.output_bytes}[budget.biggest()]  # fmt: skip
    spare = room / workers - fixed
    if workers > 1 and budget.bytes <= room:
        fix = f"give fewer --workers (at most {max(1, room // budget.bytes)} fit)"
    elif budget.biggest() == "output":
        scale = math.sqrt(
            max(spare, 0) / (budget.output_bytes / budget.output_pixels) / budget.pixels
        )
        fix = f"{budget.output_pixels / 1e6:,.0f} megapixels out; lower --output-scale" + (
            f" to {math.floor(scale * 10) / 10:g} or less" if scale >= 0.1 else ""
        )
    elif budget.biggest() == "cells":
        cells = int(max(spare, 0) / (budget.cell_bytes / budget.cells))
        fix = f"{budget.cells:,} cells; raise --cell-size (or lower --cells)" + (
            f" to at most about {cells:,} cells" if cells > 0 else ""
        )
    else:
        fix = f"{budget.pixels / 1e6:,.0f} megapixels in; use a smaller image"
    raise CliError(f"{head} ({fix}; --max-memory overrides the estimate); nothing was written")


def note_long_job(budget: Budget, quiet: bool, frames: int = 1) -> None:
    """Say beforehand when a job will take long (``--cell-size 2`` on a large photo)."""
    seconds = budget.seconds * frames
    if quiet or seconds < LONG_JOB_SECONDS:
        return
    print(
        f"vitrail: note: {budget.cells:,} cells on {budget.pixels / 1e6:.1f} megapixels is a "
        f"long job ({format_seconds(seconds)} on one core, about {format_bytes(budget.bytes)} "
        "of memory); a larger --cell-size (or fewer --cells) is much faster",
        file=sys.stderr,
    )


class _Written:
    """Which outputs a run has replaced, read from the files themselves.

    A file counts as written when its identity (inode, time, size) differs from the one
    it had before the run, so what is reported stays true whenever the run stopped, even
    between the rename and the next line of Python.
    """

    def __init__(self, outputs: dict[str, Path]) -> None:
        self.outputs = outputs
        self.before = {flag: _identity(path) for flag, path in outputs.items()}

    def flags(self) -> list[str]:
        return [
            flag
            for flag, path in self.outputs.items()
            if (now := _identity(path)) is not None and now != self.before[flag]
        ]

    def summary(self) -> str:
        done = self.flags()
        if not done:
            return "nothing was written"
        wrote = ", ".join(str(self.outputs[f]) for f in done)
        rest = [str(self.outputs[f]) for f in self.outputs if f not in done]
        return f"wrote {wrote}" + (f"; not written: {', '.join(rest)}" if rest else "")


def _identity(path: Path):
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size)


_DTYPES = {1: "uint8", 2: "uint16", 4: "float32"}


def run_mosaic(args: argparse.Namespace) -> int:
    src = Path(args.input)
    out = Path(args.output)
    if args.sites and args.density:
        raise CliError(
            "--density does nothing with --sites: the layout's sites are refined where they "
            "are, not placed again; drop --density, or --sites to place new sites"
        )
    inputs = [src] + [Path(p) for p in (args.sites, args.density) if p]
    outputs = {"-o": out}
    for flag, value in (("--svg", args.svg), ("--pattern", args.pattern),
                        ("--save-sites", args.save_sites)):  # fmt: skip
        if value:
            outputs[flag] = Path(value)
    # Everything that can be known before the work is checked before it: the files, the
    # outputs, the parameters, the sizes and the memory.
    header = probe_image(src, args.max_megapixels)
    for flag, target in outputs.items():
        _check_output(target, inputs, RASTER_SUFFIXES | {".svg"} if flag == "-o" else None)
    _check_distinct(outputs)
    if out.suffix.lower() != ".svg":
        check_encodable(out, _DTYPES[header.bytes_per_sample], header.channels)
    given = _given(args)
    layout = Pattern.load(args.sites) if args.sites else None
    params = layout.params.replace(**given) if layout else Params(**given)
    size = (header.height, header.width)
    if layout is not None and tuple(layout.shape) != size:
        raise ImageError(
            f"{src} is {header.width}x{header.height} but the site layout {args.sites} was "
            f"made for {layout.shape[1]}x{layout.shape[0]}; use the image the sites belong to"
        )
    extra = 0
    if args.density:
        dh = probe_image(args.density, args.max_megapixels)
        if (dh.height, dh.width) != size:
            raise ImageError(
                f"the density map {args.density} is {dh.width}x{dh.height} but {src} is "
                f"{header.width}x{header.height}; give a density map of the same size"
            )
        extra = dh.decoded_bytes
    check_glass_shows(size, params)
    budget = estimate(
        header.width,
        header.height,
        params,
        decoded_bytes=header.decoded_bytes + extra,
        cells=len(layout) if layout is not None else None,
    )
    check_memory(budget, args.max_memory)
    note_long_job(budget, args.quiet)

    written = _Written(outputs)
    bar = ProgressBar(args.quiet)
    try:
        picture = load_image(src, args.max_megapixels)
        image = picture.pixels
        if layout is not None:
            pattern = _mosaic.refine(image, layout, params, progress=bar)
        else:
            density = read_image(args.density, args.max_megapixels) if args.density else None
            pattern = _mosaic.optimize(image, params, density=density, progress=bar)
        bar("rendering", 0.0)
        icc = picture.icc_profile

        def main_output() -> None:
            if out.suffix.lower() == ".svg":
                _write_svg(out, pattern, params, cutting=False)
            else:
                write_image(out, _mosaic.render(pattern, params, like=image), icc_profile=icc)

        steps = {
            "-o": main_output,
            "--svg": lambda: _write_svg(outputs["--svg"], pattern, params, cutting=False),
            "--pattern": lambda: _write_svg(outputs["--pattern"], pattern, params, cutting=True),
            "--save-sites": lambda: pattern.save(outputs["--save-sites"]),
        }
        failed = []
        for flag in outputs:
            try:
                steps[flag]()
            except (OSError, ImageError) as e:
                if flag == "-o":
                    raise
                why = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
                failed.append(f"{flag} {outputs[flag]} ({why})")
    except Terminated:
        bar.done()
        print(f"\nvitrail: terminated; {written.summary()}", file=sys.stderr)
        return 130
    except (KeyboardInterrupt, Cancelled):
        bar.done()
        print(f"\nvitrail: interrupted; {written.summary()}", file=sys.stderr)
        return 130
    except MemoryError:
        print(f"\nvitrail: error: {_OUT_OF_MEMORY}; {written.summary()}", file=sys.stderr)
        return 1
    except OSError as e:
        print(f"\nvitrail: error: {_reason(e)}; {written.summary()}", file=sys.stderr)
        return 1
    bar.done()
    if failed:
        print(
            f"\nvitrail: error: could not write {'; '.join(failed)}; {written.summary()}",
            file=sys.stderr,
        )
        return 1
    if not args.quiet:
        print(f"wrote {out} ({len(pattern)} cells)")
    return 0


_OUT_OF_MEMORY = (
    "not enough memory for this image (the engine needs about 150 bytes a pixel); use a "
    "smaller image or fewer cells"
)


def _reason(e: BaseException) -> str:
    """An OSError as ``path: reason``, naming the file the user gave."""
    if isinstance(e, OSError) and e.strerror:
        return f"{e.filename}: {e.strerror}" if e.filename else e.strerror
    return str(e)


def _write_svg(path: Path, pattern: Pattern, params: Params, *, cutting: bool) -> None:
    from . import _svg

    if cutting:
        _svg.save_cutting_pattern_svg(path, pattern, params)
    else:
        _svg.save_mosaic_svg(path, pattern, params)


def run_demo(args: argparse.Namespace) -> int:
    sample = resources.files("vitrail") / "data" / "chelsea.png"
    out = Path(args.output)
    _check_output(out, [], RASTER_SUFFIXES)
    check_encodable(out, "uint8", 3)
    with resources.as_file(sample) as path:
        image = read_image(path)
    bar = ProgressBar(args.quiet)
    params = Params(**_given(args))
    result = _mosaic.stained_glass(image, params, progress=bar)
    write_image(out, result)
    bar.done()
    print(f"wrote the stained-glass mosaic of the bundled sample photo to {out.resolve()}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vitrail",
        description="Voronoi stained-glass mosaics of photographs (Dobashi et al.).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    m = sub.add_parser("mosaic", help="make the mosaic of one image")
    m.add_argument("input", help="image file (PNG, TIFF, JPEG, WebP, BMP; 8 or 16 bit)")
    m.add_argument(
        "-o",
        "--output",
        required=True,
        help="output file; the type follows the suffix (.png .tif .jpg .webp .svg)",
    )
    m.add_argument(
        "--density",
        metavar="IMAGE",
        help="grey image of the same size: cells are smaller where it is bright",
    )
    m.add_argument(
        "--sites", metavar="JSON", help="start from this site layout (edited by hand) and refine it"
    )
    m.add_argument("--save-sites", metavar="JSON", help="also save the final site layout")
    m.add_argument("--svg", metavar="SVG", help="also write the mosaic as SVG")
    m.add_argument(
        "--pattern",
        metavar="SVG",
        help="also write a numbered cutting pattern with a glass colour legend",
    )
    m.add_argument(
        "--max-megapixels",
        type=finite_positive,
        default=DEFAULT_MAX_MEGAPIXELS,
        help="refuse larger images (decompression-bomb guard) [%(default)s]",
    )
    add_memory_option(m)
    m.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_schema_options(m, skip_groups=("animation",))
    m.set_defaults(run=run_mosaic)

    d = sub.add_parser("demo", help="make the mosaic of a bundled sample photo")
    d.add_argument("-o", "--output", default="vitrail-demo.png", help="[%(default)s]")
    d.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_schema_options(d, skip_groups=("animation",))
    d.set_defaults(run=run_demo)

    from . import _cli_animate  # imports this module, so it is loaded only now

    _cli_animate.add_parser(sub)
    return parser


def add_memory_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--max-memory",
        type=finite_positive,
        metavar="GB",
        default=None,
        help="refuse jobs estimated to need more memory than this, in GB [the memory "
        "available when the job starts]",
    )


class Terminated(KeyboardInterrupt):
    """SIGTERM (a job queue cancelling the task, ``kill``): cleaned up like Ctrl-C."""


def _terminate_as_interrupt():
    def handler(signum, frame):
        raise Terminated

    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        return None


def main(argv: list[str] | None = None) -> int:
    """Run the ``vitrail`` command; returns the exit status.

    0: done; 1: it failed while running (a file could not be written, out of memory, a
    worker died); 2: what was asked cannot work (a bad option, file or parameter: the
    message says what to change); 130: interrupted (Ctrl-C, SIGTERM).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    previous = _terminate_as_interrupt()
    try:
        return args.run(args)
    except (ParamError, SiteError, ImageError, CliError) as e:
        print(f"\nvitrail: error: {e}", file=sys.stderr)
        return 2
    except Cancelled:
        print("\nvitrail: cancelled; nothing was written", file=sys.stderr)
        return 130
    except Terminated:
        print("\nvitrail: terminated; nothing was written", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("\nvitrail: interrupted; nothing was written", file=sys.stderr)
        return 130
    except MemoryError:
        print(f"\nvitrail: error: {_OUT_OF_MEMORY}; nothing was written", file=sys.stderr)
        return 1
    except OSError as e:
        print(f"\nvitrail: error: {_reason(e)}", file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    # Run as ``python -m vitrail.cli``, this file is ``__main__``, and _cli_animate imports
    # ``vitrail.cli`` a second time: its CliError would not be this one's.  So the package's
    # own module runs the command.
    from vitrail.cli import main as package_main

    sys.exit(package_main())
