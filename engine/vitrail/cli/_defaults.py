"""Defaults the command line shows in its help, in a module without numpy, so that
``vitrail --version`` and ``vitrail --help`` answer without loading the engine."""

from __future__ import annotations

from fractions import Fraction

__all__ = ["DEFAULT_MAX_MEGAPIXELS", "DEFAULT_RATE"]

#: Larger images are refused unless the caller raises the limit (decompression bombs).
DEFAULT_MAX_MEGAPIXELS = 250.0
#: Frame rate of image sequences, which do not carry one.
DEFAULT_RATE = Fraction(24)
