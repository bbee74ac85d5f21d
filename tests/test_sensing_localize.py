"""Localisation (Eqs. 9-10), presence detection, refinement and the localisation study."""

from __future__ import annotations

import numpy as np
import pytest

from isci.errors import InputError
from isci.scenario import default_scenario
from isci.sensing import LocateResult, SensingModel, localization_study
from isci.sensing.localize import Localizer
from isci.system import System

LEDS = [(0.7, 0.6), (2.2, 1.8), (1.5, 1.2), (2.5, 0.5)]
PDS = [(0.8, 0.6), (2.3, 1.8), (1.6, 1.2), (2.6, 0.5)]


def small(**over):
    d = {"room.length_m": 3.0, "room.width_m": 2.4, "leds.layout": "explicit",
         "leds.positions_m": [list(p) for p in LEDS], "sensing.pd_layout": "explicit",
         "sensing.pd_positions_m": [list(p) for p in PDS], "sensing.floor_element_m": 0.1, "user.patch_m": 0.1}
    d.update(over)
    return default_scenario().with_overrides(d)


@pytest.fixture(scope="module")
def paper_model():
    """The paper room at its default 0.1 m elements (K = 2500)."""
    system = System(default_scenario())
    return system, SensingModel(system)


@pytest.mark.parametrize("features", ["aggregate", "per-led"])
def test_noise_free_measurements_at_candidates_are_located_exactly(features):
    system = System(small(**{"sensing.features": features}))
    model = SensingModel(system)
    p = np.array([20.0, 45.0, 70.0, 33.0])
    assert model.n_features == (4 if features == "aggregate" else 16)
    meas = model.features_of(model.change_tensor(model.candidates_xy), p)  # continuous-position path
    res = model.localizer(p, refine="none").locate(meas)
    assert res.detected.all()
    np.testing.assert_array_equal(res.index, np.arange(model.K))
    np.testing.assert_array_equal(res.xy, model.candidates_xy)
    assert np.nanmax(res.loss) < 1e-24 * np.max(meas) ** 2 * 1e6


def test_kd_tree_argmin_equals_brute_force(paper_model):
    system, model = paper_model
    p = system.baseline_powers()
    loc = model.localizer(p)
    rng = np.random.default_rng(5)
    meas = model.measure_batch(rng.random((3000, 2)) * 5.0, p, rng)
    loss_t, idx_t = loc.nearest(meas)
    loss_b, idx_b = loc.brute_force(meas)
    np.testing.assert_array_equal(idx_t, idx_b)
    np.testing.assert_allclose(loss_t, loss_b, rtol=1e-9)
    # Eq. 9 by hand for the first measurement
    L = ((loc.table - meas[0]) ** 2).sum(axis=1)
    assert idx_t[0] == np.argmin(L)


def test_error_grows_with_the_noise_level():
    levels = [1e3, 3e7, 1e8, 2e8]  # sensing bandwidth, Hz: noise std ~ sqrt(B) and faster
    seeds = range(5)
    base = small()
    models = []
    for bw in levels:
        system = System(base.with_overrides({"sensing.sensing_bandwidth_hz": bw}))
        models.append((system, SensingModel(system)))
    err = np.zeros((len(seeds), len(levels)))
    for s in seeds:
        for n, (system, model) in enumerate(models):
            rng = np.random.default_rng(100 + s)
            xy = rng.random((300, 2)) * [3.0, 2.4]
            res = model.localizer(system.baseline_powers()).locate(model.measure_batch(xy, system.baseline_powers(), rng))
            d = np.linalg.norm(res.xy - xy, axis=1)
            err[s, n] = np.nanmean(d)
    mean = err.mean(axis=0)
    print("mean error per noise level [m]:", mean)
    assert np.all(np.diff(mean) > 0), mean
    assert np.all(err[:, -1] > err[:, 0]), err


@pytest.mark.parametrize("refine", ["quadratic", "weighted"])
@pytest.mark.parametrize("noisy", [False, True])
def test_refinement_lowers_the_mean_error_off_grid(paper_model, refine, noisy):
    system, model = paper_model
    p = system.baseline_powers()
    rng = np.random.default_rng(11)
    xy = rng.random((1000, 2)) * 5.0  # continuous positions: off the candidate grid
    if noisy:
        meas = model.measure_batch(xy, p, rng)
    else:
        meas = model.features_of(model.change_tensor(xy), p)
    plain = model.localizer(p, refine="none").locate(meas)
    ref = model.localizer(p, refine=refine).locate(meas)
    e0 = np.nanmean(np.linalg.norm(plain.xy - xy, axis=1))
    e1 = np.nanmean(np.linalg.norm(ref.xy - xy, axis=1))
    assert e1 < e0, (e0, e1)
    np.testing.assert_array_equal(ref.index, plain.index)  # refinement starts from the same argmin


@pytest.mark.parametrize("features", ["aggregate", "per-led"])
def test_false_alarm_rate_matches_the_chi_square_threshold(features):
    alpha = 0.01
    system = System(small(**{"sensing.features": features, "sensing.false_alarm_rate": alpha}))
    model = SensingModel(system)
    p = system.baseline_powers()
    n = 50_000
    res = model.localizer(p).locate(model.measure_batch(np.full((n, 2), np.nan), p, np.random.default_rng(2)))
    k = int(res.detected.sum())
    sd = np.sqrt(n * alpha * (1 - alpha))
    assert abs(k - n * alpha) < 5 * sd, (k, n * alpha)
    assert np.all(res.index[~res.detected] == -1) and np.isnan(res.xy[~res.detected]).all()
    # a person is always detected at the default noise
    rng = np.random.default_rng(3)
    present = model.localizer(p).locate(model.measure_batch(rng.random((500, 2)) * [3.0, 2.4], p, rng))
    assert present.detected.all()


def test_single_measurement_api_and_power_cache():
    system = System(small())
    model = SensingModel(system)
    p = system.baseline_powers()
    rng = np.random.default_rng(0)
    m = model.measure([1.2, 0.9], p, rng)
    assert m.shape == (model.n_features,)
    loc = model.localizer(p)
    assert model.localizer(p.copy()) is loc  # cached per power vector
    assert model.localizer(p * 0.5) is not loc
    r = loc.locate(m)  # one measurement: scalars, xy of shape (2,)
    assert isinstance(r, LocateResult) and r.xy.shape == (2,)
    assert type(r.detected) is bool and type(r.index) is int and type(r.loss) is float and r.detected
    assert np.linalg.norm(r.xy - [1.2, 0.9]) < 0.5
    rb = loc.locate(m[None, :])  # a batch of one stays a batch, with the same answer
    assert rb.xy.shape == (1, 2) and rb.detected.shape == (1,) and rb.index.shape == (1,) and rb.loss.shape == (1,)
    np.testing.assert_array_equal(rb.xy[0], r.xy)
    assert rb.index[0] == r.index and rb.loss[0] == r.loss and bool(rb.detected[0]) is r.detected
    r0 = loc.locate(np.zeros(model.n_features))  # nothing measured: not detected, NaN position, index -1
    assert r0.detected is False and r0.index == -1 and np.isnan(r0.loss) and r0.xy.shape == (2,)
    assert np.isnan(r0.xy).all()
    empty = model.measure(None, p, rng)
    assert empty.shape == (model.n_features,) and np.all(empty < 6 * model.null_sigma(p))  # noise only
    with pytest.raises(ValueError):
        loc.locate(np.zeros(model.n_features + 1))
    with pytest.raises(InputError):
        Localizer(model, p, refine="cubic")


def test_localization_study_section():
    system = System(small())
    out = localization_study(system, positions=200, seed=4)
    assert set(out) == {"positions", "candidates", "floor_element_m", "error_m", "detected_pct"}
    assert out["positions"] == 200 and out["candidates"] == 30 * 24 and out["floor_element_m"] == 0.1
    e = out["error_m"]
    assert 0 <= e["median"] <= e["p95"] <= e["max"] and e["mean"] <= e["max"]
    assert out["detected_pct"] == 100.0
    assert localization_study(system, positions=200, seed=4) == out  # reproducible from the seed
    inside = localization_study(system, positions=50, seed=4, only_receiving=True)
    assert inside["positions"] == 50
    for bad in (0, -5, 2.5):
        with pytest.raises(InputError):
            localization_study(system, positions=bad)


def test_no_user_detectability_scales_and_bisects():
    """lambda_k(P) = P^2 S_k / (a P + b): 0 with the LEDs off, x4 per doubling where thermal
    noise dominates (tiny P); the level the check proposes meets the 50 % rule and 0.9 of it
    does not."""
    from isci.sensing.localize import MIN_DETECTABLE_FRACTION, _noncentrality, presence_detectability

    system = System(small())
    model = SensingModel(system)
    lam0, thr = _noncentrality(model, 0.0)
    assert np.all(lam0 == 0) and thr > 0
    l1, _ = _noncentrality(model, 1e-6)
    l2, _ = _noncentrality(model, 2e-6)
    np.testing.assert_allclose(l2, 4 * l1, rtol=1e-3)
    d0 = presence_detectability(model, 0.0)
    assert d0["detectable_fraction_receiving"] == 0.0
    need = d0["level_needed_w"]
    assert need is not None and 0 < need <= system.scenario.leds.p_max_w
    assert presence_detectability(model, need)["detectable_fraction_receiving"] >= MIN_DETECTABLE_FRACTION
    assert presence_detectability(model, 0.9 * need)["detectable_fraction_receiving"] < MIN_DETECTABLE_FRACTION
    assert d0["level_all_w"] >= need


def test_sensing_model_refuses_dark_no_user_mode():
    sc = small(**{"leds.p_min_w": 0.0})
    with pytest.raises(InputError) as e:
        SensingModel(System(sc))
    assert e.value.field == "leds.p_min_w" and "dark" in e.value.rule
