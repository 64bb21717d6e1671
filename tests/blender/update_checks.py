"""Runs inside headless Blender (the bpy venv's Python): installs the extension zip into a
user folder that may already hold an older install (then it is an update, as Edit >
Preferences > Get Extensions > Install from Disk makes it), runs the operator once and
writes what numba did.

    python tests/blender/update_checks.py ZIP USER_FOLDER OUT_JSON

test_update.py runs it twice on one user folder: a first install, then an update.
"""

import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import blender_session  # noqa: E402  (must come first: it sets Blender up)

bpy, _ = blender_session.start(sys.argv[2])
import numpy as np  # noqa: E402


def cache_files(folder: str) -> dict[str, float]:
    """numba's index (.nbi) and data (.nbc) files under ``folder`` -> their mtimes."""
    found = {}
    for root, _, names in os.walk(folder):
        for name in names:
            if name.endswith((".nbi", ".nbc")):
                path = os.path.join(root, name)
                found[os.path.relpath(path, folder)] = os.stat(path).st_mtime_ns
    return found


def main() -> int:
    zip_path, out = sys.argv[1], Path(sys.argv[3])
    module = blender_session.install(bpy, zip_path)
    extension = Path(module.__file__).parent
    kernels = sys.modules[module.__name__ + ".vitrail._kernels"]
    manifest = (extension / "blender_manifest.toml").read_text()
    version = next(line for line in manifest.splitlines() if line.startswith("version = "))

    rng = np.random.default_rng(0)
    image = bpy.data.images.new("update check", 96, 64)
    image.pixels.foreach_set(rng.random(96 * 64 * 4).astype(np.float32))
    started = time.perf_counter()
    result = bpy.ops.image.vitrail_stained_glass(
        image_name=image.name, cell_size=12.0, global_iterations=2, local_sweeps=1
    )
    seconds = time.perf_counter() - started

    hits = misses = 0
    for name in dir(kernels):
        stats = getattr(getattr(kernels, name), "stats", None)
        if stats is not None and hasattr(stats, "cache_misses"):
            hits += sum(stats.cache_hits.values())
            misses += sum(stats.cache_misses.values())
    cache = os.environ.get("NUMBA_CACHE_DIR", "")
    results = {
        "result": sorted(result),
        "version": version.split('"')[1],
        "compiled_loops": kernels.AVAILABLE,
        "extension_dir": str(extension),
        "user_dir": bpy.utils.extension_path_user(module.__name__),
        "cache_dir": cache,
        "cache_files": cache_files(cache) if cache else {},
        "cache_in_extension_dir": bool(cache_files(str(extension))),
        "cache_hits": hits,
        "cache_misses": misses,
        "seconds": seconds,
    }
    out.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    blender_session.exit(main())
