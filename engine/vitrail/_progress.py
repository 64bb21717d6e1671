"""Progress reporting and cancellation: the one way the engine calls back into a host
(:mod:`vitrail.contract`)."""

from __future__ import annotations

from .contract import ProgressCallback

__all__ = ["Cancelled", "ProgressCallback", "Reporter"]


class Cancelled(Exception):
    """The progress callback asked the engine to stop; nothing was written."""


class Reporter:
    """Maps the fractions of consecutive stages onto one callback and checks for cancel."""

    def __init__(self, callback: ProgressCallback | None) -> None:
        self.callback = callback

    def __call__(self, stage: str, fraction: float) -> None:
        if self.callback is None:
            return
        if self.callback(stage, min(max(float(fraction), 0.0), 1.0)) is False:
            raise Cancelled(f"cancelled during {stage}")
