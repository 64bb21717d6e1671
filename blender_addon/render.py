"""Render post-processing: "Stained glass the render" in the render properties.

Blender's compositor cannot run Python, and Python never sees the Render Result's pixels.
What it can do is react to ``render_write``, which Blender calls right after it has written a
frame to disk: the handler reads that file, makes the mosaic and writes it back to the same
path in the same format.  So the processed frames are where Blender writes its output, for
animations (one file per frame) and for stills rendered with ``write_still``.

The frames of an animation render go through the engine's key-frame animation
(:class:`vitrail.Animator`, section 6): key frames are optimised from the same initial
sites and the frames between interpolate them, so sites keep their IDs from frame to frame
and the glass does not flicker.  A still is one mosaic.  In the UI, handlers run in the
render thread; they only touch the images they load and remove.
"""

import os
import time

import bpy
from bpy.app.handlers import persistent

from . import pixels, properties
from .vitrail import Animator, KeyFrames, ParamError
from .vitrail import stained_glass as engine_stained_glass

__all__ = [
    "FrameFiles",
    "FrameSequence",
    "process_still",
    "register",
    "unregister",
    "written_path",
]


def _log(message: str) -> None:
    print(f"vitrail: {message}", flush=True)


def _still_path(render) -> str:
    """Where ``render(write_still=True)`` writes: the output path without a frame number."""
    path = bpy.path.abspath(render.filepath)
    if render.use_file_extension and not path.lower().endswith(render.file_extension.lower()):
        path += render.file_extension
    return path


def written_path(scene, since: float) -> tuple[str | None, bool]:
    """The frame file Blender has just written for ``scene`` and whether it is a still.

    An animation writes ``frame_path(frame)``; a still with ``write_still`` the output path
    as it is.  Nothing tells a handler which kind of render runs, and both files may exist
    from earlier renders, so the newest one written since the job started wins.
    ``(None, False)`` when neither was written.
    """
    render = scene.render
    candidates = [(render.frame_path(frame=scene.frame_current), False)]
    candidates.append((_still_path(render), True))
    fresh = []
    for path, is_still in candidates:
        try:
            modified = os.path.getmtime(path)
        except OSError:
            continue
        if modified >= since - 1.0:  # file times may be coarser than time.time()
            fresh.append((modified, not is_still, path, is_still))
    if not fresh:
        return None, False
    _, _, path, is_still = max(fresh)
    return path, is_still


class FrameFiles:
    """Reads and writes the job's frame files through one image datablock.

    Removing an image inside ``render_write`` makes Blender 5.3 crash on the next frame,
    and one datablock per frame would fill ``bpy.data`` in a long animation; so one image
    is pointed at each file in turn and removed when the job ends (:meth:`close`).
    """

    def __init__(self) -> None:
        self.image = None

    def _open(self, path: str):
        if self.image is None:
            self.image = bpy.data.images.load(path, check_existing=False)
            self.image.name = "vitrail frame"
        else:
            self.image.filepath = path
            self.image.reload()
        if self.image.type == "MULTILAYER":
            raise ValueError("multilayer EXR frames are left as they are")
        return self.image

    def read(self, path: str, *, keep_alpha: bool):
        """The engine's input for the frame file at ``path``, and its encoding."""
        return pixels.read(self._open(path), keep_alpha=keep_alpha)

    def write(self, path: str, result, encoding: pixels.Encoding) -> None:
        """Write the mosaic over the frame file at ``path``, in the file's own format."""
        image = self._open(path)
        pixels.write(image, result, encoding)
        image.save()
        image.buffers_free()

    def close(self) -> None:
        if self.image is not None:
            bpy.data.images.remove(self.image)
            self.image = None


def process_still(files: FrameFiles, path: str, params) -> None:
    """A still (``write_still``): one frame, one mosaic."""
    array, encoding = files.read(path, keep_alpha=False)
    files.write(path, engine_stained_glass(array, params), encoding)


class FrameSequence:
    """The frames of one animation render and their mosaics, written over them.

    The engine's :class:`vitrail.Animator` gets the frames in order and gives back the
    mosaics as they are ready: a frame between two key frames waits for the next key frame
    (``key_every``), so it is rewritten a few frames later, and :meth:`finish` writes the
    rest.  Frames are numbered by their place in the scene's range (frame_start,
    +frame_step, ...), so a frame step other than 1 still gives consecutive frames to the
    engine, and a job that starts on a key frame inside the range (a render farm's chunk)
    gives exactly the frames of a whole render there.  A job that starts elsewhere
    (``blender -b -f 5``) starts its own key frames at its first frame.
    """

    def __init__(
        self, params, frame_start: int, frame_end: int, frame_step: int, frame: int
    ) -> None:
        self.files = FrameFiles()
        self.step = max(frame_step, 1)
        on_range = frame >= frame_start and (frame - frame_start) % self.step == 0
        self.first = frame_start if on_range else frame
        index = (frame - self.first) // self.step
        last = max((frame_end - self.first) // self.step, index)
        if KeyFrames(params.key_every, 0, last).is_key(index):
            self.animator = Animator(params, first=0, last=last, start=index)
        else:
            _log(
                f"frame {frame} is not a key frame of frames {frame_start}-{frame_end}: "
                "key frames start from it, so these frames differ from a whole render's"
            )
            self.animator = Animator(params, first=index, last=last)
        self.pending: dict[int, tuple[str, pixels.Encoding]] = {}

    def push(self, frame: int, path: str, *, keep_alpha: bool) -> None:
        """Give the engine the frame Blender wrote to ``path``; write what is ready."""
        offset = frame - self.first
        if offset % self.step:
            raise ValueError(f"frame {frame} is not on the frame step from {self.first}")
        index = offset // self.step
        array, encoding = self.files.read(path, keep_alpha=keep_alpha)
        self.pending[index] = (path, encoding)
        self._write(self.animator.push(index, array))

    def finish(self) -> None:
        """The job is over (or was cancelled): write every mosaic still pending."""
        try:
            self._write(self.animator.finish())
        finally:
            self.animator.close()
            self.files.close()

    def _write(self, ready) -> None:
        for index, result in ready:
            path, encoding = self.pending.pop(index)
            self.files.write(path, result, encoding)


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
        _JOB["params"] = properties.params_from(settings)
    except ParamError as error:
        _log(f"stained glass of the render skipped: {error}")
        return
    _JOB["since"] = time.time()


@persistent
def _on_write(scene, *_) -> None:
    params = _JOB.get("params")
    if params is None:
        return
    frame = scene.frame_current
    path, is_still = written_path(scene, _JOB["since"])
    if path is None:
        _log(f"frame {frame}: the written file was not found; left as it is")
        return
    try:
        if is_still:
            process_still(_JOB.setdefault("files", FrameFiles()), path, params)
            return
        sequence = _JOB.get("sequence")
        if sequence is None:
            sequence = _JOB["sequence"] = FrameSequence(
                params, scene.frame_start, scene.frame_end, scene.frame_step, frame
            )
        keep_alpha = scene.render.image_settings.color_mode == "RGBA"
        sequence.push(frame, path, keep_alpha=keep_alpha)
    except Exception as error:  # a handler must not stop the render; say what went wrong
        _log(f"frame {frame} ({path}): {error}")


@persistent
def _on_end(scene, *_) -> None:
    sequence = _JOB.pop("sequence", None)
    files = _JOB.pop("files", None)
    _JOB.clear()
    if files is not None:
        files.close()
    if sequence is not None:
        try:
            sequence.finish()
        except Exception as error:
            _log(f"finishing the stained-glass frames: {error}")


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
