"""Pixels between GIMP drawables and the engine, always as float32 bytes (the engine's
working type, and the pixels of the engine's process contract).

Reading and writing in a float format is a lossless round trip for 8-bit, 16-bit, half and
float images (GIMP converts), so one code path serves every precision.  The formats are the
non-linear ones (R'G'B', Y'): the engine compares colours as the eye sees them, like the
sRGB photographs of the paper.  Coordinates are the drawable's own unless said otherwise.
Only the standard library and ``gi``: the bytes go to the engine as they are, in-process or
through a pipe, with no per-pixel Python.
"""

from __future__ import annotations

from dataclasses import dataclass

import gi

gi.require_version("Gimp", "3.0")
gi.require_version("Gegl", "0.4")
from gi.repository import Gegl, Gimp  # noqa: E402

from .i18n import _  # noqa: E402

__all__ = ["Box", "float_format", "read", "read_mask", "write"]


@dataclass(frozen=True)
class Box:
    """A rectangle of a drawable: x, y in the drawable, width, height."""

    x: int
    y: int
    width: int
    height: int

    def rectangle(self):
        return Gegl.Rectangle.new(self.x, self.y, self.width, self.height)


def float_format(drawable) -> tuple[str, int]:
    """The babl float format that keeps ``drawable``'s channels, and their count."""
    alpha = drawable.has_alpha()
    if drawable.is_gray():
        return ("Y'A float", 2) if alpha else ("Y' float", 1)
    return ("R'G'B'A float", 4) if alpha else ("R'G'B' float", 3)


def read(drawable, box: Box) -> tuple[bytes, tuple[int, int, int]]:
    """The float32 pixels of ``box`` in [0, 1] and their shape ``(H, W, C)``, C = 1..4 as
    the drawable has."""
    fmt, channels = float_format(drawable)
    raw = drawable.get_buffer().get(box.rectangle(), 1.0, fmt, Gegl.AbyssPolicy.CLAMP)
    return bytes(raw), (box.height, box.width, channels)


def read_mask(channel, rect: tuple[int, int, int, int]) -> bytes:
    """The float32 ``(H, W)`` coverage of a channel (or the selection) over ``rect`` =
    (x, y, width, height) in image coordinates.  Linear "Y float": a mask value is a
    coverage, not a colour, so it must not be gamma-encoded."""
    x, y, w, h = rect
    raw = channel.get_buffer().get(
        Gegl.Rectangle.new(x, y, w, h), 1.0, "Y float", Gegl.AbyssPolicy.NONE
    )
    return bytes(raw)


def _checked(drawable, shape, expected) -> str:
    fmt, channels = float_format(drawable)
    if tuple(shape) != (*expected, channels):
        raise ValueError(f"result has shape {tuple(shape)}, the region needs {expected}")
    return fmt


def write(drawable, box: Box, data, shape) -> None:
    """Put the float32 pixels ``data`` of ``shape`` into ``box`` as one undo step of the
    drawable, blended through the selection mask (feathered edges included) by GIMP."""
    fmt = _checked(drawable, shape, (box.height, box.width))
    shadow = drawable.get_shadow_buffer()
    shadow.set(box.rectangle(), fmt, bytes(data))
    shadow.flush()  # without it merge_shadow sees stale tiles
    drawable.merge_shadow(True)
    drawable.update(box.x, box.y, box.width, box.height)


def write_direct(drawable, data, shape) -> None:
    """Fill a drawable that is not part of any undo history yet (a layer of a new image)."""
    h, w = shape[:2]
    fmt = _checked(drawable, shape, (h, w))
    buffer = drawable.get_buffer()
    buffer.set(Gegl.Rectangle.new(0, 0, w, h), fmt, bytes(data))
    buffer.flush()
    drawable.update(0, 0, w, h)


def drawable_offsets(drawable) -> tuple[int, int]:
    """Top-left corner of ``drawable`` in image coordinates."""
    ok, x, y = drawable.get_offsets()
    return (x, y) if ok else (0, 0)


def new_image_for(drawable, width: int, height: int):
    """A new image of ``drawable``'s kind (RGB/grey, same precision) with one layer."""
    image = drawable.get_image()
    base = Gimp.ImageBaseType.GRAY if drawable.is_gray() else Gimp.ImageBaseType.RGB
    result = Gimp.Image.new_with_precision(width, height, base, image.get_precision())
    if drawable.is_gray():
        kind = Gimp.ImageType.GRAYA_IMAGE if drawable.has_alpha() else Gimp.ImageType.GRAY_IMAGE
    else:
        kind = Gimp.ImageType.RGBA_IMAGE if drawable.has_alpha() else Gimp.ImageType.RGB_IMAGE
    layer = Gimp.Layer.new(
        result,
        _("Stained glass of {layer}").format(layer=drawable.get_name()),
        width,
        height,
        kind,
        100.0,
        Gimp.LayerMode.NORMAL,
    )
    result.insert_layer(layer, None, 0)
    return result, layer
