"""Sites as a GIMP path, for editing them by hand (section 4.4 of the paper).

The filter can put each site on a path as one single-anchor stroke.  The user moves, adds
or deletes anchors with the Paths tool; "Refine Stained Glass from Path" reads them back
and re-runs the local step.  This module holds the host-free half of that round trip:

- :func:`sites_svg` writes the sites as SVG path data.  The plug-in imports it with one
  ``Gimp.Image.import_paths_from_string`` call: creating strokes one by one through the PDB
  took 491 s for 3,000 sites in GIMP 3.0.4, the import takes 0.05 s for 30,000.
- :func:`parse_svg_paths` reads GIMP's own SVG export back into strokes of anchors (one
  call again; reading 30,000 strokes one by one took 7.7 s).
- :class:`SitesRecord` is what the plug-in stores on the path (a parasite): the layout, the
  region it covers and which stroke holds which site, so edits keep site IDs.
- :func:`path_edits` lists what changed between the recorded sites and the strokes as they
  are now (moves, adds, deletes); the engine applies them (``vitrail.Pattern.edited``).

Coordinates: a site at pixel (x, y) of the processed region sits at the pixel centre
(x + 0.5, y + 0.5) (``Pattern.centres``); on the path it is shifted by the region's
origin in image coordinates.  An anchor at (u, v) belongs to pixel floor(u - ox), floor(v - oy).
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import re
import zlib
from dataclasses import dataclass

from .i18n import _

__all__ = ["Edits", "SitesRecord", "parse_svg_paths", "path_edits", "sites_svg"]

RECORD_FORMAT = "vitrail-gimp-sites-path"
RECORD_VERSION = 1
#: Name of the parasite that holds a :class:`SitesRecord` on a path.
PARASITE_NAME = "vitrail-sites"


def _number(v: float) -> str:
    return f"{v:.2f}".rstrip("0").rstrip(".")


def sites_svg(centres, origin: tuple[int, int], image_size: tuple[int, int], name: str) -> str:
    """An SVG document with one path whose strokes are single anchors at ``centres``.

    ``centres`` are ``(N, 2)`` continuous (x, y) positions in the region, ``origin`` the
    region's top-left corner in the image and ``image_size`` (width, height) the image's.
    """
    ox, oy = origin
    width, height = image_size
    d = " ".join(f"M {_number(x + ox)},{_number(y + oy)}" for x, y in centres)
    name = (
        name.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;").replace(">", "&gt;")
    )
    return (
        '<svg xmlns="http://www.w3.org/2000/svg" '
        f'width="{width}" height="{height}" viewBox="0 0 {width} {height}">'
        f'<path id="{name}" d="{d}"/></svg>'
    )


_TOKEN = re.compile(r"[A-Za-z]|[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_PATH_DATA = re.compile(r'\bd="([^"]*)"')


def parse_svg_paths(svg: str) -> list[list[tuple[float, float]]]:
    """Strokes (lists of anchor (x, y)) of the first path in an SVG exported by GIMP.

    GIMP writes each Bézier stroke as ``M anchor`` followed by ``C`` triples
    (handle, handle, anchor) and ``Z`` when closed, where the last triple returns to the
    first anchor (``gimp_path_export_path_data`` in app/vectors/gimppath-export.c).  ``L``
    lists anchors only.  Absolute commands are all GIMP writes; others are refused.
    """
    m = _PATH_DATA.search(svg)
    if m is None:
        return []
    strokes: list[list[tuple[float, float]]] = []
    command = ""
    numbers: list[float] = []

    def finish_command() -> None:
        if not command:
            return
        # An odd number left over is malformed data; it is dropped, as SVG readers do.
        points = list(zip(numbers[0::2], numbers[1::2], strict=False))
        if command == "M":
            strokes.append(points[:1])
            strokes[-1].extend(points[1:])  # extra pairs after M are implicit line-tos
        elif command == "C":
            strokes[-1].extend(points[2::3])
        elif command == "L":
            strokes[-1].extend(points)

    for token in _TOKEN.findall(m.group(1)):
        if token.isalpha():
            finish_command()
            numbers = []
            if token in ("Z", "z"):
                # The closing triple came back to the first anchor: it is not a new one.
                if strokes and len(strokes[-1]) > 1 and strokes[-1][-1] == strokes[-1][0]:
                    strokes[-1].pop()
                command = ""
            elif token in ("M", "C", "L"):
                if token != "M" and not strokes:
                    raise ValueError(f"path data starts with {token!r}, not M")
                command = token
            else:
                raise ValueError(f"unexpected path command {token!r} in GIMP's path export")
        else:
            numbers.append(float(token))
    finish_command()
    return strokes


@dataclass(frozen=True)
class SitesRecord:
    """What a sites path remembers: the layout (``Pattern.to_dict()``), the region's origin
    in the image, and the stroke ID that holds each site ID."""

    layout: dict
    origin: tuple[int, int]
    stroke_ids: tuple[int, ...]
    site_ids: tuple[int, ...]

    def to_bytes(self) -> bytes:
        text = json.dumps(
            {
                "format": RECORD_FORMAT,
                "version": RECORD_VERSION,
                "origin": list(self.origin),
                "stroke_ids": list(self.stroke_ids),
                "site_ids": list(self.site_ids),
                "layout": self.layout,
            },
            separators=(",", ":"),
        )
        # A 30,000-site layout is about 2 MB of JSON; parasites travel over GIMP's wire, so
        # compress it.  Base64 keeps every byte below 128: PyGObject passes parasite data
        # as signed chars in GIMP 3.0.4 (OverflowError "156 not in range -128 to 127").
        return base64.b64encode(zlib.compress(text.encode(), 6))

    @classmethod
    def from_bytes(cls, data: bytes) -> SitesRecord:
        try:
            d = json.loads(zlib.decompress(base64.b64decode(bytes(data))).decode())
        except (binascii.Error, zlib.error, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ValueError(
                _("the path's stained-glass data is damaged ({error})").format(error=e)
            ) from None
        if not isinstance(d, dict) or d.get("format") != RECORD_FORMAT:
            raise ValueError(_("the path's stained-glass data is not a sites record"))
        if d.get("version") != RECORD_VERSION:
            raise ValueError(
                _("sites record version {version!r} is not supported").format(
                    version=d.get("version")
                )
            )
        if len(d["stroke_ids"]) != len(d["site_ids"]):
            raise ValueError(_("the path's stained-glass data is damaged (stroke/site counts)"))
        return cls(d["layout"], tuple(d["origin"]), tuple(d["stroke_ids"]), tuple(d["site_ids"]))


@dataclass(frozen=True)
class Edits:
    """What changed between the recorded sites and the path as it is now."""

    moved: int = 0
    added: int = 0
    deleted: int = 0
    ignored: int = 0  # anchors outside the region or on a pixel that already has a site

    def __str__(self) -> str:
        text = _("{moved} moved, {added} added, {deleted} deleted").format(
            moved=self.moved, added=self.added, deleted=self.deleted
        )
        if self.ignored:
            text += _(
                ", {ignored} anchors ignored (outside the region or on a taken pixel)"
            ).format(ignored=self.ignored)
        return text


def path_edits(layout: dict, record: SitesRecord, stroke_ids, strokes):
    """The user's edits of the sites on the path, and an :class:`Edits` summary.

    ``layout`` is a site layout (``Pattern.to_dict()``: sites in ID order), ``stroke_ids[i]``
    the ID of the stroke whose anchors are ``strokes[i]``, both in the path's order.  A
    recorded stroke keeps its site: the anchor nearest the site's old position is the site
    (moved when its pixel changed); its other anchors are new sites.  Strokes GIMP does not
    know are new sites; recorded strokes that are gone, or whose site was dragged out of the
    region, are deleted sites.  Where two would share a pixel, the kept site (in ID order)
    wins, then the new one first on the path; the others are ignored.

    The edits are ``{"moves": [[id, x, y], ...], "adds": [[x, y], ...], "deletes": [id, ...]}``,
    plain data: the refine job carries them with the layout, and the engine applies them
    with ``vitrail.Pattern.edited`` (new sites get IDs after the largest and their colour
    from the local step).  So this runs in a GIMP whose Python has no numpy.
    """
    h, w = int(layout["height"]), int(layout["width"])
    sites = layout["sites"]
    ox, oy = record.origin
    site_of_stroke = dict(zip(record.stroke_ids, record.site_ids, strict=True))
    index_of_site = {int(s["id"]): i for i, s in enumerate(sites)}

    def pixel(anchor):
        x, y = math.floor(anchor[0] - ox), math.floor(anchor[1] - oy)
        return (x, y) if 0 <= x < w and 0 <= y < h else None

    kept: dict[int, tuple[int, int]] = {}  # site index -> new pixel
    new_pixels: list[tuple[int, int]] = []
    ignored = 0
    for stroke_id, anchors in zip(stroke_ids, strokes, strict=True):
        anchors = list(anchors)
        site = site_of_stroke.get(int(stroke_id))
        i = index_of_site.get(site) if site is not None else None
        if i is not None and anchors and i not in kept:
            cx, cy = sites[i]["x"] + 0.5 + ox, sites[i]["y"] + 0.5 + oy
            nearest = min(
                range(len(anchors)),
                key=lambda k: (anchors[k][0] - cx) ** 2 + (anchors[k][1] - cy) ** 2,
            )
            p = pixel(anchors.pop(nearest))
            if p is not None:
                kept[i] = p
        for a in anchors:
            p = pixel(a)
            if p is None:
                ignored += 1
            else:
                new_pixels.append(p)

    # One site per pixel: kept sites first (in ID order), then new ones in path order.
    taken: set[tuple[int, int]] = set()
    keep_index = []
    for i in sorted(kept):
        if kept[i] in taken:
            ignored += 1
            continue
        taken.add(kept[i])
        keep_index.append(i)
    added = []
    for p in new_pixels:
        if p in taken:
            ignored += 1
            continue
        taken.add(p)
        added.append(p)
    if not keep_index and not added:
        raise ValueError(_("the path has no anchors inside the mosaic's region; nothing to refine"))

    moves = [
        [int(sites[i]["id"]), *kept[i]]
        for i in keep_index
        if (sites[i]["x"], sites[i]["y"]) != kept[i]
    ]
    kept_set = set(keep_index)
    deletes = [int(s["id"]) for i, s in enumerate(sites) if i not in kept_set]
    edits = {"moves": moves, "adds": [list(p) for p in added], "deletes": deletes}
    summary = Edits(moved=len(moves), added=len(added), deleted=len(deletes), ignored=ignored)
    return edits, summary
