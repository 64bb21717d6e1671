"""Pixel formats in and out of the engine.

The engine works on float32 values in [0, 1] with the colour channels (1 for grey, 3 for
RGB) apart from alpha.  Callers give and get back their own dtype and channel layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Layout", "to_working", "from_working"]

_SUPPORTED = (np.uint8, np.uint16, np.float32, np.float64)


class ImageError(ValueError):
    """The image array cannot be processed as given."""


@dataclass(frozen=True)
class Layout:
    """How the caller's image was laid out, so the result can be returned the same way."""

    dtype: np.dtype
    ndim: int  # 2 for (H, W), 3 for (H, W, C)
    channels: int  # colour channels: 1 or 3
    has_alpha: bool


def to_working(image: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, Layout]:
    """Split ``image`` into float32 colour ``(H, W, C)`` and alpha ``(H, W)`` (or None).

    Accepts ``(H, W)`` grey, ``(H, W, 1)`` grey, ``(H, W, 2)`` grey+alpha, ``(H, W, 3)`` RGB
    and ``(H, W, 4)`` RGBA, as uint8, uint16, float32 or float64 (floats in [0, 1]; values
    outside are clipped).  The caller's array is never modified: a new array is returned.
    """
    if not isinstance(image, np.ndarray):
        raise ImageError(f"image must be a numpy array, not {type(image).__name__}")
    if image.dtype.type not in _SUPPORTED:
        raise ImageError(
            f"image dtype {image.dtype} is not supported; convert it to uint8, uint16, "
            "float32 or float64"
        )
    if image.ndim == 2:
        arr = image[:, :, None]
    elif image.ndim == 3 and image.shape[2] in (1, 2, 3, 4):
        arr = image
    else:
        raise ImageError(
            f"image shape {image.shape} is not (H, W) or (H, W, C) with C in 1..4 "
            "(grey, grey+alpha, RGB, RGBA)"
        )
    h, w, c = arr.shape
    if h < 1 or w < 1:
        raise ImageError(f"image shape {image.shape} is empty")
    if image.dtype == np.uint8:
        work = arr.astype(np.float32) / np.float32(255.0)
    elif image.dtype == np.uint16:
        work = arr.astype(np.float32) / np.float32(65535.0)
    else:
        if not np.isfinite(arr).all():
            raise ImageError(
                "image contains NaN or infinite values; replace them (e.g. np.nan_to_num) "
                "before making a mosaic"
            )
        # astype copies, so clipping below never touches the caller's array.
        work = np.clip(arr.astype(np.float32, copy=True), 0.0, 1.0)
    has_alpha = c in (2, 4)
    channels = 1 if c in (1, 2) else 3
    color = np.ascontiguousarray(work[:, :, :channels])
    alpha = np.ascontiguousarray(work[:, :, channels]) if has_alpha else None
    return color, alpha, Layout(image.dtype, image.ndim, channels, has_alpha)


def from_working(color: np.ndarray, alpha: np.ndarray | None, layout: Layout) -> np.ndarray:
    """Join float32 colour (and alpha) back into the caller's dtype and channel layout."""
    parts = [color[:, :, : layout.channels]]
    if layout.has_alpha:
        if alpha is None:
            alpha = np.ones(color.shape[:2], np.float32)
        parts.append(alpha[:, :, None])
    out = np.concatenate(parts, axis=2) if len(parts) > 1 else parts[0]
    out = np.clip(out, 0.0, 1.0)
    if layout.dtype == np.uint8:
        out = np.round(out * 255.0).astype(np.uint8)
    elif layout.dtype == np.uint16:
        out = np.round(out * 65535.0).astype(np.uint16)
    else:
        out = out.astype(layout.dtype)
    if layout.ndim == 2:
        out = out[:, :, 0]
    return out
