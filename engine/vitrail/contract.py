"""The host contract: everything a host (GIMP, Blender, the command line, a script) may rely on.

G'MIC-Qt writes its whole host contract in one header; this docstring is vitrail's.  A host
uses only the names below, all importable from ``vitrail`` (a test checks that the GIMP
plug-in, the Blender add-on and the command line import nothing else).  The engine process
(:mod:`vitrail.process`) carries exactly this contract across a process boundary.

Importing
---------
``import vitrail`` needs only the standard library: each public name loads its module on
first use (PEP 562).  :mod:`vitrail.schema`, :mod:`vitrail.contract` and
:mod:`vitrail.process` (host side) import no numpy either, so a host registers its
options and starts an engine process from a Python without numpy, scipy or numba.

The parameters
--------------
Every option is declared once in :data:`vitrail.SCHEMA` (:mod:`vitrail.schema`): name,
label, help, default, hard range (validation), slider range, unit, choices with stable
nicks, group, and the derived ``digits``/``step`` a host's widgets show.  A host builds its
widgets from it, shows each group under :data:`vitrail.schema.GROUP_TITLES`, spells option
names with :func:`vitrail.schema.option_name` where it uses kebab case, and passes values as
one :class:`vitrail.Params` (JSON: ``Params.to_dict()``).  A host's own options (where the
result goes, a density channel, a sites path) are declared by the host.

Pixels
------
The image is a numpy array ``(H, W)`` or ``(H, W, C)``, C in 1..4 (grey, grey+alpha, RGB,
RGBA), uint8, uint16 or float in [0, 1], colour non-linear (sRGB-encoded) as in an image
file, alpha straight.  Results come back in the input's dtype and channel layout
(``like=`` in :func:`vitrail.render`), ``output_scale`` times its size.  The caller's array
is never modified.

Calls
-----
- :func:`vitrail.optimize` (sections 3-4) -> :class:`vitrail.Pattern`;
  :func:`vitrail.refine` re-runs the local step from an edited pattern;
  :func:`vitrail.render` draws glass and lead (section 5); :func:`vitrail.stained_glass`
  does both.  :class:`vitrail.Animator` makes an animation frame by frame (section 6; its
  own docstring says how a host drives it).
- Site edits (section 4.4): :meth:`vitrail.Pattern.edited` applies a host's moves, adds and
  deletes at once (``Pattern.moved/added/deleted`` one at a time); the layout travels as
  ``Pattern.to_dict()`` JSON (``vitrail-sites``).

Progress and cancel
-------------------
The engine calls back into a host only through the ``progress`` callback it is given
(:data:`ProgressCallback`): ``progress(stage, fraction)`` with ``stage`` one of
:data:`STAGES` and ``fraction`` the stage's own progress in [0, 1].  Returning ``False``
cancels: the call raises :class:`vitrail.Cancelled` and nothing is written.  A stage may be
skipped (``refine`` reports only the local step) but never renamed, so hosts key their
progress bars and texts on :data:`STAGES`.

Where the result goes
---------------------
:data:`OUTPUT_MODES` names what a host does with the mosaic.  The engine never places a
result (it returns pixels), so the modes are the hosts' shared vocabulary, not an engine
parameter: GIMP's "Result" option offers all three by these nicks; Blender's
``replace_source`` is ``"replace"`` when set and ``"new-image"`` otherwise (Blender images
have no layers); the command line always writes a new file (``"new-image"``).

When something goes wrong
-------------------------
:class:`vitrail.ParamError`, :class:`vitrail.ImageError` and :class:`vitrail.SiteError`
mean what the user gave cannot work (show the message as it is); :class:`vitrail.Cancelled`
that ``progress`` returned False.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["OUTPUT_MODES", "STAGES", "ProgressCallback"]

#: ``progress(stage, fraction)``; return ``False`` to cancel the run.
ProgressCallback = Callable[[str, float], "bool | None"]

#: Every stage the engine reports, in the order a run reports them: the initial lattice
#: (4.1), the global step (4.2), the local step (4.3), the relocation rounds, the local step
#: at full size after a coarse-to-fine start, and rendering (section 5).
STAGES: tuple[str, ...] = (
    "initial sites",
    "global step",
    "local step",
    "relocation",
    "full-size local step",
    "drawing glass and lead",
)

#: What a host does with the mosaic: replace the source's pixels, put it on a new layer
#: above the source (hosts with layers), or open it as a new image.
OUTPUT_MODES: tuple[str, ...] = ("replace", "new-layer", "new-image")
