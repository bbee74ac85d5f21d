"""Scenario files: defaults, round trips, and one-line errors for bad input."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from isci.errors import InputError
from isci.scenario import Scenario, default_scenario, default_scenario_text, load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]


def test_paper_defaults_match_parameters_md(paper):
    assert (paper.room.length_m, paper.room.width_m, paper.room.height_m) == (5.0, 5.0, 3.0)
    assert paper.room.h_m == pytest.approx(2.15)
    assert paper.leds.m == pytest.approx(1.0)
    assert len(paper.led_xy()) == 8 and len(paper.pd_xy()) == 8
    assert (paper.leds.p_min_w, paper.leds.p_max_w) == (10.0, 80.0)
    assert paper.leds.p_fixed_w * 8 == pytest.approx(361.6)
    # eta is calibrated (paper.toml, test_fit_layout): I(0)/P = (m + 1) eta / (2 pi) = eta / pi
    assert paper.leds.intensity_per_watt_cd == pytest.approx(paper.leds.eta_lm_per_w / math.pi)
    # parameters.md's 114.7 lm/W gives Komine's 36.5 cd/W
    assert paper.with_overrides({"leds.eta_lm_per_w": 114.7}).leds.intensity_per_watt_cd == pytest.approx(36.5, rel=2e-3)
    assert paper.noise.model == "shot-limited"
    assert (paper.modes.e_min_u, paper.modes.e_max_u, paper.modes.e_min_e, paper.modes.e_max_e) == (300, 1500, 800, 2000)


def test_toml_round_trip(tmp_path, paper):
    f = tmp_path / "s.toml"
    paper.to_toml(f)
    again = load_scenario(f)
    assert again == paper
    np.testing.assert_array_equal(again.led_xy(), paper.led_xy())


def test_random_layout_is_seeded_and_inside(paper):
    rnd = {"leds.layout": "random", "leds.positions_m": None, "leds.count": 8, "leds.wall_margin_m": 0.25}
    a = paper.with_overrides({**rnd, "leds.seed": 3}).led_xy()
    b = paper.with_overrides({**rnd, "leds.seed": 3}).led_xy()
    c = paper.with_overrides({**rnd, "leds.seed": 4}).led_xy()
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == (8, 2)
    assert np.all((a >= 0.25) & (a <= 5 - 0.25))


def test_rng_streams_are_independent_and_reproducible(paper):
    x1 = paper.rng("noise").random(4)
    x2 = paper.rng("noise").random(4)
    y = paper.rng("trajectory").random(4)
    np.testing.assert_array_equal(x1, x2)
    assert not np.array_equal(x1, y)


def _with(section, key, value, base=None):
    d = tomllib.loads(default_scenario_text()) if base is None else base
    d.setdefault(section, {})[key] = value
    return d


@pytest.mark.parametrize(
    "section,key,value,field,rule",
    [
        ("room", "foo", 1, "room.foo", "unknown key"),
        ("leds", "p_min_w", -1.0, "leds.p_min_w", "greater than or equal to 0"),
        ("leds", "p_min_w", 90.0, "leds.p_min_w", "<= leds.p_max_w"),
        ("leds", "p_fixed_w", 5.0, "leds.p_fixed_w", "must lie in [p_min_w, p_max_w]"),
        ("receiver", "fov_deg", 0.0, "receiver.fov_deg", "greater than or equal to 1"),
        ("receiver", "fov_deg", 91.0, "receiver.fov_deg", "less than or equal to 90"),
        ("sensing", "fov_deg", 120.0, "sensing.fov_deg", "less than or equal to 90"),
        ("leds", "semi_angle_deg", 90.0, "leds.semi_angle_deg", "less than 90"),
        ("noise", "model", "quantum", "noise.model", "'full' or 'shot-limited'"),
        ("room", "h_below_ceiling_m", 3.5, "room.h_below_ceiling_m", "between the floor and the ceiling"),
        ("modes", "e_min_u", 2000.0, "modes.e_min_u", "<= modes.e_max_u"),
    ],
)
def test_bad_fields_give_one_line(section, key, value, field, rule):
    with pytest.raises(InputError) as ei:
        scenario_from_dict(_with(section, key, value))
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(field), msg
    assert rule in msg
    assert repr(value) in msg or str(value) in msg


def test_led_outside_room_is_named():
    d = tomllib.loads(default_scenario_text())
    d["leds"] = {**d["leds"], "layout": "explicit", "positions_m": [[1, 1], [2, 6], [3, 1]]}
    for k in ("count", "seed", "wall_margin_m"):
        d["leds"].pop(k, None)
    with pytest.raises(InputError, match=r"^leds\.positions_m\[1\] = \(2\.0, 6\.0\): position must lie inside the room"):
        scenario_from_dict(d)


def test_pd_offset_pushing_outside_is_named():
    d = tomllib.loads(default_scenario_text())
    d["sensing"]["pd_offset_m"] = [6.0, 0.0]
    with pytest.raises(InputError, match=r"^sensing\.pd_offset_m\[0\]"):
        scenario_from_dict(d)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[room\nlength_m = 5")
    with pytest.raises(InputError, match="malformed TOML"):
        load_scenario(bad)


def test_komine_room_is_expressible():
    sc = load_scenario(ROOT / "examples" / "komine2004.toml")
    assert sc.leds.m == pytest.approx(-math.log(2) / math.log(math.cos(math.radians(70))))
    assert sc.leds.intensity_per_watt_cd * sc.leds.p_fixed_w == pytest.approx(3600 * 0.73)
    assert sc.room.receiver_z_m == 0.85 and sc.noise.model == "full"


def test_with_overrides_validates(paper):
    assert paper.with_overrides({"sensing.floor_element_m": 0.2}).sensing.floor_element_m == 0.2
    with pytest.raises(InputError, match="unknown"):
        paper.with_overrides({"sensing.nope": 1})
    with pytest.raises(InputError, match="unknown"):
        paper.with_overrides({"nosection.x": 1})


def test_units_cover_every_field(paper):
    u = paper.units()
    assert u["room.length_m"] == "m" and u["leds.p_max_w"] == "W" and u["modes.e_min_u"] == "lx"
    assert u["receiver.fov_deg"] == "deg" and u["sensing.sensing_bandwidth_hz"] == "Hz"
    for sec, model in Scenario.model_fields.items():
        if hasattr(model.annotation, "model_fields"):
            for f in model.annotation.model_fields:
                assert f"{sec}.{f}" in u
    # the optional section and the list of tables are listed by their fields too
    assert u["office.task_lx"] == "lx" and u["office.hold_s"] == "s" and "office" not in u
    assert u["faults[].start_s"] == "s" and u["faults[].gain_pct"] == "%" and "faults" not in u


@given(st.sampled_from(["room.length_m", "room.width_m", "leds.p_max_w", "receiver.area_m2",
                        "receiver.grid_spacing_m", "sensing.floor_element_m", "user.height_m"]),
       st.floats(max_value=0.0, allow_nan=False, allow_infinity=False))
@settings(max_examples=60, deadline=None)
def test_nonpositive_values_rejected_with_field_name(field, value):
    with pytest.raises(InputError) as ei:
        default_scenario().with_overrides({field: value})
    assert str(ei.value).startswith(field) and "\n" not in str(ei.value)


@given(st.floats(allow_nan=True, allow_infinity=True))
@settings(max_examples=60, deadline=None)
def test_any_reflectivity_is_validated(value):
    ok = 0 <= value <= 1 and (value == 0 or value >= 1e-30)  # issue 9: no vanishing magnitudes
    try:
        sc = default_scenario().with_overrides({"sensing.floor_reflectivity": value})
        assert ok and sc.sensing.floor_reflectivity == value
    except InputError as err:
        assert not ok
        assert str(err).startswith("sensing.floor_reflectivity")
