"""``python -m vitrail.cli``: the ``vitrail`` command."""

import sys

from . import main

sys.exit(main())
