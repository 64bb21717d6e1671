"""``python -m vitrail.cli``: the ``vitrail`` command."""

import sys

from . import console

sys.exit(console())
