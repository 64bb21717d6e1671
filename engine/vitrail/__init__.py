"""vitrail: Voronoi stained-glass mosaics (Dobashi et al., "A Method for Creating Mosaic
Images Using Voronoi Diagrams").

The public API is small:

>>> import numpy as np, vitrail
>>> image = np.zeros((32, 32, 3), np.uint8); image[:, 16:] = 255  # any (H, W[, C]) image
>>> params = vitrail.Params(cell_size=8)
>>> pattern = vitrail.optimize(image, params)          # sections 3-4
>>> out = vitrail.render(pattern, params, like=image)  # section 5 (same dtype/layout)
>>> out.shape, out.dtype
((32, 32, 3), dtype('uint8'))
>>> out = vitrail.stained_glass(image, params)         # both at once

This package never imports a host API (GIMP's ``gi`` or Blender's ``bpy``); hosts call it
and it calls back only through the ``progress`` callback it is given.  What a host may rely
on (names, pixels, progress stages, output modes, errors) is written down in one place,
:mod:`vitrail.contract`; the parameter schema is :mod:`vitrail.schema`.

Importing the package is cheap and needs only the standard library: each public name is
loaded from its module on first use (PEP 562).  So a host can read the parameter schema
(``vitrail.SCHEMA``, :mod:`vitrail.schema`) or talk to an engine process
(:mod:`vitrail.process`) from a Python that has no numpy at all.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ._version import __version__ as __version__  # the one source (pyproject reads it)

# Public name -> the private module that defines it.
_EXPORTS = {
    "Animator": "_animate",
    "FrameSites": "_animate",
    "KeyFrames": "_animate",
    "animate": "_animate",
    "interpolate": "_animate",
    "Diagram": "_diagram",
    "voronoi_diagram": "_diagram",
    "flat_image": "_mosaic",
    "optimize": "_mosaic",
    "refine": "_mosaic",
    "render": "_mosaic",
    "stained_glass": "_mosaic",
    "Pattern": "_pattern",
    "SiteError": "_pattern",
    "ImageError": "_pixels",
    "Cancelled": "_progress",
    "OUTPUT_MODES": "contract",
    "STAGES": "contract",
    "ProgressCallback": "contract",
    "SCHEMA": "schema",
    "Choice": "schema",
    "Param": "schema",
    "ParamError": "schema",
    "Params": "schema",
    "PRESETS": "schema",
    "Preset": "schema",
    "scaled_params": "schema",
    "cutting_pattern_svg": "_svg",
    "mosaic_svg": "_svg",
    "save_cutting_pattern_svg": "_svg",
    "save_mosaic_svg": "_svg",
}

__all__ = [
    "OUTPUT_MODES",
    "PRESETS",
    "SCHEMA",
    "STAGES",
    "Animator",
    "Cancelled",
    "Choice",
    "Diagram",
    "FrameSites",
    "ImageError",
    "KeyFrames",
    "Param",
    "ParamError",
    "Params",
    "Pattern",
    "Preset",
    "ProgressCallback",
    "SiteError",
    "animate",
    "cutting_pattern_svg",
    "flat_image",
    "interpolate",
    "mosaic_svg",
    "optimize",
    "refine",
    "render",
    "save_cutting_pattern_svg",
    "save_mosaic_svg",
    "scaled_params",
    "stained_glass",
    "voronoi_diagram",
]

if TYPE_CHECKING:  # type checkers and IDEs see the names as if imported eagerly
    from ._animate import Animator, FrameSites, KeyFrames, animate, interpolate
    from ._diagram import Diagram, voronoi_diagram
    from ._mosaic import flat_image, optimize, refine, render, stained_glass
    from ._pattern import Pattern, SiteError
    from ._pixels import ImageError
    from ._progress import Cancelled
    from ._svg import cutting_pattern_svg, mosaic_svg, save_cutting_pattern_svg, save_mosaic_svg
    from .contract import OUTPUT_MODES, STAGES, ProgressCallback
    from .schema import (
        PRESETS,
        SCHEMA,
        Choice,
        Param,
        ParamError,
        Params,
        Preset,
        scaled_params,
    )


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'vitrail' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
