"""The filter's GIMP arguments, generated from the engine's parameter schema.

Every engine parameter becomes one GIMP argument with a kebab-case name (``cell_size`` ->
``cell-size``), the same default and the hard range as GIMP's min/max; choices keep their
stable nicks.  The few options that only make sense inside GIMP (where the result goes,
density from a channel, sites as a path, layout files) are declared here too, after the
engine's.  Declarations are plain data (:class:`Argument`) so they can be checked without
GIMP; :func:`declare` turns them into ``Gimp.Procedure.add_*_argument`` calls.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from vitrail.contract import OUTPUT_MODES
from vitrail.schema import Group, Param, Unit, option_name

from .i18n import N_, _

__all__ = [
    "Argument",
    "HOST_ARGUMENTS",
    "REFINE_ARGUMENTS",
    "argument_name",
    "declare",
    "engine_arguments",
    "engine_values",
    "host_values",
    "reader",
    "restore_color_defaults",
]

#: The kinds of argument only GIMP has.
GIMP_KINDS = ("channel", "path", "file-open", "file-save")

# GIMP's int arguments are gint; doubles are C doubles.
_INT_RANGE = (-(2**31), 2**31 - 1)
_DOUBLE_RANGE = (-1.0e300, 1.0e300)


@dataclass(frozen=True)
class Argument(Param):
    """One GIMP argument: the engine's :class:`vitrail.schema.Param` (its fields, ``digits``
    and ``step``) with what GIMP adds.  ``kind`` is an engine kind or one of GIMP's own
    (channel, path, file-open, file-save); ``choices`` holds (nick, label, help), as
    ``Gimp.Choice.add`` takes them; a GIMP-only option may have no ``default``.
    ``engine_name`` is the schema name for engine parameters, "" for GIMP-only options."""

    default: Any = None
    engine_name: str = ""

    def __post_init__(self) -> None:
        if self.kind not in GIMP_KINDS:
            super().__post_init__()
            return
        # GIMP's own kinds are no engine Kind; the unit and group still are the schema's.
        object.__setattr__(self, "unit", Unit(self.unit))
        object.__setattr__(self, "group", Group(self.group))


#: GIMP's argument names are the schema's names in kebab case: ``cell_size`` -> ``cell-size``.
argument_name = option_name


def engine_arguments(schema) -> tuple[Argument, ...]:
    """One :class:`Argument` per engine parameter, in schema order."""
    args = []
    for p in schema:
        same = {f.name: getattr(p, f.name) for f in fields(Param)}
        args.append(
            Argument(
                **{
                    **same,
                    "name": argument_name(p.name),
                    "label": f"{p.label} ({p.unit})" if p.unit else p.label,
                    "choices": tuple((c.nick, c.label, c.help) for c in p.choices),
                    "engine_name": p.name,
                }
            )
        )
    return tuple(args)


#: What the Result option shows for each of the contract's output modes.
_OUTPUT_CHOICES = {
    "replace": (N_("On the layer"), N_("Replace the layer's pixels (inside the selection).")),
    "new-layer": (
        N_("On a new layer above"),
        N_("Keep the layer and put the mosaic on a copy above it."),
    ),
    "new-image": (
        N_("In a new image"),
        N_("Open the mosaic as a new image; needed when Output scale is not 1."),
    ),
}

#: Options of the filter that only exist in GIMP.
HOST_ARGUMENTS: tuple[Argument, ...] = (
    Argument(
        "output",
        "choice",
        N_("Result"),
        N_("Where the mosaic goes."),
        "replace",
        choices=tuple((mode, *_OUTPUT_CHOICES[mode]) for mode in OUTPUT_MODES),
        group="output",
    ),
    Argument(
        "density-source",
        "choice",
        N_("Smaller cells from"),
        N_(
            "A grey map of where cells should be smaller (section 4.1): white means cells "
            "Density strength times smaller, black means the normal size."
        ),
        "none",
        choices=(
            ("none", N_("Nothing"), N_("Cells have the same size everywhere.")),
            (
                "selection",
                N_("The selection"),
                N_("Cells are smaller where the selection is; the whole layer is processed."),
            ),
            (
                "channel",
                N_("A channel"),
                N_("Cells are smaller where the chosen channel is white."),
            ),
        ),
        group="pattern",
    ),
    Argument(
        "density-channel",
        "channel",
        N_("Density channel"),
        N_("The channel used when Smaller cells from is A channel."),
        group="pattern",
    ),
    Argument(
        "sites-path",
        "bool",
        N_("Output sites as a path"),
        N_(
            "Also add a path with one anchor per site. Move, add or delete anchors, then run "
            "Filters > Artistic > Refine Stained Glass from Path."
        ),
        False,
        group="output",
    ),
    Argument(
        "load-sites",
        "file-open",
        N_("Load sites from"),
        N_(
            "Use the sites of a saved layout (.json) instead of optimising; the layout must "
            "have been made for a region of the same size."
        ),
        group="output",
    ),
    Argument(
        "save-sites",
        "file-save",
        N_("Save sites to"),
        N_("Also save the final sites as a layout (.json) for later runs or other hosts."),
        group="output",
    ),
)

#: Options of "Refine Stained Glass from Path" (the engine parameters come from the sites).
REFINE_ARGUMENTS: tuple[Argument, ...] = (
    Argument(
        "path",
        "path",
        N_("Sites path"),
        N_(
            "The sites path to refine; by default the selected path, or else the newest "
            "sites path of the image."
        ),
        group="output",
    ),
    HOST_ARGUMENTS[0],
    Argument(
        "load-sites",
        "file-open",
        N_("Load sites from"),
        N_("Refine the sites of a saved layout (.json) instead of a path."),
        group="output",
    ),
    HOST_ARGUMENTS[5],
)


def check_names(arguments) -> None:
    """Argument names must be unique: a schema parameter may never shadow a GIMP option."""
    seen: set[str] = set()
    reserved = {"run-mode", "image", "drawables"}
    for a in arguments:
        if a.name in seen or a.name in reserved:
            raise ValueError(f"GIMP argument name {a.name!r} is used twice; rename one")
        seen.add(a.name)


def engine_values(arguments, get) -> dict[str, Any]:
    """The engine's ``Params`` keywords from GIMP values; ``get(name)`` reads one argument
    (colours must already be ``#rrggbb``)."""
    return {a.engine_name: get(a.name) for a in arguments if a.engine_name}


def host_values(arguments, get) -> dict[str, Any]:
    """The GIMP-only options, keyed by their snake_case names."""
    return {a.name.replace("-", "_"): get(a.name) for a in arguments if not a.engine_name}


# --- talking to GIMP (only from here down) ---------------------------------------------


#: Mnemonics the dialog itself uses: _Preview (the preview's check box), Pr_eset, _Help,
#: _Reset, _Cancel, _OK.
DIALOG_MNEMONICS = "pehrcosl"


def with_mnemonics(labels, reserved=DIALOG_MNEMONICS):
    """Labels with a keyboard mnemonic each ("Cell size" -> "_Cell size"), as GIMP's dialogs
    expect: the first letter of a word not yet taken (nor ``reserved`` by the dialog's own
    buttons), else the first free letter, else none."""
    taken: set[str] = set(reserved)
    out = []
    for label in labels:
        words = [
            i for i, ch in enumerate(label) if ch.isalpha() and (i == 0 or label[i - 1] == " ")
        ]
        letters = [i for i, ch in enumerate(label) if ch.isalpha()]
        pick = next((i for i in words + letters if label[i].lower() not in taken), None)
        if pick is None:
            out.append(label)
        else:
            taken.add(label[pick].lower())
            out.append(label[:pick] + "_" + label[pick:])
    return out


def mnemonic_labels(arguments, first=(), translate=lambda text: text) -> list[str]:
    """The labels of ``arguments`` (translated by ``translate``) with their mnemonics,
    given first to the arguments named in ``first`` (the dialog's order)."""
    rank = {name: i for i, name in enumerate(first)}
    order = sorted(range(len(arguments)), key=lambda i: rank.get(arguments[i].name, len(rank)))
    marked = with_mnemonics([translate(arguments[i].label) for i in order])
    labels = [""] * len(arguments)
    for i, label in zip(order, marked, strict=True):
        labels[i] = label
    return labels


def mnemonic_key(arguments, name, first=()) -> str | None:
    """The key that, with Alt, focuses argument ``name``'s widget in the dialog (English)."""
    label = mnemonic_labels(arguments, first)[[a.name for a in arguments].index(name)]
    return label[label.index("_") + 1].lower() if "_" in label else None


def declare(procedure, arguments, first=()) -> None:
    """Add ``arguments`` to a ``Gimp.Procedure``.  Mnemonics go to the arguments named in
    ``first`` (the dialog's order) before the others."""
    import gi

    gi.require_version("Gimp", "3.0")
    gi.require_version("Gegl", "0.4")
    from gi.repository import Gegl, Gimp, GObject

    check_names(arguments)
    # Colour defaults are Gegl colours, and GIMP registers plug-ins before it starts GEGL
    # in them (babl_fatal "you must call babl_init first" otherwise).
    Gegl.init(None)
    flags = GObject.ParamFlags.READWRITE
    # Translated here, for the engine's schema and GIMP's own options alike (see i18n).
    labels = mnemonic_labels(arguments, first, _)
    for a, label in zip(arguments, labels, strict=True):
        a = replace(a, label=label, help=_(a.help))
        if a.kind == "int":
            lo = int(a.minimum) if a.minimum is not None else _INT_RANGE[0]
            hi = int(a.maximum) if a.maximum is not None else _INT_RANGE[1]
            procedure.add_int_argument(a.name, a.label, a.help, lo, hi, int(a.default), flags)
        elif a.kind == "float":
            lo = float(a.minimum) if a.minimum is not None else _DOUBLE_RANGE[0]
            hi = float(a.maximum) if a.maximum is not None else _DOUBLE_RANGE[1]
            procedure.add_double_argument(a.name, a.label, a.help, lo, hi, float(a.default), flags)
        elif a.kind == "bool":
            procedure.add_boolean_argument(a.name, a.label, a.help, bool(a.default), flags)
        elif a.kind == "choice":
            choice = Gimp.Choice.new()
            for i, (nick, label, help_) in enumerate(a.choices):
                choice.add(nick, i, _(label), _(help_))
            procedure.add_choice_argument(a.name, a.label, a.help, choice, a.default, flags)
        elif a.kind == "color":
            procedure.add_color_argument(
                a.name, a.label, a.help, False, Gegl.Color.new(a.default), flags
            )
        elif a.kind == "channel":
            procedure.add_channel_argument(a.name, a.label, a.help, True, flags)
        elif a.kind == "path":
            procedure.add_path_argument(a.name, a.label, a.help, True, flags)
        elif a.kind in ("file-open", "file-save"):
            action = (
                Gimp.FileChooserAction.OPEN
                if a.kind == "file-open"
                else (Gimp.FileChooserAction.SAVE)
            )
            procedure.add_file_argument(a.name, a.label, a.help, action, True, None, flags)
        else:
            raise ValueError(f"argument {a.name!r} has unknown kind {a.kind!r}")


def restore_color_defaults(config, arguments) -> None:
    """Put the schema's default into colour arguments that arrived unset.

    GIMP 3.0.4 loses the default of a colour argument between processes: callers (the core,
    scripts) see transparent black, for GIMP's own foggify.py too.  These arguments are
    declared without alpha, so a colour of alpha 0 cannot be a user's choice; it means "not
    given".  Called before the dialog, so the dialog shows the real default too.
    """
    import gi

    gi.require_version("Gegl", "0.4")
    from gi.repository import Gegl

    for a in arguments:
        if a.kind == "color":
            value = config.get_property(a.name)
            if value is None or value.get_rgba()[3] == 0.0:
                config.set_property(a.name, Gegl.Color.new(a.default))


def reader(config, arguments):
    """``get(name)`` over a ``Gimp.ProcedureConfig`` that returns plain Python values:
    colours as ``#rrggbb`` (sRGB, as the engine expects), files as paths or None."""
    import gi

    gi.require_version("Babl", "0.1")
    from gi.repository import Babl

    kinds = {a.name: a.kind for a in arguments}

    def get(name: str):
        value = config.get_property(name)
        kind = kinds[name]
        if kind == "color":
            # Gegl colours are stored linear; ask for 8-bit sRGB, which is what #rrggbb is.
            data = bytes(value.get_bytes(Babl.format("R'G'B' u8")).get_data())
            return "#" + data[:3].hex()
        if kind in ("file-open", "file-save"):
            return value.get_path() if value is not None else None
        return value

    return get
