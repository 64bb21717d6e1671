"""Benchmark photographs: bundled ones, and larger ones fetched from Debian packages."""

from __future__ import annotations

import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
CACHE = Path(os.environ.get("VITRAIL_CACHE", Path.home() / ".cache" / "vitrail")) / "photos"

DEBIAN = {
    "path.jpg": (
        "plasma-workspace-wallpapers",
        "usr/share/wallpapers/Path/contents/images/2560x1600.jpg",
    ),
    "autumn.jpg": (
        "plasma-workspace-wallpapers",
        "usr/share/wallpapers/Autumn/contents/images/2560x1600.jpg",
    ),
    "ladybird.jpg": ("mate-backgrounds", "usr/share/backgrounds/mate/nature/LadyBird.jpg"),
    "garden.jpg": ("mate-backgrounds", "usr/share/backgrounds/mate/nature/Garden.jpg"),
}


def _fetch(name: str) -> Path:
    target = CACHE / name
    if target.exists():
        return target
    package, member = DEBIAN[name]
    CACHE.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(["apt-get", "download", "-qq", package], cwd=tmp, check=True)
        deb = next(Path(tmp).glob(f"{package}_*.deb"))
        subprocess.run(["dpkg-deb", "-x", str(deb), tmp + "/x"], check=True)
        for other, (pkg, path) in DEBIAN.items():
            if pkg == package and not (CACHE / other).exists():
                (CACHE / other).write_bytes((Path(tmp) / "x" / path).read_bytes())
    return target


def load(name: str) -> np.ndarray:
    """RGB uint8 array of a named photo."""
    bundled = {
        "astronaut": HERE / "photos" / "astronaut.png",
        "coffee": HERE / "photos" / "coffee.png",
        "chelsea": HERE.parent / "engine" / "vitrail" / "data" / "chelsea.png",
    }
    path = bundled[name] if name in bundled else _fetch(name + ".jpg")
    return np.asarray(Image.open(path).convert("RGB"))


def fit(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """Centre-crop to the aspect ratio, then resize (Lanczos) to width x height."""
    h, w = img.shape[:2]
    scale = min(w / width, h / height)
    cw, ch = int(round(width * scale)), int(round(height * scale))
    x0, y0 = (w - cw) // 2, (h - ch) // 2
    im = Image.fromarray(img[y0 : y0 + ch, x0 : x0 + cw])
    return np.asarray(im.resize((width, height), Image.LANCZOS))
