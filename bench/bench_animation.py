"""Animation benchmark (section 6): time per frame and flicker, key frames vs every frame.

    .venv/bin/python bench/bench_animation.py              # 120 frames, 640x360
    .venv/bin/python bench/bench_animation.py --frames 24  # a quick look

The clip is a slow pan and zoom across a real photograph (bundled ``coffee``), rendered
with Lanczos from a moving window, so every frame differs a little from the last, as in
video.  For each key frame interval K (1 = every frame optimised) and worker count, the
whole clip goes through :func:`vitrail.animate` with the default parameters, which steady
the key frames; K = 1 and 8 run again with ``steadiness=0``, the paper's optimisation.

*Flicker* is the mean absolute difference between consecutive output frames divided by
the same figure for the input: 1 means the mosaic changes as much as the video does.
Each run's frames are hashed, so the table also shows that more workers give the very
same frames.  The table is printed and written to bench/out/animation.md.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def make_clip(name: str, frames: int, width: int, height: int) -> list[np.ndarray]:
    """``frames`` RGB uint8 frames: a window that pans left to right while zooming in."""
    import photos

    photo = Image.fromarray(photos.load(name))
    pw, ph = photo.size
    aspect = width / height
    out = []
    for i in range(frames):
        u = i / max(frames - 1, 1)
        # The window shrinks from 90% to 70% of the photo's width and slides across it.
        w = min(pw * (0.9 - 0.2 * u), ph * aspect)
        h = w / aspect
        x0 = (pw - w) * (0.1 + 0.8 * u)
        y0 = (ph - h) * (0.5 - 0.2 * u)
        box = (x0, y0, x0 + w, y0 + h)
        out.append(np.asarray(photo.resize((width, height), Image.LANCZOS, box=box)))
    return out


def flicker(frames) -> float:
    """Mean absolute difference of consecutive frames, in [0, 1] units."""
    total, count, previous = 0.0, 0, None
    for f in frames:
        f = np.asarray(f, np.float32) / 255.0
        if previous is not None:
            total += float(np.abs(f - previous).mean())
            count += 1
        previous = f
    return total / max(count, 1)


def run_case(clip: list[np.ndarray], key_every: int, workers: int, steadiness=None) -> dict:
    import vitrail

    params = vitrail.Params(key_every=key_every)
    if steadiness is not None:
        params = params.replace(steadiness=steadiness)
    # Only the animation is timed: the frames are hashed and compared afterwards.
    t0 = time.perf_counter()
    frames = [image for _, image in vitrail.animate(clip, params, workers=workers)]
    seconds = time.perf_counter() - t0
    digest = hashlib.sha256()
    for image in frames:
        digest.update(image.tobytes())
    keys = len(vitrail.KeyFrames(key_every, 0, len(clip) - 1).keys())
    return {
        "steadiness": params.steadiness,
        "key_every": key_every,
        "workers": workers,
        "keys": keys,
        "seconds": seconds,
        "per_frame": seconds / len(clip),
        "flicker": flicker(frames),
        "digest": digest.hexdigest(),
    }


def key_frame_psnr(clip: list[np.ndarray], key_every: int, steadiness: float) -> float:
    """Mean PSNR (dB) of the key frames' flat mosaics (no lead, no glass) against the frames."""
    import vitrail
    from vitrail import _animate

    params = vitrail.Params(key_every=key_every, steadiness=steadiness)
    flat = params.replace(lead_width=0.0, lead_contrast=0.0, border_lead=False, glass_variation=0.0)
    sites = _animate.initial_sites(clip[0].shape[:2], params)
    out = []
    for k in vitrail.KeyFrames(key_every, 0, len(clip) - 1).keys():
        pattern = _animate.optimize_key_frame(clip[k], sites, params)
        image = _animate.render_frame(_animate.FrameSites.from_pattern(pattern), flat)
        mse = float(np.mean((image - clip[k] / np.float32(255.0)) ** 2))
        out.append(10 * np.log10(1.0 / mse))
    return float(np.mean(out))


def table(
    rows: list[dict], input_flicker: float, frames: int, size: str, photo: str, psnr: dict
) -> str:
    """The markdown table; speed-up and flicker are against K=1 of the same steadiness."""
    base = {(r["steadiness"], r["workers"]): r for r in rows if r["key_every"] == 1}
    per_frame = {r["steadiness"]: r["flicker"] for r in rows[::-1] if r["key_every"] == 1}
    lines = [
        f"Animation benchmark: {frames} frames, {size}, pan and zoom across `{photo}`, "
        f"default parameters but for steadiness; input flicker {input_flicker:.4f}.",
        "",
        "| steadiness | K | workers | key frames | s / frame | speed-up vs K=1 | flicker | "
        "flicker vs K=1 | same frames as 1 worker |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|:---:|",
    ]
    one = {(r["steadiness"], r["key_every"]): r["digest"] for r in rows if r["workers"] == 1}
    for r in rows:
        key = (r["steadiness"], r["key_every"])
        ref = base.get((r["steadiness"], r["workers"]))
        speed = f"{ref['per_frame'] / r['per_frame']:.1f}x" if ref else "-"
        rel = r["flicker"] / input_flicker if input_flicker else float("nan")
        k1 = per_frame.get(r["steadiness"])
        vs = f"{r['flicker'] / k1:.2f}" if k1 else "-"
        same = (
            "-"
            if r["workers"] == 1 or key not in one
            else ("yes" if one[key] == r["digest"] else "NO")
        )
        lines.append(
            f"| {r['steadiness']:g} | {r['key_every']} | {r['workers']} | {r['keys']} | "
            f"{r['per_frame']:.2f} | {speed} | {rel:.2f} | {vs} | {same} |"
        )
    lines += [
        "",
        "flicker: mean absolute difference of consecutive output frames over the same for "
        "the input. Targets: K=8 flicker at most half of K=1's, throughput at least 4x. "
        "Steadiness 0 is the paper's optimisation.",
    ]
    if psnr:
        lines += [
            "",
            "Fidelity: mean PSNR of the K=8 key frames' flat mosaics (no lead or glass) "
            "against their frames: "
            + ", ".join(f"steadiness {s:g}: {v:.2f} dB" for s, v in psnr.items())
            + ".",
        ]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--size", default="640x360")
    ap.add_argument("--photo", default="coffee")
    ap.add_argument("--key-every", type=int, nargs="+", default=[1, 4, 8, 16])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument(
        "--paper-key-every",
        type=int,
        nargs="*",
        default=[1, 8],
        help="K values run again with steadiness 0, one worker (none: skip)",
    )
    ap.add_argument("--output", default=str(HERE / "out" / "animation.md"))
    args = ap.parse_args()
    width, height = map(int, args.size.split("x"))
    clip = make_clip(args.photo, args.frames, width, height)
    input_flicker = flicker(clip)
    rows = []
    cases = [(None, k, w) for k in args.key_every for w in args.workers]
    cases += [(0.0, k, 1) for k in args.paper_key_every]
    for steadiness, k, workers in cases:
        print(f"K={k}, {workers} worker(s), steadiness {steadiness}...", file=sys.stderr)
        rows.append(run_case(clip, k, workers, steadiness))
        r = rows[-1]
        print(
            f"  {r['per_frame']:.2f} s/frame, flicker {r['flicker'] / input_flicker:.2f}",
            file=sys.stderr,
            flush=True,
        )
    psnr = {}
    if args.paper_key_every:
        import vitrail

        for s in (vitrail.Params().steadiness, 0.0):
            psnr[s] = key_frame_psnr(clip, 8, s)
    text = table(rows, input_flicker, args.frames, args.size, args.photo, psnr)
    print(text)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)


if __name__ == "__main__":
    main()
