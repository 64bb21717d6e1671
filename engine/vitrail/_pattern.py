"""The result of pattern generation: sites with stable IDs, their colours, and the editing
operations of section 4.4 (move, add, delete), saved and loaded as JSON."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ._schema import ParamError, Params

__all__ = ["Pattern", "SiteError", "write_atomic"]

FORMAT = "vitrail-sites"
FORMAT_VERSION = 1


class SiteError(ValueError):
    """A site edit or a site layout file is not valid."""


@dataclass(frozen=True)
class Pattern:
    """Sites of a mosaic and the colour of each cell.

    Attributes
    ----------
    shape : (H, W)
        Size of the image the pattern was made for, in pixels.
    ids : (N,) int64
        Stable ID of each site, increasing; IDs survive edits and animation key frames.
    xy : (N, 2) int64
        Pixel of each site, x = column, y = row.  In continuous image coordinates, where the
        image spans [0, W] x [0, H], the site sits at the pixel centre (x + 0.5, y + 0.5).
    colors : (N, C) float32
        Colour of each cell in [0, 1], C = 1 (grey) or 3 (RGB), chosen by ``color_rule``.
    alpha : (N,) float32 or None
        Mean opacity of each cell when the image had alpha.
    params : Params
        The parameters the pattern was made with.
    energy : float
        E_color (equation 1) of the flat Voronoi image, alpha-weighted, values in [0, 1].
    history : dict
        E_color after each stage (``initial``, ``global``, ``local``) and iteration counts.
    """

    shape: tuple[int, int]
    ids: np.ndarray
    xy: np.ndarray
    colors: np.ndarray
    alpha: np.ndarray | None
    params: Any
    energy: float = float("nan")
    history: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        ids = np.asarray(self.ids, np.int64)
        xy = np.asarray(self.xy, np.int64).reshape(-1, 2)
        if len(ids) != len(xy):
            raise SiteError(f"{len(ids)} ids but {len(xy)} site positions")
        if len(ids) == 0:
            raise SiteError("a pattern needs at least one site")
        if np.any(np.diff(ids) <= 0):
            raise SiteError("site ids must be unique and increasing")
        h, w = self.shape
        if xy[:, 0].min() < 0 or xy[:, 1].min() < 0 or xy[:, 0].max() >= w or xy[:, 1].max() >= h:
            raise SiteError(f"a site lies outside the {w}x{h} image")
        key = xy[:, 1] * w + xy[:, 0]
        order = np.argsort(key, kind="stable")
        same = np.nonzero(key[order][1:] == key[order][:-1])[0]
        if len(same):
            a, b = order[same[0]], order[same[0] + 1]
            raise SiteError(
                f"sites {int(ids[a])} and {int(ids[b])} are both at pixel "
                f"({int(xy[a, 0])}, {int(xy[a, 1])}); move or delete one of them"
            )
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "colors", np.asarray(self.colors, np.float32))
        if self.alpha is not None:
            object.__setattr__(self, "alpha", np.asarray(self.alpha, np.float32))

    @property
    def centres(self) -> np.ndarray:
        """``(N, 2) float64`` site positions in continuous image coordinates (x, y)."""
        return self.xy.astype(np.float64) + 0.5

    def __len__(self) -> int:
        return len(self.ids)

    # --- editing (section 4.4) ----------------------------------------------------------
    def _index(self, site_id: int) -> int:
        i = int(np.searchsorted(self.ids, site_id))
        if i >= len(self.ids) or self.ids[i] != site_id:
            raise SiteError(f"there is no site with id {site_id}")
        return i

    def _check_free(self, x: int, y: int, ignore: int | None = None) -> None:
        h, w = self.shape
        if not (0 <= x < w and 0 <= y < h):
            raise SiteError(f"pixel ({x}, {y}) is outside the {w}x{h} image")
        hit = np.nonzero((self.xy[:, 0] == x) & (self.xy[:, 1] == y))[0]
        if len(hit) and (ignore is None or hit[0] != ignore):
            raise SiteError(f"pixel ({x}, {y}) already holds site {int(self.ids[hit[0]])}")

    def moved(self, site_id: int, x: int, y: int) -> Pattern:
        """A copy with site ``site_id`` at pixel (x, y).  Re-run :func:`vitrail.refine` after."""
        i = self._index(site_id)
        self._check_free(int(x), int(y), ignore=i)
        xy = self.xy.copy()
        xy[i] = (x, y)
        return replace(self, xy=xy, energy=float("nan"))

    def added(self, x: int, y: int) -> tuple[Pattern, int]:
        """A copy with a new site at pixel (x, y), and the new site's ID (max ID + 1)."""
        self._check_free(int(x), int(y))
        new_id = int(self.ids[-1]) + 1
        pad = np.zeros((1,) + self.colors.shape[1:], np.float32)
        alpha = None if self.alpha is None else np.r_[self.alpha, np.float32(1)]
        return (
            replace(
                self,
                ids=np.r_[self.ids, new_id],
                xy=np.vstack([self.xy, [[x, y]]]),
                colors=np.vstack([self.colors, pad]),
                alpha=alpha,
                energy=float("nan"),
            ),
            new_id,
        )

    def deleted(self, site_id: int) -> Pattern:
        """A copy without site ``site_id``."""
        i = self._index(site_id)
        if len(self.ids) == 1:
            raise SiteError("cannot delete the last site")
        keep = np.arange(len(self.ids)) != i
        return replace(
            self,
            ids=self.ids[keep],
            xy=self.xy[keep],
            colors=self.colors[keep],
            alpha=None if self.alpha is None else self.alpha[keep],
            energy=float("nan"),
        )

    # --- files ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        d = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "width": int(self.shape[1]),
            "height": int(self.shape[0]),
            "params": self.params.to_dict(),
            "energy": None if not np.isfinite(self.energy) else float(self.energy),
            "sites": [
                {
                    "id": int(i),
                    "x": int(p[0]),
                    "y": int(p[1]),
                    "color": [round(float(v), 6) for v in c],
                }
                for i, p, c in zip(self.ids, self.xy, self.colors, strict=True)
            ],
        }
        if self.alpha is not None:
            for s, a in zip(d["sites"], self.alpha, strict=True):
                s["alpha"] = round(float(a), 6)
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Pattern:
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise SiteError(f'not a vitrail site layout (expected "format": "{FORMAT}")')
        if d.get("version") != FORMAT_VERSION:
            raise SiteError(f"site layout version {d.get('version')!r} is not supported")
        try:
            sites = sorted(d["sites"], key=lambda s: int(s["id"]))
            ids = [int(s["id"]) for s in sites]
            xy = [[int(s["x"]), int(s["y"])] for s in sites]
            colors = [list(map(float, s.get("color", [0.0]))) for s in sites]
            alpha = [float(s["alpha"]) for s in sites] if sites and "alpha" in sites[0] else None
            shape = (int(d["height"]), int(d["width"]))
            params = Params.from_dict(d.get("params", {}))
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, ParamError):
                raise SiteError(f"site layout has bad parameters: {e}") from None
            raise SiteError(f"site layout is malformed: {e!r}") from None
        if len({len(c) for c in colors}) > 1:
            raise SiteError("site layout mixes colour channel counts")
        energy = d.get("energy")
        return cls(
            shape,
            np.array(ids, np.int64),
            np.array(xy, np.int64).reshape(-1, 2),
            np.array(colors, np.float32),
            None if alpha is None else np.array(alpha, np.float32),
            params,
            float("nan") if energy is None else float(energy),
        )

    @classmethod
    def from_json(cls, text: str) -> Pattern:
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise SiteError(f"site layout is not valid JSON: {e}") from None
        return cls.from_dict(d)

    def save(self, path: str | os.PathLike) -> None:
        """Write the layout as JSON, atomically (a failure leaves any old file intact)."""
        write_atomic(path, self.to_json().encode())

    @classmethod
    def load(cls, path: str | os.PathLike) -> Pattern:
        try:
            text = Path(path).read_text()
        except OSError as e:
            raise SiteError(f"cannot read site layout {path}: {e.strerror}") from None
        return cls.from_json(text)


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and a rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".part", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        # mkstemp creates the file 0600; give it the permissions a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
