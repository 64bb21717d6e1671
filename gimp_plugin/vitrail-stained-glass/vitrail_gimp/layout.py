"""What the filters' dialogs show, and in which order: plain data, no GTK, so the
registration (which gives the mnemonics in this order) and the tests read it without a
display.
"""

from __future__ import annotations

from vitrail.schema import GROUP_TITLES

from .i18n import N_

__all__ = [
    "ADVANCED_TITLE",
    "OTHER_TITLE",
    "SECTIONS",
    "layout",
    "mnemonic_order",
    "number_widgets",
    "shown",
]

#: The frames of the dialog: (group, the arguments in the order shown).  Each frame's title
#: is its group's in the schema (:data:`vitrail.schema.GROUP_TITLES`, translated where the
#: dialog shows it).  Arguments of a group not listed follow the listed ones in
#: declaration order.
SECTIONS = (
    (
        "pattern",
        (
            "cell-size",
            "cells",
            "jitter",
            "color-rule",
            "detail",
            "density-source",
            "density-channel",
            "density-strength",
        ),
    ),
    ("effects", ("lead-width", "lead-contrast", "lead-color", "border-lead", "glass-variation")),
    ("output", ("output", "output-scale", "sites-path", "load-sites", "save-sites")),
)
ADVANCED_TITLE = N_("Advanced")
#: The frame of the shown arguments no section takes.
OTHER_TITLE = N_("Other")
#: Arguments a still image's dialog leaves out (scripts still pass them): the animation's,
#: the cutting pattern's legend (no SVG comes out of GIMP), and paths (no widget in 3.0).
HIDDEN_GROUPS = ("animation",)
HIDDEN = ("palette-size",)


def shown(args):
    return [
        a
        for a in args
        if a.kind != "path" and a.group not in HIDDEN_GROUPS and a.name not in HIDDEN
    ]


def layout(args):
    """The dialog's frames as (title, argument names), the Advanced section last.  A frame
    holds the arguments it lists, then the other arguments of its group.  The titles are
    the English ones (translate them with ``_`` to show them)."""
    visible = shown(args)
    main = [a for a in visible if not a.advanced]
    names = {a.name for a in main}
    listed = {n for _, order in SECTIONS for n in order}
    frames = []
    for group, order in SECTIONS:
        title = GROUP_TITLES[group]
        mine = [n for n in order if n in names]
        mine += [a.name for a in main if a.group == group and a.name not in listed]
        if mine:
            frames.append((title, mine))
    placed = {n for _, mine in frames for n in mine}
    rest = [a.name for a in main if a.name not in placed]
    if rest:
        frames.append((OTHER_TITLE, rest))
    advanced = [a.name for a in visible if a.advanced]
    if advanced:
        frames.append((ADVANCED_TITLE, advanced))
    return frames


def mnemonic_order(args) -> list[str]:
    """The arguments as the dialog shows them (frames, then Advanced): who gets the
    keyboard mnemonics first."""
    return [n for _, names in layout(args) for n in names]


def number_widgets(args):
    """How the dialog shows each number it shows with a slider, as the schema says (every
    host shows the same): (name, slider low, slider high, digits, step).  Sliders span the
    soft range; typing may go up to the hard range."""
    return [
        (a.name, float(a.soft_minimum), float(a.soft_maximum), a.digits, a.step)
        for a in shown(args)
        if a.kind in ("int", "float") and a.soft_minimum is not None and a.soft_maximum is not None
    ]
