import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
# gimproot lives next to the tests, and the plug-in's adapter package inside the plug-in
# folder (as GIMP loads it); neither is an installed package.
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parents[1] / "gimp_plugin" / "vitrail-stained-glass"))
