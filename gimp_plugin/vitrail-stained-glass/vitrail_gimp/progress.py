"""The engine's progress on GIMP's progress bar."""

from __future__ import annotations

import os
import time

import gi

gi.require_version("Gimp", "3.0")
from gi.repository import Gimp  # noqa: E402

from .i18n import N_, _  # noqa: E402

__all__ = ["FILTER_STAGES", "REFINE_STAGES", "Progress"]

# Where each engine stage sits on the bar.  The engine reports each stage's own fraction
# (0 to 1 per stage); a stage this table does not know fills the whole bar.
FILTER_STAGES = {
    "initial sites": (0.0, 0.05),
    "global step": (0.05, 0.3),
    "local step": (0.3, 0.55),
    "relocation": (0.55, 0.8),
    "full-size local step": (0.8, 0.95),
    "drawing glass and lead": (0.95, 1.0),
}
REFINE_STAGES = {"local step": (0.0, 0.95), "drawing glass and lead": (0.95, 1.0)}
#: What the bar says for each engine stage (the keys are the engine's stage names, the
#: values the text shown, translated when shown); a stage not listed is shown as named.
STAGE_TEXT = {
    "initial sites": N_("initial sites"),
    "global step": N_("global step"),
    "local step": N_("local step"),
    "relocation": N_("relocation"),
    "full-size local step": N_("full-size local step"),
    "drawing glass and lead": N_("drawing glass and lead"),
}


class Progress:
    """The engine's ``progress(stage, fraction)`` on GIMP's progress bar, stage name as text
    (``title``, already translated, then the stage's :data:`STAGE_TEXT`, translated).

    Part ``part`` of ``parts`` (one per layer) fills its share of the bar.  Updates are a
    round trip to GIMP, so at most one every 50 ms.  A user's cancel cannot be seen from
    here (GIMP ends the plug-in, and with it the engine process), so this never asks the
    engine to stop.  ``$VITRAIL_PROGRESS_LOG`` names a file that also gets each update
    (and which engine ran), for bug reports and the tests.
    """

    def __init__(self, title, stages, part=0, parts=1, where=""):
        self.title, self.stages, self.part, self.parts = title, stages, part, parts
        self.stage, self.last = None, 0.0
        self.log = os.environ.get("VITRAIL_PROGRESS_LOG")
        self._log(f"engine {where}")

    def _log(self, line):
        if self.log:
            with open(self.log, "a", encoding="utf-8") as f:
                f.write(line + "\n")

    def __call__(self, stage, fraction):
        if stage != self.stage:
            self.stage = stage
            text = _(STAGE_TEXT.get(stage, stage.replace("_", " ")))
            Gimp.progress_set_text(_("{title}: {stage}").format(title=self.title, stage=text))
        now = time.monotonic()
        if now - self.last >= 0.05 or fraction >= 1.0:
            self.last = now
            lo, hi = self.stages.get(stage, (0.0, 1.0))
            done = lo + (hi - lo) * min(max(fraction, 0.0), 1.0)
            Gimp.progress_update((self.part + done) / self.parts)
            self._log(f"{stage}\t{(self.part + done) / self.parts:.4f}")
        return True
