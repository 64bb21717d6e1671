"""Time the operator on a large image in headless Blender (a benchmark, not a test).

    python tests/blender/bench_operator.py ZIP [--size 4096] [--float] [PARAM=VALUE ...]

Installs the extension zip in a fresh Blender, makes a SIZE x SIZE image from the sample
photo (byte, or scene-linear float with --float), and prints how long the pixel transfer
(read, colour conversion, write) and the whole operator take, with the engine's defaults
unless parameters are given (``cell_size=40``).  ``make bench-blender`` runs it.
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import blender_session  # noqa: E402  (must come first: it sets Blender up)

bpy, _ = blender_session.start()
import numpy as np  # noqa: E402

CHELSEA = Path(__file__).resolve().parents[2] / "engine" / "vitrail" / "data" / "chelsea.png"


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("zip")
    parser.add_argument("--size", type=int, default=4096)
    parser.add_argument("--float", action="store_true", help="a scene-linear float image")
    parser.add_argument("params", nargs="*", help="engine parameters as NAME=VALUE")
    args = parser.parse_args()
    params = dict(p.split("=", 1) for p in args.params)
    params = {k: _value(v) for k, v in params.items()}

    module = blender_session.install(bpy, args.zip)
    photo = bpy.data.images.load(str(CHELSEA))
    big = bpy.data.images.new("big", 1, 1, alpha=True, float_buffer=args.float)
    small = np.empty(len(photo.pixels), np.float32)
    photo.pixels.foreach_get(small)
    small = small.reshape(photo.size[1], photo.size[0], 4)
    rows = np.linspace(0, photo.size[1] - 1, args.size).astype(int)
    cols = np.linspace(0, photo.size[0] - 1, args.size).astype(int)
    big.scale(args.size, args.size)
    big.pixels.foreach_set(np.ascontiguousarray(small[rows][:, cols]).reshape(-1))

    pixels = module.pixels
    started = time.perf_counter()
    array, encoding = pixels.read(big)
    read_s = time.perf_counter() - started
    started = time.perf_counter()
    pixels.write(big, array, encoding)
    write_s = time.perf_counter() - started

    started = time.perf_counter()
    result = bpy.ops.image.vitrail_stained_glass(image_name=big.name, **params)
    total_s = time.perf_counter() - started
    kind = "float" if args.float else "byte"
    print(
        f"{args.size}x{args.size} {kind} image, parameters {params or 'default'}: "
        f"operator {total_s:.1f} s ({result}); pixel read {read_s * 1000:.0f} ms, "
        f"write {write_s * 1000:.0f} ms",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    blender_session.exit(main())
