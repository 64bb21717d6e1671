"""The paper stays one switch away: ``color_rule=paper`` with the additions beyond the paper
off gives the very sites stored before those additions existed (tests/data/paper_mode.json,
first made by the engine of commit fcf1286).  Regenerated once, on purpose, for issue 15:
the local step's groups now come from the graph of touching cells at the step's start
rather than from a Delaunay triangulation every sweep, which changes the order sites are
visited in and nothing else (E_color 188.31 before, 188.57 after; over eight bench photos
and seeds at 512x512 the same total within 0.03%).  The numpy path stored sites of its own
until it followed the compiled path's order (also issue 15); now both give these."""

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import vitrail

HERE = Path(__file__).resolve().parent
STORED = json.loads((HERE / "data" / "paper_mode.json").read_text())
PAPER_OFF = {"detail": 0.0, "relocation": 0}


def _image():
    photo = HERE.parent / "bench" / "photos" / "coffee.png"
    return np.asarray(Image.open(photo).convert("RGB"))[100:228, 150:310]


def test_paper_mode_gives_the_stored_sites(engine_path):
    expected = STORED["sites"]
    params = vitrail.Params(**STORED["params"], **PAPER_OFF)
    pattern = vitrail.optimize(_image(), params)
    assert len(pattern) == expected["cells"]
    assert pattern.xy.tolist() == expected["xy"]
    assert pattern.energy == pytest.approx(expected["energy"], rel=1e-12)
