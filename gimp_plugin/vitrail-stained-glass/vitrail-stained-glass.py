#!/usr/bin/env python3
"""GIMP 3 plug-in: Filters > Artistic > Stained Glass (Voronoi), and Refine Stained Glass
from Path.  A thin host of the vitrail engine: it only moves pixels, arguments, progress
and sites between GIMP and ``vitrail``; every algorithm lives in the engine.

GIMP manners kept here: the image is touched only after the engine has finished (a run the
user cancels leaves it as it was), all changes are one undo group closed in ``finally``, the
selection's box is processed and ``merge_shadow`` blends through the selection mask, and bad
arguments come back as CALLING_ERROR with a message a user understands.
"""

import json
import os
import sys
import time

import gi

gi.require_version("Gimp", "3.0")
gi.require_version("Gegl", "0.4")
from gi.repository import Gimp, GLib  # noqa: E402

# The engine is bundled next to this file (see packaging/gimp); the folder of the script is
# already first on sys.path, this only makes it explicit for symlinked installs.
sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))

from vitrail_gimp import arguments, i18n  # noqa: E402

import vitrail  # noqa: E402  (lazy: the schema and the contract need no numpy)

HERE = os.path.dirname(os.path.realpath(__file__))

FILTER = "plug-in-vitrail-stained-glass"
REFINE = "plug-in-vitrail-refine-from-path"
BINARY = "vitrail-stained-glass"
MENU = "<Image>/Filters/Artistic"

FILTER_ARGUMENTS = arguments.engine_arguments(vitrail.SCHEMA) + arguments.HOST_ARGUMENTS
REFINE_ARGUMENTS = arguments.REFINE_ARGUMENTS

GROUP_TITLES = {
    "pattern": "Cells",
    "run": "Run",
    "effects": "Glass and lead",
    "animation": "Animation",
    "output": "Result",
}


class CallingError(Exception):
    """The arguments cannot work on this image; the message says what to change."""


def _result(procedure, status, message=None):
    if message is None:
        return procedure.new_return_values(status, GLib.Error())
    error = GLib.Error.new_literal(Gimp.PlugIn.error_quark(), message, 0)
    return procedure.new_return_values(status, error)


# --- progress ------------------------------------------------------------------------------


# Where each engine stage sits on the bar.  The engine reports each stage's own fraction
# (0 to 1 per stage); a stage this table does not know fills the whole bar.
FILTER_STAGES = {
    "initial sites": (0.0, 0.05),
    "global step": (0.05, 0.3),
    "local step": (0.3, 0.55),
    "relocation": (0.55, 0.8),
    "full-size local step": (0.8, 0.95),
    "drawing glass and lead": (0.95, 1.0),
}
REFINE_STAGES = {"local step": (0.0, 0.95), "drawing glass and lead": (0.95, 1.0)}


class Progress:
    """The engine's ``progress(stage, fraction)`` on GIMP's progress bar, stage name as text.

    Part ``part`` of ``parts`` (one per layer) fills its share of the bar.  Updates are a
    round trip to GIMP, so at most one every 50 ms.  A user's cancel cannot be seen from
    here (GIMP ends the plug-in, and with it the engine process), so this never asks the
    engine to stop.  ``$VITRAIL_PROGRESS_LOG`` names a file that also gets each update
    (and which engine ran), for bug reports and the tests.
    """

    def __init__(self, title, stages, part=0, parts=1, where=""):
        self.title, self.stages, self.part, self.parts = title, stages, part, parts
        self.stage, self.last = None, 0.0
        self.log = os.environ.get("VITRAIL_PROGRESS_LOG")
        self._log(f"engine {where}")

    def _log(self, line):
        if self.log:
            with open(self.log, "a", encoding="utf-8") as f:
                f.write(line + "\n")

    def __call__(self, stage, fraction):
        if stage != self.stage:
            self.stage = stage
            Gimp.progress_set_text(f"{self.title}: {stage.replace('_', ' ')}")
        now = time.monotonic()
        if now - self.last >= 0.05 or fraction >= 1.0:
            self.last = now
            lo, hi = self.stages.get(stage, (0.0, 1.0))
            done = lo + (hi - lo) * min(max(fraction, 0.0), 1.0)
            Gimp.progress_update((self.part + done) / self.parts)
            self._log(f"{stage}\t{(self.part + done) / self.parts:.4f}")
        return True


# --- regions: which pixels of which drawables --------------------------------------------


class Region:
    """One drawable's box to process, and the box's top-left corner in the image."""

    def __init__(self, drawable, box):
        from vitrail_gimp import pixels

        self.drawable, self.box = drawable, box
        dx, dy = pixels.drawable_offsets(drawable)
        self.origin = (dx + box.x, dy + box.y)

    def image_rect(self):
        return (*self.origin, self.box.width, self.box.height)


def _regions(image, drawables, whole):
    """A region per drawable: the selection's box, or the whole drawable when ``whole``."""
    from vitrail_gimp import pixels

    if not drawables:
        raise CallingError("Select at least one layer to turn into stained glass.")
    regions = []
    for d in drawables:
        if d.is_group():
            raise CallingError(
                f"'{d.get_name()}' is a layer group; select the layers inside it instead."
            )
        if whole:
            box = pixels.Box(0, 0, d.get_width(), d.get_height())
        else:
            touches, x, y, w, h = d.mask_intersect()
            if not touches or w == 0 or h == 0:
                raise CallingError(f"The selection does not touch '{d.get_name()}'.")
            box = pixels.Box(x, y, w, h)
        regions.append(Region(d, box))
    return regions


def _density(image, region, options):
    from vitrail_gimp import pixels

    source = options["density_source"]
    if source == "none":
        return None
    if source == "selection":
        if Gimp.Selection.is_empty(image):
            raise CallingError("'Smaller cells from: the selection' needs a selection.")
        return pixels.read_mask(image.get_selection(), region.image_rect())
    channel = options["density_channel"]
    if channel is None:
        raise CallingError("'Smaller cells from: a channel' needs a Density channel.")
    return pixels.read_mask(channel, region.image_rect())


# --- putting results into the image -------------------------------------------------------


def _place(image, region, mosaic, output, new_layers, new_images, interactive):
    """Write one region's mosaic (a ``vitrail.process.Result``) where ``output`` says."""
    from vitrail_gimp import pixels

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
                f"'{drawable.get_name()}' is not a layer; use Result: On the layer for "
                "channels and masks."
            )
        layer = drawable.copy()
        layer.set_name(f"{drawable.get_name()} (stained glass)")
        image.insert_layer(layer, drawable.get_parent(), image.get_item_position(drawable))
        new_layers.append(layer)
        drawable = layer
    pixels.write(drawable, region.box, mosaic.image, mosaic.shape)


def _add_sites_path(image, region, layout, name=None):
    """A path with one anchor per site of ``layout``, remembering it in a parasite."""
    from vitrail_gimp import sites_path

    name = name or f"Stained glass sites: {region.drawable.get_name()}"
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


def _apply(image, done, options, interactive, keep_selection_out=False):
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
                paths.append(_add_sites_path(image, region, mosaic.sites))
        if new_layers:
            image.set_selected_layers(new_layers)
        if paths:
            image.set_selected_paths(paths)
    finally:
        image.undo_group_end()
    Gimp.displays_flush()


# --- the two procedures -------------------------------------------------------------------


def _digits(a):
    """Decimals a float's spin button shows: enough for small values like tolerances."""
    span = (a.soft_maximum or 0.0) - (a.soft_minimum or 0.0)
    return 2 if span >= 10 else 3 if span >= 1 else 4


def _dialog(procedure, config, args, title):
    import gi

    gi.require_version("GimpUi", "3.0")
    gi.require_version("Gtk", "3.0")
    from gi.repository import GimpUi, Gtk

    GimpUi.init(BINARY)
    dialog = GimpUi.ProcedureDialog.new(procedure, config, title)
    # Sliders span the schema's soft range; typing may go up to the hard range.
    for a in args:
        if a.kind in ("int", "float") and a.soft_minimum is not None and a.soft_maximum is not None:
            entry = dialog.get_scale_entry(a.name, 1.0)
            entry.set_bounds(float(a.soft_minimum), float(a.soft_maximum), False)
            if a.kind == "float":
                entry.set_digits(_digits(a))
                entry.get_spin_button().set_width_chars(_digits(a) + 4)
    # One frame per schema group.  Animation parameters stay arguments (scripts may pass
    # them, nothing breaks) but mean nothing for a still image, so the dialog leaves them
    # out; path arguments have no dialog widget in GIMP 3.0.
    frames = {}
    for group, title_text in GROUP_TITLES.items():
        names = [a.name for a in args if a.group == group and a.kind != "path"]
        if not names or group == "animation":
            continue
        dialog.fill_box(f"{group}-box", names)
        dialog.get_label(f"{group}-title", title_text, False, False)
        dialog.fill_frame(f"{group}-frame", f"{group}-title", False, f"{group}-box")
        frames[group] = f"{group}-frame"
    # Two columns: how the cells are made | how they look and where they go.
    left = [frames[g] for g in ("pattern", "run") if g in frames]
    right = [frames[g] for g in ("effects", "output") if g in frames]
    if left and right:
        dialog.fill_box("left-column", left)
        dialog.fill_box("right-column", right)
        columns = dialog.fill_box("columns", ["left-column", "right-column"])
        columns.set_orientation(Gtk.Orientation.HORIZONTAL)
        columns.set_spacing(12)
        columns.set_homogeneous(True)
        dialog.fill(["columns"])
    else:
        dialog.fill(left + right)
    ok = dialog.run()
    dialog.destroy()
    return ok


def _engine(procedure):
    """(engine, None), or (None, the procedure's result) when there is no engine: the one
    message says which installer to run."""
    from vitrail_gimp import engine

    try:
        return engine.choose(HERE), None
    except engine.NoEngine as e:
        Gimp.message(str(e))
        return None, _result(procedure, Gimp.PDBStatusType.EXECUTION_ERROR, str(e))


def _load_sites(path):
    """The site layout in the JSON file ``path`` (the engine checks it in depth)."""
    try:
        with open(path, encoding="utf-8") as f:
            layout = json.load(f)
    except OSError as e:
        raise CallingError(f"Cannot read the site layout {path}: {e.strerror}.") from None
    except ValueError as e:
        raise CallingError(f"Cannot use the site layout {path}: it is not JSON ({e}).") from None
    if not isinstance(layout, dict) or layout.get("format") != "vitrail-sites":
        raise CallingError(
            f"Cannot use the site layout {path}: it is not a vitrail site layout "
            '(expected "format": "vitrail-sites").'
        )
    return layout


def _layout_shape(layout, path):
    try:
        return int(layout["height"]), int(layout["width"])
    except (KeyError, TypeError, ValueError):
        raise CallingError(f"Cannot use the site layout {path}: it has no size.") from None


def _run_jobs(engine, jobs, progress_title, stages):
    """Run ``jobs`` (one per region) and return their results; the image is not touched."""
    results = []
    for i, job in enumerate(jobs):
        progress = Progress(progress_title, stages, i, len(jobs), engine.where)
        results.append(engine.run(job(), progress))
    return results


def run_filter(procedure, run_mode, image, drawables, config, data):
    interactive = run_mode == Gimp.RunMode.INTERACTIVE
    arguments.restore_color_defaults(config, FILTER_ARGUMENTS)
    if interactive and not _dialog(procedure, config, FILTER_ARGUMENTS, "Stained Glass (Voronoi)"):
        return _result(procedure, Gimp.PDBStatusType.CANCEL)
    from vitrail_gimp import pixels

    from vitrail.process import Job

    get = arguments.reader(config, FILTER_ARGUMENTS)
    try:
        params = vitrail.Params(**arguments.engine_values(FILTER_ARGUMENTS, get))
        options = arguments.host_values(FILTER_ARGUMENTS, get)
        if params.output_scale != 1.0 and options["output"] != "new-image":
            raise CallingError(
                f"Output scale {params.output_scale:g} makes the mosaic a different size "
                "from the layer; choose Result: In a new image, or set Output scale to 1."
            )
        if options["save_sites"] and len(drawables) > 1:
            raise CallingError("Save sites works on one layer at a time; select one layer.")
        layout = _load_sites(options["load_sites"]) if options["load_sites"] else None
        whole = options["density_source"] == "selection"
        regions = _regions(image, drawables, whole)
        if layout is not None:
            wanted = _layout_shape(layout, options["load_sites"])
            for region in regions:
                if (region.box.height, region.box.width) != wanted:
                    raise CallingError(
                        f"The site layout was made for {wanted[1]}x{wanted[0]} pixels but "
                        f"the region of '{region.drawable.get_name()}' is "
                        f"{region.box.width}x{region.box.height}; select a region of that size."
                    )
    except (vitrail.ParamError, CallingError) as e:
        return _result(procedure, Gimp.PDBStatusType.CALLING_ERROR, str(e))
    engine, failed = _engine(procedure)
    if failed:
        return failed

    def job_of(region):
        def job():  # read each region's pixels only when its turn comes
            source, shape = pixels.read(region.drawable, region.box)
            density = None if layout is not None else _density(image, region, options)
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

    Gimp.progress_init("Stained glass")
    try:
        results = _run_jobs(engine, [job_of(r) for r in regions], "Stained glass", FILTER_STAGES)
        done = list(zip(regions, results, strict=True))
        _apply(image, done, options, interactive, keep_selection_out=whole)
    except Exception as e:
        return _failure(procedure, e, "Stained glass")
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
        message = f"{what} failed: {error}. The image was not changed."
        if error.kind == "internal":
            message = f"{what} failed: {error}."
        return _result(procedure, Gimp.PDBStatusType.EXECUTION_ERROR, message)
    if isinstance(error, CallingError):
        return _result(procedure, Gimp.PDBStatusType.CALLING_ERROR, str(error))
    import traceback

    traceback.print_exc()
    return _result(
        procedure,
        Gimp.PDBStatusType.EXECUTION_ERROR,
        f"{what} failed: {type(error).__name__}: {error}",
    )


def _sites_path_of(image, path):
    """The path to refine and its record: the given one, else the selected one, else the
    newest path the filter made."""
    from vitrail_gimp import sites_path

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
                f"The path '{path.get_name()}' was not made by Stained Glass; run the filter "
                "with 'Output sites as a path' first."
            )
        return path, record
    candidates = list(image.get_selected_paths()) + list(image.get_paths())
    for p in candidates:
        record = record_of(p)
        if record is not None:
            return p, record
    raise CallingError(
        "This image has no sites path; run Stained Glass with 'Output sites as a path' first."
    )


def _strokes(image, path):
    """(stroke IDs, anchors of each stroke) of ``path``, in the path's order."""
    from vitrail_gimp import sites_path

    stroke_ids = list(path.get_strokes())
    # One export call instead of a PDB call per stroke (seconds for thousands of sites).
    strokes = sites_path.parse_svg_paths(image.export_path_to_string(path))
    if len(strokes) != len(stroke_ids):
        strokes = []
        for s in stroke_ids:
            _, points, closed = path.stroke_get_points(s)
            strokes.append(list(zip(points[2::6], points[3::6], strict=True)))
    return stroke_ids, strokes


def run_refine(procedure, run_mode, image, drawables, config, data):
    interactive = run_mode == Gimp.RunMode.INTERACTIVE
    title = "Refine Stained Glass from Path"
    if interactive and not _dialog(procedure, config, REFINE_ARGUMENTS, title):
        return _result(procedure, Gimp.PDBStatusType.CANCEL)
    from vitrail_gimp import pixels, sites_path

    from vitrail.process import Job

    get = arguments.reader(config, REFINE_ARGUMENTS)
    options = arguments.host_values(REFINE_ARGUMENTS, get)
    try:
        if len(drawables) != 1:
            raise CallingError("Select the one layer whose sites you refine.")
        drawable = drawables[0]
        dx, dy = pixels.drawable_offsets(drawable)
        old_path, edits = None, None
        if options["load_sites"]:
            layout = _load_sites(options["load_sites"])
            shape = _layout_shape(layout, options["load_sites"])
            (region,) = _regions(image, drawables, whole=False)
            if (region.box.height, region.box.width) != shape:
                (region,) = _regions(image, drawables, whole=True)
        else:
            old_path, record = _sites_path_of(image, options["path"])
            layout = record.layout
            ox, oy = record.origin
            h, w = shape = _layout_shape(layout, "of the sites path")
            box = pixels.Box(ox - dx, oy - dy, w, h)
            if (
                box.x < 0
                or box.y < 0
                or box.x + w > drawable.get_width()
                or (box.y + h > drawable.get_height())
            ):
                raise CallingError(
                    f"The sites path covers {w}x{h} pixels at ({ox}, {oy}), which is not "
                    f"inside '{drawable.get_name()}'; select the layer the sites were made on."
                )
            region = Region(drawable, box)
            stroke_ids, strokes = _strokes(image, old_path)
            try:
                layout, edits = sites_path.edited_layout(layout, record, stroke_ids, strokes)
            except ValueError as e:
                raise CallingError(str(e)) from None
        if (region.box.height, region.box.width) != shape:
            raise CallingError(
                f"The site layout was made for {shape[1]}x{shape[0]} pixels; "
                f"'{drawable.get_name()}' and its selection have another size."
            )
        params = vitrail.Params.from_dict(layout.get("params") or {})
        if params.output_scale != 1.0 and options["output"] != "new-image":
            raise CallingError(
                f"These sites were made with Output scale {params.output_scale:g}; choose "
                "Result: In a new image."
            )
    except vitrail.ParamError as e:
        return _result(
            procedure, Gimp.PDBStatusType.CALLING_ERROR, f"The site layout has bad parameters: {e}"
        )
    except CallingError as e:
        return _result(procedure, Gimp.PDBStatusType.CALLING_ERROR, str(e))
    engine, failed = _engine(procedure)
    if failed:
        return failed

    def job():
        source, source_shape = pixels.read(drawable, region.box)
        return Job("refine", source, source_shape, sites=layout, save_sites=options["save_sites"])

    Gimp.progress_init(title)
    try:
        (refined,) = _run_jobs(engine, [job], "Refining stained glass", REFINE_STAGES)
        image.undo_group_start()
        try:
            _apply(image, [(region, refined)], options, interactive)
            if old_path is not None:
                # The path follows the sites the local step moved, ready for the next edit.
                name = old_path.get_name()
                image.remove_path(old_path)
                image.set_selected_paths([_add_sites_path(image, region, refined.sites, name)])
        finally:
            image.undo_group_end()
        if edits is not None:
            count = len(refined.sites["sites"])
            print(f"{BINARY}: refined {count} sites ({edits})", file=sys.stderr)
    except Exception as e:
        return _failure(procedure, e, "Refining the stained glass")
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
            procedure.set_menu_label("Stained _Glass (Voronoi)...")
            procedure.set_documentation(
                "Turn the image into a Voronoi stained-glass mosaic",
                "Covers the layer (or the selection) with glass cells whose shapes follow "
                "the image's colours (Dobashi et al., 'A Method for Creating Mosaic Images "
                "Using Voronoi Diagrams'), with lead between the cells. Several selected "
                "layers are each made into a mosaic.",
                name,
            )
        else:
            procedure.set_sensitivity_mask(Gimp.ProcedureSensitivityMask.DRAWABLE)
            procedure.set_menu_label("Refine Stained Glass from _Path...")
            procedure.set_documentation(
                "Re-fit a stained-glass mosaic after editing its sites path",
                "Reads the sites path made by Stained Glass (Voronoi) after you moved, added "
                "or deleted anchors with the Paths tool, re-runs the local optimisation from "
                "those sites and redraws the mosaic with the settings it was made with.",
                name,
            )
        procedure.add_menu_path(MENU)
        procedure.set_attribution("vitrail developers", "vitrail developers", "2026")
        arguments.declare(procedure, args)
        return procedure


Gimp.main(StainedGlass.__gtype__, sys.argv)
