import json

import pytest

import vitrail
from vitrail import SCHEMA, ParamError, Params
from vitrail.cli import build_parser


def test_every_parameter_is_documented():
    names = [p.name for p in SCHEMA]
    assert len(names) == len(set(names))
    for p in SCHEMA:
        assert p.label.strip() and p.help.strip(), p.name
        assert p.kind in ("int", "float", "bool", "choice", "color")
        if p.kind in ("int", "float"):
            assert p.minimum <= p.soft_minimum <= p.default <= p.soft_maximum <= p.maximum
        if p.kind == "choice":
            assert p.default in p.nicks
            assert all(c.label and c.help for c in p.choices)


def test_defaults_validate_and_round_trip_json():
    p = Params()
    again = Params.from_json(p.to_json())
    assert again == p
    assert json.loads(p.to_json())["cell_size"] == p.cell_size


def test_frozen_and_replace():
    p = Params()
    with pytest.raises(AttributeError):
        p.cell_size = 3  # type: ignore[misc]
    q = p.replace(cell_size=9)
    assert q.cell_size == 9.0 and p.cell_size != 9.0


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("cell_size", 0.5, r"cell_size: 0.5 is outside the allowed range 2 to 2000 px"),
        ("cells", -1, r"cells: -1 is outside the allowed range"),
        ("jitter", float("nan"), r"jitter: nan is not a finite number"),
        ("color_rule", "median", r"color_rule: 'median' is not one of mean, paper"),
        ("lead_color", "red", r"lead_color: 'red' is not a colour; write it as #rrggbb"),
        ("local_sweeps", 2.5, r"local_sweeps: 2.5 is not a whole number"),
        ("border_lead", "yes", r"border_lead: 'yes' is not a boolean"),
    ],
)
def test_errors_name_parameter_value_and_range(name, value, message):
    with pytest.raises(ParamError, match=message):
        Params(**{name: value})


def test_unknown_parameter_is_named():
    with pytest.raises(ParamError, match="unknown parameter.*cell_sise"):
        Params.from_dict({"cell_sise": 3})
    with pytest.raises(ParamError, match="not valid JSON"):
        Params.from_json("{")


def test_colour_normalised():
    assert Params(lead_color="AABBCC").lead_color == "#aabbcc"
    assert Params(lead_color=(1.0, 0.0, 0.0)).lead_color == "#ff0000"


def test_cli_options_are_generated_from_the_schema():
    parser = build_parser()
    mosaic = parser._subparsers._group_actions[0].choices["mosaic"]
    options = {o for a in mosaic._actions for o in a.option_strings}
    for p in SCHEMA:
        flag = "--" + p.name.replace("_", "-")
        assert (flag in options) == (p.group != "animation"), flag


def test_public_api_listed():
    for name in vitrail.__all__:
        assert hasattr(vitrail, name)


def test_a_misspelt_parameter_is_a_param_error_with_a_suggestion():
    """Issue 16, item 9: ``Params(cell_sise=10)`` was a plain TypeError."""
    import vitrail

    with pytest.raises(
        vitrail.ParamError, match="unknown parameter.*cell_sise.*did you mean cell_size"
    ):
        vitrail.Params(cell_sise=10)
    with pytest.raises(vitrail.ParamError, match="did you mean cell_size"):
        vitrail.Params().replace(cell_sise=10)
    assert vitrail.Params(cell_size=10).cell_size == 10


def test_scaled_params_scale_every_length_in_pixels_and_the_cell_count():
    from vitrail import Params, scaled_params

    params = Params(cell_size=40.0, lead_width=4.0, lead_contrast=2.0, output_scale=3.0)
    small = scaled_params(params, 0.25)
    assert (small.cell_size, small.lead_width, small.lead_contrast) == (10.0, 1.0, 0.5)
    assert small.output_scale == 1.0 and small.cells == 0
    assert (
        small.replace(cell_size=40.0, lead_width=4.0, lead_contrast=2.0, output_scale=3.0) == params
    )
    # A cell count is per picture: a copy that shows a quarter of it gets a quarter.
    assert scaled_params(Params(cells=1000), 0.5, area=0.25).cells == 250
    # Lengths stay in their allowed range (cells of 2 px at the least).
    assert scaled_params(Params(cell_size=4.0), 0.1).cell_size == 2.0
    assert scaled_params(params, 1.0).cell_size == 40.0
    for scale, area in [(0.0, 1.0), (float("nan"), 1.0), (1.0, 0.0), (1.0, 1.5)]:
        with pytest.raises(vitrail.ParamError):
            scaled_params(params, scale, area)


def test_presets_are_valid_and_paper_is_the_papers_method():
    from vitrail import PRESETS, Params

    by_nick = {p.nick: p for p in PRESETS}
    assert by_nick["default"].params() == Params()
    paper = by_nick["paper"].params()
    assert (paper.color_rule, paper.detail, paper.relocation) == ("paper", 0.0, 0)
    assert len(by_nick) == len(PRESETS) and all(p.label and p.help for p in PRESETS)
