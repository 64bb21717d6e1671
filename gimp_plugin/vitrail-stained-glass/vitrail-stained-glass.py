#!/usr/bin/env python3
"""GIMP 3 plug-in: Filters > Artistic > Stained Glass (Voronoi), and Refine Stained Glass
from Path.  A thin host of the vitrail engine: it only moves pixels, arguments, progress
and sites between GIMP and ``vitrail``; every algorithm lives in the engine.

GIMP manners kept here: the image is touched only after the engine has finished (a run the
user cancels leaves it as it was), all changes are one undo group closed in ``finally``, the
selection's box is processed and ``merge_shadow`` blends through the selection mask, and bad
arguments come back as CALLING_ERROR with a message a user understands.
"""

import os
import sys

import gi

gi.require_version("Gimp", "3.0")
gi.require_version("Gegl", "0.4")
from gi.repository import Gimp, GLib  # noqa: E402

# The engine is bundled next to this file (see packaging/gimp); the folder of the script is
# already first on sys.path, this only makes it explicit for symlinked installs.
sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))

from vitrail_gimp import arguments, i18n, regions, results  # noqa: E402
from vitrail_gimp.i18n import N_, _  # noqa: E402
from vitrail_gimp.progress import FILTER_STAGES, REFINE_STAGES, Progress  # noqa: E402

import vitrail  # noqa: E402  (lazy: the schema and the contract need no numpy)

HERE = os.path.dirname(os.path.realpath(__file__))

FILTER = "plug-in-vitrail-stained-glass"
REFINE = "plug-in-vitrail-refine-from-path"
BINARY = "vitrail-stained-glass"
MENU = "<Image>/Filters/Artistic"

FILTER_ARGUMENTS = arguments.engine_arguments(vitrail.SCHEMA) + arguments.HOST_ARGUMENTS
REFINE_ARGUMENTS = arguments.REFINE_ARGUMENTS
# Translated where shown (the language is the user's, read when the plug-in runs).
FILTER_TITLE = N_("Stained Glass (Voronoi)")
REFINE_TITLE = N_("Refine Stained Glass from Path")


def _result(procedure, status, message=None):
    if message is None:
        return procedure.new_return_values(status, GLib.Error())
    error = GLib.Error.new_literal(Gimp.PlugIn.error_quark(), message, 0)
    return procedure.new_return_values(status, error)


def _engine(procedure):
    """(engine, None), or (None, the procedure's result) when there is no engine: the one
    message says which installer to run."""
    from vitrail_gimp import engine

    try:
        return engine.choose(HERE), None
    except engine.NoEngine as e:
        Gimp.message(str(e))
        return None, _result(procedure, Gimp.PDBStatusType.EXECUTION_ERROR, str(e))


def _run_jobs(engine, jobs, progress_title, stages):
    """Run ``jobs`` (one per region) and return their results; the image is not touched."""
    made = []
    for i, job in enumerate(jobs):
        progress = Progress(progress_title, stages, i, len(jobs), engine.where)
        made.append(engine.run(job(), progress))
    return made


def _filter_options(config):
    """The engine's parameters and the GIMP-only options the filter's config holds."""
    get = arguments.reader(config, FILTER_ARGUMENTS)
    params = vitrail.Params(**arguments.engine_values(FILTER_ARGUMENTS, get))
    options = arguments.host_values(FILTER_ARGUMENTS, get)
    if params.output_scale != 1.0 and options["output"] != "new-image":
        raise regions.CallingError(
            _(
                "Output scale {scale:g} makes the mosaic a different size "
                "from the layer; choose Result: In a new image, or set Output scale to 1."
            ).format(scale=params.output_scale)
        )
    return params, options


def _preview_for(image, drawables):
    """``preview_factory`` of the filter's dialog: a live preview of the first layer, or
    None where there is nothing to preview or no engine (OK then says why)."""
    from vitrail_gimp import engine

    if not drawables or drawables[0].is_group():
        return None
    try:
        box = regions.box_of(drawables[0], whole=False)
        runner = engine.choose(HERE)
    except (regions.CallingError, engine.NoEngine):
        return None

    def factory(config):
        from vitrail_gimp.preview import LivePreview

        preview = LivePreview(
            image,
            drawables[0],
            lambda: _filter_options(config),
            runner,
            box,
            lambda options: regions.density_channel(image, options),
        )
        params = _filter_options(config)[0]
        preview.zoom_to_cells(params)
        return preview

    return factory


def run_filter(procedure, run_mode, image, drawables, config, data):
    interactive = run_mode == Gimp.RunMode.INTERACTIVE
    arguments.restore_color_defaults(config, FILTER_ARGUMENTS)
    if interactive:
        from vitrail_gimp import dialog

        factory = _preview_for(image, drawables)
        ran = dialog.run(
            procedure, config, FILTER_ARGUMENTS, _(FILTER_TITLE), BINARY, factory, presets=True
        )
        if not ran:
            return _result(procedure, Gimp.PDBStatusType.CANCEL)
    from vitrail_gimp import pixels

    from vitrail.process import Job

    try:
        params, options = _filter_options(config)
        if options["save_sites"] and len(drawables) > 1:
            raise regions.CallingError(
                _("Save sites works on one layer at a time; select one layer.")
            )
        layout = regions.load_sites(options["load_sites"]) if options["load_sites"] else None
        whole = options["density_source"] == "selection"
        todo = regions.regions(image, drawables, whole)
        if layout is not None:
            wanted = regions.layout_shape(layout, options["load_sites"])
            for region in todo:
                if (region.box.height, region.box.width) != wanted:
                    raise regions.CallingError(
                        _(
                            "The site layout was made for {layout_width}x{layout_height} "
                            "pixels but the region of '{name}' is {width}x{height}; select a "
                            "region of that size."
                        ).format(
                            layout_width=wanted[1],
                            layout_height=wanted[0],
                            name=region.drawable.get_name(),
                            width=region.box.width,
                            height=region.box.height,
                        )
                    )
    except (vitrail.ParamError, regions.CallingError) as e:
        return _result(procedure, Gimp.PDBStatusType.CALLING_ERROR, str(e))
    engine, failed = _engine(procedure)
    if failed:
        return failed

    def job_of(region):
        def job():  # read each region's pixels only when its turn comes
            source, shape = pixels.read(region.drawable, region.box)
            density = None if layout is not None else regions.density(image, region, options)
            return Job(
                "mosaic",
                source,
                shape,
                params.to_dict(),
                density=density,
                sites=layout,
                save_sites=options["save_sites"],
            )

        return job

    Gimp.progress_init(_("Stained glass"))
    try:
        made = _run_jobs(engine, [job_of(r) for r in todo], _("Stained glass"), FILTER_STAGES)
        done = list(zip(todo, made, strict=True))
        results.apply(image, done, options, interactive, keep_selection_out=whole)
    except Exception as e:
        return _failure(procedure, e, _("Stained glass"))
    finally:
        engine.close()
        Gimp.progress_end()
    return _result(procedure, Gimp.PDBStatusType.SUCCESS)


def _failure(procedure, error, what):
    """The procedure's result for ``error``: cancelled; a calling error for what the user
    gave (parameters, image, site layout, region), said as it is; else an execution error
    saying ``what`` failed, with the traceback on stderr for a bug report.  Called from an
    ``except`` clause."""
    from vitrail.process import USER_ERRORS, EngineError

    if isinstance(error, EngineError):
        if error.kind == "Cancelled":
            return _result(procedure, Gimp.PDBStatusType.CANCEL)
        if error.kind in USER_ERRORS:
            return _result(procedure, Gimp.PDBStatusType.CALLING_ERROR, str(error))
        message = _("{what} failed: {error}. The image was not changed.")
        if error.kind == "internal":
            message = _("{what} failed: {error}.")
        message = message.format(what=what, error=error)
        return _result(procedure, Gimp.PDBStatusType.EXECUTION_ERROR, message)
    if isinstance(error, regions.CallingError):
        return _result(procedure, Gimp.PDBStatusType.CALLING_ERROR, str(error))
    import traceback

    traceback.print_exc()
    return _result(
        procedure,
        Gimp.PDBStatusType.EXECUTION_ERROR,
        _("{what} failed: {kind}: {error}").format(
            what=what, kind=type(error).__name__, error=error
        ),
    )


def run_refine(procedure, run_mode, image, drawables, config, data):
    interactive = run_mode == Gimp.RunMode.INTERACTIVE
    title = _(REFINE_TITLE)
    if interactive:
        from vitrail_gimp import dialog

        if not dialog.run(procedure, config, REFINE_ARGUMENTS, title, BINARY):
            return _result(procedure, Gimp.PDBStatusType.CANCEL)
    from vitrail_gimp import pixels, sites_path

    from vitrail.process import Job

    get = arguments.reader(config, REFINE_ARGUMENTS)
    options = arguments.host_values(REFINE_ARGUMENTS, get)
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
        return _result(
            procedure,
            Gimp.PDBStatusType.CALLING_ERROR,
            _("The site layout has bad parameters: {error}").format(error=e),
        )
    except regions.CallingError as e:
        return _result(procedure, Gimp.PDBStatusType.CALLING_ERROR, str(e))
    engine, failed = _engine(procedure)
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
        (refined,) = _run_jobs(engine, [job], _("Refining stained glass"), REFINE_STAGES)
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
            print(f"{BINARY}: refined {count} sites ({summary})", file=sys.stderr)
    except Exception as e:
        return _failure(procedure, e, _("Refining the stained glass"))
    finally:
        engine.close()
        Gimp.progress_end()
    return _result(procedure, Gimp.PDBStatusType.SUCCESS)


# --- registration -------------------------------------------------------------------------


class StainedGlass(Gimp.PlugIn):
    def do_set_i18n(self, name):
        return i18n.set_i18n()

    def do_query_procedures(self):
        return [FILTER, REFINE]

    def do_create_procedure(self, name):
        run, args = (
            (run_filter, FILTER_ARGUMENTS) if name == FILTER else (run_refine, REFINE_ARGUMENTS)
        )
        procedure = Gimp.ImageProcedure.new(self, name, Gimp.PDBProcType.PLUGIN, run, None)
        procedure.set_image_types("RGB*, GRAY*")
        if name == FILTER:
            procedure.set_sensitivity_mask(
                Gimp.ProcedureSensitivityMask.DRAWABLE | Gimp.ProcedureSensitivityMask.DRAWABLES
            )
            procedure.set_menu_label(_("Stained _Glass (Voronoi)..."))
            procedure.set_documentation(
                _("Turn the image into a Voronoi stained-glass mosaic"),
                _(
                    "Covers the layer (or the selection) with glass cells whose shapes follow "
                    "the image's colours (Dobashi et al., 'A Method for Creating Mosaic Images "
                    "Using Voronoi Diagrams'), with lead between the cells. Several selected "
                    "layers are each made into a mosaic."
                ),
                name,
            )
        else:
            procedure.set_sensitivity_mask(Gimp.ProcedureSensitivityMask.DRAWABLE)
            procedure.set_menu_label(_("Refine Stained Glass from _Path..."))
            procedure.set_documentation(
                _("Re-fit a stained-glass mosaic after editing its sites path"),
                _(
                    "Reads the sites path made by Stained Glass (Voronoi) after you moved, "
                    "added or deleted anchors with the Paths tool, re-runs the local "
                    "optimisation from those sites and redraws the mosaic with the settings it "
                    "was made with."
                ),
                name,
            )
        procedure.add_menu_path(MENU)
        procedure.set_attribution("vitrail developers", "vitrail developers", "2026")
        from vitrail_gimp import layout

        arguments.declare(procedure, args, first=layout.mnemonic_order(args))
        return procedure


Gimp.main(StainedGlass.__gtype__, sys.argv)
