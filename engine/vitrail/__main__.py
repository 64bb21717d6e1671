"""``python -m vitrail``: the command line, for a Python that has vitrail but no ``vitrail``
script on its PATH (GIMP's or Blender's Python, a venv that is not activated)."""

import sys

from .cli import console

if __name__ == "__main__":
    sys.exit(console())
