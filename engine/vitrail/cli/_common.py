"""What the command line's commands share: errors, messages, the progress display, the
memory checks and the options every command takes.  No numpy here either."""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time

from ..schema import GROUP_TITLES, SCHEMA, Param, option_name
from ._budget import (
    LONG_JOB_SECONDS,
    Budget,
    available_memory,
    format_bytes,
    format_seconds,
)
from ._defaults import DEFAULT_MAX_MEGAPIXELS

log = logging.getLogger("vitrail")


class CliError(Exception):
    """A problem the user can fix; printed without a traceback."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (a job queue cancelling the task, ``kill``): cleaned up like Ctrl-C."""


# --- messages ----------------------------------------------------------------------------

# Whether a progress bar has drawn on the terminal's current line (``\r``, no newline):
# a message then starts a line of its own; otherwise it starts where it is, so that an
# error is one line, with no empty line before it.
_line_open = False


def say(text: str) -> None:
    """Print one message (``vitrail: error: ...``, ``vitrail: note: ...``) on stderr."""
    global _line_open
    if _line_open:
        sys.stderr.write("\n")
        _line_open = False
    print(text, file=sys.stderr)


class _SayHandler(logging.Handler):
    """The ``vitrail`` logger's records, through :func:`say` (to the stderr of the moment)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            say(self.format(record))
        except Exception:  # a log line must never stop the work
            self.handleError(record)


def _configure_logging(verbose: bool):
    """Send the ``vitrail`` logger's records to stderr: INFO and above with ``-v``, else
    warnings only (as Python prints them unconfigured).  Returns the undo."""
    logger = logging.getLogger("vitrail")
    handler = _SayHandler()
    handler.setFormatter(logging.Formatter("%(message)s"))
    before = (logger.level, logger.propagate)
    logger.addHandler(handler)
    logger.setLevel(logging.INFO if verbose else logging.WARNING)
    logger.propagate = False

    def undo() -> None:
        logger.removeHandler(handler)
        logger.level, logger.propagate = before

    return undo


# --- options from the schema -------------------------------------------------------------


def _option(p: Param) -> str:
    return "--" + option_name(p.name)


def _number(p: Param, value) -> str:
    """An int parameter's bound as an integer (2147483647, not 2.14748e+09)."""
    return str(int(value)) if p.kind == "int" else f"{value:g}"


def _sentence(text: str) -> str:
    return text.rstrip().rstrip(".")


def _describe(p: Param) -> str:
    text = f"{p.label}: {p.help}"
    if p.kind in ("int", "float"):
        unit = f" {p.unit}" if p.unit else ""
        text += (
            f" [{_number(p, p.minimum)} to {_number(p, p.maximum)}{unit}; "
            f"default {_number(p, p.default)}]"
        )
    elif p.kind == "choice":
        # Each choice's help is a sentence of its own; joined, they read as one list.
        text += " " + "; ".join(f"{c.nick}: {_sentence(c.help)}" for c in p.choices) + "."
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
            groups[p.group] = parser.add_argument_group(GROUP_TITLES[p.group])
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


# --- progress ----------------------------------------------------------------------------


class ProgressBar:
    """A one-line progress bar on stderr (stage lines only when stderr is not a terminal).

    It also clocks the stages (:meth:`times`) for ``-v``.  For a batch, :meth:`item`
    starts the next input: the bar then reads ``[2/5] local step``, and where stderr is no
    terminal one line names each input instead of a line a stage.
    """

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.stage = None
        self.start = time.perf_counter()
        self.prefix = ""
        self.batch = False
        self._clock: dict[str, float] = {}
        self._since = self.start

    def item(self, number: int, total: int, name: str) -> None:
        """The batch moves on to input ``number`` of ``total`` (called ``name``)."""
        global _line_open
        self.batch = True
        self.prefix = f"[{number}/{total}] "
        self.stage = None
        self._clock = {}
        self._since = time.perf_counter()
        if not self.quiet and not self.tty:
            sys.stderr.write(f"{self.prefix}{name}...\n")

    def mark(self, stage: str) -> None:
        """Start clocking ``stage`` (time up to now goes to the stage before)."""
        now = time.perf_counter()
        if self.stage is not None:
            self._clock[self.stage] = self._clock.get(self.stage, 0.0) + now - self._since
        self._since = now
        self.stage = stage

    def times(self) -> dict[str, float]:
        """Seconds per stage so far (of the current input, in a batch), in stage order."""
        self.mark(self.stage)
        return dict(self._clock)

    def __call__(self, stage: str, fraction: float) -> None:
        global _line_open
        changed = stage != self.stage
        if changed:
            self.mark(stage)
        if self.quiet:
            return
        if self.tty:
            bar = "#" * int(fraction * 30)
            sys.stderr.write(f"\r{self.prefix}{stage:<14} [{bar:<30}] {fraction * 100:5.1f}%")
            sys.stderr.flush()
            _line_open = True
        elif changed and not self.batch:
            sys.stderr.write(f"{stage}...\n")

    def clear(self) -> None:
        """Wipe the bar's line, so that a line on stdout can take it."""
        global _line_open
        if _line_open and self.tty:
            sys.stderr.write("\r" + " " * 60 + "\r")
            sys.stderr.flush()
            _line_open = False

    def done(self) -> None:
        global _line_open
        if not self.quiet and self.tty:
            elapsed = time.perf_counter() - self.start
            sys.stderr.write(f"\rdone in {elapsed:.1f} s" + " " * 40 + "\n")
            _line_open = False


def format_times(times: dict[str, float]) -> str:
    """``2.1 s: initial sites 0.1 s, global step 0.5 s, ...`` for ``-v``."""
    total = sum(times.values())
    parts = ", ".join(f"{stage} {seconds:.2f} s" for stage, seconds in times.items())
    return f"{total:.2f} s: {parts}"


# --- checks shared by the commands -------------------------------------------------------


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
    naming the option that brings it down (see :mod:`vitrail.cli._budget`)."""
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
    say(
        f"vitrail: note: {budget.cells:,} cells on {budget.pixels / 1e6:.1f} megapixels is a "
        f"long job ({format_seconds(seconds)} on one core, about {format_bytes(budget.bytes)} "
        "of memory); a larger --cell-size (or fewer --cells) is much faster"
    )


_OUT_OF_MEMORY = (
    "not enough memory for this image (the engine needs about 150 bytes a pixel); use a "
    "smaller image or fewer cells"
)


def _reason(e: BaseException) -> str:
    """An OSError as ``path: reason``, naming the file the user gave."""
    if isinstance(e, OSError) and e.strerror:
        return f"{e.filename}: {e.strerror}" if e.filename else e.strerror
    return str(e)


# --- the parser --------------------------------------------------------------------------


def add_memory_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--max-memory",
        type=finite_positive,
        metavar="GB",
        default=None,
        help="refuse jobs estimated to need more memory than this, in GB [default: the "
        "memory available when the job starts]",
    )


def add_max_megapixels(parser: argparse.ArgumentParser, what: str = "images") -> None:
    parser.add_argument(
        "--max-megapixels",
        type=finite_positive,
        metavar="X",
        default=DEFAULT_MAX_MEGAPIXELS,
        help=f"refuse {what} of more than X megapixels (decompression-bomb guard) "
        f"[default {DEFAULT_MAX_MEGAPIXELS:g}]",
    )


def add_png_compression(parser: argparse.ArgumentParser) -> None:
    """``--png-compression``: how 8-bit PNG outputs are compressed (the keys of
    :data:`vitrail.cli._io.PNG_COMPRESSION`, not imported here: ``--help`` loads no numpy)."""
    parser.add_argument(
        "--png-compression",
        choices=("fast", "small"),
        default="fast",
        help="8-bit PNG output: fast (about 3x faster to write than zlib's usual level 6, "
        "files 8-14%% larger) or small (zlib level 9, as GIMP writes: 3-5%% smaller "
        "than level 6, several times slower) [default %(default)s]",
    )


def add_output_options(parser: argparse.ArgumentParser) -> None:
    """``-q`` and ``-v``, the same on every command."""
    parser.add_argument(
        "-q", "--quiet", action="store_true", help="no progress bar and no closing line"
    )
    parser.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="say which backend runs, how many cells each image has and where the time went",
    )
