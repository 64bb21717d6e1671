"""Pixels between Blender images and the engine's arrays.

Blender's side (checked in Blender 5.0, see tests/blender/):

* ``image.pixels`` is flat float32, ``channels`` values a pixel, the bottom row first.
* Byte images hold sRGB-encoded values / 255 with straight alpha.
* Float images hold scene-linear values (Linear Rec.709) with premultiplied alpha, except
  non-colour data (``colorspace_settings.is_data``), whose values are used as they are.

The engine's side: it compares colours as the eye sees them, on display-referred (sRGB)
values with straight alpha, like the photographs of the paper; so a photo gives the same
mosaic in Blender, GIMP and the command line.  Byte images go in as ``uint8`` (exactly the
bytes of the file), float images as float32 sRGB, and the result is converted back.
"""

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Encoding",
    "ImagePixelsError",
    "flat",
    "linear_from_srgb",
    "read",
    "srgb_from_linear",
    "to_blender",
    "write",
]


def srgb_from_linear(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer function (IEC 61966-2-1), float32; negative values become 0."""
    x = np.maximum(linear, np.float32(0.0))
    curve = np.float32(1.055) * np.power(x, np.float32(1.0 / 2.4)) - np.float32(0.055)
    return np.where(x <= np.float32(0.0031308), x * np.float32(12.92), curve).astype(np.float32)


def linear_from_srgb(encoded: np.ndarray) -> np.ndarray:
    """Inverse of :func:`srgb_from_linear`, float32."""
    x = np.maximum(encoded, np.float32(0.0))
    curve = np.power((x + np.float32(0.055)) / np.float32(1.055), np.float32(2.4))
    return np.where(x <= np.float32(0.04045), x / np.float32(12.92), curve).astype(np.float32)


@dataclass(frozen=True)
class Encoding:
    """How an image's pixels were turned into the engine's array, to turn the result back."""

    is_float: bool  # float buffer (scene-linear, premultiplied) rather than bytes
    is_data: bool  # non-colour data: no colour conversion


class ImagePixelsError(ValueError):
    """The image has no pixels to read (not loaded, file missing, empty)."""


def flat(image) -> np.ndarray:
    """``image.pixels`` as one float32 array (bottom row first)."""
    if image.type in {"RENDER_RESULT", "COMPOSITING"}:
        raise ImagePixelsError(
            f"Blender does not give add-ons the pixels of {image.name!r}; save it "
            "(Image > Save As) and open the saved file, or tick Stained glass the render "
            "in the render properties"
        )
    # len(image.pixels) loads the image if needed; a missing file gives 0.
    count = len(image.pixels)
    width, height = image.size
    if count == 0 or width * height * image.channels != count:
        raise ImagePixelsError(
            f"image {image.name!r} has no pixels to read; check that its file "
            f"({image.filepath or 'none'}) exists and can be loaded"
        )
    buffer = np.empty(count, np.float32)  # foreach_get needs float32: float64 raises
    image.pixels.foreach_get(buffer)
    return buffer


def read(
    image, buffer: np.ndarray | None = None, *, keep_alpha: bool = False
) -> tuple[np.ndarray, Encoding]:
    """The engine's input for ``image``: ``(H, W, C)`` with the top row first.

    ``uint8`` for byte images, float32 sRGB in [0, 1] (straight alpha) for float images.
    An alpha channel that is 1 everywhere is left out, so an opaque image gives the mosaic of
    its colours alone, as the same file does on the command line (``keep_alpha`` keeps it:
    the frames of an animation must all have the same layout).  ``buffer`` is
    :func:`flat`'s array when the caller already has it.
    """
    if buffer is None:
        buffer = flat(image)
    width, height = image.size
    channels = image.channels
    # Blender stores the bottom row first; the engine (and every image file) the top row.
    pixels = buffer.reshape(height, width, channels)[::-1]
    has_alpha = channels in (2, 4)
    dropped_alpha = has_alpha and not keep_alpha and bool(np.all(pixels[..., -1] == 1.0))
    is_float = bool(image.is_float)
    is_data = bool(image.colorspace_settings.is_data)
    encoding = Encoding(is_float, is_data)
    if dropped_alpha:
        pixels = pixels[..., :-1]
    if not is_float:
        # Exactly the file's bytes: Blender gives them as byte / 255 in float32.
        return np.rint(pixels * np.float32(255.0)).astype(np.uint8), encoding
    pixels = pixels.copy()  # the reversed view is turned into a new array below
    if has_alpha and not dropped_alpha:
        alpha = pixels[..., -1:]
        colour = pixels[..., :-1]
        # Float buffers are premultiplied; the engine wants straight colour.
        np.divide(colour, alpha, out=colour, where=alpha > 0)
    if not is_data:
        colour_channels = channels - 1 if has_alpha and not dropped_alpha else pixels.shape[2]
        pixels[..., :colour_channels] = srgb_from_linear(pixels[..., :colour_channels])
    return pixels, encoding


def to_blender(result: np.ndarray, encoding: Encoding, channels: int) -> np.ndarray:
    """The flat float32 buffer, bottom row first, of the engine's ``result`` (laid out as
    :func:`read` gave it) for an image with ``channels`` channels (1 to 4)."""
    if result.ndim == 2:
        result = result[:, :, None]
    has_alpha = result.shape[2] in (2, 4)
    colour_channels = result.shape[2] - 1 if has_alpha else result.shape[2]
    if encoding.is_float:
        pixels = np.array(result, np.float32)  # a copy: the engine's array stays as it is
        if not encoding.is_data:
            pixels[..., :colour_channels] = linear_from_srgb(pixels[..., :colour_channels])
        if has_alpha:
            pixels[..., :colour_channels] *= pixels[..., -1:]  # back to premultiplied
    else:
        pixels = result.astype(np.float32) / np.float32(255.0)
    colour = pixels[..., :colour_channels]
    alpha = pixels[..., -1:] if has_alpha else np.ones(pixels.shape[:2] + (1,), np.float32)
    want_alpha = channels in (2, 4)
    want_colour = channels - 1 if want_alpha else channels
    if want_colour != colour_channels:
        if colour_channels == 1:
            colour = np.repeat(colour, want_colour, axis=2)
        else:  # RGB into a grey image: the mean of the channels
            colour = colour.mean(axis=2, keepdims=True)
    pixels = np.concatenate([colour, alpha], axis=2) if want_alpha else colour
    return np.ascontiguousarray(pixels[::-1], np.float32).reshape(-1)


def write(image, result: np.ndarray, encoding: Encoding) -> None:
    """Put the engine's ``result`` into ``image``, resizing it to the result's size."""
    height, width = result.shape[:2]
    if tuple(image.size) != (width, height):
        image.scale(width, height)
    image.pixels.foreach_set(to_blender(result, encoding, image.channels))
    image.update()
