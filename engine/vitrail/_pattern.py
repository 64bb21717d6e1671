"""The result of pattern generation: sites with stable IDs, their colours, and the editing
operations of section 4.4 (move, add, delete), saved and loaded as JSON."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .schema import ParamError, Params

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
        try:
            h, w = (int(v) for v in self.shape)
        except (TypeError, ValueError):
            raise SiteError(f"shape must be (height, width), not {self.shape!r}") from None
        if h < 1 or w < 1:
            raise SiteError(f"a pattern needs an image of at least 1x1 pixels, not {w}x{h}")
        ids = np.asarray(self.ids, np.int64).reshape(-1)
        xy = np.asarray(self.xy, np.int64).reshape(-1, 2)
        if len(ids) != len(xy):
            raise SiteError(f"{len(ids)} ids but {len(xy)} site positions")
        if len(ids) == 0:
            raise SiteError("a pattern needs at least one site")
        if np.any(np.diff(ids) <= 0):
            raise SiteError("site ids must be unique and increasing")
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
        # Checked here, once, so that render, the SVG writers and animation never meet a
        # pattern they cannot draw (a short colour list used to fail deep inside render).
        colors = np.asarray(self.colors, np.float32)
        if colors.ndim != 2 or colors.shape[0] != len(ids) or colors.shape[1] not in (1, 3):
            raise SiteError(
                f"colors has shape {colors.shape} but the pattern has {len(ids)} sites; give "
                f"one colour per site, ({len(ids)}, 1) for grey or ({len(ids)}, 3) for RGB"
            )
        if not np.isfinite(colors).all():
            raise SiteError("colors contains NaN or infinite values; give values in [0, 1]")
        alpha = None
        if self.alpha is not None:
            alpha = np.asarray(self.alpha, np.float32).reshape(-1)
            if alpha.shape != (len(ids),):
                raise SiteError(
                    f"alpha has {alpha.size} values but the pattern has {len(ids)} sites"
                )
            if not np.isfinite(alpha).all():
                raise SiteError("alpha contains NaN or infinite values; give values in [0, 1]")
        object.__setattr__(self, "shape", (h, w))
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "colors", colors)
        object.__setattr__(self, "alpha", alpha)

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

    def edited(self, *, moves=(), adds=(), deletes=()) -> Pattern:
        """A copy with many edits made at once (section 4.4): what a host's editor collects.

        Unlike a chain of :meth:`moved`, :meth:`added` and :meth:`deleted` (each copies
        every site), this costs one copy however many edits there are, and the edits count
        together: two sites may swap pixels, and a site may move onto a pixel a deleted site
        left.  The result must still hold one site per pixel.  Re-run :func:`vitrail.refine`
        after.

        Parameters
        ----------
        moves : iterable of (site_id, x, y)
            Sites to put at new pixels.
        adds : iterable of (x, y)
            New sites; they get the IDs after the largest, in this order, and start black
            and opaque until :func:`vitrail.refine` gives them their colour.
        deletes : iterable of site_id
            Sites to remove.

        Raises
        ------
        SiteError
            An ID that is not a site, a site moved twice or both moved and deleted, a pixel
            outside the image, two sites on one pixel, or no site left.

        Examples
        --------
        >>> import numpy as np, vitrail
        >>> p = vitrail.Pattern((8, 8), [1, 2, 3], [[1, 1], [5, 5], [2, 6]],
        ...                     np.zeros((3, 3)), None, vitrail.Params())
        >>> q = p.edited(moves=[(1, 5, 5), (2, 1, 1)], adds=[(7, 0)], deletes=[3])
        >>> q.ids.tolist(), q.xy.tolist()
        ([1, 2, 4], [[5, 5], [1, 1], [7, 0]])
        """
        h, w = self.shape
        xy = self.xy.copy()
        keep = np.ones(len(self.ids), bool)
        move = np.asarray(list(moves), np.int64).reshape(-1, 3)
        gone = np.asarray(list(deletes), np.int64).reshape(-1)
        add = np.asarray(list(adds), np.int64).reshape(-1, 2)
        moved = self._indices(move[:, 0], "moved")
        deleted = self._indices(gone, "deleted")
        if len(np.intersect1d(moved, deleted)):
            both = int(self.ids[np.intersect1d(moved, deleted)[0]])
            raise SiteError(f"site {both} is both moved and deleted; do one or the other")
        for pixels in (move[:, 1:], add):
            outside = (pixels[:, 0] < 0) | (pixels[:, 0] >= w) | (pixels[:, 1] < 0)
            outside |= pixels[:, 1] >= h
            if outside.any():
                x, y = (int(v) for v in pixels[np.argmax(outside)])
                raise SiteError(f"pixel ({x}, {y}) is outside the {w}x{h} image")
        xy[moved] = move[:, 1:]
        keep[deleted] = False
        if not keep.any() and not len(add):
            raise SiteError("the edits delete every site; keep or add at least one")
        new_ids = int(self.ids[-1]) + 1 + np.arange(len(add), dtype=np.int64)
        pad = np.zeros((len(add),) + self.colors.shape[1:], np.float32)
        alpha = None
        if self.alpha is not None:
            alpha = np.r_[self.alpha[keep], np.ones(len(add), np.float32)]
        return replace(
            self,
            ids=np.r_[self.ids[keep], new_ids],
            xy=np.vstack([xy[keep], add]),
            colors=np.vstack([self.colors[keep], pad]),
            alpha=alpha,
            energy=float("nan"),
        )

    def _indices(self, site_ids: np.ndarray, what: str) -> np.ndarray:
        """The indices of ``site_ids``, each a site, none twice."""
        i = np.searchsorted(self.ids, site_ids)
        bad = (i >= len(self.ids)) | (self.ids[np.minimum(i, len(self.ids) - 1)] != site_ids)
        if bad.any():
            raise SiteError(f"there is no site with id {int(site_ids[np.argmax(bad)])}")
        unique, counts = np.unique(i, return_counts=True)
        if (counts > 1).any():
            twice = int(self.ids[unique[np.argmax(counts > 1)]])
            raise SiteError(f"site {twice} is {what} twice; give each site once")
        return i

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
        """The pattern of a site layout as :meth:`to_dict` writes it.

        Every value is checked for its JSON type, not converted: a coordinate of 3.7,
        ``"3"`` or ``true`` is an error that names the site, never a silent 3 or 1.

        Raises
        ------
        SiteError
            If the layout is not one, or a value has the wrong type or range.
        """
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise SiteError(f'not a vitrail site layout (expected "format": "{FORMAT}")')
        version = d.get("version")
        if not _is_int(version) or version != FORMAT_VERSION:
            raise SiteError(
                f"site layout version {version!r} is not supported (this vitrail reads "
                f"version {FORMAT_VERSION})"
            )
        width = _int_field(d, "width", "the layout", 1, _MAX_SIDE)
        height = _int_field(d, "height", "the layout", 1, _MAX_SIDE)
        raw_sites = d.get("sites")
        if not isinstance(raw_sites, list) or not raw_sites:
            raise SiteError('site layout needs "sites": a list of at least one site')
        sites = []
        for k, s in enumerate(raw_sites):
            where = f"site {k + 1} of the list"
            if not isinstance(s, dict):
                raise SiteError(f"{where} is {_json_type(s)}, not an object")
            site_id = _int_field(s, "id", where, 0, _MAX_ID)
            where = f"site {site_id}"
            x = _int_field(s, "x", where, 0, width - 1)
            y = _int_field(s, "y", where, 0, height - 1)
            color = s.get("color", [0.0])
            if (
                not isinstance(color, list)
                or len(color) not in (1, 3)
                or not all(_is_number(v) for v in color)
            ):
                raise SiteError(
                    f'{where}: "color" must be a list of 1 (grey) or 3 (RGB) numbers in '
                    f"[0, 1], not {_short(color)}"
                )
            alpha = s.get("alpha")
            if alpha is not None and not _is_number(alpha):
                raise SiteError(f'{where}: "alpha" must be a number in [0, 1], not {_short(alpha)}')
            sites.append((site_id, x, y, [float(v) for v in color], alpha))
        sites.sort(key=lambda t: t[0])
        if len({len(t[3]) for t in sites}) > 1:
            raise SiteError("site layout mixes colour channel counts")
        has_alpha = [t[4] is not None for t in sites]
        if any(has_alpha) and not all(has_alpha):
            raise SiteError(
                'site layout gives "alpha" for some sites only; give it for all or none'
            )
        energy = d.get("energy")
        if energy is not None and not _is_number(energy):
            raise SiteError(f'"energy" must be a number or null, not {_short(energy)}')
        try:
            params = Params.from_dict(d.get("params", {}))
        except (ParamError, TypeError) as e:
            raise SiteError(f"site layout has bad parameters: {e}") from None
        return cls(
            (height, width),
            np.array([t[0] for t in sites], np.int64),
            np.array([[t[1], t[2]] for t in sites], np.int64).reshape(-1, 2),
            np.array([t[3] for t in sites], np.float32),
            np.array([t[4] for t in sites], np.float32) if all(has_alpha) else None,
            params,
            float("nan") if energy is None else float(energy),
        )

    @classmethod
    def from_json(cls, text: str | bytes) -> Pattern:
        """The pattern of a JSON site layout (text, or UTF-8 bytes)."""
        if isinstance(text, (bytes, bytearray)):
            try:
                text = bytes(text).decode("utf-8")
            except UnicodeDecodeError as e:
                raise SiteError(
                    f"site layout is not UTF-8 text (byte {e.start} is {text[e.start]:#04x}); "
                    "save it as UTF-8 JSON"
                ) from None
        try:
            d = json.loads(text, parse_constant=_refuse_constant)
        except json.JSONDecodeError as e:
            raise SiteError(f"site layout is not valid JSON: {e}") from None
        except RecursionError:
            raise SiteError(
                "site layout is nested too deeply to be a vitrail site layout"
            ) from None
        return cls.from_dict(d)

    def save(self, path: str | os.PathLike) -> None:
        """Write the layout as JSON, atomically (a failure leaves any old file intact)."""
        write_atomic(path, self.to_json().encode())

    @classmethod
    def load(cls, path: str | os.PathLike) -> Pattern:
        path = Path(path)
        try:
            size = path.stat().st_size
            if path.is_dir():
                raise SiteError(f"{path} is a folder, not a site layout file")
            if not path.is_file():
                raise SiteError(f"{path} is not a regular file; give a JSON site layout file")
            if size > _MAX_FILE:
                raise SiteError(
                    f"{path} is {size / 1e6:.0f} MB, too large for a site layout "
                    f"(at most {_MAX_FILE / 1e6:.0f} MB)"
                )
            data = path.read_bytes()
        except OSError as e:
            raise SiteError(f"cannot read site layout {path}: {e.strerror}") from None
        return cls.from_json(data)


# Bounds of what a layout may hold: beyond them a value is a typo, and int64 overflows.
_MAX_SIDE = 1 << 20
_MAX_ID = (1 << 62) - 1
# A layout of 2 million cells (the schema's most) is about 150 MB of JSON.
_MAX_FILE = 512 * 1024 * 1024


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)


def _json_type(v: Any) -> str:
    names = {bool: "a boolean", str: "a string", float: "a number with a fraction",
             list: "a list", dict: "an object", type(None): "null"}  # fmt: skip
    return names.get(type(v), "a number")


def _short(v: Any) -> str:
    text = json.dumps(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _int_field(d: dict, key: str, where: str, lo: int, hi: int) -> int:
    """``d[key]``, which must be a JSON integer in [lo, hi]; SiteError naming it if not."""
    if key not in d:
        raise SiteError(f'{where} has no "{key}"')
    v = d[key]
    if not _is_int(v):
        raise SiteError(
            f'{where}: "{key}" must be a whole number, not {_json_type(v)} ({_short(v)})'
        )
    if not lo <= v <= hi:
        raise SiteError(f'{where}: "{key}" is {_short(v)}, outside {lo} to {hi}')
    return v


def _refuse_constant(name: str) -> None:
    # json.loads takes NaN and Infinity, which are not JSON; no layout value may be one.
    raise SiteError(f"site layout holds {name}, which is not a JSON number; give a finite value")


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and a rename.

    Raises
    ------
    OSError
        Naming ``path``, never the hidden temporary file (which is removed): the user
        asked for ``path`` and knows nothing of the other.
    """
    import tempfile  # here: a still's import does not need it (some 10-20 ms)

    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(
            prefix="." + path.name + ".", suffix=".part", dir=path.parent or "."
        )
    except OSError as e:
        raise OSError(e.errno, e.strerror or str(e), str(path)) from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        # mkstemp creates the file 0600; give it the permissions a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError):
            raise OSError(e.errno, e.strerror or str(e), str(path)) from None
        raise
