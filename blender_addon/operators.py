"""The Image Editor operator: Image > Stained Glass.

``execute()`` runs synchronously and depends only on the operator's properties, so it serves
scripts, ``blender -b``, the redo panel and "Repeat Last" alike.  ``invoke()`` (a click in the
UI) runs the engine in a worker thread and polls it from a modal timer, so Blender stays
responsive; Esc cancels.  Headless, modal operators never tick, so ``invoke()`` falls back to
``execute()`` there.  Only the main thread touches ``bpy`` data: the worker gets a numpy array.
"""

import threading
import time

import bpy

from . import api, properties
from .vitrail import Cancelled, ParamError

__all__ = ["IMAGE_OT_vitrail_stained_glass"]

# Errors a user can act on; their message goes to the report as it is.
_USER_ERRORS = (ParamError, ValueError, LookupError)


def _context_image(context):
    space = getattr(context, "space_data", None)
    return getattr(space, "image", None) if space is not None else None


class _Worker(threading.Thread):
    """Runs the engine on one job; the modal operator reads its progress and result."""

    def __init__(self, job: api.Job) -> None:
        super().__init__(name="vitrail stained glass", daemon=True)
        self.job = job
        self.stage = "starting"
        self.fraction = 0.0
        self.result = None
        self.error: BaseException | None = None
        self.cancel = threading.Event()

    def _progress(self, stage: str, fraction: float) -> bool:
        self.stage, self.fraction = stage, fraction
        return not self.cancel.is_set()

    def run(self) -> None:
        try:
            self.result = api.run(self.job, self._progress)
        except BaseException as error:  # handed to the main thread, which reports it
            self.error = error


class IMAGE_OT_vitrail_stained_glass(bpy.types.Operator):
    """Turn the image into a Voronoi stained-glass mosaic (Dobashi et al.)"""

    bl_idname = "image.vitrail_stained_glass"
    bl_label = "Stained Glass"
    bl_options = {"REGISTER", "UNDO"}

    # Every engine parameter, generated from vitrail.SCHEMA.  SKIP_SAVE: a click starts from
    # the scene's settings (the sidebar), a script from the engine's defaults, never from
    # whatever the last run happened to use.
    __annotations__ = {
        **properties.OPERATOR_PROPERTIES,
        **properties.schema_properties(options={"SKIP_SAVE"}),
    }

    @classmethod
    def poll(cls, context):
        space = getattr(context, "space_data", None)
        if space is not None and space.type == "IMAGE_EDITOR" and space.image is None:
            cls.poll_message_set("Open or create an image first")
            return False
        return True

    def _image(self, context):
        if self.image_name:
            image = bpy.data.images.get(self.image_name)
            if image is None:
                raise LookupError(f"there is no image named {self.image_name!r}")
            return image
        image = _context_image(context)
        if image is None:
            raise LookupError(
                "no image to process: open one in the Image Editor or pass image_name"
            )
        return image

    def _density(self):
        if not self.density_image:
            return None
        image = bpy.data.images.get(self.density_image)
        if image is None:
            raise LookupError(f"there is no density map image named {self.density_image!r}")
        return image

    def _prepare(self, context) -> api.Job:
        return api.prepare(
            self._image(context),
            properties.params_from(self),
            replace_source=self.replace_source,
            density=self._density(),
        )

    def _show(self, context, image) -> None:
        space = getattr(context, "space_data", None)
        if space is not None and space.type == "IMAGE_EDITOR":
            space.image = image

    def _finish(self, context, job: api.Job, result, seconds: float) -> set[str]:
        image = api.store(job, result)
        self._show(context, image)
        self.report({"INFO"}, f"Stained glass of {job.source_name!r} in {seconds:.1f} s")
        return {"FINISHED"}

    def execute(self, context):
        wm = context.window_manager
        started = time.perf_counter()
        try:
            job = self._prepare(context)
        except _USER_ERRORS as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        wm.progress_begin(0.0, 1.0)
        try:
            result = api.run(job, lambda stage, fraction: wm.progress_update(fraction))
            return self._finish(context, job, result, time.perf_counter() - started)
        except Cancelled:
            self.report({"WARNING"}, "Stained glass cancelled; the image is unchanged")
            return {"CANCELLED"}
        except _USER_ERRORS as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        finally:
            wm.progress_end()

    def invoke(self, context, event):
        settings = context.scene.vitrail
        properties.copy_parameters(settings, self, only_unset=True)
        if not self.properties.is_property_set("replace_source"):
            self.replace_source = settings.replace_source
        if not self.properties.is_property_set("density_image") and settings.density_image:
            self.density_image = settings.density_image.name
        if bpy.app.background:
            return self.execute(context)
        try:
            job = self._prepare(context)
        except _USER_ERRORS as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        self._started = time.perf_counter()
        self._worker = _Worker(job)
        self._worker.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.progress_begin(0.0, 1.0)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _status(self, context, text) -> None:
        workspace = getattr(context, "workspace", None)
        if workspace is not None:
            workspace.status_text_set(text)

    def _end_modal(self, context) -> None:
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        self._status(context, None)

    def modal(self, context, event):
        worker = self._worker
        if event.type == "ESC" and event.value == "PRESS":
            worker.cancel.set()
            self._status(context, "Stained glass: cancelling...")
            return {"RUNNING_MODAL"}  # Esc is ours while the run lasts
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if worker.is_alive():
            context.window_manager.progress_update(worker.fraction)
            self._status(
                context,
                f"Stained glass: {worker.stage} {worker.fraction:.0%} (Esc cancels)",
            )
            return {"RUNNING_MODAL"}
        self._end_modal(context)
        if isinstance(worker.error, Cancelled):
            self.report({"WARNING"}, "Stained glass cancelled; the image is unchanged")
            return {"CANCELLED"}
        if worker.error is not None:
            self.report({"ERROR"}, str(worker.error) or type(worker.error).__name__)
            return {"CANCELLED"}
        try:
            return self._finish(
                context, worker.job, worker.result, time.perf_counter() - self._started
            )
        except _USER_ERRORS as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}

    def cancel(self, context):
        # Blender closes the window or the file under a running modal operator.
        self._worker.cancel.set()
        self._end_modal(context)


def menu_entry(self, context):
    """Image Editor > Image > Stained Glass."""
    self.layout.separator()
    self.layout.operator(IMAGE_OT_vitrail_stained_glass.bl_idname)
