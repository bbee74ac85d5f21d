"""The SNR-dB-variance uniformity objective (issue 9 item 7, "What must hold" 5).

Every value is recomputed through the System (``snr``, ``illuminance``) or by an independent
solver (scipy SLSQP), never taken from the optimiser's own bookkeeping.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from isci.optimize import max_violation, modes_section, solve_modes, solve_problem, system_problems
from isci.optimize.uniformity_db import snr_db_and_jacobian, snr_db_variance
from isci.physics.noise import NoiseParams
from isci.scenario import default_scenario, load_scenario
from isci.system import System

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.toml"))

PINNED = {  # the pinned layout of tests/test_optimize_modes.py
    "leds.layout": "explicit",
    "leds.positions_m": [[3.4638, 0.4187], [1.5239, 3.0548], [4.2167, 1.3066], [1.3424, 3.8906],
                         [1.2719, 3.5324], [3.1114, 4.2706], [4.2213, 2.0165], [3.8706, 2.7486]],
    "leds.eta_lm_per_w": 114.7,
    "modes.snr_threshold_db": None,
}
SQUARE = {"leds.layout": "explicit", "leds.positions_m": [[1.5, 1.5], [3.5, 1.5], [3.5, 3.5], [1.5, 3.5]],
          "leds.count": None, "modes.snr_threshold_db": 60.0}
RANDOM = {"leds.layout": "random", "leds.positions_m": None, "leds.count": 8, "leds.eta_lm_per_w": 114.7}


def _var_db_I(system: System, p) -> float:
    """The reported metric, recomputed: variance over I of 10 log10 System.snr, dB^2."""
    s = system.snr(p)[system.masks["receiving"]]
    return float(np.var(10 * np.log10(s)))


def _scenarios():
    """Every scenario family the test suite solves modes on, plus every file in examples/."""
    base = default_scenario()
    out = {
        "paper": base,
        "paper 0.1 m": base.with_overrides({"receiver.grid_spacing_m": 0.1}),
        "paper full noise": base.with_overrides({"receiver.grid_spacing_m": 0.1, "noise.model": "full",
                                                 "modes.snr_threshold_db": 66.0}),
        "paper eta 114.7": base.with_overrides({"receiver.grid_spacing_m": 0.1, "leds.eta_lm_per_w": 114.7}),
        "paper p_min 1 W": base.with_overrides({"receiver.grid_spacing_m": 0.1, "leds.p_min_w": 1.0}),
        "pinned": base.with_overrides({**PINNED, "receiver.grid_spacing_m": 0.1}),
        "pinned full": base.with_overrides({**PINNED, "receiver.grid_spacing_m": 0.1, "noise.model": "full",
                                            "modes.snr_threshold_db": 70.0}),
        "square": base.with_overrides({**SQUARE, "receiver.grid_spacing_m": 0.1}),
        "e_min_u 1000 lx": base.with_overrides({"receiver.grid_spacing_m": 0.1, "modes.e_min_u": 1000.0,
                                                "modes.e_max_u": 2500.0}),
    }
    for seed in (1, 2, 3, 4, 7, 8, 10, 14):
        out[f"random seed {seed}"] = base.with_overrides({**RANDOM, "leds.seed": seed, "receiver.grid_spacing_m": 0.1})
    for f in EXAMPLES:
        sc = load_scenario(f)
        out[f"examples/{f.name}"] = sc
        other = "shot-limited" if sc.noise.model == "full" else "full"
        ov = {"noise.model": other}
        if other == "full":
            ov["modes.snr_threshold_db"] = 60.0
        out[f"examples/{f.name} {other}"] = sc.with_overrides(ov)
    return out


SCENARIOS = _scenarios()


@pytest.fixture(scope="module")
def paper():
    s = System(default_scenario())
    return (s, solve_modes(s, uniformity_objective="linear_snr_variance"),
            solve_modes(s, uniformity_objective="snr_db_variance"))


@pytest.mark.parametrize("model", ["shot-limited", "full"])
def test_jacobian_matches_central_differences(model):
    rng = np.random.default_rng(3)
    H = rng.uniform(1e-7, 1e-5, (50, 6))
    p = rng.uniform(5, 60, 6)
    noise = NoiseParams.from_scenario(default_scenario()).with_model(model)
    g, J = snr_db_and_jacobian(H, p, noise)
    for i in range(6):
        h = 1e-4 * p[i]
        e = np.zeros(6)
        e[i] = h
        fd = (snr_db_and_jacobian(H, p + e, noise)[0] - snr_db_and_jacobian(H, p - e, noise)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-6)
    # shot-limited: g = const + 10 log10(H p), so J p = 10 / ln 10 at every row (Euler, degree 0 in log)
    if model == "shot-limited":
        np.testing.assert_allclose(J @ p, 10 / np.log(10), rtol=1e-12)


def test_objective_is_the_reported_metric(paper):
    s, _, res = paper
    I = s.masks["receiving"]
    p = res["uniformity"].powers_w
    assert snr_db_variance(s.gain[I], p, s.noise) == pytest.approx(_var_db_I(s, p), rel=1e-12)
    assert res["uniformity"].objective == pytest.approx(s.region_metrics(p)["receiving"]["snr_db"]["var_db2"],
                                                        rel=1e-12)


def test_linear_objective_is_the_untouched_qp(paper):
    """``linear_snr_variance`` is the paper's QP, bit for bit, and its JSON has no new keys."""
    s, qp, _ = paper
    ref = solve_problem(system_problems(s)["uniformity"], "uniformity", "auto", 1e-6, s.noise, "the receiving plane")
    np.testing.assert_array_equal(qp["uniformity"].powers_w, ref.powers_w)
    assert qp["uniformity"].objective == ref.objective
    d = qp["uniformity"].to_dict()
    assert d["objective_unit"] == "1 (linear SNR^2)" and "refinement" not in d
    assert modes_section(s, qp)["uniformity_objective"] == "linear_snr_variance"


def test_paper_db_objective_not_worse_than_qp_and_feasible(paper):
    """What must hold 5 (paper): the new objective's SNR variance on I <= the QP's; every
    illuminance row of I and every power bound holds (recomputed with System.illuminance)."""
    s, qp, res = paper
    sc = s.scenario
    u, q = res["uniformity"], qp["uniformity"]
    assert type(sc.modes).model_fields["uniformity_objective"].default == "snr_db_variance"  # the default
    assert sc.modes.uniformity_objective == "linear_snr_variance"  # the paper scenario: the paper's QP
    assert u.status == "optimal"
    v_new, v_qp = _var_db_I(s, u.powers_w), _var_db_I(s, q.powers_w)
    assert v_new < v_qp  # strictly better on the paper scenario (0.733 vs 0.795 dB^2 when written)
    e = s.illuminance(u.powers_w)[s.masks["receiving"]]
    assert e.min() >= sc.modes.e_min_u * (1 - 1e-6) and e.max() <= sc.modes.e_max_u * (1 + 1e-6)
    assert np.all(u.powers_w >= sc.leds.p_min_w - 1e-9) and np.all(u.powers_w <= sc.leds.p_max_w + 1e-9)
    sec = modes_section(s, res)
    base = s.region_metrics(s.baseline_powers())["receiving"]["snr_db"]["var_db2"]
    assert sec["uniformity_improvement_pct"]["snr_db_var"] == pytest.approx(100 * (1 - v_new / base), rel=1e-9)
    d = u.to_dict()
    assert d["objective_unit"] == "dB^2" and d["uniformity_objective"] == "snr_db_variance"
    assert d["refinement"]["qp_snr_db_var_db2"] == pytest.approx(v_qp, rel=1e-12)


def test_scp_matches_an_independent_nlp_solver():
    """scipy SLSQP (exact gradient, every row of a coarse grid, started from the QP and from
    five other feasible points) finds no lower SNR-dB variance than the SCP result."""
    from scipy.optimize import LinearConstraint, minimize

    s = System(default_scenario().with_overrides({"receiver.grid_spacing_m": 0.25}))
    sc = s.scenario
    I = s.masks["receiving"]
    H, E = s.gain[I], s.illum_per_w[I]
    ours = _var_db_I(s, solve_modes(s, uniformity_objective="snr_db_variance")["uniformity"].powers_w)
    qp = solve_modes(s, uniformity_objective="linear_snr_variance")["uniformity"].powers_w

    def fun(p):
        g, J = snr_db_and_jacobian(H, p, s.noise)
        gc = g - g.mean()
        return float(np.mean(gc**2)), 2 * (J - J.mean(axis=0)).T @ gc / len(g)

    con = LinearConstraint(E, sc.modes.e_min_u, sc.modes.e_max_u)
    bounds = [(sc.leds.p_min_w, sc.leds.p_max_w)] * s.n_leds
    rng = np.random.default_rng(0)
    starts = [qp] + [np.clip(qp * rng.uniform(0.8, 1.6, s.n_leds), sc.leds.p_min_w, sc.leds.p_max_w)
                     for _ in range(5)]
    best = np.inf
    for x0 in starts:
        r = minimize(fun, x0, jac=True, method="SLSQP", bounds=bounds, constraints=[con],
                     options={"ftol": 1e-14, "maxiter": 500})
        e = E @ r.x
        if e.min() >= sc.modes.e_min_u * (1 - 1e-7) and e.max() <= sc.modes.e_max_u * (1 + 1e-7):
            best = min(best, _var_db_I(s, r.x))
    assert np.isfinite(best)
    assert ours <= best * (1 + 1e-6)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_never_worse_than_qp_nor_a_feasible_baseline(name):
    """What must hold 5 (every scenario of the test suite and examples/*.toml): the SNR-dB
    objective's variance on I is <= the QP's, and the improvement over the baseline is >= 0
    whenever the baseline meets the uniformity bounds (ties within 1e-12 relative are
    floating-point round-off of the scale-invariant shot-limited dB variance)."""
    s = System(SCENARIOS[name])
    new = solve_modes(s, uniformity_objective="snr_db_variance")
    qp = solve_modes(s, uniformity_objective="linear_snr_variance")
    u, q = new["uniformity"], qp["uniformity"]
    if q.status != "optimal":  # infeasible QP: the fallback is returned unchanged
        np.testing.assert_array_equal(u.powers_w, q.powers_w)
        return
    prob = system_problems(s)["uniformity"]
    assert max_violation(prob, u.powers_w) <= 1e-6
    v_new, v_qp = _var_db_I(s, u.powers_w), _var_db_I(s, q.powers_w)
    assert v_new <= v_qp * (1 + 1e-12)
    base = s.baseline_powers()
    if max_violation(prob, base) <= 0:
        v_b = _var_db_I(s, base)
        assert v_new <= v_b * (1 + 1e-12)
        imp = modes_section(s, new)["uniformity_improvement_pct"]["snr_db_var"]
        assert imp >= -1e-9


def test_komine_room_qp_gets_worse_new_objective_does_not():
    """The issue's example: in the Komine room (full noise model) the QP lowers every power and
    the dB variance gets worse than the baseline; the new objective never does."""
    f = [x for x in EXAMPLES if x.name == "komine2004.toml"]
    if not f:
        pytest.skip("examples/komine2004.toml absent")
    s = System(load_scenario(f[0]))
    qp = modes_section(s, solve_modes(s, uniformity_objective="linear_snr_variance"))
    new = modes_section(s, solve_modes(s))
    assert qp["uniformity_improvement_pct"]["snr_db_var"] < 0
    assert new["uniformity_improvement_pct"]["snr_db_var"] >= 0


def test_scenario_field_selects_the_objective_and_rejects_others():
    from isci.errors import InputError
    from isci.scenario import scenario_from_dict

    sc = default_scenario().with_overrides({"receiver.grid_spacing_m": 0.1,
                                            "modes.uniformity_objective": "linear_snr_variance"})
    s = System(sc)
    assert "refinement" not in solve_modes(s)["uniformity"].to_dict()
    d = default_scenario().to_dict()
    d["modes"]["uniformity_objective"] = "variance"
    with pytest.raises((InputError, ValueError)):
        scenario_from_dict(d)
