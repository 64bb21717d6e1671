"""Fingerprints of the mosaic's outputs, to show that a refactor changes no pixel.

Renders a fixed set of mosaics (bundled photos and a synthetic image; RGB, grey and
RGBA; lead widths 0/2/5, border lead on/off, glass variation 0/0.08, output scale 1/2.5;
the CPU renderer with numba's lead kernel and with its numpy twin, the GL renderer, the
labels, the analytic diagram and both SVGs) and prints one SHA-256 per case.  Run it
before and after a change and compare::

    .venv/bin/python bench/check_render_identical.py > before.txt
    ... change the code ...
    .venv/bin/python bench/check_render_identical.py > after.txt
    diff before.txt after.txt && echo identical

Nothing is stored; ``--no-gl`` leaves out the GL cases where no OpenGL 4.5 context opens.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "tests")]

import photos  # noqa: E402
import synthetic  # noqa: E402

import vitrail  # noqa: E402
from vitrail import _kernels, _render  # noqa: E402
from vitrail._svg import cutting_pattern_svg, mosaic_svg  # noqa: E402


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        if a is None:
            h.update(b"none")
        elif isinstance(a, str):
            h.update(a.encode("utf-8"))
        else:
            a = np.ascontiguousarray(a)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(a.tobytes())
    return h.hexdigest()


def _images() -> dict[str, np.ndarray]:
    """Small inputs of every layout: RGB photos, a grey photo, RGBA with holes."""
    chelsea = photos.fit(photos.load("chelsea"), 120, 90)
    astronaut = photos.fit(photos.load("astronaut"), 96, 96)
    coffee = photos.fit(photos.load("coffee"), 100, 75)
    grey = np.round(coffee.astype(np.float64) @ [0.299, 0.587, 0.114]).astype(np.uint8)
    shapes = synthetic.flat_shapes(70, 90)
    yy, xx = np.mgrid[0:70, 0:90]
    alpha = np.where((yy - 35) ** 2 + (xx - 45) ** 2 < 30**2, 1.0, 0.25).astype(np.float32)
    alpha[:10, :20] = 0.0
    rgba = np.concatenate([shapes, alpha[..., None]], axis=2)
    return {"chelsea": chelsea, "astronaut": astronaut, "grey-coffee": grey, "rgba-shapes": rgba}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-gl", action="store_true", help="leave out the GL renderer")
    args = ap.parse_args()
    gl_ok = not args.no_gl
    numba = _kernels.AVAILABLE
    print(f"# numba lead kernel: {numba}")
    for name, image in _images().items():
        base = vitrail.Params(cell_size=9, seed=3, backend="cpu")
        pattern = vitrail.optimize(image, base)
        print(f"{name} pattern {_digest(pattern.centres, pattern.colors, pattern.alpha)}")
        d = vitrail.voronoi_diagram(pattern.centres, pattern.shape)
        print(
            f"{name} diagram "
            f"{_digest(d.vertices, d.counts, d.across, d.edges, d.edge_points, d.areas())}"
        )
        for scale in (1.0, 2.5, 0.7):
            labels = _render.render_labels(pattern, scale)
            print(f"{name} labels scale={scale} {_digest(labels)}")
        for lw, border, glass, scale in itertools.product(
            (0.0, 2.0, 5.0), (True, False), (0.0, 0.08), (1.0, 2.5)
        ):
            p = base.replace(
                lead_width=lw, border_lead=border, glass_variation=glass, output_scale=scale
            )
            case = f"{name} lead={lw:g} border={border} glass={glass:g} scale={scale:g}"
            color, alpha = _render.render_mosaic(pattern, p)
            print(f"{case} cpu {_digest(color, alpha)}")
            if numba:
                _kernels.AVAILABLE = False  # the numpy twin of the lead kernel
                try:
                    color, alpha = _render.render_mosaic(pattern, p)
                finally:
                    _kernels.AVAILABLE = True
                print(f"{case} cpu-numpy {_digest(color, alpha)}")
            out = vitrail.render(pattern, p, like=image)
            print(f"{case} render-like {_digest(out)}")
            if scale == 1.0:
                print(f"{case} svg {_digest(mosaic_svg(pattern, p))}")
            if gl_ok:
                try:
                    out = vitrail.render(pattern, p.replace(backend="gl"))
                except Exception as e:  # noqa: BLE001 - say why, then go on without GL
                    print(f"# GL left out: {type(e).__name__}: {e}")
                    gl_ok = False
                else:
                    print(f"{case} gl {_digest(out)}")
        print(f"{name} cutting {_digest(cutting_pattern_svg(pattern, base))}")


if __name__ == "__main__":
    main()
