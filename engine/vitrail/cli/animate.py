"""``vitrail animate``: stained glass of an image sequence or a video (section 6).

Frames are numbered from 1, as Blender and ffmpeg number image sequences.  Registered
by :func:`vitrail.cli.build_parser`.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import shlex
import time
from pathlib import Path
from typing import TYPE_CHECKING

from .. import Cancelled
from ..schema import Params
from ._budget import WORKER_BASE, available_memory, estimate, format_bytes
from ._common import (
    CliError,
    ProgressBar,
    Terminated,
    _given,
    _reason,
    add_max_megapixels,
    add_memory_option,
    add_output_options,
    add_schema_options,
    check_memory,
    format_times,
    note_long_job,
    say,
)
from ._defaults import DEFAULT_RATE

if TYPE_CHECKING:
    from .. import KeyFrames

# The parser is built for every command (and for --version), so the engine's modules,
# which import numpy, are imported by run_animate only.

__all__ = ["add_parser", "run_animate"]

log = logging.getLogger("vitrail")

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
        help="processes optimising key frames in parallel, at most one a core and as many as "
        f"the memory holds [all cores: {default_workers()}]",
    )
    a.add_argument(
        "--fps",
        metavar="RATE",
        help=f"frame rate of the output, e.g. 25 or 30000/1001 [the input video's; "
        f"{DEFAULT_RATE} for image sequences]",
    )
    add_max_megapixels(a, "frames")
    add_memory_option(a)
    add_output_options(a)
    add_schema_options(a)
    a.set_defaults(run=run_animate)


def _frame_range(text: str | None, keys: KeyFrames, exact: bool) -> tuple[int, int | None]:
    """``--frames A-B`` (or ``A-``) as (start, stop); stop None: to the end.

    ``exact``: the frame count is known for sure (image files), so a range past the last
    frame is refused rather than cut short without a word; a video's count is only its
    header's word, so there the range runs to the end of the stream, with a note.
    """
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
    if keys.last is not None and stop is not None and stop > keys.last:
        if exact:
            raise CliError(
                f"--frames {text}: the input has {keys.last - keys.first + 1} frames "
                f"({keys.first}-{keys.last}); use {start}-{keys.last} or {start}-"
            )
        say(
            f"vitrail: note: --frames {text}: the video's header says it has "
            f"{keys.last - keys.first + 1} frames; going to its end"
        )
    if keys.last is not None and stop is not None and stop >= keys.last:
        stop = None  # to the end: the last frame is always a key frame
    try:
        keys.check_range(start, stop)
    except ValueError as e:
        raise CliError(f"--frames {text}: {e}") from None
    return start, stop


def _workers(requested: int | None, budget, max_memory: float | None, quiet: bool) -> int:
    """The worker count: as asked (default: every core), but no more than the cores and
    the memory allow, with a note saying so when the request was cut."""
    if requested is not None and requested < 1:
        raise CliError(f"--workers {requested}: give at least 1")
    cores = default_workers()
    wanted = cores if requested is None else requested
    room = available_memory() if max_memory is None else int(max_memory * 1e9)
    each = WORKER_BASE + budget.bytes
    by_memory = wanted if room is None else max(1, room // each)
    workers = max(1, min(wanted, cores, by_memory))
    if workers < wanted and not quiet:
        why = []
        if cores < wanted:
            why.append(f"this machine has {cores} core{'s' * (cores > 1)}")
        if by_memory < min(wanted, cores):
            why.append(f"memory for {by_memory}: each needs about {format_bytes(each)}")
        asked = f"--workers {requested}" if requested is not None else "workers"
        say(f"vitrail: note: {asked}: using {workers} ({'; '.join(why)})")
    return workers


def _check_not_inputs(output: str, writer, inputs: list[Path], planned: range) -> None:
    from ._sequence import ImageSequenceWriter

    taken = {p.resolve() for p in inputs}
    if isinstance(writer, ImageSequenceWriter):
        for index in planned:
            if writer.path_for(index).resolve() in taken:
                raise CliError(
                    f"frame {index} would overwrite the input file {writer.path_for(index)}; "
                    "write the frames to another folder or name"
                )
    elif Path(output).resolve() in taken:
        raise CliError(f"refusing to overwrite the input file {output}; choose another output")


def _carry_audio(source, writer, video_writer: type, *, whole: bool) -> str | None:
    """Copy the input video's sound to the output where it can go as it is; returns what
    happened to it (``with the input's aac audio``, ``dropped the audio: ...``), or None
    when the input had none."""
    codec = getattr(source, "audio", None)
    if codec is None:
        return None
    if not isinstance(writer, video_writer):
        kind = "an image sequence" if hasattr(writer, "path_for") else "an animated image"
        return f"dropped the input's {codec} audio: {kind} holds no sound; write a video to keep it"
    if not whole:
        return (
            f"dropped the input's {codec} audio: --frames makes a chunk, whose sound would not "
            "line up once the chunks are joined; add the sound to the joined video"
        )
    from .. import ImageError

    try:
        writer.copy_audio(source.path)
    except ImageError as e:
        return f"dropped the input's audio: {e}; .mkv holds any audio"
    return f"with the input's {codec} audio"


def resume_command(argv: list[str], start: int, stop: int | None) -> str:
    """The command line of this run with ``--frames start-[stop]`` in place of any other."""
    kept, skip = [], False
    for arg in argv:
        if skip:
            skip = False
            continue
        if arg == "--frames":
            skip = True
            continue
        if arg.startswith("--frames="):
            continue
        kept.append(arg)
    return shlex.join(["vitrail", *kept, "--frames", f"{start}-{'' if stop is None else stop}"])


def run_animate(args: argparse.Namespace) -> int:
    """Run ``vitrail animate``; returns the exit status."""
    from concurrent.futures.process import BrokenProcessPool

    from .. import Animator, ImageError, KeyFrames
    from .._render import check_glass_shows
    from ._sequence import (
        ImageSequence,
        ImageSequenceWriter,
        VideoWriter,
        open_frames,
        open_writer,
        rate_of,
    )

    params = Params(**_given(args))
    source = open_frames(args.inputs, max_megapixels=args.max_megapixels)
    if isinstance(source, ImageSequence):
        width, height, channels, depth = source.check()  # every frame alike, before work
    else:
        (width, height), channels, depth = source.size, 3, 1
    rate = rate_of(args.fps) if args.fps else (source.rate or DEFAULT_RATE)
    # A video's frame count is the container's word for it; the stream decides, so the
    # last frame is found when it arrives (it becomes a key frame either way).
    count = source.count
    last = FIRST + count - 1 if count is not None else None
    keys = KeyFrames(params.key_every, FIRST, last)
    start, stop = _frame_range(args.frames, keys, exact=isinstance(source, ImageSequence))
    check_glass_shows((height, width), params)
    budget = estimate(width, height, params, decoded_bytes=width * height * channels * depth)
    check_memory(budget, args.max_memory)
    workers = _workers(args.workers, budget, args.max_memory, args.quiet)
    inputs = source.paths if isinstance(source, ImageSequence) else [source.path]
    planned = range(start, (stop if stop is not None else (last or start)) + 1)
    estimate_count = source.estimated_count()
    end = stop if stop is not None else (FIRST + estimate_count - 1 if estimate_count else None)
    if end is not None:
        n_keys = len(KeyFrames(params.key_every, start, end).keys(start, end))
        note_long_job(budget, args.quiet, frames=math.ceil(n_keys / workers))
    text = os.fspath(args.output)
    for src in inputs:  # before open_writer, which makes the folder or the temporary file
        if Path(text).resolve() == src.resolve():
            raise CliError(f"refusing to overwrite the input file {src}; choose another output")
    writer = open_writer(args.output, rate)
    try:
        _check_not_inputs(text, writer, inputs, planned)
        writer.check(start, {1: "uint8", 2: "uint16", 4: "float32"}[depth], channels)
        sound = _carry_audio(source, writer, VideoWriter, whole=start == FIRST and stop is None)
    except BaseException:
        writer.abort()
        raise
    if sound and sound.startswith("dropped") and not args.quiet:
        say(f"vitrail: note: {sound}")
    total = None if end is None else end - start + 1
    bar = ProgressBar(args.quiet)
    written = []
    sequence = isinstance(writer, ImageSequenceWriter)

    def kept() -> str:
        """What stays on disk, and how to go on from there."""
        if not written:
            return "nothing was written" + ("; the same command starts again" if sequence else "")
        where = writer.path.parent
        text = f"frames {written[0]}-{written[-1]} are complete in {where}"
        done_to_end = last is not None and written[-1] >= (stop or last)
        if done_to_end:
            return text
        resume = keys.previous_key(written[-1] + 1)
        return text + f"; to go on from there: {resume_command(args.argv, resume, stop)}"

    log.info(
        "vitrail: %dx%d frames, about %s cells a key frame, a key frame every %d, %d worker%s",
        width, height, f"{budget.cells:,}", params.key_every, workers, "s" * (workers > 1),
    )  # fmt: skip
    # Where the time goes, for -v: the workers' optimising and drawing is what this
    # process waits for in push() and finish().
    clock = dict.fromkeys(("reading frames", "key frames and drawing", "writing frames"), 0.0)

    def timed(stage: str, start: float) -> float:
        now = time.perf_counter()
        clock[stage] += now - start
        return now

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
                t = time.perf_counter()
                for index, image in frames:
                    writer.write(index, image)
                    written.append(index)
                    bar("frames", len(written) / total if total else 0.0)
                timed("writing frames", t)

            bar("frames", 0.0)
            index = start
            frame_stop = None if stop is None else stop - FIRST + 1
            t = time.perf_counter()
            for image in source.frames(start - FIRST, frame_stop):
                t = timed("reading frames", t)
                frames = animator.push(index, image)
                timed("key frames and drawing", t)
                emit(frames)
                index += 1
                t = time.perf_counter()
            if index == start:
                raise CliError(f"--frames {args.frames}: the input has no frame {start}")
            t = time.perf_counter()
            frames = animator.finish()
            timed("key frames and drawing", t)
            emit(frames)
    except (KeyboardInterrupt, Cancelled) as e:
        bar.done()
        how = "terminated" if isinstance(e, Terminated) else "interrupted"
        say(f"vitrail: {how}; {kept()}")
        return 130
    except BrokenProcessPool:
        bar.done()
        say(
            "vitrail: error: a worker process died (killed, or out of memory: fewer "
            f"--workers need less); {kept()}"
        )
        return 1
    except (OSError, MemoryError, ImageError) as e:
        bar.done()
        if isinstance(e, MemoryError):
            reason = "out of memory (fewer --workers or a larger --cell-size need less)"
        else:
            reason = _reason(e) if isinstance(e, OSError) else str(e)
        say(f"vitrail: error: {reason}; {kept()}")
        return 2 if isinstance(e, ImageError) else 1
    bar.done()
    log.info("vitrail: %s", format_times(clock))
    if not args.quiet:
        final = KeyFrames(params.key_every, FIRST, written[-1])
        n_keys = len(final.keys(written[0], written[-1]))
        where = writer.path.parent if sequence else writer.path
        with_sound = f", {sound}" if sound and not sound.startswith("dropped") else ""
        print(
            f"wrote {where} (frames {written[0]}-{written[-1]}: {len(written)} frames, "
            f"{n_keys} key frames, {float(rate):g} fps{with_sound})"
        )
    return 0
