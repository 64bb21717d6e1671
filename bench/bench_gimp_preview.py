"""The filter dialog's live preview on a 12 Mpx photo in real GIMP 3.0 (issue: a live
preview): how long after a change the preview is drawn.

    .venv/bin/python bench/bench_gimp_preview.py [--size 4000x3000]     # make bench-gimp

The full GIMP runs on a virtual display; keys are pressed with xdotool as a user would
(Cell size 20 -> 24, Lead width 2 -> 3, Cell size 24 -> 16), and the plug-in's preview
records (``$VITRAIL_PREVIEW_LOG``) give each preview's latency: from the option's change
(the dialog's config notifying it) to the preview drawn, GimpPreview's own debounce
included.  A Cell size change first draws the new cells as placed ("first", when the
previous optimisation took over 0.4 s) and then the optimised ones; a Lead width change
redraws the same cells.  The first preview after the dialog opens, which loads the
engine, is not a change and is reported apart.  Writes bench/out/gimp-preview.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from PIL import Image

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO / "tests" / "gimp"))

import gimproot  # noqa: E402
import photos  # noqa: E402


def measure(root: Path, photo) -> dict:
    session = gimproot.Session(root)
    try:
        session.install("profile")
        Image.fromarray(photo).save(session.host_dir / "photo.png")
        env = {
            "PHOTO": session.inside("photo.png"),
            "VITRAIL_PREVIEW_LOG": session.inside("out", "previews"),
        }
        (session.host_dir / "out" / "previews").mkdir(parents=True)
        done = session.batch(HERE / "gimp_batch_preview.py", env=env, gui=True, timeout=1200)
        found = session.host_dir / "out" / "preview.json"
        if not found.exists():
            raise SystemExit(f"GIMP did not finish:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
        return json.loads(found.read_text())
    finally:
        session.close()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="4000x3000", help="photo size WxH (default 12 Mpx)")
    args = parser.parse_args(argv)
    w, h = map(int, args.size.lower().split("x"))
    root = gimproot.root_from_env("VITRAIL_GIMP_ROOT")
    if root is None:
        raise SystemExit("set VITRAIL_GIMP_ROOT (make bench-gimp)")
    data = measure(root, photos.fit(photos.load("astronaut"), w, h))
    records = data["records"]
    lines = [
        f"# Live preview in GIMP 3.0, {w}x{h} ({w * h / 1e6:.0f} Mpx), default parameters",
        "",
        "Latency: from the change of the option to the preview drawn (GimpPreview's debounce",
        "included); engine: the engine's share of it.",
        "",
        "| change | preview | zoom | preview size | cells | latency | engine | main-loop gap |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    labels = [
        ("dialog opened (engine loaded)", lambda r: r["cell_size_asked"] == 20.0),
        (
            "Cell size 20 -> 24",
            lambda r: r["cell_size_asked"] == 24.0 and r["lead_width_asked"] == 2.0,
        ),
        (
            "Lead width 2 -> 3",
            lambda r: r["lead_width_asked"] == 3.0 and r["cell_size_asked"] == 24.0,
        ),
        ("Cell size 24 -> 16", lambda r: r["cell_size_asked"] == 16.0),
    ]
    for label, pick in labels:
        for r in (r for r in records if pick(r)):
            hh, ww, _ = r["shape"]
            lines.append(
                f"| {label} | {r['kind']} | {r['zoom']:.2f} | {ww}x{hh} (1:{1 / r['scale']:.1f}) "
                f"| {r['cells']} | {r['latency']:.2f} s | {r['engine_seconds']:.2f} s | "
                f"{r['longest_main_loop_gap']:.2f} s |"
            )
    text = "\n".join(lines) + "\n"
    print(text)
    out = HERE / "out"
    out.mkdir(exist_ok=True)
    (out / "gimp-preview.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
