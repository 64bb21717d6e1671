"""Frames in and out of files: image sequences, videos (PyAV) and animated GIF/WebP.

Frames are read one at a time and written as they come, so a long video never sits in
memory (animated GIF and WebP are the exception: Pillow writes them in one go, so they
suit short clips).  Single-file outputs are written to a temporary file beside the
target and renamed when complete, so an error or Ctrl-C never leaves a half-written
file; an image sequence keeps the frames finished so far, each written atomically.

Video needs the optional ``video`` extra (PyAV): ``pip install 'vitrail[video]'``.
"""

from __future__ import annotations

import glob
import os
import re
import secrets
from collections.abc import Iterator, Sequence
from fractions import Fraction
from pathlib import Path

import numpy as np

from .. import ImageError
from . import _janitor
from ._defaults import DEFAULT_RATE
from ._io import (
    DEFAULT_MAX_MEGAPIXELS,
    RASTER_SUFFIXES,
    check_encodable,
    check_output_path,
    probe_image,
    read_image,
    write_image,
)

__all__ = [
    "DEFAULT_RATE",
    "VIDEO_SUFFIXES",
    "FrameSource",
    "ImageSequence",
    "VideoFile",
    "FrameWriter",
    "ImageSequenceWriter",
    "VideoWriter",
    "COLOUR_TAGS",
    "audio_fits",
    "AnimatedImageWriter",
    "natural_key",
    "open_frames",
    "open_writer",
    "rate_of",
]

VIDEO_SUFFIXES = {".mp4", ".m4v", ".mov", ".mkv", ".webm", ".avi"}
ANIMATED_SUFFIXES = {".gif", ".webp"}
# Codec per container, in order of preference (ffmpeg names).
_CODECS = {".webm": ("libvpx-vp9",), ".avi": ("mpeg4",)}
_DEFAULT_CODECS = ("libx264", "libopenh264", "mpeg4")
# Audio codecs each container takes as they are, copied without re-encoding (what
# ffmpeg's muxers accept); Matroska takes any.
_MP4_AUDIO = {"aac", "mp3", "ac3", "eac3", "alac", "opus", "flac"}
_AUDIO_CODECS = {
    ".mp4": _MP4_AUDIO,
    ".m4v": _MP4_AUDIO,
    ".mov": {"aac", "mp3", "ac3", "alac", "pcm_s16le", "pcm_s16be", "pcm_s24le", "pcm_f32le"},
    ".webm": {"opus", "vorbis"},
    ".avi": {"mp3", "ac3", "pcm_s16le", "pcm_u8"},
}
# How the RGB frames become video (ffmpeg's names): BT.709, the matrix and primaries of
# HD video and of sRGB, in limited ("tv") range, as players expect of H.264 and VP9.  The
# same values convert the pixels and tag the stream, so a player decodes what was meant.
COLOUR_TAGS = {"colorspace": "bt709", "color_primaries": "bt709", "color_trc": "bt709",
               "color_range": "tv"}  # fmt: skip
_AVCOL_BT709 = 1  # AVCOL_SPC_BT709 = AVCOL_PRI_BT709 = AVCOL_TRC_BT709 (libavutil/pixfmt.h)
_AVCOL_RANGE_MPEG = 1  # limited range ("tv")
_HASHES = re.compile(r"#+")
_PRINTF = re.compile(r"%(0?\d*)d")


def natural_key(path: str | os.PathLike) -> tuple:
    """Sort key that puts ``frame2`` before ``frame10`` (digit runs compare as numbers)."""
    parts = re.split(r"(\d+)", os.fspath(path))
    return tuple(int(p) if i % 2 else p.casefold() for i, p in enumerate(parts)), os.fspath(path)


def _import_av():
    try:
        import av
    except ImportError:
        raise ImageError(
            "video files need PyAV, which is not installed; install it with "
            "pip install 'vitrail[video]' (or use an image sequence)"
        ) from None
    return av


# --- reading -----------------------------------------------------------------------------


class FrameSource:
    """Frames of an animation, read one at a time.

    Attributes
    ----------
    name : str
        What to call the input in messages.
    count : int or None
        Number of frames, when known exactly.
    rate : Fraction or None
        Frames per second, when the input carries it (videos).
    """

    name: str
    count: int | None
    rate: Fraction | None

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[np.ndarray]:
        """The frames at positions ``start`` to ``stop - 1`` (0-based), in order."""
        raise NotImplementedError

    def estimated_count(self) -> int | None:
        """The number of frames, or an estimate of it (for progress bars)."""
        return self.count


class ImageSequence(FrameSource):
    """Frames from image files, in the given order; all must have the same size."""

    def __init__(self, paths: Sequence[Path], max_megapixels: float = DEFAULT_MAX_MEGAPIXELS):
        self.paths = [Path(p) for p in paths]
        self.name = str(self.paths[0].parent) if self.paths else "?"
        self.count = len(self.paths)
        self.rate = None
        self.max_megapixels = max_megapixels

    def check(self) -> tuple[int, int, int, int]:
        """Read every frame's header (nothing decoded): (width, height, channels, bytes
        per sample) of the frames, all alike.

        Raises
        ------
        ImageError
            Naming the first frame whose size, channels or bit depth differs from the first
            frame's, before any work (mixed 8- and 16-bit frames came out 8-bit).
        """
        first = None
        for path in self.paths:
            h = probe_image(path, self.max_megapixels)
            shape = (h.height, h.width) if h.channels == 1 else (h.height, h.width, h.channels)
            if first is None:
                first = (path, shape, h)
                continue
            if shape != first[1]:
                raise ImageError(
                    f"{path} is {_size(shape)} but {first[0]} is {_size(first[1])}; "
                    "every frame must have the same size and channels"
                )
            if h.bytes_per_sample != first[2].bytes_per_sample:
                bits = {1: "8-bit", 2: "16-bit", 4: "32-bit float"}
                raise ImageError(
                    f"{path} is {bits[h.bytes_per_sample]} but {first[0]} is "
                    f"{bits[first[2].bytes_per_sample]}; every frame must have the same bit "
                    "depth (save them all as 16-bit to keep the most)"
                )
        h = first[2]
        return h.width, h.height, h.channels, h.bytes_per_sample

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[np.ndarray]:
        first = None
        for path in self.paths[start:stop]:
            image = read_image(path, self.max_megapixels)
            if first is None:
                first = (path, image.shape, image.dtype)
            elif image.shape != first[1]:
                raise ImageError(
                    f"{path} is {_size(image.shape)} but {first[0]} is {_size(first[1])}; "
                    "every frame must have the same size and channels"
                )
            yield image


def _size(shape: tuple) -> str:
    channels = {2: " grey+alpha", 3: " RGB", 4: " RGBA"}.get(shape[2], "") if len(shape) > 2 else ""
    return f"{shape[1]}x{shape[0]}{channels}"


class VideoFile(FrameSource):
    """Frames of a video file, decoded with PyAV as 8-bit RGB."""

    def __init__(self, path: Path) -> None:
        av = _import_av()
        self.path = Path(path)
        self.name = str(path)
        try:
            with av.open(str(path)) as container:
                if not container.streams.video:
                    raise ImageError(f"{path} has no video stream")
                #: The codec of the first audio stream (ffmpeg's name), or None.
                self.audio = (
                    container.streams.audio[0].codec_context.name
                    if container.streams.audio
                    else None
                )
                stream = container.streams.video[0]
                rate = stream.average_rate or stream.guessed_rate or stream.base_rate
                self.rate = Fraction(rate) if rate else None
                self.count = int(stream.frames) or None
                self.size = (int(stream.width), int(stream.height))
                self._duration = container.duration  # microseconds, or None
        except av.error.FFmpegError as e:
            raise ImageError(f"{path}: not a video file PyAV can read ({e})") from None

    def estimated_count(self) -> int | None:
        if self.count is not None:
            return self.count
        if self._duration and self.rate:
            return max(1, round(self._duration / 1e6 * self.rate))
        return None

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[np.ndarray]:
        av = _import_av()
        position = 0
        with av.open(str(self.path)) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"  # decode with several threads
            try:
                for frame in container.decode(stream):
                    if stop is not None and position >= stop:
                        return
                    if position >= start:
                        yield frame.to_ndarray(format="rgb24")
                    position += 1
            except av.error.FFmpegError as e:
                raise ImageError(
                    f"{self.path}: frame {position + 1} cannot be decoded ({e})"
                ) from None


def open_frames(
    inputs: Sequence[str | os.PathLike], *, max_megapixels: float = DEFAULT_MAX_MEGAPIXELS
) -> FrameSource:
    """The frames named by ``inputs``: one video, one folder, glob patterns or image files.

    A folder gives its image files; a glob (``'frames/*.png'``) the files it matches;
    image files are taken as they are.  Image frames are put in natural order
    (``frame2`` before ``frame10``), whatever order the shell gave them in.

    Raises
    ------
    ImageError
        If nothing names a frame, a file is missing, or a video is mixed with images.
    """
    if not inputs:
        raise ImageError("no input frames given")
    if len(inputs) == 1:
        single = Path(inputs[0])
        if single.is_file() and single.suffix.lower() in VIDEO_SUFFIXES:
            return VideoFile(single)
    paths: list[Path] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = [
                p
                for p in path.iterdir()
                if p.is_file()
                and not p.name.startswith(".")
                and p.suffix.lower() in RASTER_SUFFIXES
            ]
            if not found:
                raise ImageError(
                    f"{path}: the folder has no image files ("
                    + ", ".join(sorted(RASTER_SUFFIXES))
                    + ")"
                )
            paths += found
        elif not path.exists() and glob.has_magic(str(item)):
            found = [Path(p) for p in glob.glob(str(item)) if Path(p).is_file()]
            if not found:
                raise ImageError(f"no files match {item}")
            paths += found
        elif not path.exists():
            raise ImageError(f"{path}: no such file")
        elif path.suffix.lower() in VIDEO_SUFFIXES:
            raise ImageError(f"{path} is a video; give one video alone, or only image files")
        else:
            paths.append(path)
    paths = sorted(set(paths), key=natural_key)
    if len(paths) == 1:
        raise ImageError(
            f"{paths[0]} is a single image, not an animation; give a video, a folder of "
            "frames, a glob such as 'frames/*.png', or several images (vitrail mosaic "
            "makes the mosaic of one image)"
        )
    return ImageSequence(paths, max_megapixels)


# --- writing -----------------------------------------------------------------------------


class FrameWriter:
    """Where output frames go: :meth:`write` each, then :meth:`close`, or :meth:`abort`."""

    path: Path

    def write(self, index: int, image: np.ndarray) -> None:
        raise NotImplementedError

    def check(self, index: int, dtype, channels: int) -> None:
        """Raise :class:`ImageError` unless frames of this layout can be written (before
        any work); a single file was already tried by making its temporary file."""

    def close(self) -> None:
        """Finish the output (for a single file: put it in place)."""

    def abort(self) -> None:
        """Give up: remove any partial single-file output; finished frames stay."""

    def __enter__(self) -> FrameWriter:
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()


class ImageSequenceWriter(FrameWriter):
    """One image file per frame, named by a pattern with the frame number.

    ``pattern`` holds the number as a run of ``#`` (``glass_####.png``, zero-padded to
    the run's length, as Blender does) or printf-style (``glass_%04d.png``).
    """

    def __init__(self, pattern: str | os.PathLike) -> None:
        self.pattern = os.fspath(pattern)
        self.path = Path(self.pattern)
        name = self.path.name
        if self.path.suffix.lower() not in RASTER_SUFFIXES:
            raise ImageError(
                f"{self.pattern}: unknown image type; end the pattern with one of "
                + ", ".join(sorted(RASTER_SUFFIXES))
            )
        if not (_HASHES.search(name) or _PRINTF.search(name)):
            raise ImageError(
                f"{self.pattern} names one image; for an image sequence put the frame "
                "number in the name (glass_####.png or glass_%04d.png) or give a folder"
            )

    def path_for(self, index: int) -> Path:
        """The file of frame ``index``."""
        folder, name = os.path.split(self.pattern)
        runs = list(_HASHES.finditer(name))
        if runs:
            m = runs[-1]
            name = name[: m.start()] + f"{index:0{len(m.group())}d}" + name[m.end() :]
        else:
            name = _PRINTF.sub(lambda m: f"%{m.group(1)}d" % index, name, count=1)
        return Path(folder) / name

    def check(self, index: int, dtype, channels: int) -> None:
        path = self.path_for(index)
        check_output_path(path, RASTER_SUFFIXES)
        check_encodable(path, dtype, channels)

    def write(self, index: int, image: np.ndarray) -> None:
        write_image(self.path_for(index), image)


def _to_rgb8(image: np.ndarray, alpha: bool = False) -> np.ndarray:
    """``(H, W, 3)`` (or 4 with ``alpha``) uint8 of any frame the engine returns."""
    a = np.asarray(image)
    if a.dtype == np.uint16:
        a = ((a.astype(np.uint32) + 128) // 257).astype(np.uint8)
    elif a.dtype.kind == "f":
        a = np.round(np.clip(a, 0.0, 1.0) * 255.0).astype(np.uint8)
    if a.ndim == 2:
        a = a[:, :, None]
    c = a.shape[2]
    colour = a[:, :, :1].repeat(3, axis=2) if c in (1, 2) else a[:, :, :3]
    if not alpha:
        return np.ascontiguousarray(colour)
    opacity = a[:, :, -1:] if c in (2, 4) else np.full(a.shape[:2] + (1,), 255, np.uint8)
    return np.ascontiguousarray(np.concatenate([colour, opacity], axis=2))


class _SingleFile(FrameWriter):
    """A single output file, built in a temporary file beside it and renamed at the end."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        # Not mkstemp: its 0600 mode would stay on the output; this one follows the umask.
        for _ in range(100):
            tmp = (
                self.path.parent
                / f".{self.path.name}.{secrets.token_hex(4)}.part{self.path.suffix}"
            )
            try:
                os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
                break
            except FileExistsError:
                continue
            except OSError as e:  # name the output, not the hidden file
                raise ImageError(
                    f"cannot write {self.path} ({e.strerror}); choose another output"
                ) from None
        self.tmp = tmp
        self.frames = 0
        _janitor.watch(tmp)  # removed even if this process is killed outright

    def _commit(self) -> None:
        if self.frames == 0:
            self._remove()
            raise ImageError(f"{self.path}: no frames to write")
        try:
            os.replace(self.tmp, self.path)
        except OSError as e:
            self._remove()
            raise OSError(e.errno, e.strerror, str(self.path)) from None
        _janitor.forget(self.tmp)

    def _remove(self) -> None:
        try:
            self.tmp.unlink()
        except OSError:
            pass
        _janitor.forget(self.tmp)


def audio_fits(path: str | os.PathLike, codec: str) -> bool:
    """Whether audio in ``codec`` can be copied as it is into the container ``path`` names."""
    suffix = Path(path).suffix.lower()
    return suffix == ".mkv" or codec in _AUDIO_CODECS.get(suffix, ())


class VideoWriter(_SingleFile):
    """A video file (PyAV): H.264 in .mp4/.mov/.mkv, VP9 in .webm, MPEG-4 in .avi.

    Frames are converted to YUV with the BT.709 matrix in limited range and the stream is
    tagged so (:data:`COLOUR_TAGS`); :meth:`copy_audio` carries a video's sound over.
    """

    def __init__(self, path: str | os.PathLike, rate: Fraction, *, crf: int = 18) -> None:
        av = _import_av()
        suffix = Path(path).suffix.lower()
        names = _CODECS.get(suffix, _DEFAULT_CODECS)
        codec = next((c for c in names if c in av.codecs_available), None)
        if codec is None:
            raise ImageError(f"{path}: this PyAV build has no encoder for {suffix} ({names[0]})")
        super().__init__(path)
        self.av, self.codec, self.rate, self.crf = av, codec, Fraction(rate), crf
        try:
            self.container = av.open(str(self.tmp), mode="w")
        except BaseException:
            self._remove()
            raise
        self.stream = None
        self._audio = None  # (input container, its audio stream, the output's)

    def copy_audio(self, source: str | os.PathLike) -> str:
        """Copy ``source``'s first audio stream into this video, as it is (no
        re-encoding), when the video is closed; call it before the first frame.

        Returns the audio's codec name.  Raises :class:`ImageError` when the container
        cannot hold it (see :func:`audio_fits`).
        """
        src = self.av.open(str(source))
        try:
            audio = src.streams.audio[0]
            codec = audio.codec_context.name
            if not audio_fits(self.path, codec):
                raise ImageError(f"{self.path.suffix} cannot hold {codec} audio as it is")
            self._audio = (src, audio, self.container.add_stream_from_template(audio))
        except BaseException:
            src.close()
            raise
        return codec

    def _mux_audio(self) -> None:
        if self._audio is None:
            return
        src, audio, out = self._audio
        for packet in src.demux(audio):
            if packet.dts is None:  # the demuxer's flush packet
                continue
            packet.stream = out
            self.container.mux(packet)

    def _close_audio(self) -> None:
        if self._audio is not None:
            self._audio[0].close()
            self._audio = None

    def _open_stream(self, width: int, height: int) -> None:
        stream = self.container.add_stream(self.codec, rate=self.rate)
        stream.width, stream.height = width, height
        odd = width % 2 or height % 2
        if odd and self.codec in ("mpeg4", "libopenh264"):
            raise ImageError(
                f"{self.path}: {self.codec} cannot encode a {width}x{height} video (odd size); "
                "use an even output size, or an image sequence"
            )
        # 4:2:0 is what every player plays, but it needs even sizes; 4:4:4 keeps odd ones.
        stream.pix_fmt = "yuv444p" if odd else "yuv420p"
        context = stream.codec_context
        context.colorspace = context.color_primaries = context.color_trc = _AVCOL_BT709
        context.color_range = _AVCOL_RANGE_MPEG
        if self.codec == "libx264":
            stream.options = {"crf": str(self.crf), "preset": "medium"}
        elif self.codec == "libvpx-vp9":
            stream.options = {"crf": str(self.crf + 12), "b": "0", "row-mt": "1"}
        self.stream = stream

    def write(self, index: int, image: np.ndarray) -> None:
        rgb = _to_rgb8(image)
        if self.stream is None:
            self._open_stream(rgb.shape[1], rgb.shape[0])
        frame = self.av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(
            format=self.stream.pix_fmt,
            src_colorspace="ITU709",
            dst_colorspace="ITU709",
            src_color_range="JPEG",  # RGB is full range
            dst_color_range="MPEG",
        )
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        try:
            if self.stream is not None:
                for packet in self.stream.encode(None):
                    self.container.mux(packet)
                self._mux_audio()
            self.container.close()
        except BaseException:
            self.abort()
            raise
        finally:
            self._close_audio()
        self._commit()

    def abort(self) -> None:
        self._close_audio()
        try:
            self.container.close()
        except Exception:  # already broken; the file goes anyway
            pass
        self._remove()


class AnimatedImageWriter(_SingleFile):
    """An animated GIF or WebP (Pillow), written in one go when closed.

    Frames are held until then: GIF frames as 8-bit palette images (1 byte a pixel),
    WebP frames as RGB(A); use a video or an image sequence for long clips.  Frame times
    are rounded to the format's unit (10 ms for GIF, 1 ms for WebP) without drift, so
    the average rate stays the input's.
    """

    def __init__(self, path: str | os.PathLike, rate: Fraction) -> None:
        super().__init__(path)
        self.rate = Fraction(rate)
        self.gif = self.path.suffix.lower() == ".gif"
        self.images: list = []

    def write(self, index: int, image: np.ndarray) -> None:
        from PIL import Image

        if self.gif:
            im = Image.fromarray(_to_rgb8(image)).convert("P", palette=Image.Palette.ADAPTIVE)
        else:
            a = np.asarray(image)
            has_alpha = a.ndim == 3 and a.shape[2] in (2, 4)
            im = Image.fromarray(_to_rgb8(a, alpha=has_alpha))
        self.images.append(im)
        self.frames += 1

    def durations(self) -> list[int]:
        """Per-frame display times in ms, rounded to the format's unit without drift."""
        unit = 10 if self.gif else 1
        ends = [
            round(Fraction(1000 * (i + 1)) / self.rate / unit) * unit for i in range(self.frames)
        ]
        starts = [0] + ends[:-1]
        return [max(unit, e - s) for s, e in zip(starts, ends, strict=True)]

    def close(self) -> None:
        if not self.images:
            self._commit()  # raises: nothing to write
        try:
            first, rest = self.images[0], self.images[1:]
            kw = {"format": "GIF"} if self.gif else {"format": "WEBP", "quality": 90}
            first.save(
                self.tmp, save_all=True, append_images=rest, duration=self.durations(), loop=0, **kw
            )
        except BaseException:
            self.abort()
            raise
        self.images = []
        self._commit()

    def abort(self) -> None:
        self.images = []
        self._remove()


def open_writer(output: str | os.PathLike, rate: Fraction) -> FrameWriter:
    """The writer for ``output``: a video, an animated GIF/WebP, or an image sequence.

    An image sequence is a folder (frames ``frame_####.png`` in it; created if its parent
    exists) or a file pattern with ``#`` or ``%0Nd`` for the frame number.

    Raises
    ------
    ImageError
        If the output type is unknown or its folder does not exist.
    """
    text = os.fspath(output)
    path = Path(text)
    if path.is_dir() or text.endswith(("/", os.sep)):
        if not path.parent.exists():
            raise ImageError(f"the folder {path.parent} does not exist; create it first")
        path.mkdir(exist_ok=True)
        return ImageSequenceWriter(path / "frame_####.png")
    if not path.parent.exists():
        raise ImageError(f"the folder {path.parent} does not exist; create it first")
    suffix = path.suffix.lower()
    if _HASHES.search(path.name) or _PRINTF.search(path.name):
        return ImageSequenceWriter(text)
    if suffix in VIDEO_SUFFIXES:
        return VideoWriter(path, rate)
    if suffix in ANIMATED_SUFFIXES:
        return AnimatedImageWriter(path, rate)
    if suffix in RASTER_SUFFIXES:
        return ImageSequenceWriter(text)  # raises: a pattern is needed
    raise ImageError(
        f"{path}: unknown output type {suffix or '(none)'}; use a video ("
        + ", ".join(sorted(VIDEO_SUFFIXES))
        + "), .gif, .webp, a folder, or an image pattern such as glass_####.png"
    )


def rate_of(text: str) -> Fraction:
    """A frame rate from ``24``, ``29.97`` or ``30000/1001``."""
    try:
        rate = Fraction(text)
    except (ValueError, ZeroDivisionError):
        raise ImageError(
            f"frame rate {text!r} is not a number; write e.g. 24 or 30000/1001"
        ) from None
    if not 0 < rate <= 1000:
        raise ImageError(f"frame rate {text} is outside 0 to 1000 frames per second")
    return rate
