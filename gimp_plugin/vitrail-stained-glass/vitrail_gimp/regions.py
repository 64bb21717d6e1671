"""Which pixels of which drawables a run reads: regions, density maps, site layouts.

Everything here is checked before the engine starts, and a problem the user can fix is a
:class:`CallingError` whose message says what to change.
"""

from __future__ import annotations

import json

import gi

gi.require_version("Gimp", "3.0")
from gi.repository import Gimp  # noqa: E402

from . import pixels  # noqa: E402
from .i18n import _  # noqa: E402

__all__ = ["CallingError", "Region", "density", "layout_shape", "load_sites", "regions"]


class CallingError(Exception):
    """The arguments cannot work on this image; the message says what to change."""


class Region:
    """One drawable's box to process, and the box's top-left corner in the image."""

    def __init__(self, drawable, box):
        self.drawable, self.box = drawable, box
        dx, dy = pixels.drawable_offsets(drawable)
        self.origin = (dx + box.x, dy + box.y)

    def image_rect(self):
        return (*self.origin, self.box.width, self.box.height)


def box_of(drawable, whole: bool) -> pixels.Box:
    """The box of ``drawable`` a run processes: the selection's box, or all of it."""
    if whole:
        return pixels.Box(0, 0, drawable.get_width(), drawable.get_height())
    touches, x, y, w, h = drawable.mask_intersect()
    if not touches or w == 0 or h == 0:
        raise CallingError(
            _("The selection does not touch '{name}'.").format(name=drawable.get_name())
        )
    return pixels.Box(x, y, w, h)


def regions(image, drawables, whole):
    """A region per drawable: the selection's box, or the whole drawable when ``whole``."""
    if not drawables:
        raise CallingError(_("Select at least one layer to turn into stained glass."))
    found = []
    for d in drawables:
        if d.is_group():
            raise CallingError(
                _("'{name}' is a layer group; select the layers inside it instead.").format(
                    name=d.get_name()
                )
            )
        found.append(Region(d, box_of(d, whole)))
    return found


def density_channel(image, options):
    """The channel the density map comes from (the selection's or the chosen one), or
    None for no density map."""
    source = options["density_source"]
    if source == "none":
        return None
    if source == "selection":
        if Gimp.Selection.is_empty(image):
            raise CallingError(_("'Smaller cells from: the selection' needs a selection."))
        return image.get_selection()
    channel = options["density_channel"]
    if channel is None:
        raise CallingError(_("'Smaller cells from: a channel' needs a Density channel."))
    return channel


def density(image, region, options):
    """The float32 density map of ``region``, or None."""
    channel = density_channel(image, options)
    return None if channel is None else pixels.read_mask(channel, region.image_rect())


def load_sites(path):
    """The site layout in the JSON file ``path`` (the engine checks it in depth)."""
    try:
        with open(path, encoding="utf-8") as f:
            layout = json.load(f)
    except OSError as e:
        raise CallingError(
            _("Cannot read the site layout {path}: {reason}.").format(path=path, reason=e.strerror)
        ) from None
    except ValueError as e:
        raise CallingError(
            _("Cannot use the site layout {path}: it is not JSON ({error}).").format(
                path=path, error=e
            )
        ) from None
    if not isinstance(layout, dict) or layout.get("format") != "vitrail-sites":
        raise CallingError(
            _(
                "Cannot use the site layout {path}: it is not a vitrail site layout "
                '(expected "format": "vitrail-sites").'
            ).format(path=path)
        )
    return layout


def layout_shape(layout, path):
    try:
        return int(layout["height"]), int(layout["width"])
    except (KeyError, TypeError, ValueError):
        raise CallingError(
            _("Cannot use the site layout {path}: it has no size.").format(path=path)
        ) from None
