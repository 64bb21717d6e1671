"""Reading and writing image files for the command line (Pillow; pypng for 16-bit PNG).

Files are written atomically: to a temporary file beside the target, then renamed, so a
failure or Ctrl-C never leaves a half-written file or destroys an existing one.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from ._pattern import write_atomic
from ._pixels import ImageError

__all__ = ["read_image", "write_image", "DEFAULT_MAX_MEGAPIXELS", "RASTER_SUFFIXES"]

#: Larger images are refused unless the caller raises the limit (decompression bombs).
DEFAULT_MAX_MEGAPIXELS = 250.0
RASTER_SUFFIXES = {".png", ".tif", ".tiff", ".jpg", ".jpeg", ".webp", ".bmp"}
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_bit_depth(head: bytes) -> int | None:
    """Bit depth from a PNG's IHDR chunk, or None when not a PNG."""
    if len(head) >= 26 and head[:8] == _PNG_SIGNATURE and head[12:16] == b"IHDR":
        return head[24]
    return None


def read_image(path: str | os.PathLike, max_megapixels: float = DEFAULT_MAX_MEGAPIXELS):
    """Read an image file into a numpy array in its own bit depth.

    Returns uint8 or uint16 ``(H, W)`` / ``(H, W, C)`` arrays (float32 for float TIFFs),
    C = 2 (grey+alpha), 3 (RGB) or 4 (RGBA).  Raises :class:`ImageError` with a readable
    message for missing, unreadable, corrupt or oversized files.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.exists():
        raise ImageError(f"{path}: no such file")
    if path.is_dir():
        raise ImageError(f"{path} is a folder, not an image file")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ImageError(f"{path}: cannot read it ({e.strerror})") from None
    limit = int(max_megapixels * 1e6)
    Image.MAX_IMAGE_PIXELS = None  # we check the size ourselves, before decoding
    try:
        with Image.open(io.BytesIO(data)) as im:
            w, h = im.size
            if w * h > limit:
                raise ImageError(
                    f"{path} is {w}x{h} ({w * h / 1e6:.0f} megapixels), more than the limit of "
                    f"{max_megapixels:g}; raise it with --max-megapixels if the file is genuine"
                )
            if _png_bit_depth(data[:32]) == 16 and im.mode not in ("I;16", "I;16B", "I"):
                return _read_png16(data, path)
            return _from_pil(im, path)
    except UnidentifiedImageError:
        raise ImageError(f"{path}: not an image file Pillow can read") from None
    except ImageError:
        raise
    except (OSError, SyntaxError, ValueError) as e:
        raise ImageError(f"{path}: the file is corrupt or truncated ({e})") from None


def _from_pil(im, path: Path) -> np.ndarray:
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


def _read_png16(data: bytes, path: Path) -> np.ndarray:
    import png

    try:
        w, h, rows, info = png.Reader(bytes=data).asDirect()
        planes = info["planes"]
        a = np.vstack([np.asarray(r, np.uint16) for r in rows]).reshape(h, w, planes)
    except png.Error as e:
        raise ImageError(f"{path}: the PNG file is corrupt ({e})") from None
    return a[:, :, 0] if planes == 1 else a


def write_image(path: str | os.PathLike, image: np.ndarray, *, quality: int = 92) -> None:
    """Write ``image`` to ``path`` in the format its suffix names, atomically.

    uint16 arrays are written as 16-bit PNG (or 16-bit grey TIFF); JPEG has no alpha, so
    it is dropped there.  Float arrays are written as 16-bit PNG or 8-bit elsewhere.
    """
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
    buf = io.BytesIO()
    if a.dtype == np.uint16 and suffix == ".png":
        import png

        planes = 1 if a.ndim == 2 else a.shape[2]
        png.Writer(
            a.shape[1], a.shape[0], bitdepth=16, greyscale=planes in (1, 2), alpha=planes in (2, 4)
        ).write(buf, a.reshape(a.shape[0], -1))
    else:
        if a.dtype == np.uint16 and not (a.ndim == 2 and suffix in (".tif", ".tiff")):
            a = (a // 257).astype(np.uint8)  # this format takes 8 bits a channel here
        im = Image.fromarray(a) if a.dtype == np.uint8 or a.ndim == 2 else None
        if im is None:
            raise ImageError(f"cannot write a {a.dtype} {a.shape} array as {suffix}")
        fmt = {".jpg": "JPEG", ".jpeg": "JPEG", ".tif": "TIFF", ".tiff": "TIFF"}.get(
            suffix, suffix[1:].upper()
        )
        kw = {"quality": quality} if fmt in ("JPEG", "WEBP") else {}
        im.save(buf, format=fmt, **kw)
    write_atomic(path, buf.getvalue())
