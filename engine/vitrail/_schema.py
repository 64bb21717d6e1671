"""The parameter schema's old private name, kept while the command line (``cli.py``,
``_cli_animate.py``) still imports it; the schema is :mod:`vitrail.schema`."""

from .schema import *  # noqa: F403
from .schema import __all__ as __all__
