"""vitrail: Voronoi stained-glass mosaics (Dobashi et al., "A Method for Creating Mosaic
Images Using Voronoi Diagrams").

The public API is small::

    import vitrail
    params = vitrail.Params(cell_size=16)
    pattern = vitrail.optimize(image, params)          # sections 3-4
    out = vitrail.render(pattern, image=image)         # section 5 (same dtype/layout)
    out = vitrail.stained_glass(image, params)         # both at once

This package never imports a host API (GIMP's ``gi`` or Blender's ``bpy``); hosts call it
and it calls back only through the ``progress`` callback it is given.
"""

from ._animate import Animator, FrameSites, KeyFrames, animate, interpolate
from ._diagram import Diagram, voronoi_diagram
from ._mosaic import flat_image, optimize, refine, render, stained_glass
from ._pattern import Pattern, SiteError
from ._pixels import ImageError
from ._progress import Cancelled
from ._schema import SCHEMA, Choice, Param, ParamError, Params
from ._svg import cutting_pattern_svg, mosaic_svg, save_cutting_pattern_svg, save_mosaic_svg

__version__ = "0.1.0"

__all__ = [
    "SCHEMA",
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
    "stained_glass",
    "voronoi_diagram",
]
