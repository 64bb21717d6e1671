"""Stained glass of Blender images from Python.

:func:`stained_glass` is the function for scripts.  The operator runs the same three steps
one at a time (:func:`prepare` and :func:`store` in Blender's main thread, the engine in
between, possibly in another thread), because the engine must not touch ``bpy``.
"""

import hashlib
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass

import bpy
import numpy as np

from . import pixels
from .vitrail import Params, ProgressCallback
from .vitrail import stained_glass as engine_stained_glass

__all__ = ["Job", "output_name", "prepare", "run", "stained_glass", "store", "to_params"]

# Blender 4.2 cuts ID names at 63 bytes; keep the output's name findable again.
_NAME_LIMIT = 63


def output_name(source_name: str) -> str:
    """Name of the image that receives the mosaic of image ``source_name``."""
    suffix = " stained glass"
    room = _NAME_LIMIT - len(suffix.encode())
    head = source_name.encode()[:room].decode(errors="ignore")
    return head + suffix


def to_params(params: Params | Mapping | None = None, overrides: Mapping | None = None) -> Params:
    """A :class:`vitrail.Params` from a Params, a dict of name: value or None (defaults),
    with single ``overrides``; raises :class:`vitrail.ParamError`."""
    if params is None:
        value = Params()
    elif isinstance(params, Params):
        value = params
    elif isinstance(params, Mapping):
        value = Params.from_dict(params)
    else:
        raise TypeError(f"params must be a vitrail.Params or a dict, not {type(params).__name__}")
    return value.replace(**overrides) if overrides else value


@dataclass(frozen=True)
class Job:
    """One image's run: the engine's input and where its result goes."""

    source_name: str
    source_uid: int
    array: np.ndarray
    encoding: pixels.Encoding
    params: Params
    replace_source: bool
    density: np.ndarray | None = None


# With "Replace the source", the redo panel (and running again with other parameters) must
# start from the original pixels, not from the mosaic: Blender's undo does not restore image
# pixels.  So the original is kept, keyed by the image, with a digest of the pixels written;
# as long as the image still holds exactly those, it is the mosaic of the kept original.
_ORIGINALS: "OrderedDict[int, tuple[bytes, np.ndarray, pixels.Encoding]]" = OrderedDict()
_ORIGINALS_KEPT = 4


def _digest(buffer: np.ndarray) -> bytes:
    return hashlib.blake2b(buffer.tobytes(), digest_size=16).digest()


def forget_originals() -> None:
    """Drop the kept originals (called when the add-on is disabled)."""
    _ORIGINALS.clear()


def prepare(image, params: Params, *, replace_source: bool = False, density=None) -> Job:
    """Read ``image``'s pixels (and the ``density`` image's) for the engine (main thread
    only)."""
    buffer = pixels.flat(image)
    uid = image.session_uid
    kept = _ORIGINALS.get(uid) if replace_source else None
    if kept is not None and kept[0] == _digest(buffer):
        array, encoding = kept[1], kept[2]
    else:
        array, encoding = pixels.read(image, buffer)
    # The engine takes the density map's mean colour as it is shown (sRGB).
    density_array = None if density is None else pixels.read(density)[0]
    return Job(image.name, uid, array, encoding, params, replace_source, density_array)


def run(job: Job, progress: ProgressCallback | None = None) -> np.ndarray:
    """The engine's mosaic of the job's pixels; touches no ``bpy`` data (any thread)."""
    return engine_stained_glass(job.array, job.params, density=job.density, progress=progress)


def _source(job: Job):
    image = bpy.data.images.get(job.source_name)
    if image is None or image.session_uid != job.source_uid:
        raise LookupError(f"image {job.source_name!r} was removed or renamed during the run")
    return image


def _output_image(source, result: np.ndarray, encoding: pixels.Encoding):
    name = output_name(source.name)
    height, width = result.shape[:2]
    image = bpy.data.images.get(name)
    # Reuse the output of an earlier run (redo, running again) when it is one of ours.
    if image is not None and (image.source != "GENERATED" or image.is_float != encoding.is_float):
        image = None  # someone else's image of that name: Blender picks a free name below
    if image is None:
        image = bpy.data.images.new(name, width, height, alpha=True, float_buffer=encoding.is_float)
        # Colour space before any pixels are written (setting it can reload the buffer).
        if encoding.is_data:
            image.colorspace_settings.name = "Non-Color"
    return image


def store(job: Job, result: np.ndarray):
    """Write ``result`` to the job's target image and return it (main thread only)."""
    source = _source(job)
    target = source if job.replace_source else _output_image(source, result, job.encoding)
    pixels.write(target, result, job.encoding)
    if job.replace_source:
        _ORIGINALS[job.source_uid] = (_digest(pixels.flat(target)), job.array, job.encoding)
        _ORIGINALS.move_to_end(job.source_uid)
        while len(_ORIGINALS) > _ORIGINALS_KEPT:
            _ORIGINALS.popitem(last=False)
    return target


def stained_glass(
    image,
    params: Params | Mapping | None = None,
    *,
    replace_source: bool = False,
    density=None,
    progress: ProgressCallback | None = None,
    **overrides,
):
    """Turn a Blender image into a Voronoi stained-glass mosaic.

    Parameters
    ----------
    image : bpy.types.Image
        The source image: byte (sRGB) or float (scene-linear) pixels, any alpha.
    params : vitrail.Params or dict, optional
        Engine parameters (see ``vitrail.SCHEMA``); defaults for those left out.
    replace_source : bool
        Write the mosaic into ``image`` instead of a new image.
    density : bpy.types.Image, optional
        Density map the size of ``image``: bright where cells should be smaller (section
        4.1, with ``density_strength`` > 1).
    progress : callable, optional
        ``progress(stage, fraction)``; return False to stop (raises ``vitrail.Cancelled``).
    **overrides
        Single parameters, e.g. ``cell_size=30``.

    Returns
    -------
    bpy.types.Image
        ``image`` itself with ``replace_source``, else the image named
        ``"<source name> stained glass"`` (made, or reused from an earlier run).

    Raises
    ------
    vitrail.ParamError
        A parameter is unknown or out of range; the message names it and its range.
    vitrail.Cancelled
        ``progress`` returned False.
    ValueError
        The image has no pixels (its file is missing).

    Examples
    --------
    >>> import bpy
    >>> from bl_ext.user_default.vitrail import stained_glass
    >>> photo = bpy.data.images.load("//photo.png")
    >>> mosaic = stained_glass(photo, cell_size=30, lead_width=3)
    >>> mosaic.name
    'photo.png stained glass'
    """
    params = to_params(params, overrides)
    job = prepare(image, params, replace_source=replace_source, density=density)
    return store(job, run(job, progress))
