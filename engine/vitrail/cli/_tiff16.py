"""16-bit colour TIFF, which Pillow reads and writes only as 8 bits a channel.

Pillow parses the tags; the strips are read here (TIFF 6.0: none, deflate or PackBits,
the horizontal predictor), and writing makes a plain baseline TIFF with deflate strips.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from .. import ImageError

__all__ = ["encode", "is_sixteen_bit", "read"]

_BITS, _SAMPLES, _FORMAT, _PLANAR = 258, 277, 339, 284
_STRIP_BYTES = 1 << 18  # about 256 KB of pixels a strip, as libtiff writes


def is_sixteen_bit(im) -> bool:
    """Whether ``im`` is an RGB or RGBA TIFF with 16-bit unsigned samples."""
    if im.format != "TIFF":
        return False
    tags = im.tag_v2
    bits = tags.get(_BITS)
    samples = tags.get(_SAMPLES, 1)
    bits = bits if isinstance(bits, tuple) else (bits,)
    return (
        samples in (3, 4)
        and im.mode in ("RGB", "RGBA")
        and len(bits) >= 1
        and all(b == 16 for b in bits)
        and tags.get(_FORMAT, 1) in (1, (1,) * samples)
    )


def read(im, path: Path) -> np.ndarray | None:
    """The ``(H, W, C)`` uint16 pixels of a TIFF that :func:`is_sixteen_bit` accepts.

    Strips with no compression, deflate or PackBits, with or without the horizontal
    predictor, are decoded here; for anything else (LZW, tiles, separate planes) None is
    returned and the caller reads the file as Pillow does, at 8 bits (and says so).
    """
    tags = im.tag_v2
    w, h = im.size
    c = int(tags.get(_SAMPLES))
    compression = tags.get(259, 1)
    predictor = tags.get(317, 1)
    if (
        tags.get(_PLANAR, 1) != 1
        or 322 in tags  # tiled
        or compression not in (1, 8, 32946, 32773)
        or predictor not in (1, 2)
    ):
        return None
    offsets = tags.get(273)
    counts = tags.get(279)
    rows_per_strip = min(int(tags.get(278, h)), h)
    if not offsets or not counts or len(offsets) != len(counts):
        raise ImageError(f"{path}: the TIFF has no valid strips; the file is corrupt")
    row = w * c * 2
    fp = im.fp
    parts = []
    for k, (offset, count) in enumerate(zip(offsets, counts, strict=True)):
        rows = min(rows_per_strip, h - k * rows_per_strip)
        if rows <= 0:
            break
        fp.seek(offset)
        data = fp.read(count)
        if compression in (8, 32946):
            data = zlib.decompress(data)
        elif compression == 32773:
            data = _unpack_bits(data, rows * row)
        if len(data) < rows * row:
            raise ImageError(f"{path}: strip {k + 1} of the TIFF is truncated")
        parts.append(data[: rows * row])
    dtype = ">u2" if tags._endian == ">" else "<u2"
    a = np.frombuffer(b"".join(parts), dtype)
    if a.size != h * w * c:
        raise ImageError(f"{path}: the TIFF's strips do not hold {w}x{h} pixels")
    a = a.reshape(h, w, c).astype(np.uint16)
    if predictor == 2:  # horizontal differencing (TIFF 6.0 section 14), modulo 2**16
        a = np.cumsum(a, axis=1, dtype=np.uint16)
    return a


def _unpack_bits(data: bytes, size: int) -> bytes:
    from PIL import Image

    # Pillow's PackBits decoder, run over an 8-bit image exactly the size of the bytes.
    width = 1 << 12
    rows = -(-size // width)
    im = Image.new("L", (width, rows))
    decoder = Image._getdecoder("L", "packbits", ("L",))
    decoder.setimage(im.im, (0, 0, width, rows))
    decoder.decode(data)
    return im.tobytes()[:size]


def encode(a: np.ndarray, icc: bytes | None = None) -> bytes:
    """A little-endian baseline TIFF of ``a`` ``(H, W, C)`` uint16, C = 3 (RGB) or 4 (RGBA).

    (Pillow opens no 16-bit grey+alpha TIFF, so none is written.)
    """
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"16-bit TIFF is written for RGB and RGBA, not {a.shape}")
    h, w, c = a.shape
    row = w * c * 2
    rows_per_strip = max(1, min(h, _STRIP_BYTES // row))
    raw = np.ascontiguousarray(a, "<u2").tobytes()
    strips = [
        zlib.compress(raw[y * row : min(h, y + rows_per_strip) * row], 6)
        for y in range(0, h, rows_per_strip)
    ]
    out = bytearray(b"II*\x00\x00\x00\x00\x00")
    offsets = []
    for s in strips:
        offsets.append(len(out))
        out += s
        if len(out) % 2:
            out += b"\x00"  # values start on a word boundary
    alpha = c == 4
    tags = [
        (256, 4, [w]),  # ImageWidth, LONG
        (257, 4, [h]),  # ImageLength
        (258, 3, [16] * c),  # BitsPerSample, SHORT
        (259, 3, [8]),  # Compression: deflate
        (262, 3, [2]),  # Photometric: RGB
        (273, 4, offsets),  # StripOffsets
        (277, 3, [c]),  # SamplesPerPixel
        (278, 4, [rows_per_strip]),  # RowsPerStrip
        (279, 4, [len(s) for s in strips]),  # StripByteCounts
        (284, 3, [1]),  # PlanarConfiguration: chunky
    ]
    if alpha:
        tags.append((338, 3, [2]))  # ExtraSamples: unassociated alpha
    tags.append((339, 3, [1] * c))  # SampleFormat: unsigned
    if icc:
        tags.append((34675, 7, icc))  # InterColorProfile, UNDEFINED
    ifd_at = len(out)
    struct.pack_into("<I", out, 4, ifd_at)
    size = {3: 2, 4: 4, 7: 1}
    extra_at = ifd_at + 2 + 12 * len(tags) + 4
    entries, extra = [], bytearray()
    for tag, kind, values in tags:
        data = (
            bytes(values)
            if kind == 7
            else struct.pack("<" + {3: "H", 4: "I"}[kind] * len(values), *values)
        )
        count = len(values)
        if len(data) <= 4:
            field = data.ljust(4, b"\x00")
        else:
            field = struct.pack("<I", extra_at + len(extra))
            extra += data
            if len(extra) % 2:
                extra += b"\x00"
        assert size[kind] * count == len(data)
        entries.append(struct.pack("<HHI", tag, kind, count) + field)
    out += struct.pack("<H", len(tags)) + b"".join(entries) + b"\x00\x00\x00\x00" + extra
    return bytes(out)
