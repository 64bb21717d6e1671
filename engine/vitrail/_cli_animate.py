"""``vitrail animate``: stained glass of an image sequence or a video (section 6).

Frames are numbered from 1, as Blender and ffmpeg number image sequences.  Registered
by :func:`vitrail.cli.build_parser`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from ._animate import Animator, KeyFrames
from ._io import DEFAULT_MAX_MEGAPIXELS
from ._progress import Cancelled
from ._schema import Params
from ._sequence import (
    DEFAULT_RATE,
    ImageSequence,
    ImageSequenceWriter,
    open_frames,
    open_writer,
    rate_of,
)
from .cli import CliError, ProgressBar, _check_output, _given, add_schema_options

__all__ = ["add_parser", "run_animate"]

#: Number of the first frame of the input.
FIRST = 1


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add the ``animate`` subcommand to the ``vitrail`` parser."""
    a = sub.add_parser(
        "animate",
        help="make the stained-glass animation of an image sequence or a video",
        description=(
            "Stained glass of an animation by the key-frame method (section 6 of the paper): "
            "every K-th frame and the last are optimised from the same initial sites, and "
            "the frames between move each cell and its colour smoothly between them. "
            "Frames are numbered from 1."
        ),
    )
    a.add_argument(
        "inputs",
        nargs="+",
        metavar="IN",
        help="a video file (needs PyAV: pip install 'vitrail[video]'), a folder of frames, "
        "a quoted glob such as 'frames/*.png', or several image files; image frames are "
        "taken in natural order (frame2 before frame10)",
    )
    a.add_argument(
        "-o",
        "--output",
        required=True,
        help="a video (.mp4 .mkv .mov .webm .avi), an animated .gif or .webp (short clips), "
        "or an image sequence: a folder, or a name with #### or %%04d for the frame number "
        "(glass/frame_####.png)",
    )
    a.add_argument(
        "--frames",
        metavar="A-B",
        help="only frames A to B (or A- to the end), which must be key frames "
        "(1, 1+K, 1+2K, ... or the last); such a chunk gives exactly the frames of a whole "
        "run, so chunks can run on different machines (see docs/animation.md)",
    )
    a.add_argument(
        "--workers",
        type=int,
        metavar="N",
        default=None,
        help=f"processes optimising key frames in parallel [all cores: {default_workers()}]",
    )
    a.add_argument(
        "--fps",
        metavar="RATE",
        help=f"frame rate of the output, e.g. 25 or 30000/1001 [the input video's; "
        f"{DEFAULT_RATE} for image sequences]",
    )
    a.add_argument(
        "--max-megapixels",
        type=float,
        default=DEFAULT_MAX_MEGAPIXELS,
        help="refuse larger frames (decompression-bomb guard) [%(default)s]",
    )
    a.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_schema_options(a)
    a.set_defaults(run=run_animate)


def _frame_range(text: str | None, keys: KeyFrames) -> tuple[int, int | None]:
    """``--frames A-B`` (or ``A-``) as (start, stop); stop None: to the end."""
    if not text:
        return keys.first, None
    head, dash, tail = text.partition("-")
    try:
        start = int(head)
        stop = int(tail) if tail.strip() else None
    except ValueError:
        start = stop = None
    if not dash or start is None:
        raise CliError(f"--frames {text}: write the range as A-B (e.g. 1-65) or A- (to the end)")
    if keys.last is not None and stop is not None and stop >= keys.last:
        stop = None  # to the end: the last frame is always a key frame
    try:
        keys.check_range(start, stop)
    except ValueError as e:
        raise CliError(f"--frames {text}: {e}") from None
    return start, stop


def run_animate(args: argparse.Namespace) -> int:
    """Run ``vitrail animate``; returns the exit status."""
    params = Params(**_given(args))
    source = open_frames(args.inputs, max_megapixels=args.max_megapixels)
    rate = rate_of(args.fps) if args.fps else (source.rate or DEFAULT_RATE)
    # A video's frame count is the container's word for it; the stream decides, so the
    # last frame is found when it arrives (it becomes a key frame either way).
    count = source.count
    last = FIRST + count - 1 if count is not None else None
    keys = KeyFrames(params.key_every, FIRST, last)
    start, stop = _frame_range(args.frames, keys)
    workers = default_workers() if args.workers is None else args.workers
    if workers < 1:
        raise CliError(f"--workers {workers}: give at least 1")
    inputs = source.paths if isinstance(source, ImageSequence) else [source.path]
    _check_output(Path(args.output), inputs)
    writer = open_writer(args.output, rate)
    if isinstance(writer, ImageSequenceWriter):
        planned = range(start, (stop if stop is not None else (last or start)) + 1)
        taken = {p.resolve() for p in inputs}
        for index in planned:
            if writer.path_for(index).resolve() in taken:
                raise CliError(
                    f"frame {index} would overwrite the input file {writer.path_for(index)}; "
                    "write the frames to another folder or name"
                )
    estimate = source.estimated_count()
    end = stop if stop is not None else (FIRST + estimate - 1 if estimate else None)
    total = None if end is None else end - start + 1
    bar = ProgressBar(args.quiet)
    written = []
    previous = _terminate_as_interrupt()
    try:
        with (
            writer,
            Animator(
                params,
                first=FIRST,
                last=last if isinstance(source, ImageSequence) else None,
                start=start,
                workers=workers,
            ) as animator,
        ):

            def emit(frames) -> None:
                for index, image in frames:
                    writer.write(index, image)
                    written.append(index)
                    bar("frames", len(written) / total if total else 0.0)

            bar("frames", 0.0)
            index = start
            frame_stop = None if stop is None else stop - FIRST + 1
            for image in source.frames(start - FIRST, frame_stop):
                emit(animator.push(index, image))
                index += 1
            if index == start:
                raise CliError(f"--frames {args.frames}: the input has no frame {start}")
            emit(animator.finish())
    except (KeyboardInterrupt, Cancelled):
        bar.done()
        if isinstance(writer, ImageSequenceWriter) and written:
            kept = f"frames {written[0]}-{written[-1]} are complete in {writer.path.parent}"
        else:
            kept = "nothing was written"
        print(f"\nvitrail: interrupted; {kept}", file=sys.stderr)
        return 130
    finally:
        _restore(previous)
    bar.done()
    if not args.quiet:
        final = KeyFrames(params.key_every, FIRST, written[-1])
        n_keys = len(final.keys(written[0], written[-1]))
        where = writer.path.parent if isinstance(writer, ImageSequenceWriter) else writer.path
        print(
            f"wrote {where} (frames {written[0]}-{written[-1]}: {len(written)} frames, "
            f"{n_keys} key frames, {float(rate):g} fps)"
        )
    return 0


def _terminate_as_interrupt():
    """Treat SIGTERM (a job queue cancelling the task) like Ctrl-C, so outputs are cleaned."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        return None


def _restore(previous) -> None:
    if previous is not None:
        signal.signal(signal.SIGTERM, previous)
