"""The dialog's live preview: the engine's mosaic of what the preview shows, computed away
from GTK's main loop.

The widget is GIMP's own ``GimpUi.ZoomPreview``.  A mosaic is one optimisation over the
whole region, so a 1:1 window on part of it (``DrawablePreview``) would show cells that
only fit that window, and a fixed fit-to-size copy (``AspectPreview``) would hide the lead
of a large photo; the zoom preview shows the region reduced to fit and lets the user zoom
in down to 1:1, processes the same region as OK (the selection's box), and draws the result
through the selection mask as ``merge_shadow`` does.  It opens zoomed in just enough for
the cells to be a few preview pixels wide.

What the preview computes is the engine's mosaic of the 8-bit copy of the region shown,
with every length in pixels scaled to the copy and the cell count to the area shown
(:func:`vitrail.scaled_params`); the density map is read from the same area at the same
size.  So the preview looks like the full-size result at that zoom, and is exactly the
engine's result for that input.

How it runs: a change of an option or of the view invalidates the preview; GimpPreview
waits until the changes stop (its own short debounce) and emits ``invalidated``.  The main
loop then reads the shown area and the options and hands a request to the worker thread,
which runs the engine (in GIMP's Python, or in the engine process, whichever the filter
uses).  A newer request cancels the running job (the engine's progress callback answers
False).  Results come back to the main loop with ``GLib.idle_add`` and are drawn unless a
newer request came in the meantime.  When only the glass and lead options changed, the
cells of the last preview are drawn again with the new options, without optimising.  A
first, unoptimised layout is drawn while a slow optimisation runs.

``$VITRAIL_PREVIEW_LOG`` names a folder that gets a record of each preview drawn (its
inputs, its pixels and its timings), for bug reports, the tests and the benchmark.
"""

from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import dataclass

import gi

gi.require_version("Gimp", "3.0")
gi.require_version("GimpUi", "3.0")
gi.require_version("Gtk", "3.0")
from gi.repository import GimpUi, GLib, Gtk  # noqa: E402

import vitrail  # noqa: E402  (lazy: its schema needs no numpy)

from .i18n import _  # noqa: E402

__all__ = ["LivePreview", "Request", "factory_for", "initial_zoom"]

#: The preview's longest side, in screen pixels (GimpZoomPreview allows up to 512).
SIZE = 360
#: The preview opens zoomed in until the cells are at least this many preview pixels wide.
CELL_PIXELS = 5.0
#: A first, unoptimised layout is drawn when the last optimisation took longer than this.
QUICK_AFTER = 0.4
#: Parameters of that first layout (the cells as placed, then drawn).
QUICK = {"global_iterations": 0, "local_sweeps": 0, "relocation": 0}
_CSS = f"* {{ -GimpPreview-size: {SIZE}; }}".encode()


@dataclass
class Request:
    """One preview to compute: the 8-bit copy of the area shown and the options for it."""

    key: str  # everything the preview's pixels depend on
    generation: int
    source: bytes
    shape: tuple[int, int, int]
    density: bytes | None
    params: dict  # scaled to the copy (vitrail.scaled_params)
    asked: dict  # as the dialog has them
    pattern_key: str  # what the cells depend on: the area shown and the cell options
    scale: float  # preview pixels per image pixel
    area: tuple[int, int, int, int]  # x, y, width, height of the area shown, drawable's
    masked: bool  # drawn through the selection (OK writes through it)
    changed_at: float  # when the last change came (monotonic)
    clamped: bool  # the cells were too small for the copy and were made 2 px


def initial_zoom(region_width: int, preview_width: int, cell_spacing: float) -> float:
    """The zoom factor (1 = the whole region fits) at which cells of ``cell_spacing`` image
    pixels are :data:`CELL_PIXELS` preview pixels wide, never past 1:1."""
    fit = preview_width / max(region_width, 1)
    most = max(region_width / max(preview_width, 1), 1.0)
    return min(max(CELL_PIXELS / (max(cell_spacing, 1e-6) * fit), 1.0), most)


class LivePreview:
    """A ZoomPreview of ``drawable`` that shows the mosaic the options give.

    ``options()`` returns ``(params, host_options)`` as the filter reads them from the
    dialog, or raises with a message to show.  ``engine`` runs the jobs (the filter's own
    kind of engine, see ``vitrail_gimp.engine``).  ``region`` is the box OK processes.
    """

    def __init__(self, image, drawable, options, engine, region_box, density_channel):
        self.image, self.drawable, self.options = image, drawable, options
        self.engine, self.region = engine, region_box
        self.density_channel = density_channel
        provider = Gtk.CssProvider()
        provider.load_from_data(_CSS)
        self.model = GimpUi.ZoomModel()
        self.model.set_range(1.0, 256.0)
        self.widget = GimpUi.ZoomPreview.new_with_model_from_drawable(drawable, self.model)
        self.widget.get_style_context().add_provider(
            provider, Gtk.STYLE_PROVIDER_PRIORITY_APPLICATION
        )
        self.label = Gtk.Label(label="")
        self.label.set_line_wrap(True)
        self.label.set_max_width_chars(40)
        self.label.set_xalign(0.0)
        self.box = Gtk.Box(orientation=Gtk.Orientation.VERTICAL, spacing=6)
        self.box.set_valign(Gtk.Align.START)
        self.box.pack_start(self.widget, False, False, 0)
        self.box.pack_start(self.label, False, False, 0)
        self.generation = 0
        self.wanted: str | None = None  # the key of the preview asked for last
        self.shown: tuple | None = None  # (request, result) drawn last
        self.changed_at = time.monotonic()
        self.closed = False
        self.cond = threading.Condition()
        self.pending: Request | None = None
        self.cache: dict[str, dict] = {}
        self.last_full = 0.0
        self.log = os.environ.get("VITRAIL_PREVIEW_LOG")
        self.drawn = 0
        self.ticks = _Ticks()
        self.widget.connect("invalidated", self._invalidated)
        self.widget.connect("notify::update", self._update_toggled)
        self.thread = threading.Thread(target=self._work, name="vitrail-preview", daemon=True)
        self.thread.start()

    # -- the main loop's side --------------------------------------------------------------

    def zoom_to_cells(self, params) -> None:
        """Zoom in until the cells of ``params`` are a few preview pixels wide."""
        # The preview's width at zoom 1 (the widget has no size before it is shown): the
        # region fitted into SIZE x SIZE.
        w, h = self.region.width, self.region.height
        width = w * min(SIZE / w, SIZE / h, 1.0)
        spacing = params.cell_size
        if params.cells:
            spacing = (self.region.width * self.region.height / params.cells) ** 0.5
        target = initial_zoom(self.region.width, width, spacing)
        for _step in range(64):
            if self.model.get_factor() >= target * 0.999:
                break
            before = self.model.get_factor()
            self.model.zoom(GimpUi.ZoomType.IN, 0.0)
            if self.model.get_factor() <= before:
                break

    def changed(self, *_args) -> None:
        """An option changed: the preview is out of date (GimpPreview debounces)."""
        self.changed_at = time.monotonic()
        self.generation += 1  # a job still running for the old options is cancelled
        self.wanted = None
        if self.widget.get_update():
            self.label.set_text(_("Preview: waiting for the changes to stop…"))
        self.widget.invalidate()

    def _update_toggled(self, *_args) -> None:
        if not self.widget.get_update():
            self.generation += 1  # Preview off: drop what runs, show the image itself
            self.wanted = None
            self.label.set_text(_("Preview is off."))

    def _invalidated(self, *_args) -> None:
        try:
            request = self._request()
        except Exception as e:  # an option the engine refuses: say it where the preview is
            self.generation += 1
            self.wanted = None
            self.label.set_text(_("No preview: {error}").format(error=e))
            return
        if request.key == self.wanted:
            # Nothing changed (GimpPreview also invalidates when it is resized): draw the
            # last result again, or let the job that makes it finish.
            if self.shown is not None and self.shown[0].key == request.key:
                self._draw(*self.shown)
            return
        self.generation += 1
        request.generation = self.generation
        self.wanted = request.key
        with self.cond:
            self.pending = request
            self.cond.notify()
        self.label.set_text(_("Preview: computing…"))

    def _request(self) -> Request:
        params, host = self.options()
        # What GimpZoomPreview.get_source() gives (which crashes through introspection
        # in GIMP 3.0): the thumbnail of the area shown, at the preview's size.
        factor = self.model.get_factor()
        x, y = self.widget.untransform(0, 0)
        shown_w = max(1, int(self.region.width / factor))
        shown_h = max(1, int(self.region.height / factor))
        width, height = self.widget.get_size()
        data, width, height, bpp = self.drawable.get_sub_thumbnail_data(
            x, y, shown_w, shown_h, width, height
        )
        source = bytes(data.get_data())
        scale = width / shown_w
        whole = host["density_source"] == "selection"
        full_w = self.drawable.get_width() if whole else self.region.width
        full_h = self.drawable.get_height() if whole else self.region.height
        fraction = min(1.0, (shown_w * shown_h) / (full_w * full_h))
        scaled = vitrail.scaled_params(params, scale, fraction)
        clamped = params.cell_size * scale < scaled.cell_size - 1e-9 and not params.cells
        density = None
        channel = self.density_channel(host)
        if channel is not None:
            ox, oy = _offsets(self.drawable)
            raw, dw, dh, dbpp = channel.get_sub_thumbnail_data(
                x + ox, y + oy, shown_w, shown_h, width, height
            )
            if (dw, dh, dbpp) != (width, height, 1):
                raise RuntimeError(f"the density map came {dw}x{dh}x{dbpp}, not {width}x{height}")
            density = bytes(raw.get_data())
        effects = {p.name for p in vitrail.SCHEMA if p.group == "effects"}
        cells = {k: v for k, v in scaled.to_dict().items() if k not in effects}
        key = json.dumps(
            [x, y, shown_w, shown_h, width, height, host["density_source"], cells], sort_keys=True
        )
        effects_values = {k: v for k, v in scaled.to_dict().items() if k in effects}
        return Request(
            key=key + json.dumps(effects_values, sort_keys=True),
            generation=self.generation,
            source=source,
            shape=(height, width, bpp),
            density=density,
            params=scaled.to_dict(),
            asked=params.to_dict(),
            pattern_key=key,
            scale=scale,
            area=(x, y, shown_w, shown_h),
            masked=not whole,
            changed_at=self.changed_at,
            clamped=clamped,
        )

    def _show(self, request: Request, kind: str, result, timing: dict) -> bool:
        if self.closed or request.generation != self.generation or not self.widget.get_update():
            return False
        self._draw(request, result)
        if kind != "first":
            self.shown = (request, result)
        latency = time.monotonic() - request.changed_at
        self.label.set_text(_caption(request, kind))
        self._record(request, kind, result, latency, timing)
        return False

    def _draw(self, request: Request, result) -> None:
        height, width, bpp = request.shape
        if request.masked:
            self.widget.draw_buffer(result.image, width * bpp)
        else:  # the whole layer is written unmasked (density from the selection)
            self.widget.get_area().draw(
                0, 0, width, height, self.drawable.type(), result.image, width * bpp
            )

    def _failed(self, request: Request, message: str) -> bool:
        if not self.closed and request.generation == self.generation:
            self.label.set_text(_("No preview: {error}").format(error=message))
        return False

    def close(self) -> None:
        """Stop the worker (a running job is cancelled) and the engine it used."""
        self.closed = True
        self.generation += 1
        with self.cond:
            self.cond.notify()
        self.thread.join(timeout=30)
        self.ticks.stop()
        self.engine.close()

    def release(self) -> None:
        """Drop the widgets once the dialog is destroyed, while the plug-in still runs (the
        zoom preview saves its Preview check box through GIMP when it is finalised)."""
        self.widget = self.model = self.box = self.label = None
        self.shown = None

    # -- the worker thread's side ------------------------------------------------------------

    def _work(self) -> None:
        from vitrail.process import EngineError

        while True:
            with self.cond:
                while self.pending is None and not self.closed:
                    self.cond.wait()
                if self.closed:
                    return
                request, self.pending = self.pending, None
            try:
                self._compute(request)
            except EngineError as e:
                if e.kind != "Cancelled":
                    GLib.idle_add(self._failed, request, str(e))
            except Exception as e:  # a bug: say it in the dialog, keep the dialog
                GLib.idle_add(self._failed, request, f"{type(e).__name__}: {e}")

    def _run(self, request: Request, params: dict, sites=None):
        from vitrail.process import Job

        def progress(stage, fraction):
            return not self.closed and request.generation == self.generation

        job = Job(
            "mosaic",
            request.source,
            request.shape,
            params,
            density=None if sites is not None else request.density,
            sites=sites,
            format="u8",
        )
        self.ticks.start()
        started = time.monotonic()
        try:
            result = self.engine.run(job, progress)
        finally:
            self.ticks.pause()
        timing = {
            "engine_seconds": time.monotonic() - started,
            "main_loop_ticks": self.ticks.count,
            "longest_main_loop_gap": self.ticks.longest,
        }
        return result, timing

    def _compute(self, request: Request) -> None:
        layout = self.cache.get(request.pattern_key)
        if layout is not None:  # only the glass and lead changed: the same cells again
            result, timing = self._run(request, request.params, sites=layout)
            GLib.idle_add(self._show, request, "redrawn", result, timing)
            return
        if self.last_full > QUICK_AFTER:
            first, timing = self._run(request, {**request.params, **QUICK})
            GLib.idle_add(self._show, request, "first", first, timing)
        result, timing = self._run(request, request.params)
        self.last_full = timing["engine_seconds"]
        self.cache = {request.pattern_key: result.sites}
        GLib.idle_add(self._show, request, "optimised", result, timing)

    # -- records for the tests and the benchmark ----------------------------------------------

    def _record(self, request: Request, kind: str, result, latency: float, timing: dict):
        if not self.log:
            return
        self.drawn += 1
        os.makedirs(self.log, exist_ok=True)
        stem = os.path.join(self.log, f"preview-{self.drawn:03d}")
        with open(stem + ".source", "wb") as f:
            f.write(request.source)
        with open(stem + ".mosaic", "wb") as f:
            f.write(bytes(result.image))
        if request.density is not None:
            with open(stem + ".density", "wb") as f:
                f.write(request.density)
        record = {
            "kind": kind,
            "engine": self.engine.where,
            "shape": list(request.shape),
            "params": request.params,
            "cell_size_asked": request.asked["cell_size"],
            "lead_width_asked": request.asked["lead_width"],
            "cells": len(result.sites.get("sites", [])) if result.sites else None,
            "scale": request.scale,
            "area": list(request.area),
            "zoom": self.model.get_factor(),
            "masked": request.masked,
            "density": request.density is not None,
            "latency": latency,
            **timing,
            "caption": self.label.get_text(),
            "sites": result.sites if kind != "redrawn" else None,
        }
        with open(stem + ".json", "w", encoding="utf-8") as f:
            json.dump(record, f)


def _caption(request: Request, kind: str) -> str:
    ratio = 1.0 / request.scale if request.scale > 0 else 1.0
    if abs(ratio - 1.0) < 0.01:
        parts = [_("Preview at 1:1.")]
    else:
        parts = [
            _(
                "Preview at 1:{ratio:.3g}, on a reduced copy: cell size, lead widths and the "
                "density map are scaled to it."
            ).format(ratio=ratio)
        ]
    if request.clamped:
        parts.append(_("Cells this small cannot be shown at this zoom; zoom in."))
    if kind == "first":
        parts.append(_("Optimising…"))
    return " ".join(parts)


def _offsets(drawable) -> tuple[int, int]:
    ok, x, y = drawable.get_offsets()
    return (x, y) if ok else (0, 0)


class _Ticks:
    """Counts the main loop's ticks while a preview job runs, and the longest gap between
    two: a dialog that froze would show one long gap."""

    PERIOD_MS = 20

    def __init__(self) -> None:
        self.count, self.longest = 0, 0.0
        self.last: float | None = None
        self.source = GLib.timeout_add(self.PERIOD_MS, self._tick)
        self.active = False

    def start(self) -> None:
        self.count, self.longest = 0, 0.0
        self.last = time.monotonic()
        self.active = True

    def pause(self) -> None:
        if self.active and self.last is not None:
            self.longest = max(self.longest, time.monotonic() - self.last)
        self.active = False

    def _tick(self) -> bool:
        now = time.monotonic()
        if self.active and self.last is not None:
            self.count += 1
            self.longest = max(self.longest, now - self.last)
            self.last = now
        return self.source is not None

    def stop(self) -> None:
        if self.source is not None:
            GLib.source_remove(self.source)
            self.source = None


def factory_for(image, drawables, options, plugin_dir):
    """``preview_factory`` of the filter's dialog: a live preview of the first layer, or
    None where there is nothing to preview or no engine (OK then says why).  ``options``
    reads ``(params, host options)`` from a config as the filter does."""
    from . import engine, regions

    if not drawables or drawables[0].is_group():
        return None
    try:
        box = regions.box_of(drawables[0], whole=False)
        runner = engine.choose(plugin_dir)
    except (regions.CallingError, engine.NoEngine):
        return None

    def factory(config):
        preview = LivePreview(
            image,
            drawables[0],
            lambda: options(config),
            runner,
            box,
            lambda host: regions.density_channel(image, host),
        )
        params = options(config)[0]
        preview.zoom_to_cells(params)
        return preview

    return factory
