"""The engine never imports a host API: GIMP's gi or Blender's bpy."""

import ast
from pathlib import Path

ENGINE = Path(__file__).resolve().parents[1] / "engine" / "vitrail"


def test_engine_does_not_import_host_apis():
    offenders = []
    for path in ENGINE.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                if name.split(".")[0] in ("bpy", "gi", "bmesh", "mathutils", "gimpfu"):
                    offenders.append(f"{path.name}: {name}")
    assert offenders == []
