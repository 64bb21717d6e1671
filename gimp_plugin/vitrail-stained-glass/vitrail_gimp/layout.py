"""What the filters' dialogs show, and in which order: plain data, no GTK, so the
registration (which gives the mnemonics in this order) and the tests read it without a
display.
"""

from __future__ import annotations

from .i18n import N_

__all__ = ["ADVANCED_TITLE", "OTHER_TITLE", "SECTIONS", "layout", "mnemonic_order", "shown"]

#: The frames of the dialog: (group, title, the arguments in the order shown).  Arguments
#: of a group not listed follow the listed ones in declaration order.  The titles are
#: marked for translation here and translated where the dialog shows them.
SECTIONS = (
    (
        "pattern",
        N_("Cells"),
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
    (
        "effects",
        N_("Glass and lead"),
        ("lead-width", "lead-contrast", "lead-color", "border-lead", "glass-variation"),
    ),
    ("output", N_("Result"), ("output", "output-scale", "sites-path", "load-sites", "save-sites")),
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
    listed = {n for _, _, order in SECTIONS for n in order}
    frames = []
    for group, title, order in SECTIONS:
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
