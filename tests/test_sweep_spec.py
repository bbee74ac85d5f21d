"""Sweep specification, per-run seeds and row flattening (no worker processes)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from isci.errors import InputError
from isci.sweep.pipeline import flatten, run_one
from isci.sweep.report import describe, percentile_of
from isci.sweep.seeds import run_seeds
from isci.sweep.spec import SweepSpec, parse_param, parse_value


# ---------------------------------------------------------------------- --param parsing
@pytest.mark.parametrize(
    "text, expected",
    [
        ("sensing.floor_element_m=0.2,0.1,0.05", ("sensing.floor_element_m", [0.2, 0.1, 0.05])),
        ("leds.count=6,8", ("leds.count", [6, 8])),
        ("sensing.floor_element_m=0.2,1", ("sensing.floor_element_m", [0.2, 1.0])),  # one type per column
        ("noise.model=full,shot-limited", ("noise.model", ["full", "shot-limited"])),
        ("sensing.pd_offset_m=[0.1,0],[0,0.1]", ("sensing.pd_offset_m", [[0.1, 0], [0, 0.1]])),
    ],
)
def test_parse_param(text, expected):
    assert parse_param(text) == expected


@pytest.mark.parametrize(
    "text",
    ["sensing.floor_element_m", "=0.1", "sensing.floor_element_m=", "sensing.floor_element_m=0.1,,0.2",
     "a..b=1", "leds.seed=1,2", "seed=3", "leds.layout=random", "x=nan", "x=1,1", "x=[1,2", "x=1,abc"],
)
def test_parse_param_rejects(text):
    with pytest.raises(InputError):
        parse_param(text)


def test_parse_value_types():
    assert parse_value("3") == 3 and isinstance(parse_value("3"), int)
    assert parse_value("true") is True
    assert parse_value("shadow") == "shadow"
    with pytest.raises(InputError):
        parse_value("inf")


# ---------------------------------------------------------------------- spec validation
def test_unknown_field_and_bad_value_fail_before_running():
    with pytest.raises(InputError, match="unknown"):
        SweepSpec.build(None, 2, params=["sensing.no_such_field=1,2"])
    with pytest.raises(InputError):
        SweepSpec.build(None, 2, params=["nosection.x=1"])
    with pytest.raises(InputError):  # gt=0 violated by the second value
        SweepSpec.build(None, 2, params=["sensing.floor_element_m=0.1,-0.1"])
    with pytest.raises(InputError):
        SweepSpec.build(None, 0)
    with pytest.raises(InputError):
        SweepSpec.build(None, 2, params=["leds.count=6", "leds.count=8"])
    with pytest.raises(InputError):
        SweepSpec.build(None, 2, pipeline="nope")


def test_run_id_layout_major_and_combination_order():
    spec = SweepSpec.build(None, 3, params=["leds.count=6,8", "sensing.floor_element_m=0.2,0.1,0.05"])
    assert spec.n_combos == 6 and spec.n_runs == 18
    combos = list(itertools.product([6, 8], [0.2, 0.1, 0.05]))  # last parameter fastest
    for rid in range(spec.n_runs):
        t = spec.task(rid)
        assert (t.layout_index, t.combo_index) == (rid // 6, rid % 6)
        assert (t.params["leds.count"], t.params["sensing.floor_element_m"]) == combos[t.combo_index]
    for bad in (-1, 18, 2.0, True):
        with pytest.raises(InputError):
            spec.task(bad)


@settings(max_examples=40, deadline=None)
@given(layouts=st.integers(1, 30), sizes=st.lists(st.integers(1, 4), max_size=3))
def test_run_ids_are_a_bijection(layouts, sizes):
    params = [(f"p{i}", list(range(n))) for i, n in enumerate(sizes)]
    spec = SweepSpec(scenario={}, layouts=layouts, params=params)
    pairs = {(spec.task(i).layout_index, spec.task(i).combo_index) for i in range(spec.n_runs)}
    assert len(pairs) == spec.n_runs == layouts * int(np.prod(sizes or [1]))
    assert pairs == set(itertools.product(range(layouts), range(spec.n_combos)))


def test_growing_layouts_keeps_run_ids():
    a = SweepSpec.build(None, 3, params=["leds.count=6,8"])
    b = SweepSpec.build(None, 5, params=["leds.count=6,8"])
    assert a.same_sweep(b)
    for rid in range(a.n_runs):
        assert a.task(rid) == b.task(rid)


def test_spec_json_round_trip():
    a = SweepSpec.build(None, 4, seed=9, params=["sensing.pd_offset_m=[0.1,0],[0,0.1]"], pipeline="stand-in")
    b = SweepSpec.from_json_dict(a.to_json_dict())
    assert a.same_sweep(b) and b.layouts == 4 and b.combo_params(1) == {"sensing.pd_offset_m": [0, 0.1]}


# ---------------------------------------------------------------------- seeds
def test_seeds_are_seedsequence_of_sweep_seed_and_layout():
    # independent derivation from the documented recipe
    words = np.random.SeedSequence([42, 7]).generate_state(2, dtype=np.uint32)
    assert run_seeds(42, 7) == {"leds_seed": int(words[0]), "run_seed": int(words[1])}


def test_seeds_distinct_across_layouts_and_sweeps():
    seeds = [run_seeds(0, k)["leds_seed"] for k in range(2000)]
    assert len(set(seeds)) == len(seeds)
    assert run_seeds(0, 5) != run_seeds(1, 5)


def test_runs_of_one_layout_share_layout_and_noise():
    """Common random numbers: combinations of one layout get the same seeds."""
    spec = SweepSpec.build(None, 2, seed=3, params=["sensing.floor_element_m=0.2,0.1"], pipeline="stand-in")
    r0, r1, r2 = (run_one(spec, i) for i in range(3))
    assert (r0["leds_seed"], r0["run_seed"]) == (r1["leds_seed"], r1["run_seed"])
    assert r0["leds_seed"] != r2["leds_seed"]
    if r0["status"] != "error":
        # the stand-in's layout statistics do not depend on the parameter; its scaled metric
        # is floor_element_m * (1 + z^2) with the same z, so the ratio is exactly 2
        assert r0["mean_nn_distance_m"] == r1["mean_nn_distance_m"]
        assert r0["scaled_metric_m"] / r1["scaled_metric_m"] == pytest.approx(2.0, rel=1e-12)


def test_run_one_layout_is_the_seeded_random_layout():
    """The run's scenario draws its LEDs from leds.seed = the derived seed (Scenario.led_xy)."""
    from isci.scenario import default_scenario
    from isci.sweep.pipeline import run_scenario

    spec = SweepSpec.build(None, 3, seed=11, pipeline="stand-in")
    sc, ident = run_scenario(spec, 2)
    s = run_seeds(11, 2)
    assert ident["leds_seed"] == s["leds_seed"] == sc.leds.seed and sc.seed == s["run_seed"]
    base = default_scenario()
    lo, L = base.leds.wall_margin_m, base.room.length_m
    expected = lo + np.random.default_rng(s["leds_seed"]).random((base.leds.count, 2)) * (L - 2 * lo)
    np.testing.assert_array_equal(sc.led_xy(), expected)


def test_failing_run_is_a_row():
    spec = SweepSpec.build(None, 1, pipeline="stand-in")

    def boom(sc):
        raise ValueError("no\nluck")

    row = run_one(spec, 0, pipeline=boom)
    assert row["status"] == "error" and row["reason"] == "ValueError: no luck"
    assert row["run_id"] == 0 and "leds_seed" in row


# ---------------------------------------------------------------------- flattening
def test_flatten_names_and_units():
    nested = {
        "receiving": {"points": 10, "snr_db": {"min": 1.0, "var_db2": 2.0}, "illuminance_lx": {"mean": 500.0},
                      "u0": 0.5},
        "error_m": {"mean": 0.1, "p95": 0.3},
        "uniformity_improvement_pct": {"snr_db_var": 57.0},
        "powers_w": [1.0, 2.0],
        "flag": np.bool_(True),
        "count": np.int64(3),
    }
    assert flatten(nested) == {
        "receiving_points": 10,
        "receiving_snr_min_db": 1.0,
        "receiving_snr_db_var_db2": 2.0,
        "receiving_illuminance_mean_lx": 500.0,
        "receiving_u0": 0.5,
        "error_mean_m": 0.1,
        "error_p95_m": 0.3,
        "uniformity_improvement_snr_db_var_pct": 57.0,
        "flag": True,
        "count": 3,
    }


# ---------------------------------------------------------------------- report statistics
def test_percentile_of_mid_rank():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    assert percentile_of(x, 0.0) == 0.0
    assert percentile_of(x, 5.0) == 100.0
    assert percentile_of(x, 2.5) == 50.0
    assert percentile_of(x, 2.0) == pytest.approx(100 * 1.5 / 4)
    assert percentile_of(np.full(5, 7.0), 7.0) == 50.0
    assert percentile_of(np.array([np.nan]), 1.0) is None


def test_describe_by_hand():
    d = describe(np.array([4.0, 1.0, 3.0, 2.0, 5.0, np.nan]))
    # sorted 1..5: median 3; linear percentiles q25 = 2, q75 = 4, p05 = 1.2, p95 = 4.8
    assert d["n"] == 5 and d["median"] == 3.0 and d["q25"] == 2.0 and d["q75"] == 4.0 and d["iqr"] == 2.0
    assert d["p05"] == pytest.approx(1.2) and d["p95"] == pytest.approx(4.8) and d["mean"] == 3.0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=1, max_size=6, unique=True))
def test_parse_param_round_trips_floats(values):
    name, parsed = parse_param("sensing.floor_element_m=" + ",".join(repr(v) for v in values))
    assert name == "sensing.floor_element_m" and parsed == [float(v) for v in values]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=50),
       st.sampled_from([0.0, 1e-13, 1e-3]))
def test_bin_edges_cover_the_data_and_are_increasing(values, jitter):
    """Edges are finite, strictly increasing and contain every value -- also for a metric
    pinned at a bound up to round-off (the case that broke numpy's automatic bins)."""
    from isci.sweep.report import bin_edges

    x = np.array(values + [values[0] * (1 + jitter)])
    e = bin_edges(x)
    assert np.all(np.isfinite(e)) and np.all(np.diff(e) > 0)
    assert e[0] <= x.min() and e[-1] >= x.max()
    counts, _ = np.histogram(x, bins=e)
    assert counts.sum() == x.size
