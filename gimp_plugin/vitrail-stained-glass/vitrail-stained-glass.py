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
from gi.repository import Gimp  # noqa: E402

# The engine is bundled next to this file (see packaging/gimp); the folder of the script is
# already first on sys.path, this only makes it explicit for symlinked installs.
sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))

from vitrail_gimp import arguments, i18n, refine, regions, results, runs  # noqa: E402
from vitrail_gimp.i18n import N_, _  # noqa: E402
from vitrail_gimp.progress import FILTER_STAGES  # noqa: E402

import vitrail  # noqa: E402  (lazy: the schema and the contract need no numpy)

HERE = os.path.dirname(os.path.realpath(__file__))

FILTER = "plug-in-vitrail-stained-glass"
REFINE = "plug-in-vitrail-refine-from-path"
BINARY = "vitrail-stained-glass"
MENU = "<Image>/Filters/Artistic"

FILTER_ARGUMENTS = arguments.engine_arguments(vitrail.SCHEMA) + arguments.HOST_ARGUMENTS
# Translated where shown (the language is the user's, read when the plug-in runs).
FILTER_TITLE = N_("Stained Glass (Voronoi)")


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


def run_filter(procedure, run_mode, image, drawables, config, data):
    interactive = run_mode == Gimp.RunMode.INTERACTIVE
    arguments.restore_color_defaults(config, FILTER_ARGUMENTS)
    if interactive:
        from vitrail_gimp import dialog, preview

        factory = preview.factory_for(image, drawables, _filter_options, HERE)
        ran = dialog.run(
            procedure, config, FILTER_ARGUMENTS, _(FILTER_TITLE), BINARY, factory, presets=True
        )
        if not ran:
            return runs.result(procedure, Gimp.PDBStatusType.CANCEL)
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
        return runs.result(procedure, Gimp.PDBStatusType.CALLING_ERROR, str(e))
    engine, failed = runs.engine_or_failure(procedure, HERE)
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
        made = runs.run_jobs(engine, [job_of(r) for r in todo], _("Stained glass"), FILTER_STAGES)
        done = list(zip(todo, made, strict=True))
        results.apply(image, done, options, interactive, keep_selection_out=whole)
    except Exception as e:
        return runs.failure(procedure, e, _("Stained glass"))
    finally:
        engine.close()
        Gimp.progress_end()
    return runs.result(procedure, Gimp.PDBStatusType.SUCCESS)


def run_refine(procedure, run_mode, image, drawables, config, data):
    return refine.run(HERE, BINARY, procedure, run_mode, image, drawables, config, data)


# --- registration -------------------------------------------------------------------------


class StainedGlass(Gimp.PlugIn):
    def do_set_i18n(self, name):
        return i18n.set_i18n()

    def do_query_procedures(self):
        return [FILTER, REFINE]

    def do_create_procedure(self, name):
        run, args = (
            (run_filter, FILTER_ARGUMENTS) if name == FILTER else (run_refine, refine.ARGUMENTS)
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
