"""The filters' dialogs: GIMP's ProcedureDialog laid out in a GIMP user's words.

The artistic options come first, in frames (the cells, the glass and lead, where the result
goes); the engine's tuning (iteration counts, tolerances, relocation, backend, seed: the
schema's ``advanced`` parameters) sits in a collapsed "Advanced" section.  A preset list on
top fills every option from a named set (:data:`vitrail.PRESETS`).  The filter's dialog
has a live preview on its left (:mod:`vitrail_gimp.preview`).  Labels and tooltips are the
schema's; every argument stays an argument for scripts, shown or not.
"""

from __future__ import annotations

import gi

gi.require_version("Gimp", "3.0")
gi.require_version("GimpUi", "3.0")
gi.require_version("Gtk", "3.0")
gi.require_version("Gegl", "0.4")
from gi.repository import Gegl, GimpUi, Gtk  # noqa: E402

from . import arguments  # noqa: E402
from .i18n import _  # noqa: E402
from .layout import ADVANCED_TITLE, layout, number_widgets  # noqa: E402

__all__ = ["run"]


CUSTOM = "custom"


class Presets:
    """The preset list on top of the options: choosing one fills every engine option from
    it (:data:`vitrail.PRESETS`); once an option differs from it, the list says Custom.
    GIMP's own "Save Settings" and "Load Saved Settings" keep working beside it."""

    def __init__(self, config, args):
        import vitrail

        self.config, self.args = config, args
        self.presets = {p.nick: p for p in vitrail.PRESETS}
        self.engine_args = [a for a in args if a.engine_name]
        self.applying = False
        self.combo = Gtk.ComboBoxText()
        self.combo.append(CUSTOM, _("Custom"))
        for p in vitrail.PRESETS:
            self.combo.append(p.nick, _(p.label))
        label = Gtk.Label.new_with_mnemonic(_("Pr_eset"))
        label.set_mnemonic_widget(self.combo)
        label.set_xalign(0.0)
        described = [
            _("{label}: {help}").format(label=_(p.label), help=_(p.help)) for p in vitrail.PRESETS
        ]
        self.combo.set_tooltip_text(
            " ".join(
                [
                    _(
                        "Fill every option from a named set; changing an option afterwards "
                        "makes it Custom."
                    ),
                    *described,
                ]
            )
        )
        self.box = Gtk.Box(orientation=Gtk.Orientation.HORIZONTAL, spacing=6)
        self.box.pack_start(label, False, False, 0)
        self.box.pack_start(self.combo, True, True, 0)
        self.combo.set_active_id(self._matching() or CUSTOM)
        self.combo.connect("changed", self._chosen)
        config.connect("notify", self._notify)

    def _values(self, nick):
        return self.presets[nick].params().to_dict()

    def _chosen(self, combo):
        nick = combo.get_active_id()
        if self.applying or nick not in self.presets:
            return
        self.applying = True
        try:
            values = self._values(nick)
            for a in self.engine_args:
                value = values[a.engine_name]
                self.config.set_property(
                    a.name, Gegl.Color.new(value) if a.kind == "color" else value
                )
        finally:
            self.applying = False

    def _notify(self, config, pspec):
        if not self.applying:
            self.applying = True
            try:
                self.combo.set_active_id(self._matching() or CUSTOM)
            finally:
                self.applying = False

    def _matching(self):
        get = arguments.reader(self.config, self.args)
        now = {a.engine_name: get(a.name) for a in self.engine_args}
        for nick in self.presets:
            values = self._values(nick)
            if all(now[name] == values[name] for name in now):
                return nick
        return None


def run(procedure, config, args, title, binary, preview_factory=None, presets=False) -> bool:
    """Show the dialog; True when the user pressed OK.  ``preview_factory(config)`` makes
    the live preview (a :class:`vitrail_gimp.preview.LivePreview`) or returns None;
    ``presets`` puts the preset list on top."""
    GimpUi.init(binary)
    dialog = GimpUi.ProcedureDialog.new(procedure, config, title)
    # Sliders span the schema's soft range; typing may go up to the hard range.  Digits
    # and step are the schema's, as in every host.
    for name, low, high, digits, step in number_widgets(args):
        entry = dialog.get_scale_entry(name, 1.0)
        entry.set_bounds(low, high, False)
        if digits:
            entry.set_digits(digits)
            entry.get_spin_button().set_width_chars(digits + 4)
        if 10 * step < high - low:
            entry.set_increments(step, 10 * step)
    parts = []
    for i, (frame_title, names) in enumerate(layout(args)):
        box, label, frame = f"section-{i}-box", f"section-{i}-title", f"section-{i}"
        dialog.fill_box(box, names)
        dialog.get_label(label, _(frame_title), False, False)
        if frame_title == ADVANCED_TITLE:
            dialog.fill_expander(frame, label, False, box)  # collapsed until opened
        else:
            dialog.fill_frame(frame, label, False, box)
        parts.append(frame)
    options = dialog.fill_box("options", parts)
    dialog.fill(["options"])
    chooser = Presets(config, args) if presets else None
    if chooser is not None:
        options.pack_start(chooser.box, False, False, 0)
        options.reorder_child(chooser.box, 0)
        chooser.box.show_all()
    preview = preview_factory(config) if preview_factory else None
    if preview is not None:
        # The preview on the left, the options on the right, as GIMP's own filters do.
        parent = options.get_parent()
        parent.remove(options)
        columns = Gtk.Box(orientation=Gtk.Orientation.HORIZONTAL, spacing=12)
        columns.pack_start(preview.box, True, True, 0)
        columns.pack_start(options, False, False, 0)
        parent.pack_start(columns, True, True, 0)
        columns.show_all()
        config.connect("notify", preview.changed)
    try:
        ok = dialog.run()
    finally:
        if preview is not None:
            preview.close()
        dialog.destroy()
        if preview is not None:
            preview.release()
    return ok
