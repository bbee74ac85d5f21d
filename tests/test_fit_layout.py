"""Layout recovery (isci.reporting.fit_layout): the distance, the search and its TOML output."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from isci.errors import InputError
from isci.reporting.fit_layout import PAPER_BASELINE, VAR_WEIGHT, fit_layout, layout_distance, leds_toml_lines
from isci.scenario import default_scenario, scenario_from_dict


def test_distance_by_hand():
    assert layout_distance(dict(PAPER_BASELINE)) == 0.0
    s = dict(PAPER_BASELINE, ref_above_avg_pct=60.85, mec_below_dev_pct=4.0, mec_var_db2=1.49)
    assert layout_distance(s) == pytest.approx(3.0**2 + 4.0**2 + VAR_WEIGHT * 0.5**2)  # 9 + 16 + 25
    assert layout_distance(dict(PAPER_BASELINE, mic_above_avg_pct=None)) == float("inf")


@pytest.fixture(scope="module")
def small_fit():
    sc = default_scenario().with_overrides({"receiver.grid_spacing_m": 0.2})
    return sc, fit_layout(sc, count=6, seed_start=10, screen_spacing_m=0.25, top=3, progress=False)


def test_search_picks_best_feasible_confirmed(small_fit):
    sc, res = small_fit
    assert 10 <= res.seed < 16 and len(res.positions_m) == 8
    feas = [c for c in res.confirmed if c["feasible"]]
    assert res.distance == min(c["distance"] for c in feas)
    assert layout_distance(res.stats) == pytest.approx(res.distance)
    # the layout is the scenario generator's draw for that seed
    d = sc.to_dict()
    d["leds"].pop("positions_m", None)
    d["leds"].update(layout="random", seed=res.seed, count=8, wall_margin_m=0.25)
    np.testing.assert_allclose(scenario_from_dict(d).led_xy(), res.positions_m, atol=1e-4)


def test_toml_lines_load_as_explicit_layout(small_fit):
    sc, res = small_fit
    leds = tomllib.loads("\n".join(leds_toml_lines(res)))
    assert leds["layout"] == "explicit"
    d = sc.to_dict()
    for k in ("count", "seed", "wall_margin_m"):
        d["leds"].pop(k, None)
    d["leds"].update(leds)
    np.testing.assert_allclose(scenario_from_dict(d).led_xy(), res.positions_m)


@pytest.mark.parametrize("kw, field", [({"count": 0}, "--count"), ({"seed_start": -1}, "--seed-start"),
                                       ({"top": 0}, "--top")])
def test_bad_arguments(kw, field):
    args = {"count": 2, "seed_start": 0, "top": 1} | kw
    with pytest.raises(InputError, match=field):
        fit_layout(default_scenario(), args["count"], args["seed_start"], top=args["top"], progress=False)
