"""Pure optimisation functions: Q reduction, analytic optima, independent solvers, constraint
generation on a large grid, verification (issue 4, items 2 and the constraint-generation proof)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from isci.errors import SolverError
from isci.optimize import (
    enhanced_problem,
    max_violation,
    solve_enhanced,
    solve_full,
    solve_grid,
    solve_problem,
    solve_uniformity,
    system_problems,
    uniformity_problem,
    variance_matrix,
)
from isci.optimize import solvers as solvers_mod
from isci.scenario import default_scenario
from isci.system import System


# ----------------------------------------------------------------------------- Q = A^T M A / L
def test_variance_matrix_matches_explicit_centering_matrix_and_np_var():
    rng = np.random.default_rng(1)
    A = rng.random((300, 6))
    L = A.shape[0]
    Mc = np.eye(L) - np.ones((L, L)) / L  # the paper's M, formed here only for this small check
    np.testing.assert_allclose(variance_matrix(A, chunk=64), A.T @ Mc @ A / L, rtol=1e-12, atol=1e-14)
    for _ in range(5):
        p = rng.random(6)
        assert p @ variance_matrix(A) @ p == pytest.approx(np.var(A @ p), rel=1e-12)


def test_variance_matrix_is_psd_and_kills_constant_response():
    rng = np.random.default_rng(2)
    B = rng.random((500, 4))
    A = np.column_stack([B, B[:, :1] * 0 + 3.0])  # a column with constant response
    Q = variance_matrix(A)
    assert np.linalg.eigvalsh(Q).min() > -1e-12
    e = np.zeros(5)
    e[-1] = 1.0
    assert e @ Q @ e == pytest.approx(0.0, abs=1e-12)


# ----------------------------------------------------------------------------- analytic optima
def _one_led(L=50, seed=0):
    rng = np.random.default_rng(seed)
    e = 5.0 + 20.0 * rng.random((L, 1))  # lx/W
    h = 1e-7 * (1.0 + rng.random((L, 1)))  # W/W
    return e, h


@pytest.mark.parametrize("e_min", [3.0, 100.0, 300.0])
def test_single_led_uniformity_is_the_smallest_power_meeting_e_min(e_min):
    """M = 1: var(a p) = p^2 var(a) grows with p, so p* = max(p_min, E_min / min e)."""
    e, _ = _one_led()
    r = solve_uniformity(e, e, e_min, 1e6, 1.0, 80.0)
    assert r.status == "optimal"
    assert r.powers_w[0] == pytest.approx(max(1.0, e_min / e.min()), rel=1e-7)


def test_single_led_enhanced_is_the_largest_of_three_lower_bounds():
    """M = 1: p* = max(p_min, E_min / min e, P_r,req / min h)."""
    e, h = _one_led(seed=3)
    for pr_min in (1e-7, 3e-6):
        r = solve_enhanced(e, h, pr_min, 200.0, 1e6, 1.0, 80.0)
        assert r.status == "optimal"
        assert r.powers_w[0] == pytest.approx(max(1.0, 200.0 / e.min(), pr_min / h.min()), rel=1e-7)


def test_single_led_enhanced_infeasible_when_upper_bound_below_forced_minimum():
    e, h = _one_led(seed=4)
    r = solve_enhanced(e, h, 0.0, 10.0, 11.0, 0.1, 80.0)  # max/min of e is > 1.1
    assert r.status == "infeasible" and r.fallback
    assert r.diagnosis["conflict"] == "joint"


# ----------------------------------------------------------------------------- independent solvers
def _layout_systems(max_seed=14):
    out = []
    for seed in range(max_seed):
        s = System(default_scenario().with_overrides({
            "leds.layout": "random", "leds.positions_m": None, "leds.count": 8, "leds.seed": seed,
            "leds.wall_margin_m": 0.25, "receiver.grid_spacing_m": 0.1}))
        probs = system_problems(s)
        out.append((seed, s, probs))
    return out


@pytest.fixture(scope="module")
def layouts():
    return _layout_systems()


def test_qp_and_lp_agree_with_a_second_solver_on_random_layouts(layouts):
    """Mode solvers (constraint generation, DAQP) vs an interior point solver (Clarabel) on every
    row at once: objectives to 1e-6 relative; QP powers too (Q is positive definite: unique)."""
    agreed = {"uniformity": 0, "enhanced": 0}
    for seed, s, probs in layouts:
        for mode, backend in (("uniformity", "daqp"), ("enhanced", "daqp")):
            prob = probs[mode]
            r = solve_problem(prob, mode, backend)
            ref = solve_full(prob, "clarabel")
            assert (r.status == "optimal") == (ref.status == "optimal"), (seed, mode)
            if r.status != "optimal":
                continue
            assert r.objective == pytest.approx(ref.objective, rel=1e-6), (seed, mode)
            if mode == "uniformity":
                assert np.linalg.eigvalsh(prob.Q).min() > 0
                np.testing.assert_allclose(r.powers_w, ref.p, rtol=1e-5, atol=1e-5 * prob.p_hi.max())
            agreed[mode] += 1
        if min(agreed.values()) >= 5:
            break
    assert min(agreed.values()) >= 5, agreed


def test_lp_backends_agree_on_random_layouts(layouts):
    """Enhanced LP by HiGHS simplex with warm-started rows vs DAQP vs scipy linprog."""
    n = 0
    for seed, s, probs in layouts[:12]:
        prob = probs["enhanced"]
        r1 = solve_grid(prob, "highs")
        r2 = solve_grid(prob, "daqp")
        r3 = solve_grid(prob, "scipy")
        assert r1.status == r2.status == r3.status, seed
        if r1.status == "optimal":
            assert r1.objective == pytest.approx(r2.objective, rel=1e-6)
            assert r1.objective == pytest.approx(r3.objective, rel=1e-6)
            n += 1
    assert n >= 5


# ----------------------------------------------------------------------------- constraint generation
def test_constraint_generation_satisfies_every_point_of_a_large_grid():
    """62,500 points (0.02 m): the CG solution meets every row within 1e-6 relative, checked on
    System.illuminance/System.snr directly, and equals the all-rows optimum."""
    s = System(default_scenario().with_overrides({"receiver.grid_spacing_m": 0.02}))
    sc = s.scenario
    probs = system_problems(s)
    I, W = s.masks["receiving"], s.masks["activity"]
    u = solve_grid(probs["uniformity"], "daqp")
    e = s.illuminance(u.p)[I]
    assert np.all(e >= sc.modes.e_min_u * (1 - 1e-6)) and np.all(e <= sc.modes.e_max_u * (1 + 1e-6))
    assert u.rows < 0.05 * I.sum()  # it really used a small subset
    full_u = solve_full(probs["uniformity"], "daqp")
    assert u.objective == pytest.approx(full_u.objective, rel=1e-6)
    g = solve_grid(probs["enhanced"], "highs")
    ew = s.illuminance(g.p)[W]
    assert np.all(ew >= sc.modes.e_min_e * (1 - 1e-6)) and np.all(ew <= sc.modes.e_max_e * (1 + 1e-6))
    assert np.all(s.received_power(g.p)[W] >= s.required_received_power_w * (1 - 1e-6))
    full_e = solve_full(probs["enhanced"], "scipy")
    assert g.objective == pytest.approx(full_e.objective, rel=1e-6)


def test_infeasible_subproblem_proves_full_infeasibility():
    e, h = _one_led(seed=5)
    prob = enhanced_problem(e, h, 0.0, 1e5, 2e5, 1.0, 80.0)
    assert solve_grid(prob, "highs").status == "infeasible"
    assert solve_full(prob, "scipy").status == "infeasible"


# ----------------------------------------------------------------------------- verification
def test_a_solver_that_lies_raises_solver_error(monkeypatch):
    """A back-end that says 'optimal' for a point violating the rows is an error, not a result."""

    def liar(prob, x0=None):
        x = prob.x_lo.copy()  # every LED at p_min: far below E_min
        return solvers_mod.SolverOutput("optimal", x, prob.objective(x), "liar", 0.0)

    monkeypatch.setitem(solvers_mod._DISPATCH, "liar", liar)
    e, h = _one_led(seed=6)
    prob = uniformity_problem(e, e, 300.0, 1e6, 1.0, 80.0)
    with pytest.raises(SolverError):
        solve_problem(prob, "uniformity", "liar")


# ----------------------------------------------------------------------------- properties
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(0.1, 10.0), perm_seed=st.integers(0, 100))
def test_lp_invariant_under_led_permutation_and_unit_scaling(seed, scale, perm_seed):
    """Permuting the LEDs permutes the optimum; scaling the matrices and bounds together
    (a change of units) leaves the powers unchanged."""
    rng = np.random.default_rng(seed)
    L, M = 60, 4
    E = 1.0 + 10 * rng.random((L, M))
    H = 1e-7 * (1.0 + rng.random((L, M)))
    args = (1e-6, 60.0, 400.0, 1.0, 30.0)
    base = solve_enhanced(E, H, *args, backend="highs")
    perm = np.random.default_rng(perm_seed).permutation(M)
    permuted = solve_enhanced(E[:, perm], H[:, perm], *args, backend="highs")
    scaled = solve_enhanced(E * scale, H, args[0], args[1] * scale, args[2] * scale, *args[3:], backend="highs")
    assert base.status == permuted.status == scaled.status
    assert permuted.objective == pytest.approx(base.objective, rel=1e-7)
    assert scaled.objective == pytest.approx(base.objective, rel=1e-7)
    if base.status == "optimal":
        assert max_violation(enhanced_problem(E, H, *args), base.powers_w) <= 1e-6
        np.testing.assert_allclose(scaled.powers_w.sum(), base.powers_w.sum(), rtol=1e-7)


def test_random_layouts_really_differ(layouts):
    xy = [s.led_xy for _, s, _ in layouts[:5]]
    assert all(not np.allclose(xy[0], other) for other in xy[1:])


def test_false_infeasibility_claim_is_an_error(monkeypatch):
    """A back-end that claims 'infeasible' for a feasible problem is caught by the
    minimum-violation LP (HiGHS), which finds powers meeting every row."""

    def pessimist(prob, x0=None):
        return solvers_mod.SolverOutput("infeasible", None, None, "pessimist", 0.0)

    monkeypatch.setitem(solvers_mod._DISPATCH, "pessimist", pessimist)
    e, _ = _one_led(seed=7)
    prob = uniformity_problem(e, e, 20.0, 1e6, 1.0, 80.0)
    with pytest.raises(SolverError):
        solve_problem(prob, "uniformity", "pessimist")


@pytest.mark.parametrize("kind", ["lp", "qp"])
def test_every_backend_solves_the_same_small_dense_problem(kind):
    """solve_dense: HiGHS, linprog, DAQP, Clarabel (and OSQP for the QP) give one optimum."""
    rng = np.random.default_rng(11)
    n, k = 6, 30
    A = rng.random((k, n))
    B = rng.random((40, n))
    P = 2 * variance_matrix(B) + 1e-3 * np.eye(n) if kind == "qp" else None
    c = np.ones(n) if kind == "lp" else -0.1 * np.ones(n)
    prob = solvers_mod.DenseProblem(c, A, np.full(k, 1.0), np.full(k, 3.0), np.full(n, 0.1), np.full(n, 0.9), P)
    names = ["highs", "daqp", "clarabel"] + (["scipy"] if kind == "lp" else ["osqp"])
    outs = {b: solvers_mod.solve_dense(prob, b) for b in names}
    ref = outs["highs"]
    assert ref.status == "optimal"
    for b, o in outs.items():
        assert o.status == "optimal", b
        assert o.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-9), b
        assert np.all(A @ o.x >= 1.0 - 1e-6) and np.all(A @ o.x <= 3.0 + 1e-6), b


def test_unknown_backend_is_an_input_error():
    from isci.errors import InputError

    e, h = _one_led()
    with pytest.raises(InputError):
        solve_grid(enhanced_problem(e, h, 0.0, 10.0, 1e6, 1.0, 80.0), "nosuchsolver")
