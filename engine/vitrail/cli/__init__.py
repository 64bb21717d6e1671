"""The ``vitrail`` command line: one more host of the engine, beside GIMP and Blender.

Every parameter option is generated from :data:`vitrail.SCHEMA`.  The package holds the
parser and the exit codes (here), what the commands share (:mod:`._common`: messages, the
progress display, memory checks), the commands (:mod:`.mosaic`, :mod:`.animate`, loaded only
when one runs, so ``vitrail --version`` and ``--help`` import no numpy) and the files they
read and write (:mod:`._io` images, :mod:`._sequence` frames and videos, :mod:`._tiff16`,
:mod:`._budget` the memory estimate, :mod:`._janitor` temporary files of killed runs).  It
reaches the engine through ``vitrail``'s public names where it can.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import signal
import sys

from .. import Cancelled, __version__
from ..schema import ParamError
from . import _common
from ._common import (
    _OUT_OF_MEMORY,
    CliError,
    Terminated,
    _configure_logging,
    _reason,
    add_max_megapixels,
    add_memory_option,
    add_output_options,
    add_png_compression,
    add_schema_options,
    say,
)

__all__ = ["build_parser", "main", "console"]


def _runs(module: str, function: str):
    """``args.run`` of a command: its module is imported only when the command runs."""

    def run(args: argparse.Namespace) -> int:
        return getattr(importlib.import_module(f"{__package__}.{module}"), function)(args)

    return run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vitrail",
        description="Voronoi stained-glass mosaics of photographs (Dobashi et al.).",
    )
    parser.add_argument("--version", action="version", version=f"vitrail {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    m = sub.add_parser(
        "mosaic",
        help="make the mosaic of one image or of several",
        description="Make the stained-glass mosaic of each input image.  Several inputs "
        "are done in one process (much faster than one run each); every output is checked "
        "before the first one starts, and the batch stops at the first input that fails, "
        "saying which outputs were written.",
    )
    m.add_argument(
        "inputs",
        nargs="+",
        metavar="IN",
        help="image file (PNG, TIFF, JPEG, WebP, BMP; 8 or 16 bit), or - to read one image "
        "from standard input",
    )
    m.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT",
        help="output file; the type follows the suffix (.png .tif .jpg .webp .svg); - for "
        "standard output (type from --format); for several inputs an existing folder, or a "
        "name ending in /, or a template such as 'out/{stem}-glass.png' ({stem} {name} "
        "{suffix} {index})",
    )
    m.add_argument(
        "--format",
        choices=("png", "tif", "jpg", "webp", "bmp", "svg"),
        help="type of the output where no file suffix names it: -o - and output folders "
        "[default png]",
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
    add_png_compression(m)
    add_max_megapixels(m)
    add_memory_option(m)
    add_output_options(m)
    add_schema_options(m, skip_groups=("animation",))
    m.set_defaults(run=_runs("mosaic", "run_mosaic"))

    d = sub.add_parser("demo", help="make the mosaic of a bundled sample photo")
    d.add_argument(
        "-o", "--output", metavar="OUT", default="vitrail-demo.png", help="[default %(default)s]"
    )
    add_png_compression(d)
    add_output_options(d)
    add_schema_options(d, skip_groups=("animation",))
    d.set_defaults(run=_runs("mosaic", "run_demo"))

    from . import animate  # its parser; its work imports the engine only when it runs

    animate.add_parser(sub)
    return parser


# --- running -----------------------------------------------------------------------------


def _terminate_as_interrupt():
    def handler(signum, frame):
        raise Terminated

    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        return None


def _user_errors() -> tuple[type[BaseException], ...]:
    # Loaded here, not at the top: their modules import numpy (and a command that raised
    # one has loaded them already).
    from .. import ImageError, SiteError

    return (ParamError, SiteError, ImageError, CliError)


def main(argv: list[str] | None = None) -> int:
    """Run the ``vitrail`` command; returns the exit status.

    0: done; 1: it failed while running (a file could not be written, out of memory, a
    worker died); 2: what was asked cannot work (a bad option, file or parameter: the
    message says what to change); 130: interrupted (Ctrl-C, SIGTERM).
    """
    _common._line_open = False  # no progress line is open yet
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    undo_logging = _configure_logging(getattr(args, "verbose", False))
    previous = _terminate_as_interrupt()
    try:
        return args.run(args)
    except Cancelled:
        say("vitrail: cancelled; nothing was written")
        return 130
    except Terminated:
        say("vitrail: terminated; nothing was written")
        return 130
    except KeyboardInterrupt:
        say("vitrail: interrupted; nothing was written")
        return 130
    except MemoryError:
        say(f"vitrail: error: {_OUT_OF_MEMORY}; nothing was written")
        return 1
    except OSError as e:
        say(f"vitrail: error: {_reason(e)}")
        return 1
    except Exception as e:
        if not isinstance(e, _user_errors()):
            raise
        say(f"vitrail: error: {e}")
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        undo_logging()


def console(argv: list[str] | None = None) -> int:
    """The ``vitrail`` script and ``python -m vitrail``: :func:`main`, in a process that
    ends when it returns.

    Everything was written and closed by then, so the objects still alive (numba's loaded
    loops leave some 125 000) are frozen out of the cycle collector first: the interpreter's
    shutdown then skips the full collections it would run over them: 0.05-0.08 s from the
    return to the end of the process against 0.19-0.30 s, measured on a 2-core machine.
    Tests and hosts that call :func:`main` in a process that goes on keep their collector
    as it was.
    """
    try:
        return main(argv)
    finally:
        gc.freeze()
