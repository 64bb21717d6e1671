"""Filters > Artistic > Refine Stained Glass from Path: re-fit a mosaic after its sites
path was edited (moved, added or deleted anchors)."""

from __future__ import annotations

import sys

import gi

gi.require_version("Gimp", "3.0")
from gi.repository import Gimp  # noqa: E402

import vitrail  # noqa: E402

from . import arguments, regions, results, runs  # noqa: E402
from .i18n import N_, _  # noqa: E402
from .progress import REFINE_STAGES  # noqa: E402

__all__ = ["ARGUMENTS", "TITLE", "run"]

ARGUMENTS = arguments.REFINE_ARGUMENTS
TITLE = N_("Refine Stained Glass from Path")


def run(plugin_dir, binary, procedure, run_mode, image, drawables, config, data):
    """Refine Stained Glass from Path: the local step again from the sites of a path the
    user edited (or of a saved layout), then the mosaic redrawn with its own settings."""
    interactive = run_mode == Gimp.RunMode.INTERACTIVE
    title = _(TITLE)
    if interactive:
        from . import dialog

        if not dialog.run(procedure, config, ARGUMENTS, title, binary):
            return runs.result(procedure, Gimp.PDBStatusType.CANCEL)
    from vitrail.process import Job

    from . import pixels, sites_path

    get = arguments.reader(config, ARGUMENTS)
    options = arguments.host_values(ARGUMENTS, get)
    try:
        if len(drawables) != 1:
            raise regions.CallingError(_("Select the one layer whose sites you refine."))
        drawable = drawables[0]
        dx, dy = pixels.drawable_offsets(drawable)
        old_path, edits, summary = None, None, None
        if options["load_sites"]:
            layout = regions.load_sites(options["load_sites"])
            shape = regions.layout_shape(layout, options["load_sites"])
            (region,) = regions.regions(image, drawables, whole=False)
            if (region.box.height, region.box.width) != shape:
                (region,) = regions.regions(image, drawables, whole=True)
        else:
            old_path, record = results.sites_path_of(image, options["path"])
            layout = record.layout
            ox, oy = record.origin
            h, w = shape = regions.layout_shape(layout, _("of the sites path"))
            box = pixels.Box(ox - dx, oy - dy, w, h)
            if (
                box.x < 0
                or box.y < 0
                or box.x + w > drawable.get_width()
                or (box.y + h > drawable.get_height())
            ):
                raise regions.CallingError(
                    _(
                        "The sites path covers {width}x{height} pixels at ({x}, {y}), which "
                        "is not inside '{name}'; select the layer the sites were made on."
                    ).format(width=w, height=h, x=ox, y=oy, name=drawable.get_name())
                )
            region = regions.Region(drawable, box)
            stroke_ids, strokes = results.strokes(image, old_path)
            try:
                edits, summary = sites_path.path_edits(layout, record, stroke_ids, strokes)
            except ValueError as e:
                raise regions.CallingError(str(e)) from None
        if (region.box.height, region.box.width) != shape:
            raise regions.CallingError(
                _(
                    "The site layout was made for {width}x{height} pixels; "
                    "'{name}' and its selection have another size."
                ).format(width=shape[1], height=shape[0], name=drawable.get_name())
            )
        params = vitrail.Params.from_dict(layout.get("params") or {})
        if params.output_scale != 1.0 and options["output"] != "new-image":
            raise regions.CallingError(
                _(
                    "These sites were made with Output scale {scale:g}; choose "
                    "Result: In a new image."
                ).format(scale=params.output_scale)
            )
    except vitrail.ParamError as e:
        return runs.result(
            procedure,
            Gimp.PDBStatusType.CALLING_ERROR,
            _("The site layout has bad parameters: {error}").format(error=e),
        )
    except regions.CallingError as e:
        return runs.result(procedure, Gimp.PDBStatusType.CALLING_ERROR, str(e))
    engine, failed = runs.engine_or_failure(procedure, plugin_dir)
    if failed:
        return failed

    def job():
        source, source_shape = pixels.read(drawable, region.box)
        return Job(
            "refine",
            source,
            source_shape,
            sites=layout,
            edits=edits,
            save_sites=options["save_sites"],
        )

    Gimp.progress_init(title)
    try:
        (refined,) = runs.run_jobs(engine, [job], _("Refining stained glass"), REFINE_STAGES)
        image.undo_group_start()
        try:
            results.apply(image, [(region, refined)], options, interactive)
            if old_path is not None:
                # The path follows the sites the local step moved, ready for the next edit.
                name = old_path.get_name()
                image.remove_path(old_path)
                image.set_selected_paths(
                    [results.add_sites_path(image, region, refined.sites, name)]
                )
        finally:
            image.undo_group_end()
        if summary is not None:
            count = len(refined.sites["sites"])
            print(f"{binary}: refined {count} sites ({summary})", file=sys.stderr)
    except Exception as e:
        return runs.failure(procedure, e, _("Refining the stained glass"))
    finally:
        engine.close()
        Gimp.progress_end()
    return runs.result(procedure, Gimp.PDBStatusType.SUCCESS)
