"""Render post-processing: "Stained glass the render" in the render properties.

Blender's compositor cannot run Python, and Python never sees the Render Result's pixels.
What it can do is react to ``render_write``, which Blender calls right after it has written a
frame to disk: the handler reads that file, makes the mosaic and writes it back to the same
path in the same format.  So the processed frames are where Blender writes its output, for
animations (one file per frame) and for stills rendered with ``write_still``.

The frames of one render job form one sequence, processed by the engine's frame-by-frame
animation API when it is there (sites keep their IDs from frame to frame, section 6), else
frame by frame on their own.  Handlers run in the render thread in the UI; they only touch
the image they load and remove.
"""

import os
import time

import bpy
from bpy.app.handlers import persistent

from . import pixels, properties
from .vitrail import ParamError
from .vitrail import stained_glass as engine_stained_glass

__all__ = ["FrameSequence", "register", "unregister"]


def _log(message: str) -> None:
    print(f"vitrail: {message}", flush=True)


def _still_path(render) -> str:
    """Where ``render(write_still=True)`` writes: the output path without a frame number."""
    path = bpy.path.abspath(render.filepath)
    if render.use_file_extension and not path.lower().endswith(render.file_extension.lower()):
        path += render.file_extension
    return path


def written_path(scene, since: float) -> str | None:
    """The frame file Blender has just written for ``scene`` (None when none is found).

    An animation writes ``frame_path(frame)``; a still with ``write_still`` the output path
    as it is.  Both may exist from earlier renders, so the newest one written since the
    job started wins.
    """
    render = scene.render
    candidates = {render.frame_path(frame=scene.frame_current), _still_path(render)}
    fresh = []
    for path in candidates:
        try:
            modified = os.path.getmtime(path)
        except OSError:
            continue
        if modified >= since - 1.0:  # file times may be coarser than time.time()
            fresh.append((modified, path))
    return max(fresh)[1] if fresh else None


def _load(path: str):
    image = bpy.data.images.load(path, check_existing=False)
    image.name = "vitrail frame"
    return image


def _multilayer(image) -> bool:
    return image.type == "MULTILAYER"


class FrameSequence:
    """The frames one render job writes, and their mosaics written over them."""

    def __init__(self, params, frame_start: int, frame_end: int, frame_step: int) -> None:
        self.params = params
        self.frames = range(frame_start, frame_end + 1, max(frame_step, 1))
        self.paths: dict[int, str] = {}

    def push(self, frame: int, path: str) -> None:
        """Process the frame Blender wrote to ``path``."""
        image = _load(path)
        try:
            if _multilayer(image):
                _log(f"{path}: multilayer EXR frames are left as they are")
                return
            array, encoding = pixels.read(image)
            self.paths[frame] = path
            result = engine_stained_glass(array, self.params)
            pixels.write(image, result, encoding)
            image.save()
        finally:
            bpy.data.images.remove(image)

    def finish(self) -> None:
        """The job is over: nothing is pending when frames are processed one by one."""


_JOB: dict = {}


@persistent
def _on_init(scene, *_) -> None:
    _JOB.clear()
    settings = scene.vitrail
    if not settings.use_render:
        return
    if scene.render.is_movie_format:
        _log("stained glass of renders needs image-file output, not a movie format; skipped")
        return
    try:
        params = properties.params_from(settings)
    except ParamError as error:
        _log(f"stained glass of the render skipped: {error}")
        return
    _JOB["since"] = time.time()
    _JOB["sequence"] = FrameSequence(params, scene.frame_start, scene.frame_end, scene.frame_step)


@persistent
def _on_write(scene, *_) -> None:
    sequence = _JOB.get("sequence")
    if sequence is None:
        return
    path = written_path(scene, _JOB["since"])
    if path is None:
        _log(f"frame {scene.frame_current}: the written file was not found; left as it is")
        return
    try:
        sequence.push(scene.frame_current, path)
    except Exception as error:  # a handler must not stop the render; say what went wrong
        _log(f"frame {scene.frame_current} ({path}): {error}")


@persistent
def _on_end(scene, *_) -> None:
    sequence = _JOB.pop("sequence", None)
    if sequence is not None:
        try:
            sequence.finish()
        except Exception as error:
            _log(f"finishing the stained-glass frames: {error}")
    _JOB.clear()


_HANDLERS = (
    ("render_init", _on_init),
    ("render_write", _on_write),
    ("render_complete", _on_end),
    ("render_cancel", _on_end),
)


def register() -> None:
    for name, handler in _HANDLERS:
        getattr(bpy.app.handlers, name).append(handler)


def unregister() -> None:
    for name, handler in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if handler in handlers:
            handlers.remove(handler)
    _JOB.clear()
