"""The one declaration of every vitrail parameter (standard library only).

Each parameter is declared once here (GEGL-style: name, label, help, default, hard range,
slider range, unit, choices with stable nicks).  The frozen :class:`Params` value, its
validation, the command-line options and the GIMP and Blender adapters are all generated
from :data:`SCHEMA`, so nothing can drift between hosts.  What a host shows is derived here
too, by one rule each: the decimals and the step of a number (:attr:`Param.digits`,
:attr:`Param.step`), the title of each group (:data:`GROUP_TITLES`) and the name of an
option in kebab case (:func:`option_name`).

This module imports only the standard library, so a host whose Python has no numpy (GIMP on
Windows) imports it as it is: ``import vitrail.schema`` or ``vitrail.SCHEMA``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

__all__ = [
    "GROUP_TITLES",
    "Choice",
    "Group",
    "Kind",
    "PRESETS",
    "Param",
    "Preset",
    "SCHEMA",
    "Params",
    "ParamError",
    "Unit",
    "color_to_rgb",
    "option_name",
    "param",
    "parse_color",
    "scaled_params",
    "schema_param",
]


class _StrEnum(str, Enum):
    """An enum whose members are their string values everywhere (``==``, ``hash``, ``str``,
    f-strings, JSON), so code and files that spell ``"float"`` or ``"px"`` keep working
    (``enum.StrEnum`` is Python 3.11+)."""

    __hash__ = str.__hash__
    __str__ = str.__str__
    __format__ = str.__format__


class Kind(_StrEnum):
    """What a parameter's values are."""

    INT = "int"
    FLOAT = "float"
    BOOL = "bool"
    CHOICE = "choice"  # one of ``choices``, by nick
    COLOR = "color"  # ``#rrggbb``, sRGB-encoded


class Unit(_StrEnum):
    """What a number is measured in; ``px`` lengths scale with the picture (previews)."""

    NONE = ""
    PIXELS = "px"
    TIMES = "x"
    FRAMES = "frames"


class Group(_StrEnum):
    """Which stage reads a parameter; hosts show one section per group."""

    PATTERN = "pattern"  # sections 3-4
    EFFECTS = "effects"  # section 5
    ANIMATION = "animation"  # section 6
    RUN = "run"  # how the work runs (seed, backend)
    OUTPUT = "output"  # no engine parameter: the hosts' own "where the result goes"


#: The title hosts give each group's section, in the order they show them.  Blender's
#: panels, GIMP's dialog frames and the command line's option groups all use these.
GROUP_TITLES: dict[str, str] = {
    Group.PATTERN: "Cells",
    Group.EFFECTS: "Glass and lead",
    Group.OUTPUT: "Result",
    Group.ANIMATION: "Animation",
    Group.RUN: "Run",
}


def option_name(name: str) -> str:
    """A parameter's name as hosts spell options, in kebab case: ``cell_size`` ->
    ``cell-size`` (GIMP's argument names, the command line's ``--cell-size``)."""
    return name.replace("_", "-")


class ParamError(ValueError):
    """A parameter value is outside what the schema allows."""


@dataclass(frozen=True)
class Choice:
    """One value of a choice parameter: ``nick`` is stable (files, scripts), ``label`` is shown."""

    nick: str
    label: str
    help: str


@dataclass(frozen=True)
class Param:
    """Declaration of one parameter.

    ``minimum``/``maximum`` are the hard range (validation); ``soft_minimum``/``soft_maximum``
    only bound sliders.  ``kind`` is a :class:`Kind` (``int``, ``float``, ``bool``,
    ``choice``, ``color``), ``unit`` a :class:`Unit`; both are given as their strings.
    ``group`` (a :class:`Group`) says which stage reads it: ``pattern`` (sections 3-4),
    ``effects`` (section 5), ``animation`` (section 6) or ``run``.  ``digits`` and ``step``
    (derived) are what every host's widgets show.  ``advanced`` marks the engine's tuning (iteration
    counts, tolerances, backend, seed): hosts show those apart, after the artistic options.
    """

    name: str
    kind: str
    label: str
    help: str
    default: Any
    minimum: float | None = None
    maximum: float | None = None
    soft_minimum: float | None = None
    soft_maximum: float | None = None
    unit: str = ""
    choices: tuple[Choice, ...] = ()
    group: str = "pattern"
    advanced: bool = False

    @property
    def nicks(self) -> tuple[str, ...]:
        return tuple(c.nick for c in self.choices)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", Kind(self.kind))
        object.__setattr__(self, "unit", Unit(self.unit))
        object.__setattr__(self, "group", Group(self.group))

    @property
    def digits(self) -> int | None:
        """Decimals a host shows for a number (None for other kinds): 0 for an int; for a
        float, from the slider range's span (2 from 10 up, 3 from 1 up, else 4: enough for
        tolerances), and at least as many as the default and the slider ends need."""
        if self.kind == Kind.INT:
            return 0
        if self.kind != Kind.FLOAT:
            return None
        span = (self.soft_maximum or 0.0) - (self.soft_minimum or 0.0)
        digits = 2 if span >= 10 else 3 if span >= 1 else 4
        for value in (self.default, self.soft_minimum, self.soft_maximum):
            if value is not None:
                text = f"{float(value):.6f}".rstrip("0")
                digits = max(digits, len(text.partition(".")[2]))
        return min(digits, 6)

    @property
    def step(self) -> float | None:
        """The increment of a host's arrows and keys (None for other kinds): 1 for an int;
        for a float, one unit of its last decimal but one (``digits`` 2 -> 0.1)."""
        if self.kind == Kind.INT:
            return 1
        if self.kind != Kind.FLOAT:
            return None
        digits = self.digits or 0
        return round(10.0 ** -(digits - 1), digits)

    @property
    def python_type(self) -> type:
        """The Python type of the parameter's values (the :class:`Params` field's type)."""
        return {Kind.INT: int, Kind.FLOAT: float, Kind.BOOL: bool}.get(self.kind, str)

    def validate(self, value: Any) -> Any:
        """Return ``value`` converted to this parameter's type, or raise :class:`ParamError`."""
        kind = self.kind
        if kind == "bool":
            if isinstance(value, bool):
                return value
            if isinstance(value, (int,)) and value in (0, 1):
                return bool(value)
            raise ParamError(f"{self.name}: {value!r} is not a boolean; use true or false")
        if kind == "choice":
            if value not in self.nicks:
                raise ParamError(f"{self.name}: {value!r} is not one of {', '.join(self.nicks)}")
            return value
        if kind == "color":
            return parse_color(value, self.name)
        if kind in ("int", "float"):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                try:
                    value = float(value) if kind == "float" else int(value)
                except (TypeError, ValueError):
                    raise ParamError(f"{self.name}: {value!r} is not a number") from None
            if kind == "int":
                if isinstance(value, float):
                    if not value.is_integer():
                        raise ParamError(f"{self.name}: {value!r} is not a whole number")
                value = int(value)
            else:
                value = float(value)
                if value != value or value in (float("inf"), float("-inf")):
                    raise ParamError(f"{self.name}: {value!r} is not a finite number")
            lo, hi = self.minimum, self.maximum
            if (lo is not None and value < lo) or (hi is not None and value > hi):
                raise ParamError(
                    f"{self.name}: {value!r} is outside the allowed range "
                    f"{_fmt(lo)} to {_fmt(hi)}{(' ' + self.unit) if self.unit else ''}"
                )
            return value
        raise AssertionError(f"unknown parameter kind {kind!r}")


def _fmt(x: float | None) -> str:
    if x is None:
        return "unbounded"
    return f"{x:g}"


_HEX = re.compile(r"^#?([0-9a-fA-F]{6})$")


def parse_color(value: Any, name: str = "color") -> str:
    """Normalise a colour to ``#rrggbb``; accepts ``#rrggbb``, ``rrggbb`` or (r, g, b) in 0..1."""
    if isinstance(value, str):
        m = _HEX.match(value.strip())
        if m:
            return "#" + m.group(1).lower()
    elif isinstance(value, (tuple, list)) and len(value) in (3, 4):
        try:
            rgb = [float(v) for v in value[:3]]
        except (TypeError, ValueError):
            rgb = None
        if rgb is not None and all(0.0 <= v <= 1.0 for v in rgb):
            return "#" + "".join(f"{round(v * 255):02x}" for v in rgb)
    raise ParamError(f"{name}: {value!r} is not a colour; write it as #rrggbb, e.g. #1a1a1a")


def color_to_rgb(value: str) -> tuple[float, float, float]:
    """``#rrggbb`` to floats in [0, 1]."""
    h = parse_color(value).lstrip("#")
    return tuple(int(h[i : i + 2], 16) / 255.0 for i in (0, 2, 4))  # type: ignore[return-value]


def param(name: str, kind: str, label: str, help: str, default: Any, **kw: Any) -> Param:
    return Param(name, kind, label, help, default, **kw)


SCHEMA: tuple[Param, ...] = (
    # --- pattern generation (sections 3 and 4) -------------------------------------------
    param(
        "cell_size",
        "float",
        "Cell size",
        "Expected distance between neighbouring sites of the initial hexagonal lattice "
        "(section 4.1). Ignored when Cells is set.",
        20.0,
        minimum=2.0,
        maximum=2000.0,
        soft_minimum=4.0,
        soft_maximum=200.0,
        unit="px",
    ),
    param(
        "cells",
        "int",
        "Cells",
        "Target number of cells; 0 derives it from Cell size.",
        0,
        minimum=0,
        maximum=2_000_000,
        soft_minimum=0,
        soft_maximum=50_000,
    ),
    param(
        "jitter",
        "float",
        "Jitter",
        "Random displacement of each initial site from its lattice point, as a fraction of "
        "the cell size (section 4.1).",
        0.25,
        minimum=0.0,
        maximum=1.0,
        soft_minimum=0.0,
        soft_maximum=1.0,
    ),
    param(
        "density_strength",
        "float",
        "Density strength",
        "How much denser the cells get where the density map is bright: at full brightness "
        "the cell spacing is divided by this factor (1 = no effect).",
        2.0,
        minimum=1.0,
        maximum=8.0,
        soft_minimum=1.0,
        soft_maximum=4.0,
    ),
    param(
        "detail",
        "float",
        "Detail",
        "Beyond the paper: smaller cells where the picture has detail, found automatically "
        "(edges, texture). At the most detailed places the cell spacing is divided by 1 + "
        "this; the number of cells stays the same. 0 is the paper's uniform lattice. "
        "Combines with the density map (their effects multiply).",
        5.0,
        minimum=0.0,
        maximum=16.0,
        soft_minimum=0.0,
        soft_maximum=8.0,
    ),
    param(
        "color_rule",
        "choice",
        "Cell colour",
        "How each cell's colour is chosen while optimising.",
        "mean",
        choices=(
            Choice("mean", "Mean colour", "Each cell takes its mean colour (least squares)."),
            Choice(
                "paper",
                "Site colour (paper)",
                "Each cell takes the colour under its site, as in the paper.",
            ),
        ),
    ),
    param(
        "global_iterations",
        "int",
        "Global iterations",
        "Most iterations of the global step that moves all sites at once (section 4.2); "
        "0 skips it.",
        40,
        minimum=0,
        maximum=1000,
        soft_minimum=0,
        soft_maximum=100,
        advanced=True,
    ),
    param(
        "global_tolerance",
        "float",
        "Global tolerance",
        "The global step stops when E_color falls by less than this fraction in an iteration.",
        0.002,
        minimum=0.0,
        maximum=1.0,
        soft_minimum=0.0,
        soft_maximum=0.05,
        advanced=True,
    ),
    param(
        "local_sweeps",
        "int",
        "Local sweeps",
        "Most sweeps of the local step that moves one site at a time with the exact change "
        "of E_color (section 4.3); 0 skips it.",
        30,
        minimum=0,
        maximum=1000,
        soft_minimum=0,
        soft_maximum=100,
        advanced=True,
    ),
    param(
        "local_tolerance",
        "float",
        "Local tolerance",
        "The local step stops when E_color falls by less than this fraction in a sweep.",
        0.002,
        minimum=0.0,
        maximum=1.0,
        soft_minimum=0.0,
        soft_maximum=0.05,
        advanced=True,
    ),
    param(
        "relocation",
        "int",
        "Relocation rounds",
        "Beyond the paper: after optimising, rounds that move cells from where they add "
        "little to where the error is largest, keeping the number of cells; each round is "
        "kept only if the error falls. 0 is off (the paper's optimisation).",
        3,
        minimum=0,
        maximum=50,
        soft_minimum=0,
        soft_maximum=10,
        advanced=True,
    ),
    param(
        "seed",
        "int",
        "Seed",
        "Seed of every random choice (jitter, glass variation); same seed, same mosaic.",
        0,
        minimum=0,
        maximum=2**31 - 1,
        soft_minimum=0,
        soft_maximum=9999,
        group="run",
        advanced=True,
    ),
    param(
        "backend",
        "choice",
        "Backend",
        "Where the discrete Voronoi image and the optimisation are computed. The detail map "
        "and the relocation rounds (beyond the paper) always run on the CPU.",
        "auto",
        choices=(
            Choice("auto", "Automatic", "The GPU where it has OpenGL 4.5, else the CPU."),
            Choice("cpu", "CPU", "numpy and scipy on the processor."),
            Choice("gl", "GPU (OpenGL)", "OpenGL 4.5 through moderngl; an error without it."),
        ),
        group="run",
        advanced=True,
    ),
    # --- effects (section 5) -------------------------------------------------------------
    param(
        "lead_width",
        "float",
        "Lead width",
        "Base width W_base of the lead lines between cells (equation 2); 0 draws no lead.",
        2.0,
        minimum=0.0,
        maximum=100.0,
        soft_minimum=0.0,
        soft_maximum=10.0,
        unit="px",
        group="effects",
    ),
    param(
        "lead_contrast",
        "float",
        "Lead contrast",
        "W_color of equation 2: extra lead width per unit of colour difference D_color "
        "between the two cells (D_color is the RGB distance in [0, 1] units, at most about 1.73).",
        3.0,
        minimum=0.0,
        maximum=100.0,
        soft_minimum=0.0,
        soft_maximum=10.0,
        unit="px",
        group="effects",
    ),
    param(
        "lead_color",
        "color",
        "Lead colour",
        "Colour of the lead lines.",
        "#1c1c1c",
        group="effects",
    ),
    param(
        "border_lead",
        "bool",
        "Lead along the border",
        "Also draw lead along the edges of the image.",
        True,
        group="effects",
    ),
    param(
        "glass_variation",
        "float",
        "Glass variation",
        "Amplitude of the random colour variation at each cell corner, Gouraud-shaded across "
        "the cell (section 5.2); 0 gives flat cells.",
        0.08,
        minimum=0.0,
        maximum=1.0,
        soft_minimum=0.0,
        soft_maximum=0.3,
        group="effects",
    ),
    param(
        "output_scale",
        "float",
        "Output scale",
        "Render the mosaic this many times larger than the input, without re-optimising.",
        1.0,
        minimum=0.05,
        maximum=16.0,
        soft_minimum=0.25,
        soft_maximum=8.0,
        unit="x",
        group="effects",
    ),
    param(
        "palette_size",
        "int",
        "Palette size",
        "Number of distinct glass colours in the cutting pattern's legend.",
        16,
        minimum=1,
        maximum=256,
        soft_minimum=2,
        soft_maximum=64,
        group="effects",
    ),
    # --- animation (section 6) -----------------------------------------------------------
    param(
        "key_every",
        "int",
        "Key frame interval",
        "Every this many frames (and the last frame) is a key frame, optimised from the same "
        "initial sites; the frames between interpolate each site's position and colour "
        "(section 6). 1 optimises every frame.",
        8,
        minimum=1,
        maximum=10_000,
        soft_minimum=1,
        soft_maximum=32,
        unit="frames",
        group="animation",
    ),
    param(
        "steadiness",
        "float",
        "Key-frame steadiness",
        "A key frame's site moves only when that lowers E_color by more than this fraction of "
        "the mean cell energy (five times as much in the global step, whose 3x3 estimate is "
        "approximate). Key frames then agree more with one another, so the animation "
        "flickers less and optimises faster, at a small cost in fidelity. 0 moves a site for "
        "any gain, as the paper does.",
        0.03,
        minimum=0.0,
        maximum=1.0,
        soft_minimum=0.0,
        soft_maximum=0.1,
        group="animation",
    ),
)

_BY_NAME = {p.name: p for p in SCHEMA}


def _validate_all(self: Any) -> None:
    for p in SCHEMA:
        object.__setattr__(self, p.name, p.validate(getattr(self, p.name)))


def _to_dict(self: Any) -> dict[str, Any]:
    return {p.name: getattr(self, p.name) for p in SCHEMA}


def _to_json(self: Any) -> str:
    return json.dumps(self.to_dict(), sort_keys=True)


def _replace(self: Any, **changes: Any) -> Any:
    _check_names(changes)
    return dataclasses.replace(self, **changes)


def _check_names(values: Mapping[str, Any]) -> None:
    unknown = sorted(set(values) - set(_BY_NAME))
    if unknown:
        import difflib  # only for a wrong name

        close = difflib.get_close_matches(unknown[0], list(_BY_NAME), n=1)
        hint = f"did you mean {close[0]}? " if close else ""
        raise ParamError(
            f"unknown parameter(s) {', '.join(unknown)}; {hint}known: {', '.join(_BY_NAME)}"
        )


def _from_dict(cls: Any, values: Mapping[str, Any]) -> Any:
    _check_names(values)
    return cls(**values)


def _from_json(cls: Any, text: str) -> Any:
    try:
        values = json.loads(text)
    except json.JSONDecodeError as e:
        raise ParamError(f"parameters are not valid JSON: {e}") from None
    if not isinstance(values, dict):
        raise ParamError("parameters JSON must be an object of name: value")
    return cls.from_dict(values)


Params = dataclasses.make_dataclass(
    "Params",
    [(p.name, p.python_type, dataclasses.field(default=p.default)) for p in SCHEMA],
    frozen=True,
    namespace={
        "__post_init__": _validate_all,
        "__doc__": "Frozen, validated, JSON-serialisable value of every parameter in SCHEMA.",
        "to_dict": _to_dict,
        "to_json": _to_json,
        "replace": _replace,
        "from_dict": classmethod(_from_dict),
        "from_json": classmethod(_from_json),
    },
)
Params.__module__ = __name__
_dataclass_init = Params.__init__


@functools.wraps(_dataclass_init)
def _init(self: Any, *args: Any, **values: Any) -> None:
    _check_names(values)  # a misspelt name is a ParamError, not the dataclass's TypeError
    _dataclass_init(self, *args, **values)


Params.__init__ = _init


def schema_param(name: str) -> Param:
    """The declaration of parameter ``name``."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ParamError(f"unknown parameter {name!r}") from None


# --- presets and previews (standard library only: hosts read them without numpy) ---------


@dataclass(frozen=True)
class Preset:
    """A named set of parameter values; every parameter it does not name takes its default."""

    nick: str
    label: str
    help: str
    values: Mapping[str, Any]

    def params(self) -> Any:
        """The :class:`Params` of this preset."""
        return Params(**self.values)


PRESETS: tuple[Preset, ...] = (
    Preset("default", "Default", "vitrail's defaults: the paper's method and its gains.", {}),
    Preset(
        "paper",
        "Paper (Dobashi 2002)",
        "The paper's method exactly: each cell takes the colour under its site, the uniform "
        "jittered lattice, the global and local steps only (no detail map, no relocation).",
        {"color_rule": "paper", "detail": 0.0, "relocation": 0},
    ),
)


def scaled_params(params: Any, scale: float, area: float = 1.0) -> Any:
    """The parameters that give ``params``' look to a copy of the picture scaled by
    ``scale`` that shows ``area`` of it (a preview).

    Every length in pixels (the parameters whose unit is ``px``: cell size, lead widths)
    is multiplied by ``scale``, clamped to its allowed range; a cell count is multiplied
    by ``area``, the fraction of the picture's pixels the copy shows; the output scale is
    1 (the copy is drawn as it is).  ``scale`` 1 and ``area`` 1 give ``params`` back
    (output scale aside).
    """
    if not (scale > 0.0 and math.isfinite(scale)) or not (0.0 < area <= 1.0):
        raise ParamError(
            f"a preview needs a scale above 0 and an area in (0, 1], not {scale}, {area}"
        )
    changes: dict[str, Any] = {"output_scale": 1.0}
    for p in SCHEMA:
        if p.unit == "px":
            value = getattr(params, p.name) * scale
            lo = p.minimum if p.minimum is not None else value
            hi = p.maximum if p.maximum is not None else value
            changes[p.name] = min(max(value, lo), hi)
    if params.cells:
        changes["cells"] = max(1, round(params.cells * area))
    return params.replace(**changes)
