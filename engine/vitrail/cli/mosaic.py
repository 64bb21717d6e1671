"""``vitrail mosaic`` and ``vitrail demo``: the mosaic of one image, or of several in one
process, from files or standard input, to files or standard output.

Everything that can be known before the work is checked before it, for every input of a
batch: the files, the outputs (distinct, none an input, each folder writable), the
parameters, the sizes and the memory.  A batch then stops at the first input that fails,
saying which it was and which outputs were written (exit 1, or 2 for an input found
corrupt only when decoded): stopping is what a script can rely on, and what was written
is whole.  Registered by :func:`vitrail.cli.build_parser`.
"""

from __future__ import annotations

import argparse
import logging
import os
import string
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .. import Cancelled, ImageError, Pattern, _mosaic
from .._render import check_glass_shows
from ..schema import Params
from ._budget import estimate
from ._common import (
    _OUT_OF_MEMORY,
    CliError,
    ProgressBar,
    Terminated,
    _given,
    _reason,
    check_memory,
    format_times,
    note_long_job,
    say,
)
from ._io import (
    RASTER_SUFFIXES,
    ImageBytes,
    ImageHeader,
    check_encodable,
    check_output_path,
    encode_image,
    load_image,
    probe_image,
    read_image,
    write_image,
)

__all__ = ["run_demo", "run_mosaic"]

log = logging.getLogger("vitrail")

#: The name that means standard input (as an input) or standard output (as ``-o``).
STDIO = "-"
_FORMAT_SUFFIX = {"png": ".png", "tif": ".tif", "jpg": ".jpg", "webp": ".webp", "bmp": ".bmp",
                  "svg": ".svg"}  # fmt: skip
_FIELDS = ("stem", "name", "suffix", "index")
_DTYPES = {1: "uint8", 2: "uint16", 4: "float32"}
# Standard input is read whole (Pillow needs to seek); beyond what the largest image the
# --max-megapixels limit lets in can take, uncompressed at 16 bits RGBA, it is no image.
_BYTES_PER_PIXEL_AT_MOST = 8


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
    seen: dict[Path, str] = {}
    for flag in flags:
        key = outputs[flag].resolve()
        if key in seen:
            raise CliError(
                f"{seen[key]} and {flag} both name {outputs[flag]}; give each its own name"
            )
        seen[key] = flag
    for k, a in enumerate(flags):  # hard links and the like: the same file by two names
        for b in flags[k + 1 :]:
            if _same_file(outputs[a], outputs[b]):
                raise CliError(f"{a} and {b} both name {outputs[a]}; give each its own name")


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


# --- naming the outputs ------------------------------------------------------------------


@dataclass
class _Job:
    """One input of the command and where its outputs go."""

    number: int
    source: Path | ImageBytes
    header: ImageHeader
    #: flag -> output file; ``-o`` is None when the image goes to standard output.
    outputs: dict[str, Path | None] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return str(self.source)


def _is_folder(spec: str, several: bool) -> bool:
    """Whether ``spec`` names an output folder: a name ending in ``/``, or, for several
    inputs, a folder that exists (for one input, an existing folder is refused as a file
    name, as before batches: ``-o photos`` is likelier a slip than a wish)."""
    return spec.endswith(("/", os.sep)) or (several and Path(spec).is_dir())


def _is_template(spec: str) -> bool:
    try:
        return any(name is not None for _, name, _, _ in string.Formatter().parse(spec))
    except ValueError:
        return "{" in spec


def _named(
    flag: str, spec: str, source: Path | ImageBytes, number: int, suffix: str, several: bool
) -> Path:
    """The file ``spec`` names for input ``number``: ``spec`` as it is, a file in the
    folder ``spec`` (the input's stem, then ``suffix``), or the template filled in."""
    stem, name, own = ("stdin", "stdin", "") if isinstance(source, ImageBytes) else (
        source.stem, source.name, source.suffix)  # fmt: skip
    if _is_folder(spec, several):
        return Path(spec) / f"{stem}{suffix}"
    if not _is_template(spec):
        return Path(spec)
    try:
        return Path(spec.format(stem=stem, name=name, suffix=own, index=number))
    except KeyError as e:
        raise CliError(
            f"{flag} {spec}: unknown field {{{e.args[0]}}}; use "
            + ", ".join("{" + f + "}" for f in _FIELDS)
        ) from None
    except (ValueError, IndexError) as e:
        raise CliError(
            f"{flag} {spec}: not a name template ({e}); write fields as {{stem}}, and braces "
            "meant as text as {{ and }}"
        ) from None


def _plan(args: argparse.Namespace, sources: list[Path | ImageBytes], headers) -> list[_Job]:
    """Every input's outputs, named; refuses names that cannot serve several inputs."""
    several = len(sources) > 1
    out = args.output
    if args.format and not (out == STDIO or _is_folder(out, several)):
        raise CliError(
            f"--format {args.format}: the suffix of -o {out} names its type; --format is for "
            "-o - and output folders"
        )
    main_suffix = _FORMAT_SUFFIX[args.format or "png"]
    specs = {"-o": (out, main_suffix)}
    for flag, value, suffix in (("--svg", args.svg, ".svg"),
                                ("--pattern", args.pattern, "-pattern.svg"),
                                ("--save-sites", args.save_sites, ".json")):  # fmt: skip
        if value:
            if value == STDIO:
                raise CliError(f"{flag} -: only -o writes to standard output; name a file")
            specs[flag] = (value, suffix)
    if out == STDIO and several:
        raise CliError(
            f"-o - writes one image to standard output, but {len(sources)} inputs were given; "
            "give an output folder (out/) or a template such as 'out/{stem}-glass.png'"
        )
    for flag, (spec, _) in specs.items():
        if several and spec != STDIO and not (_is_folder(spec, several) or _is_template(spec)):
            raise CliError(
                f"{flag} {spec} names one file for {len(sources)} inputs; give a folder "
                f"({Path(spec).stem}/) or a name template such as "
                f"'{Path(spec).parent / ('{stem}-' + Path(spec).name)}'"
            )
    jobs = []
    for number, (source, header) in enumerate(zip(sources, headers, strict=True), start=1):
        job = _Job(number, source, header)
        for flag, (spec, suffix) in specs.items():
            job.outputs[flag] = (
                None if spec == STDIO else _named(flag, spec, source, number, suffix, several)
            )
        jobs.append(job)
    return jobs


def _read_stdin(max_megapixels: float) -> ImageBytes:
    stream = sys.stdin
    if stream is None or stream.isatty():
        raise CliError(
            "- reads an image from standard input, which is a terminal here; pipe one in "
            "(vitrail mosaic - -o out.png < photo.jpg) or give a file name"
        )
    limit = int(max_megapixels * 1e6 * _BYTES_PER_PIXEL_AT_MOST) + 2**20
    data = stream.buffer.read(limit + 1)
    if not data:
        raise ImageError("standard input is empty; pipe an image file into it")
    if len(data) > limit:
        raise ImageError(
            f"standard input holds more than {limit / 1e6:,.0f} MB, more than any image within "
            f"--max-megapixels {max_megapixels:g}; raise it if the image is genuine"
        )
    return ImageBytes(data)


# --- the command -------------------------------------------------------------------------


def run_mosaic(args: argparse.Namespace) -> int:
    if args.sites and args.density:
        raise CliError(
            "--density does nothing with --sites: the layout's sites are refined where they "
            "are, not placed again; drop --density, or --sites to place new sites"
        )
    names = list(args.inputs)
    if STDIO in names and len(names) > 1:
        raise CliError("- (standard input) holds one image; give it alone, or only files")
    if len(names) > 1 and (args.sites or args.density):
        flag = "--sites" if args.sites else "--density"
        raise CliError(f"{flag} belongs to one image; give one input with it")
    if args.output == STDIO and sys.stdout.isatty():
        raise CliError(
            "-o - writes the image to standard output, which is a terminal here; redirect it "
            "(> out.png) or pipe it on, or give -o a file name"
        )
    # Everything that can be known before the work is checked before it: the files, the
    # outputs, the parameters, the sizes and the memory, for every input.
    sources = [_read_stdin(args.max_megapixels) if n == STDIO else Path(n) for n in names]
    headers = [probe_image(s, args.max_megapixels) for s in sources]
    jobs = _plan(args, sources, headers)
    inputs = [s for s in sources if isinstance(s, Path)]
    inputs += [Path(p) for p in (args.sites, args.density) if p]
    files = {}
    for job in jobs:
        for flag, target in job.outputs.items():
            label = flag if len(jobs) == 1 else f"{flag} of {job.name}"
            if target is None:
                _check_stdout(args.format or "png", job.header)
                continue
            _check_output(target, inputs, RASTER_SUFFIXES | {".svg"} if flag == "-o" else None)
            if flag == "-o" and target.suffix.lower() != ".svg":
                check_encodable(target, _DTYPES[job.header.bytes_per_sample], job.header.channels)
            files[label] = target
    _check_distinct(files)
    given = _given(args)
    layout = Pattern.load(args.sites) if args.sites else None
    params = layout.params.replace(**given) if layout else Params(**given)
    extra = 0
    if layout is not None and (jobs[0].header.height, jobs[0].header.width) != tuple(layout.shape):
        h = jobs[0].header
        raise ImageError(
            f"{jobs[0].name} is {h.width}x{h.height} but the site layout {args.sites} was "
            f"made for {layout.shape[1]}x{layout.shape[0]}; use the image the sites belong to"
        )
    if args.density:
        dh = probe_image(args.density, args.max_megapixels)
        h = jobs[0].header
        if (dh.height, dh.width) != (h.height, h.width):
            raise ImageError(
                f"the density map {args.density} is {dh.width}x{dh.height} but {jobs[0].name} "
                f"is {h.width}x{h.height}; give a density map of the same size"
            )
        extra = dh.decoded_bytes
    budgets = []
    for job in jobs:
        h = job.header
        check_glass_shows((h.height, h.width), params)
        budgets.append(
            estimate(
                h.width,
                h.height,
                params,
                decoded_bytes=h.decoded_bytes + extra,
                cells=len(layout) if layout is not None else None,
            )
        )
    biggest = max(budgets, key=lambda b: b.bytes)
    check_memory(biggest, args.max_memory)  # one image at a time: the largest must fit
    note_long_job(max(budgets, key=lambda b: b.seconds), args.quiet, frames=len(jobs))

    written = _Written(files)
    bar = ProgressBar(args.quiet)
    current = jobs[0]
    try:
        for current in jobs:
            if len(jobs) > 1:
                bar.item(current.number, len(jobs), current.name)
            failed = _one(args, current, params, layout, bar)
            if failed:
                bar.done()
                say(
                    f"vitrail: error: {_which(jobs, current)}could not write "
                    f"{'; '.join(failed)}; {written.summary()}"
                )
                return 1
    except Terminated:
        bar.done()
        say(f"vitrail: terminated; {written.summary()}")
        return 130
    except (KeyboardInterrupt, Cancelled):
        bar.done()
        say(f"vitrail: interrupted; {written.summary()}")
        return 130
    except MemoryError:
        say(f"vitrail: error: {_which(jobs, current)}{_OUT_OF_MEMORY}; {written.summary()}")
        return 1
    except OSError as e:
        say(f"vitrail: error: {_which(jobs, current)}{_reason(e)}; {written.summary()}")
        return 1
    except ImageError as e:  # found only when decoded (a damaged file)
        if len(jobs) == 1:
            raise
        say(f"vitrail: error: {e}; {written.summary()}")
        return 2
    bar.done()
    return 0


def _which(jobs: list[_Job], job: _Job) -> str:
    return f"{job.name}: " if len(jobs) > 1 else ""


def _check_stdout(fmt: str, header: ImageHeader) -> None:
    if fmt != "svg":
        # A name only for the check: the suffix picks the encoder, as for a file.
        check_encodable(
            Path("standard output").with_suffix(_FORMAT_SUFFIX[fmt]),
            _DTYPES[header.bytes_per_sample],
            header.channels,
        )


def _one(args, job: _Job, params: Params, layout: Pattern | None, bar: ProgressBar) -> list[str]:
    """Make and write one input's mosaic; returns the side outputs that failed (the main
    output's failure raises)."""
    bar.mark("reading")
    picture = load_image(job.source, args.max_megapixels)
    image = picture.pixels
    if layout is not None:
        pattern = _mosaic.refine(image, layout, params, progress=bar)
    else:
        density = read_image(args.density, args.max_megapixels) if args.density else None
        pattern = _mosaic.optimize(image, params, density=density, progress=bar)
    bar("rendering", 0.0)
    icc = picture.icc_profile
    out = job.outputs["-o"]

    def main_output() -> None:
        if out is None:
            _to_stdout(args.format or "png", pattern, params, image, icc, args.png_compression)
        elif out.suffix.lower() == ".svg":
            _write_svg(out, pattern, params, cutting=False)
        else:
            write_image(
                out,
                _mosaic.render(pattern, params, like=image),
                icc_profile=icc,
                png_compression=args.png_compression,
            )

    steps = {
        "-o": main_output,
        "--svg": lambda: _write_svg(job.outputs["--svg"], pattern, params, cutting=False),
        "--pattern": lambda: _write_svg(job.outputs["--pattern"], pattern, params, cutting=True),
        "--save-sites": lambda: pattern.save(job.outputs["--save-sites"]),
    }
    failed = []
    for flag in job.outputs:
        if flag != "-o":
            bar.mark("writing")
        try:
            steps[flag]()
        except (OSError, ImageError) as e:
            if flag == "-o":
                raise
            why = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
            failed.append(f"{flag} {job.outputs[flag]} ({why})")
    log.info("vitrail: %s: %d cells, %s", job.name, len(pattern), format_times(bar.times()))
    if not args.quiet and not failed:
        bar.clear()
        line = f"wrote {out if out is not None else 'standard output'} ({len(pattern)} cells)"
        # With the image on stdout, stdout carries nothing else.
        print(line, file=sys.stderr if out is None else sys.stdout)
    return failed


def _to_stdout(
    fmt: str, pattern: Pattern, params: Params, image, icc: bytes | None, png_compression: str
) -> None:
    """The mosaic as one file's bytes on standard output (no temporary file: a reader of
    a pipe takes the bytes as they come, and an error leaves the stream short)."""
    if fmt == "svg":
        from .. import mosaic_svg

        data = mosaic_svg(pattern, params).encode()
    else:
        picture = _mosaic.render(pattern, params, like=image)
        data = encode_image(
            Path("standard output" + _FORMAT_SUFFIX[fmt]),
            picture,
            icc_profile=icc,
            png_compression=png_compression,
        )
    stream = sys.stdout.buffer
    try:
        stream.write(data)
        stream.flush()
    except BrokenPipeError:
        # The reader has gone (``| head``); keep Python from complaining again at exit.
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        os.close(devnull)
        raise OSError(
            "standard output was closed before the image was all written (a pipe's reader stopped)"
        ) from None


def _write_svg(path: Path, pattern: Pattern, params: Params, *, cutting: bool) -> None:
    from .. import save_cutting_pattern_svg, save_mosaic_svg

    if cutting:
        save_cutting_pattern_svg(path, pattern, params)
    else:
        save_mosaic_svg(path, pattern, params)


def run_demo(args: argparse.Namespace) -> int:
    from importlib import resources  # the demo's only: it imports tempfile and more

    sample = resources.files("vitrail") / "data" / "chelsea.png"
    out = Path(args.output)
    _check_output(out, [], RASTER_SUFFIXES)
    check_encodable(out, "uint8", 3)
    bar = ProgressBar(args.quiet)
    bar.mark("reading")
    with resources.as_file(sample) as path:
        image = read_image(path)
    params = Params(**_given(args))
    check_glass_shows(image.shape[:2], params)  # before the work, not after it
    pattern = _mosaic.optimize(image, params, progress=bar)
    bar("rendering", 0.0)
    write_image(
        out, _mosaic.render(pattern, params, like=image), png_compression=args.png_compression
    )
    bar.done()
    log.info("vitrail: %d cells, %s", len(pattern), format_times(bar.times()))
    if not args.quiet:
        print(f"wrote the stained-glass mosaic of the bundled sample photo to {out.resolve()}")
    return 0
