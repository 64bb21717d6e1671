"""Blender properties generated from the engine's parameter schema.

Every parameter is declared once, in ``vitrail.SCHEMA``; this module turns each declaration
into a ``bpy.props`` property (label, help, default, slider range, unit, choices with their
stable nicks) for both the operator and the scene settings the panels show.

Only the slider range (``soft_minimum``/``soft_maximum``) becomes a Blender limit.  The hard
range is left to the engine's validation on purpose: Blender clamps out-of-range values
silently, so a script asking for ``cell_size=1`` would get a different mosaic without a word,
while the engine's :class:`vitrail.ParamError` names the parameter, the value and the range,
and the operator reports it.
"""

import bpy
import numpy as np
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from .vitrail import SCHEMA, Params
from .vitrail.schema import GROUP_TITLES, color_to_rgb

__all__ = ["VitrailSettings", "copy_parameters", "params_from", "schema_properties"]

# Blender subtypes for the schema's units; units without one are shown in the help text only.
_FLOAT_SUBTYPES = {"px": "PIXEL"}


def float_step(param) -> int:
    """The schema's step as Blender's ``FloatProperty(step=)`` takes it: in hundredths,
    a whole number from 1 to 100 (so a step below 0.01 shows as 0.01)."""
    return min(max(round(param.step * 100), 1), 100)


def _slider_range(param) -> dict:
    bounds = {}
    low = param.soft_minimum if param.soft_minimum is not None else param.minimum
    high = param.soft_maximum if param.soft_maximum is not None else param.maximum
    if low is not None:
        bounds["soft_min"] = low
    if high is not None:
        bounds["soft_max"] = high
    return bounds


def _property(param, options: set[str]):
    """The ``bpy.props`` property of one schema parameter."""
    description = param.help + (f" ({param.unit})" if param.unit else "")
    common = {"name": param.label, "description": description, "options": options}
    if param.kind == "bool":
        return BoolProperty(default=bool(param.default), **common)
    if param.kind == "int":
        bounds = {k: int(v) for k, v in _slider_range(param).items()}
        return IntProperty(default=int(param.default), step=int(param.step), **bounds, **common)
    if param.kind == "float":
        return FloatProperty(
            default=float(param.default),
            precision=param.digits,
            step=float_step(param),
            subtype=_FLOAT_SUBTYPES.get(param.unit, "NONE"),
            **_slider_range(param),
            **common,
        )
    if param.kind == "choice":
        items = [(c.nick, c.label, c.help) for c in param.choices]
        return EnumProperty(items=items, default=param.default, **common)
    if param.kind == "color":
        # The schema's colours are display (sRGB-encoded) values, hence COLOR_GAMMA.
        return FloatVectorProperty(
            default=color_to_rgb(param.default),
            size=3,
            min=0.0,
            max=1.0,
            subtype="COLOR_GAMMA",
            **common,
        )
    raise AssertionError(f"vitrail parameter {param.name} has unknown kind {param.kind!r}")


def schema_properties(options: set[str] | None = None) -> dict:
    """Annotations ``{name: property}`` for every parameter of ``vitrail.SCHEMA``."""
    return {p.name: _property(p, set(options or ())) for p in SCHEMA}


def _value(owner, param):
    value = getattr(owner, param.name)
    if param.kind == "color":
        return tuple(value)
    if param.kind == "float":
        # Blender keeps float properties as float32: 0.05 comes back as 0.0500000007.  The
        # shortest decimal that gives the same float32 is what the user typed, and what the
        # command line and GIMP pass, so the same settings give the same mosaic everywhere.
        return float(str(np.float32(value)))
    return value


def params_from(owner) -> Params:
    """The engine's :class:`vitrail.Params` from the properties of ``owner`` (an operator or
    :class:`VitrailSettings`); raises :class:`vitrail.ParamError` with a readable message."""
    return Params(**{p.name: _value(owner, p) for p in SCHEMA})


def copy_parameters(source, target, *, only_unset: bool = False) -> None:
    """Copy every schema parameter from ``source`` to ``target`` (operators or settings).

    With ``only_unset``, parameters already set on ``target`` (an operator called with them)
    are kept.
    """
    for param in SCHEMA:
        if only_unset and target.properties.is_property_set(param.name):
            continue
        setattr(target, param.name, _value(source, param))


def parameters_by_group() -> dict[str, list[str]]:
    """Schema parameter names by group, in the panels' order."""
    groups: dict[str, list[str]] = {}
    for param in SCHEMA:
        groups.setdefault(param.group, []).append(param.name)
    order = list(GROUP_TITLES)  # the schema's order, as in every host
    return dict(sorted(groups.items(), key=lambda kv: order.index(kv[0]) if kv[0] in order else 99))


_DENSITY_HELP = (
    "Image, the size of the source, that is bright where cells should be smaller "
    "(section 4.1; see Density strength). None: the same cell size everywhere"
)


class VitrailSettings(bpy.types.PropertyGroup):
    """The scene's stained-glass settings: what the sidebar and the render panel show."""

    __annotations__ = {
        **schema_properties(),
        "replace_source": BoolProperty(
            name="Replace the source",
            description="Write the mosaic into the source image instead of a new image",
            default=False,
        ),
        "density_image": PointerProperty(
            type=bpy.types.Image,
            name="Density map",
            description=_DENSITY_HELP,
        ),
        "use_render": BoolProperty(
            name="Stained glass the render",
            description=(
                "Turn every frame Blender writes to disk (animations, and stills rendered "
                "with write_still) into a mosaic, in place"
            ),
            default=False,
        ),
    }


# Properties of the operator that are not engine parameters.
OPERATOR_PROPERTIES = {
    "image_name": StringProperty(
        name="Image",
        description="Name of the image to turn into a mosaic; empty uses the Image Editor's image",
        default="",
        options={"SKIP_SAVE"},
    ),
    "replace_source": BoolProperty(
        name="Replace the source",
        description="Write the mosaic into the source image instead of a new image",
        default=False,
        options={"SKIP_SAVE"},
    ),
    "density_image": StringProperty(
        name="Density map",
        description="Name of the density map image: " + _DENSITY_HELP,
        default="",
        options={"SKIP_SAVE"},
    ),
}
