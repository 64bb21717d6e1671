"""Reading and writing image files for the command line (Pillow; pypng for 16-bit PNG).

Files are written atomically: to a temporary file beside the target, then renamed, so a
failure or Ctrl-C never leaves a half-written file or destroys an existing one.

What a photo means is kept: the EXIF orientation is applied on reading (a portrait phone
photo stays upright), the ICC profile travels to outputs that can hold it, and 16 bits a
channel stay 16 bits (PNG and TIFF).
"""

from __future__ import annotations

import io
import logging
import math
import os
import stat
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import ImageError
from .._pattern import write_atomic
from . import _tiff16
from ._defaults import DEFAULT_MAX_MEGAPIXELS

__all__ = [
    "DEFAULT_MAX_MEGAPIXELS",
    "RASTER_SUFFIXES",
    "ImageBytes",
    "ImageHeader",
    "Picture",
    "check_encodable",
    "check_output_path",
    "describe_layout",
    "encode_image",
    "load_image",
    "probe_image",
    "read_image",
    "regular_file",
    "write_image",
]

log = logging.getLogger("vitrail")

RASTER_SUFFIXES = {".png", ".tif", ".tiff", ".jpg", ".jpeg", ".webp", ".bmp"}
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_FORMATS = {".jpg": "JPEG", ".jpeg": "JPEG", ".tif": "TIFF", ".tiff": "TIFF"}
_ORIENTATION = 0x0112  # EXIF tag
# Formats whose files can hold an ICC profile (Pillow writes it for these).
_ICC_FORMATS = {"PNG", "JPEG", "TIFF", "WEBP"}
#: How 8-bit PNG files are compressed (``--png-compression``): "fast", zlib's run-length
#: strategy after PNG's row filters, writes a mosaic about 3x faster than Pillow's default
#: (level 6) in files 8-14% larger; "small" is zlib's level 9 (GIMP's default), 3-5%
#: smaller than level 6 and about 9x slower.
PNG_COMPRESSION = {"fast": {"compress_type": zlib.Z_RLE}, "small": {"compress_level": 9}}


@dataclass(frozen=True)
class ImageHeader:
    """What an image file holds, from its header alone (nothing decoded).

    ``width`` and ``height`` are those of the upright picture (after EXIF orientation);
    ``channels`` 1 to 4; ``bytes_per_sample`` 1, 2 or 4.
    """

    width: int
    height: int
    channels: int
    bytes_per_sample: int

    @property
    def decoded_bytes(self) -> int:
        """Bytes of the decoded pixels, as :func:`read_image` returns them."""
        return self.width * self.height * self.channels * self.bytes_per_sample


@dataclass(frozen=True)
class Picture:
    """Decoded pixels and what travels with them to the outputs."""

    pixels: np.ndarray
    icc_profile: bytes | None = None


@dataclass(frozen=True)
class ImageBytes:
    """The bytes of an image file that is no file on disk: what came on standard input.

    :func:`probe_image` and :func:`load_image` take one where they take a path; messages
    call it by ``name``.
    """

    data: bytes
    name: str = "standard input"

    def __str__(self) -> str:
        return self.name


def _source(path) -> Path | ImageBytes:
    """A path checked to be a regular file (see :func:`regular_file`), or the bytes as given."""
    return path if isinstance(path, ImageBytes) else regular_file(path)


def regular_file(path: str | os.PathLike) -> Path:
    """``path``, checked to be a regular file before anything opens it.

    A FIFO would block the first read for good and a device such as ``/dev/zero`` never
    ends, so both are refused from ``stat`` alone.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise ImageError(f"{path}: no such file") from None
    except OSError as e:
        raise ImageError(f"{path}: cannot read it ({e.strerror})") from None
    if stat.S_ISDIR(mode):
        raise ImageError(f"{path} is a folder, not an image file")
    if not stat.S_ISREG(mode):
        raise ImageError(
            f"{path} is not a regular file (a pipe, a device or a socket); give an image file"
        )
    return path


def _check_limit(max_megapixels: float) -> int:
    if isinstance(max_megapixels, bool) or not (
        isinstance(max_megapixels, (int, float)) and math.isfinite(max_megapixels)
    ):
        raise ImageError(f"max_megapixels {max_megapixels!r} is not a finite number; give e.g. 250")
    if max_megapixels <= 0:
        raise ImageError(f"max_megapixels {max_megapixels:g} must be more than 0")
    return int(max_megapixels * 1e6)


def _open(path: Path | ImageBytes):
    from PIL import Image, UnidentifiedImageError

    Image.MAX_IMAGE_PIXELS = None  # we check the size ourselves, before decoding
    try:
        if isinstance(path, ImageBytes):
            return Image.open(io.BytesIO(path.data))
        return Image.open(path)  # reads the header only, never a whole large non-image
    except UnidentifiedImageError:
        raise ImageError(f"{path}: not an image file Pillow can read") from None
    except (OSError, SyntaxError, ValueError, struct.error) as e:
        raise ImageError(f"{path}: the file is corrupt or truncated ({e})") from None


def _header(im, path: Path) -> ImageHeader:
    w, h = im.size
    if _orientation(im) in (5, 6, 7, 8):
        w, h = h, w
    bands = len(im.getbands())
    if im.mode == "P":
        bands = 4 if "transparency" in im.info else 3
    elif im.mode not in ("1", "L", "LA", "RGB", "RGBA", "I", "F") and not im.mode.startswith(
        "I;16"
    ):
        bands = 4 if "A" in im.getbands() else 3  # converted to RGB(A)
    if _sixteen_bit_png(im) or im.mode.startswith("I;16") or _tiff16.is_sixteen_bit(im):
        size = 2
    elif im.mode in ("I", "F"):
        size = 4 if im.mode == "F" else 2
    else:
        size = 1
    return ImageHeader(w, h, bands, size)


def probe_image(
    path: str | os.PathLike | ImageBytes, max_megapixels: float = DEFAULT_MAX_MEGAPIXELS
) -> ImageHeader:
    """The header of an image file: its size, channels and bit depth, nothing decoded.

    Raises :class:`ImageError` for a missing file, a folder, a pipe or device, a file that
    is no image, and an image beyond ``max_megapixels``.
    """
    path = _source(path)
    limit = _check_limit(max_megapixels)
    with _open(path) as im:
        header = _header(im, path)
    _check_size(header, path, limit, max_megapixels)
    return header


def _check_size(header: ImageHeader, path: Path, limit: int, max_megapixels: float) -> None:
    w, h = header.width, header.height
    if w * h > limit:
        raise ImageError(
            f"{path} is {w}x{h} ({w * h / 1e6:.0f} megapixels), more than the limit of "
            f"{max_megapixels:g}; raise it with --max-megapixels if the file is genuine"
        )


def load_image(
    path: str | os.PathLike | ImageBytes, max_megapixels: float = DEFAULT_MAX_MEGAPIXELS
) -> Picture:
    """Read an image file: its pixels, upright, in its own bit depth, and its ICC profile.

    Pixels are uint8 or uint16 ``(H, W)`` / ``(H, W, C)`` arrays (float32 for float
    TIFFs), C = 2 (grey+alpha), 3 (RGB) or 4 (RGBA), turned as the EXIF orientation says.
    Raises :class:`ImageError` with a readable message for missing, unreadable, corrupt or
    oversized files, and for anything that is not a regular file.  ``path`` may be an
    :class:`ImageBytes` (standard input).
    """
    path = _source(path)
    limit = _check_limit(max_megapixels)
    with _open(path) as im:
        header = _header(im, path)
        _check_size(header, path, limit, max_megapixels)
        icc = im.info.get("icc_profile") or None
        orientation = _orientation(im)
        try:
            if _sixteen_bit_png(im):
                pixels = _read_png16(path)
            elif _tiff16.is_sixteen_bit(im):
                pixels = _tiff16.read(im, path)
                if pixels is None:
                    log.warning(
                        "vitrail: %s: this 16-bit TIFF's compression is read at 8 bits a "
                        "channel; save it uncompressed, with ZIP/deflate, or as 16-bit PNG to "
                        "keep 16 bits",
                        path,
                    )
                    pixels = _from_pil(im)
            else:
                pixels = _from_pil(im)
        except ImageError:
            raise  # already says what is wrong (an ImageError is a ValueError)
        except (OSError, SyntaxError, ValueError, struct.error, zlib.error, EOFError) as e:
            raise ImageError(f"{path}: the file is corrupt or truncated ({e})") from None
    return Picture(_upright(pixels, orientation), icc)


def read_image(path: str | os.PathLike, max_megapixels: float = DEFAULT_MAX_MEGAPIXELS):
    """The pixels of an image file (see :func:`load_image`)."""
    return load_image(path, max_megapixels).pixels


def _orientation(im) -> int:
    """The EXIF orientation (1 to 8), read without decoding any pixels.

    ``im.getexif()`` would decode a whole PNG to look for an eXIf chunk after the pixels,
    before the size is checked; the EXIF block read with the header is enough.
    """
    from PIL import Image

    try:
        if im.format == "TIFF":
            exif = im.getexif()  # the tags were read with the header
        else:
            raw = im.info.get("exif")
            if not raw:
                return 1
            exif = Image.Exif()
            exif.load(raw)
        value = exif.get(_ORIENTATION, 1)
    except Exception:  # a broken EXIF block must not make the picture unreadable
        return 1
    return value if isinstance(value, int) and 1 <= value <= 8 else 1


def _upright(a: np.ndarray, orientation: int) -> np.ndarray:
    """``a`` turned as EXIF orientation ``orientation`` says (PIL.ImageOps.exif_transpose)."""
    if orientation == 1:
        return a
    turned = {
        2: lambda x: x[:, ::-1],
        3: lambda x: x[::-1, ::-1],
        4: lambda x: x[::-1],
        5: lambda x: np.swapaxes(x, 0, 1),
        6: lambda x: np.rot90(x, -1),
        7: lambda x: np.swapaxes(x, 0, 1)[::-1, ::-1],
        8: lambda x: np.rot90(x, 1),
    }[orientation](a)
    return np.ascontiguousarray(turned)


def _sixteen_bit_png(im) -> bool:
    # Pillow reads 16-bit colour PNGs as 8-bit RGB(A); pypng keeps the 16 bits.
    return im.format == "PNG" and im.mode not in ("I;16", "I;16B", "I") and _png_depth(im) == 16


def _png_depth(im) -> int | None:
    fp = im.fp
    if fp is None:
        return None
    position = fp.tell()
    try:
        fp.seek(0)
        head = fp.read(26)
    finally:
        fp.seek(position)
    if len(head) >= 26 and head[:8] == _PNG_SIGNATURE and head[12:16] == b"IHDR":
        return head[24]
    return None


def _from_pil(im) -> np.ndarray:
    im.load()
    mode = im.mode
    if mode in ("I;16", "I;16B", "I;16L"):
        return np.asarray(im, dtype=np.uint16)
    if mode == "I":
        a = np.asarray(im)
        return np.clip(a, 0, 65535).astype(np.uint16)
    if mode == "F":
        return np.clip(np.asarray(im, dtype=np.float32), 0.0, 1.0)
    if mode in ("L", "LA", "RGB", "RGBA"):
        return np.asarray(im).copy()
    if mode == "1":
        return np.asarray(im.convert("L")).copy()
    has_alpha = "A" in im.getbands() or "transparency" in im.info
    return np.asarray(im.convert("RGBA" if has_alpha else "RGB")).copy()


def _read_png16(path: Path | ImageBytes) -> np.ndarray:
    import png

    if isinstance(path, ImageBytes):
        reader = png.Reader(bytes=path.data)
    else:
        reader = png.Reader(filename=str(path))
    try:
        w, h, rows, info = reader.asDirect()
        planes = info["planes"]
        a = np.vstack([np.asarray(r, np.uint16) for r in rows]).reshape(h, w, planes)
    except (png.Error, zlib.error) as e:
        raise ImageError(f"{path}: the PNG file is corrupt ({e})") from None
    return a[:, :, 0] if planes == 1 else a


# --- writing -------------------------------------------------------------------------------


def describe_layout(dtype: np.dtype, channels: int) -> str:
    """``16-bit RGB``, ``8-bit grey+alpha``... for messages."""
    bits = {1: "8-bit", 2: "16-bit"}.get(np.dtype(dtype).itemsize, "float")
    kind = {1: "grey", 2: "grey+alpha", 3: "RGB", 4: "RGBA"}.get(channels, f"{channels}-channel")
    return f"{bits} {kind}"


def check_output_path(path: str | os.PathLike, suffixes: set[str] | None = None) -> Path:
    """Raise :class:`ImageError` unless a file can be written at ``path``: a known suffix
    (from ``suffixes``; None: any), a folder that exists, is a folder and takes new files.

    Called before any work, so that a typo costs nothing; the folder is tried by making
    (and removing) a small file in it, which also catches read-only mounts and ACLs.
    """
    path = Path(path)
    if path.is_dir():
        raise ImageError(f"{path} is a folder; give a file name")
    suffix = path.suffix.lower()
    if suffixes is not None and suffix not in suffixes:
        raise ImageError(
            f"{path}: unknown image type {suffix or '(none)'}; use one of "
            + ", ".join(sorted(suffixes))
        )
    folder = path.parent
    if not folder.exists():
        for above in folder.parents:
            if above.exists() and not above.is_dir():
                raise ImageError(f"{above} is a file, not a folder; {path} cannot be written")
        raise ImageError(f"the folder {folder} does not exist; create it first")
    if not folder.is_dir():
        raise ImageError(f"{folder} is a file, not a folder; {path} cannot be written")
    probe = folder / f".{path.name}.{os.getpid()}.probe"
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    except FileExistsError:
        pass
    except OSError as e:
        raise ImageError(
            f"cannot write in the folder {folder} ({e.strerror}); choose another output"
        ) from None
    try:
        probe.unlink()
    except OSError:
        pass
    return path


def check_encodable(path: str | os.PathLike, dtype, channels: int) -> None:
    """Raise :class:`ImageError` unless ``path``'s format can hold images of this layout.

    It encodes a 2x2 image of the layout with :func:`encode_image`, the very code that
    writes the output, so the check and the writer cannot disagree.
    """
    path = Path(path)
    shape = (2, 2) if channels == 1 else (2, 2, channels)
    try:
        encode_image(path, np.zeros(shape, dtype))
    except ImageError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as e:
        what = describe_layout(dtype, channels)
        raise ImageError(
            f"{path}: {path.suffix} cannot hold {what} images ({e}); use .png or .tif"
        ) from None


def encode_image(
    path: str | os.PathLike,
    image: np.ndarray,
    *,
    icc_profile: bytes | None = None,
    quality: int = 92,
    png_compression: str = "fast",
) -> bytes:
    """The bytes of the file ``write_image`` writes at ``path`` (the suffix picks the type).

    uint16 arrays are written as 16-bit PNG or TIFF; JPEG has no alpha, so it is dropped
    there.  Float arrays are written as 16 bits where the format can, else 8.  8-bit PNG
    is compressed as ``png_compression`` says (a key of :data:`PNG_COMPRESSION`).
    """
    if png_compression not in PNG_COMPRESSION:
        raise ValueError(
            f"png_compression {png_compression!r}: use one of " + ", ".join(PNG_COMPRESSION)
        )
    from PIL import Image

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in RASTER_SUFFIXES:
        raise ImageError(
            f"{path}: unknown image type {suffix or '(none)'}; use one of "
            + ", ".join(sorted(RASTER_SUFFIXES))
        )
    a = np.asarray(image)
    if a.dtype.kind == "f":
        a = np.round(np.clip(a, 0, 1) * 65535).astype(np.uint16)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if suffix in (".jpg", ".jpeg") and a.ndim == 3 and a.shape[2] in (2, 4):
        a = a[:, :, :-1] if a.shape[2] == 4 else a[:, :, 0]
    channels = 1 if a.ndim == 2 else a.shape[2]
    icc = icc_profile if _icc_fits(icc_profile, channels) else None
    if a.dtype == np.uint16 and suffix == ".png":
        return _png16(a, icc)
    if a.dtype == np.uint16 and suffix in (".tif", ".tiff") and channels in (3, 4):
        return _tiff16.encode(a, icc)
    if a.dtype == np.uint16 and not (a.ndim == 2 and suffix in (".tif", ".tiff")):
        a = ((a.astype(np.uint32) + 128) // 257).astype(np.uint8)  # 8 bits a channel here
    if a.dtype != np.uint8 and a.ndim != 2:
        raise ImageError(f"cannot write a {a.dtype} {a.shape} array as {suffix}")
    im = Image.fromarray(a)
    fmt = _FORMATS.get(suffix, suffix[1:].upper())
    kw = {"quality": quality} if fmt in ("JPEG", "WEBP") else {}
    if fmt == "PNG":
        kw.update(PNG_COMPRESSION[png_compression])
    if icc and fmt in _ICC_FORMATS:
        kw["icc_profile"] = icc
    buf = io.BytesIO()
    im.save(buf, format=fmt, **kw)
    return buf.getvalue()


def _icc_fits(icc: bytes | None, channels: int) -> bool:
    """Whether ``icc`` describes images of ``channels`` (its colour space, bytes 16-19)."""
    if not icc or len(icc) < 20:
        return False
    space = icc[16:20]
    return space == (b"GRAY" if channels in (1, 2) else b"RGB ")


def _png16(a: np.ndarray, icc: bytes | None) -> bytes:
    import png

    planes = 1 if a.ndim == 2 else a.shape[2]
    buf = io.BytesIO()
    png.Writer(
        a.shape[1], a.shape[0], bitdepth=16, greyscale=planes in (1, 2), alpha=planes in (2, 4)
    ).write(buf, a.reshape(a.shape[0], -1))
    data = buf.getvalue()
    if not icc:
        return data
    # pypng writes no iCCP chunk; it goes right after IHDR (PNG spec 5.6: before PLTE/IDAT).
    body = b"ICC Profile\x00\x00" + zlib.compress(icc)
    chunk = struct.pack(">I", len(body)) + b"iCCP" + body
    chunk += struct.pack(">I", zlib.crc32(b"iCCP" + body) & 0xFFFFFFFF)
    end_of_ihdr = 8 + 8 + 13 + 4
    return data[:end_of_ihdr] + chunk + data[end_of_ihdr:]


def write_image(
    path: str | os.PathLike,
    image: np.ndarray,
    *,
    icc_profile: bytes | None = None,
    quality: int = 92,
    png_compression: str = "fast",
) -> None:
    """Write ``image`` to ``path`` in the format its suffix names, atomically.

    See :func:`encode_image`; ``icc_profile`` is embedded where the format can hold it.
    """
    data = encode_image(
        path, image, icc_profile=icc_profile, quality=quality, png_compression=png_compression
    )
    write_atomic(path, data)
