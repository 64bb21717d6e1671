"""Putting finished mosaics into the image, and the sites paths that go with them.

The image is touched only here, only after the engine has finished, and every change of
one run is one undo group.
"""

from __future__ import annotations

import gi

gi.require_version("Gimp", "3.0")
from gi.repository import Gimp  # noqa: E402

from . import pixels, sites_path  # noqa: E402
from .i18n import _  # noqa: E402
from .regions import CallingError, Region  # noqa: E402

__all__ = ["add_sites_path", "apply", "sites_path_of", "strokes"]


def _place(image, region, mosaic, output, new_layers, new_images, interactive):
    """Write one region's mosaic (a ``vitrail.process.Result``) where ``output`` says."""
    drawable = region.drawable
    if output == "new-image":
        height, width = mosaic.shape[:2]
        result, layer = pixels.new_image_for(drawable, width, height)
        profile = image.get_color_profile()
        if profile is not None:
            result.set_color_profile(profile)
        pixels.write_direct(layer, mosaic.image, mosaic.shape)
        if interactive:
            Gimp.Display.new(result)
        new_images.append(result)
        return
    if output == "new-layer":
        if not drawable.is_layer():
            raise CallingError(
                _(
                    "'{name}' is not a layer; use Result: On the layer for channels and masks."
                ).format(name=drawable.get_name())
            )
        layer = drawable.copy()
        layer.set_name(_("{name} (stained glass)").format(name=drawable.get_name()))
        image.insert_layer(layer, drawable.get_parent(), image.get_item_position(drawable))
        new_layers.append(layer)
        drawable = layer
    pixels.write(drawable, region.box, mosaic.image, mosaic.shape)


def add_sites_path(image, region: Region, layout, name=None):
    """A path with one anchor per site of ``layout``, remembering it in a parasite."""
    name = name or _("Stained glass sites: {name}").format(name=region.drawable.get_name())
    sites = layout["sites"]
    centres = [(s["x"] + 0.5, s["y"] + 0.5) for s in sites]
    svg = sites_path.sites_svg(
        centres, region.origin, (image.get_width(), image.get_height()), name
    )
    ok, paths = image.import_paths_from_string(svg, -1, False, False)
    if not ok or len(paths) != 1:
        raise RuntimeError("GIMP did not import the sites path")
    path = paths[0]
    path.set_name(name)
    stroke_ids = path.get_strokes()
    if len(stroke_ids) != len(sites):
        raise RuntimeError(f"the sites path got {len(stroke_ids)} strokes for {len(sites)} sites")
    record = sites_path.SitesRecord(
        layout, region.origin, tuple(stroke_ids), tuple(int(s["id"]) for s in sites)
    )
    flags = Gimp.PARASITE_PERSISTENT | Gimp.PARASITE_UNDOABLE
    path.attach_parasite(Gimp.Parasite.new(sites_path.PARASITE_NAME, flags, record.to_bytes()))
    path.set_visible(True)
    return path


def apply(image, done, options, interactive, keep_selection_out=False):
    """Put every finished result into the image as one undo step.

    ``done`` holds (region, result).  With ``keep_selection_out`` (density from the
    selection) the whole layer is written, so the selection is set aside for the merge and
    put back afterwards, inside the same undo group.
    """
    new_layers, new_images, paths = [], [], []
    image.undo_group_start()
    try:
        saved = None
        if keep_selection_out and options["output"] != "new-image":
            saved = Gimp.Selection.save(image)
            Gimp.Selection.none(image)
        try:
            for region, mosaic in done:
                _place(
                    image, region, mosaic, options["output"], new_layers, new_images, interactive
                )
        finally:
            if saved is not None:
                image.select_item(Gimp.ChannelOps.REPLACE, saved)
                image.remove_channel(saved)
        if options.get("sites_path"):
            for region, mosaic in done:
                paths.append(add_sites_path(image, region, mosaic.sites))
        if new_layers:
            image.set_selected_layers(new_layers)
        if paths:
            image.set_selected_paths(paths)
    finally:
        image.undo_group_end()
    Gimp.displays_flush()


def sites_path_of(image, path):
    """The path to refine and its record: the given one, else the selected one, else the
    newest path the filter made."""

    def record_of(p):
        parasite = p.get_parasite(sites_path.PARASITE_NAME)
        return (
            None
            if parasite is None
            else sites_path.SitesRecord.from_bytes(bytes(parasite.get_data()))
        )

    if path is not None:
        record = record_of(path)
        if record is None:
            raise CallingError(
                _(
                    "The path '{name}' was not made by Stained Glass; run the filter "
                    "with 'Output sites as a path' first."
                ).format(name=path.get_name())
            )
        return path, record
    candidates = list(image.get_selected_paths()) + list(image.get_paths())
    for p in candidates:
        record = record_of(p)
        if record is not None:
            return p, record
    raise CallingError(
        _("This image has no sites path; run Stained Glass with 'Output sites as a path' first.")
    )


def strokes(image, path):
    """(stroke IDs, anchors of each stroke) of ``path``, in the path's order."""
    stroke_ids = list(path.get_strokes())
    # One export call instead of a PDB call per stroke (seconds for thousands of sites).
    found = sites_path.parse_svg_paths(image.export_path_to_string(path))
    if len(found) != len(stroke_ids):
        found = []
        for s in stroke_ids:
            points = path.stroke_get_points(s)[1]
            found.append(list(zip(points[2::6], points[3::6], strict=True)))
    return stroke_ids, found
