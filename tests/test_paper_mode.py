"""The paper stays one switch away: ``color_rule=paper`` with the additions beyond the paper
off gives the very sites stored before those additions existed (tests/data/paper_mode.json,
made by the engine of commit fcf1286 on its compiled path).  The numpy path stored sites of
its own until its local step followed the compiled path's order (issue 15); now both give
these."""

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
