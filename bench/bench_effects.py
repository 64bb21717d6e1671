"""Rendering time and peak memory of the effects (section 5.2): lead lines and glass.

Run as ``.venv/bin/python bench/bench_effects.py``.  Patterns are jittered hexagonal
lattices (section 4.1) with the colour of the photograph under each site, so no
optimisation is timed; the diagram (5.1) is timed with the render, as ``render()`` runs it.

It also writes ``bench/out/effects_side_by_side.png``: input | flat mosaic | lead lines |
lead and glass, at twice the input size, for a pattern of mean cell colours.
"""

from __future__ import annotations

import resource
import time
import tracemalloc
from pathlib import Path

import numpy as np
from PIL import Image

import vitrail
from vitrail._lattice import hex_lattice_sites
from vitrail._render import render_mosaic

PHOTO = Path(__file__).resolve().parents[1] / "engine" / "vitrail" / "data" / "chelsea.png"
OUT = Path(__file__).resolve().parent / "out"
CASES = ((512, 512, 1278), (3000, 4000, 30000))


def photo_pattern(height: int, width: int, cells: int, *, seed: int = 0) -> vitrail.Pattern:
    """A pattern of about ``cells`` cells coloured from the photograph scaled to the size."""
    image = Image.open(PHOTO).convert("RGB").resize((width, height), Image.BILINEAR)
    rgb = np.asarray(image, np.float32) / 255.0
    xy = hex_lattice_sites((height, width), interval=0.0, cells=cells, jitter=0.5, seed=seed)
    colors = rgb[xy[:, 1], xy[:, 0]]
    return vitrail.Pattern(
        (height, width), np.arange(len(xy)), xy, colors, None, vitrail.Params(seed=seed)
    )


def time_render(pattern: vitrail.Pattern, params: vitrail.Params, repeat: int = 3) -> float:
    """Best wall-clock time of ``repeat`` renders, in seconds."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        render_mosaic(pattern, params, 1.0)
        best = min(best, time.perf_counter() - t0)
    return best


def peakmem_render(pattern: vitrail.Pattern, params: vitrail.Params) -> float:
    """Peak memory traced during one render (numpy buffers included), in MiB."""
    tracemalloc.start()
    render_mosaic(pattern, params, 1.0)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def side_by_side(path: Path, *, interval: float = 10.0, scale: float = 2.0) -> None:
    """Write input | flat mosaic | lead lines | lead and glass of the optimised photograph."""
    rgb = np.asarray(Image.open(PHOTO).convert("RGB"), np.float32) / 255.0
    h, w = rgb.shape[:2]
    # The optimised pattern (sections 3-4), as a user gets it.
    pattern = vitrail.optimize(rgb, cell_size=interval, seed=1, backend="cpu")
    defaults = vitrail.Params()
    panels = [
        np.asarray(
            Image.open(PHOTO).convert("RGB").resize((int(w * scale), int(h * scale)), Image.BICUBIC)
        ),
    ]
    for params in (
        defaults.replace(lead_width=0.0, lead_contrast=0.0, glass_variation=0.0),
        defaults.replace(glass_variation=0.0),
        defaults,
    ):
        color, _ = render_mosaic(pattern, params, scale)
        panels.append(np.round(color * 255).astype(np.uint8))
    gap = np.full((panels[0].shape[0], 8, 3), 255, np.uint8)
    row = np.concatenate([x for p in panels for x in (p, gap)][:-1], axis=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(row).save(path)
    print(f"wrote {path} ({len(pattern)} cells, scale {scale:g})")


def main() -> None:
    params = vitrail.Params()  # defaults: lead and glass on
    print(
        f"render_mosaic, defaults (lead_width={params.lead_width}, "
        f"lead_contrast={params.lead_contrast}, glass_variation={params.glass_variation})"
    )
    print(f"{'size':>11} {'cells':>7} {'Mpx':>6} {'time s':>8} {'peak MiB':>9} {'out MiB':>8}")
    for h, w, cells in CASES:
        pattern = photo_pattern(h, w, cells)
        repeat = 3 if h * w < 2_000_000 else 1
        seconds = time_render(pattern, params, repeat)
        peak = peakmem_render(pattern, params)
        out = h * w * 3 * 4 / 2**20
        print(
            f"{w:>5}x{h:<5} {len(pattern):>7} {h * w / 1e6:>6.2f} {seconds:>8.2f} "
            f"{peak:>9.0f} {out:>8.0f}"
        )
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"process max RSS {rss:.0f} MiB")
    side_by_side(OUT / "effects_side_by_side.png")


if __name__ == "__main__":
    main()
