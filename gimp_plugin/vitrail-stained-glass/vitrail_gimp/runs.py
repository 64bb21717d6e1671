"""What both procedures do around the engine: their results, the engine to use, running
the jobs with progress, and the result for a failure."""

from __future__ import annotations

import gi

gi.require_version("Gimp", "3.0")
from gi.repository import Gimp, GLib  # noqa: E402

from .i18n import _  # noqa: E402
from .progress import Progress  # noqa: E402
from .regions import CallingError  # noqa: E402

__all__ = ["engine_or_failure", "failure", "result", "run_jobs"]


def result(procedure, status, message=None):
    if message is None:
        return procedure.new_return_values(status, GLib.Error())
    error = GLib.Error.new_literal(Gimp.PlugIn.error_quark(), message, 0)
    return procedure.new_return_values(status, error)


def engine_or_failure(procedure, plugin_dir):
    """(engine, None), or (None, the procedure's result) when there is no engine: the one
    message says which installer to run."""
    from . import engine

    try:
        return engine.choose(plugin_dir), None
    except engine.NoEngine as e:
        Gimp.message(str(e))
        return None, result(procedure, Gimp.PDBStatusType.EXECUTION_ERROR, str(e))


def run_jobs(engine, jobs, progress_title, stages):
    """Run ``jobs`` (one per region) and return their results; the image is not touched."""
    made = []
    for i, job in enumerate(jobs):
        progress = Progress(progress_title, stages, i, len(jobs), engine.where)
        made.append(engine.run(job(), progress))
    return made


def failure(procedure, error, what):
    """The procedure's result for ``error``: cancelled; a calling error for what the user
    gave (parameters, image, site layout, region), said as it is; else an execution error
    saying ``what`` failed, with the traceback on stderr for a bug report.  Called from an
    ``except`` clause."""
    from vitrail.process import USER_ERRORS, EngineError

    if isinstance(error, EngineError):
        if error.kind == "Cancelled":
            return result(procedure, Gimp.PDBStatusType.CANCEL)
        if error.kind in USER_ERRORS:
            return result(procedure, Gimp.PDBStatusType.CALLING_ERROR, str(error))
        message = _("{what} failed: {error}. The image was not changed.")
        if error.kind == "internal":
            message = _("{what} failed: {error}.")
        message = message.format(what=what, error=error)
        return result(procedure, Gimp.PDBStatusType.EXECUTION_ERROR, message)
    if isinstance(error, CallingError):
        return result(procedure, Gimp.PDBStatusType.CALLING_ERROR, str(error))
    import traceback

    traceback.print_exc()
    return result(
        procedure,
        Gimp.PDBStatusType.EXECUTION_ERROR,
        _("{what} failed: {kind}: {error}").format(
            what=what, kind=type(error).__name__, error=error
        ),
    )
