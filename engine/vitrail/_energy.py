"""E_color (equation 1) and the per-cell sums that make it cheap.

For a cell k with pixel weights w (alpha; 1 without alpha), the sums W = sum w,
S = sum w R (per channel) and Q = sum w |R|^2 give its error for any colour c in O(1):
E_k(c) = Q - 2 c.S + W |c|^2.  The ``mean`` rule picks the minimiser c = S / W, so
E_k = Q - |S|^2 / W; the ``paper`` rule uses the reference colour under the site.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels

__all__ = ["Reference", "CellStats"]


@dataclass
class Reference:
    """The reference image, flattened: ``color (P, C)``, weights ``w (P,)``, width, height."""

    color: np.ndarray  # (P, C) float32
    w: np.ndarray  # (P,) float32, alpha or ones
    wc: np.ndarray  # (C, P) float64, w * color, channel-major
    q: np.ndarray  # (P,) float64, w * |color|^2
    shape: tuple[int, int]

    @classmethod
    def from_image(cls, color: np.ndarray, alpha: np.ndarray | None) -> Reference:
        h, w, c = color.shape
        flat = color.reshape(-1, c)
        weight = (
            np.ones(h * w, np.float32) if alpha is None else alpha.reshape(-1).astype(np.float32)
        )
        # float64 sums: E = Q - |S|^2 / W cancels, so float32 inputs would cost digits.
        # Stored channel-major, (C, P): bincount then reads each channel without a copy.
        wc = np.empty((c, h * w))
        q = np.empty(h * w)
        if _kernels.AVAILABLE:  # one pass, the same products and sums
            _kernels.reference_sums(flat, weight, wc, q)
        else:
            _reference_sums_numpy(flat, weight, wc, q)
        return cls(flat, weight, wc, q, (h, w))

    @property
    def channels(self) -> int:
        return self.color.shape[1]

    def site_colors(self, xy: np.ndarray) -> np.ndarray:
        """Reference colour under each site (the paper's colour rule), float64 (N, C)."""
        return self.color[xy[:, 1] * self.shape[1] + xy[:, 0]].astype(np.float64)


def _reference_sums_numpy(flat, weight, wc, q) -> None:
    """:func:`vitrail._kernels.reference_sums` in numpy, a channel at a time (without the
    (P, C) float64 temporaries of the whole image); q adds the channels in order."""
    w64 = weight.astype(np.float64)
    for ch in range(flat.shape[1]):
        np.multiply(flat[:, ch], w64, out=wc[ch])
        if ch == 0:
            np.multiply(wc[0], flat[:, 0], out=q)
        else:
            q += wc[ch] * flat[:, ch]


@dataclass
class CellStats:
    """Per-cell sums W (N,), S (N, C), Q (N,), float64."""

    W: np.ndarray
    S: np.ndarray
    Q: np.ndarray

    @classmethod
    def from_labels(cls, ref: Reference, labels: np.ndarray, n: int) -> CellStats:
        lab = labels.reshape(-1)
        if _kernels.AVAILABLE:  # one pass over the pixels, the same sums as bincount's
            W, Q = np.empty(n), np.empty(n)
            S = np.empty((n, ref.channels))
            _kernels.cell_sums(np.ascontiguousarray(lab), ref.w, ref.wc, ref.q, n, W, S, Q)
            return cls(W, S, Q)
        W = np.bincount(lab, weights=ref.w, minlength=n)
        S = np.stack(
            [np.bincount(lab, weights=ref.wc[c], minlength=n) for c in range(ref.channels)],
            axis=1,
        )
        Q = np.bincount(lab, weights=ref.q, minlength=n)
        return cls(W, S, Q)


def mean_colors(W: np.ndarray, S: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """S / W, or ``fallback`` (or 0) where a cell has no weight (empty or transparent)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        c = S / W[..., None]
    bad = ~(W > 0)
    if bad.any():
        c[bad] = 0.0 if fallback is None else fallback[bad]
    return c


def cell_energy(W, S, Q, colors=None):
    """E_k for each cell: the ``mean`` rule when ``colors`` is None, else for those colours."""
    if colors is None:
        with np.errstate(invalid="ignore", divide="ignore"):
            e = Q - (S * S).sum(axis=-1) / W
        return np.where(W > 0, e, 0.0)
    return Q - 2.0 * (colors * S).sum(axis=-1) + W * (colors * colors).sum(axis=-1)


def direct_energy(ref: Reference, labels: np.ndarray, colors: np.ndarray) -> float:
    """E_color summed pixel by pixel (equation 1, alpha-weighted): the from-scratch check."""
    diff = ref.color.astype(np.float64) - colors[labels.reshape(-1)]
    return float((ref.w * (diff * diff).sum(axis=1)).sum())
