"""Issue 13 item 5 (a faster core): every fast path against an independent float64 reference.

The fast paths are the Lambertian-order snap, the blocked / separable LOS and illuminance
kernels and the single stored matrix of System (``gain = kappa E``), the closed-form MIC and
disc-rectangle area (no SciPy import), the SciPy-free chi-square quantile and direct 1-NN of
the localiser, the per-cluster row picks of constraint generation, and the region blocks that
reference the System's matrix by row indices (no (L_region, M) copies, the 50 x 50 m case of
must-hold 2, here on a small floor so that it stays cheap).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from isci import geometry
from isci.physics.channel import lambertian_factor, lambertian_factor_grid, los_gain
from isci.physics.lambertian import lambertian_order
from isci.physics.noise import chi2_isf, chi2_sf
from isci.physics.photometry import illuminance_per_watt
from isci.scenario import default_scenario, snap_order
from isci.system import System


# ---------------------------------------------------------------------------- references
def _dense_factor(tx, rx, m, cos_fov=None):
    """cos^m(phi) cos(psi) / d^2 from the pair vectors (downward emitters, upward receivers)."""
    v = rx[:, None, :] - tx[None, :, :]
    d = np.sqrt((v**2).sum(-1))
    cphi = -v[..., 2] / d
    cpsi = -v[..., 2] / d
    ok = (cphi > 0) & (cpsi > 0)
    if cos_fov is not None:
        ok &= cpsi >= cos_fov - 1e-12
    return np.where(ok, np.clip(cphi, 0, None) ** m * cpsi / d**2, 0.0)


def _reference_matrices(sc):
    """Eq. 1-3 on the System's grid from first principles (dense pair vectors), float64."""
    xs, ys, xy = geometry.grid_points(sc.room.length_m, sc.room.width_m, sc.receiver.grid_spacing_m)
    rx = np.column_stack([xy, np.full(len(xy), sc.room.receiver_z_m)])
    tx = np.column_stack([sc.led_xy(), np.full(len(sc.led_xy()), sc.room.height_m)])
    r, m = sc.receiver, sc.leds.m
    fov = math.radians(r.fov_deg)
    g = r.refractive_index**2 / math.sin(fov) ** 2
    H = (m + 1) * r.area_m2 * r.filter_gain * g / (2 * math.pi) * _dense_factor(tx, rx, m, math.cos(fov))
    E = sc.leds.intensity_per_watt_cd * _dense_factor(tx, rx, m)
    return H, E


# ---------------------------------------------------------------------------- Lambertian order
def test_lambertian_order_of_60_deg_is_exactly_one():
    assert -math.log(2) / math.log(math.cos(math.radians(60))) != 1.0  # the round-off being snapped
    assert lambertian_order(math.radians(60)) == 1.0
    assert default_scenario().leds.m == 1.0
    # cos(45 deg)^2 = 1/2 exactly in real numbers: m = 2 within a few ulps, snapped
    assert lambertian_order(math.radians(45)) == 2.0
    # not near an integer: unchanged
    m70 = -math.log(2) / math.log(math.cos(math.radians(70)))
    assert lambertian_order(math.radians(70)) == m70
    assert snap_order(1.0 + 1e-12) == 1.0 + 1e-12  # far more than 4 ulps away: kept
    assert snap_order(3.0 + 2 * math.ulp(3.0)) == 3.0


# ---------------------------------------------------------------------------- LOS / illuminance kernels
@pytest.mark.parametrize("m", [1.0, 1.7])
def test_kernels_match_dense_pair_vectors(m):
    rng = np.random.default_rng(3)
    tx = np.column_stack([rng.uniform(0, 4, 7), rng.uniform(0, 3, 7), np.full(7, 3.0)])
    xs, ys = np.linspace(0.05, 3.95, 40), np.linspace(0.05, 2.95, 30)
    X, Y = np.meshgrid(xs, ys)
    rx = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, 0.85)])
    ref = _dense_factor(tx, rx, m)
    np.testing.assert_allclose(lambertian_factor(tx, rx, m), ref, rtol=1e-13, atol=0)
    np.testing.assert_allclose(lambertian_factor_grid(tx, xs, ys, 0.85, m), ref, rtol=1e-13, atol=0)
    fov = math.radians(50)
    g = 1.5**2 / math.sin(fov) ** 2
    np.testing.assert_allclose(los_gain(tx, rx, m, 1e-4, fov, 1.5),
                               (m + 1) * 1e-4 * g / (2 * math.pi) * _dense_factor(tx, rx, m, math.cos(fov)),
                               rtol=1e-13, atol=0)
    np.testing.assert_allclose(illuminance_per_watt(tx, rx, m, 36.5), 36.5 * ref, rtol=1e-13, atol=0)


@pytest.mark.parametrize("over", [{}, {"receiver.fov_deg": 60.0}])
def test_system_matrices_equal_first_principles(over):
    sc = default_scenario().with_overrides({"receiver.grid_spacing_m": 0.1, **over})
    s = System(sc)
    H, E = _reference_matrices(sc)
    proportional = not over
    assert (s.received_w_per_lx is not None) == proportional
    assert (s._gain is None) == proportional  # only one (L, M) matrix stored until asked for
    p = np.linspace(10, 80, s.n_leds)
    np.testing.assert_allclose(s.received_power(p), H @ p, rtol=1e-13)
    np.testing.assert_allclose(s.illum_per_w, E, rtol=1e-13, atol=0)
    np.testing.assert_allclose(s.gain, H, rtol=1e-13, atol=0)


# ---------------------------------------------------------------------------- geometry without SciPy
def test_mic_equals_the_chebyshev_lp():
    from scipy.optimize import linprog

    rng = np.random.default_rng(5)
    for _ in range(40):
        pts = rng.random((int(rng.integers(3, 30)), 2)) * 5
        hull = geometry.convex_hull(pts, scale=5)
        A, b = geometry.hull_halfplanes(hull)
        res = linprog([0, 0, -1.0], A_ub=np.column_stack([A, np.ones(len(A))]), b_ub=b,
                      bounds=[(None, None), (None, None), (0, None)], method="highs")
        c = geometry.max_inscribed_circle(hull)
        assert c.radius == pytest.approx(-res.fun, rel=1e-10)
        assert np.min(b - A @ c.center) == pytest.approx(c.radius, rel=1e-12)  # inscribed, tangent
    # a non-square rectangle: the centre is the midpoint of the optimal segment
    c = geometry.max_inscribed_circle(np.array([[0, 0], [4, 0], [4, 1], [0, 1.0]]))
    np.testing.assert_allclose(c.center, [2.0, 0.5], atol=1e-12)
    assert c.radius == pytest.approx(0.5, rel=1e-12)


def test_circle_rect_area_closed_form():
    C = geometry.Circle
    r = 0.7
    assert geometry.circle_rect_area(C(np.array([2.0, 2.0]), r), 0, 5, 0, 5) == pytest.approx(math.pi * r * r, rel=1e-14)
    assert geometry.circle_rect_area(C(np.array([0.0, 2.0]), r), 0, 5, 0, 5) == pytest.approx(math.pi * r * r / 2, rel=1e-14)
    assert geometry.circle_rect_area(C(np.array([0.0, 0.0]), r), 0, 5, 0, 5) == pytest.approx(math.pi * r * r / 4, rel=1e-14)
    assert geometry.circle_rect_area(C(np.array([2.5, 2.5]), 9.0), 0, 5, 0, 5) == pytest.approx(25.0, rel=1e-14)
    # circular segment cut by one wall: r^2 acos(a/r) - a sqrt(r^2 - a^2), a = distance to the wall
    a = 0.3
    seg = r * r * math.acos(a / r) - a * math.sqrt(r * r - a * a)
    assert geometry.circle_rect_area(C(np.array([2.0, -a]), r), 0, 5, 0, 5) == pytest.approx(seg, rel=1e-13)
    # the disc cut by y = 0 just below its centre: thin slivers near the circle's ends (where an
    # asin form of the antiderivative loses 8 digits); segment below: R^2 acos(c/R) - c sqrt(R^2 - c^2)
    cx, cy, R = 3.76096397, 0.05403274, 1.602361115344244
    below = R * R * math.acos(cy / R) - cy * math.sqrt(R * R - cy * cy)
    got = geometry.circle_rect_area(C(np.array([cx, cy]), R), -9, 9, 0, 9)
    assert got == pytest.approx(math.pi * R * R - below, rel=1e-14)


def test_system_imports_no_scipy_optimize_or_integrate():
    import subprocess
    import sys

    code = ("import sys; from isci.scenario import default_scenario; from isci.system import System; "
            "System(default_scenario()); "
            "print(sorted(m for m in sys.modules if m.startswith(('scipy.optimize', 'scipy.integrate'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# ---------------------------------------------------------------------------- sensing without SciPy
def test_chi2_isf_equals_scipy():
    from scipy.special import chdtri

    for k in (1, 2, 3, 7, 8, 16, 64, 151):
        for a in (1e-9, 1e-3, 0.05, 0.5, 0.9):
            assert chi2_isf(k, a) == pytest.approx(chdtri(k, a), rel=1e-13)
            assert chi2_sf(chi2_isf(k, a), k) == pytest.approx(a, rel=1e-12)


def test_direct_nearest_neighbour_equals_kdtree():
    from scipy.spatial import cKDTree

    from isci.sensing.localize import Localizer

    rng = np.random.default_rng(2)
    loc = Localizer.__new__(Localizer)
    loc._scaled = rng.random((2500, 8))
    loc._scaled[7] = loc._scaled[3]  # an exact tie: the first index wins
    loc._tree, loc._t2 = None, None
    q = np.vstack([rng.random((300, 8)), loc._scaled[[3, 10, 2499]], loc._scaled[5] + 1e-9])
    d, i = loc._query(q, 1)
    dt, it = cKDTree(loc._scaled).query(q, k=1)
    ex = ((loc._scaled[None, :, :] - q[:, None, :]) ** 2).sum(-1)
    np.testing.assert_array_equal(i, np.argmin(ex, axis=1))  # exact argmin, first on ties
    np.testing.assert_array_equal(i[:300], it[:300])
    assert i[300] == 3 and list(i[301:]) == [10, 2499, 5]
    np.testing.assert_allclose(d, dt, rtol=1e-12, atol=1e-15)
    d1, i1 = loc._query(q[:1], 1)  # one query (the controller's case)
    assert i1[0] == i[0] and d1[0] == d[0]


def test_change_tensor_cache_returns_independent_copies():
    from isci.sensing import SensingModel

    sc = default_scenario().with_overrides({"receiver.grid_spacing_m": 0.2, "sensing.floor_element_m": 0.25})
    model = SensingModel(System(sc))
    xy = np.array([[2.31, 1.77], [3.0, 2.5]])
    a = model.change_tensor(xy)
    a[:] = 0.0
    b = model.change_tensor(xy)
    np.testing.assert_allclose(b, model._change_tensor(xy), rtol=0, atol=0)
    assert np.abs(b).max() > 0


# ---------------------------------------------------------------------------- optimisation on large floors
def test_per_cluster_extreme_equals_the_sorted_picks():
    from isci.optimize.constraint_generation import _per_cluster_extreme

    def sorted_picks(score, idx, cluster, k):  # the former implementation: stable sort, first of each cluster
        order = idx[np.argsort(-score[idx], kind="stable")]
        _, first = np.unique(cluster[order], return_index=True)
        return order[np.sort(first)][:k]

    rng = np.random.default_rng(4)
    for t in range(300):
        L = int(rng.integers(1, 200))
        score = rng.integers(0, 4, L).astype(float) if t % 2 else rng.standard_normal(L)
        cl = rng.integers(0, int(rng.integers(1, 12)), L)
        idx = rng.permutation(L)[: int(rng.integers(1, L + 1))]
        k = int(rng.integers(1, 15))
        np.testing.assert_array_equal(_per_cluster_extreme(score, idx, cl, k), sorted_picks(score, idx, cl, k))


@pytest.mark.parametrize("over", [
    {},  # feasible modes
    {"modes.e_min_u": 600.0, "modes.e_min_e": 3000.0, "modes.e_max_e": 5000.0},  # infeasible: diagnosis, fallback
])
def test_region_row_blocks_equal_the_float64_reference(monkeypatch, over):
    """Must-hold 2 on a small floor: the row-index / kappa blocks (used above COPY_LIMIT_BYTES,
    i.e. on the 50 x 50 m floor) give the modes of the float64 reference built from dense
    first-principles matrices and copied region slices, to 1e-9 relative."""
    import isci.optimize.modes as modes_mod
    from isci.optimize import solve_modes
    from isci.reporting.report import evaluate_report

    sc = default_scenario().with_overrides({"receiver.grid_spacing_m": 0.1,
                                            "modes.uniformity_objective": "linear_snr_variance", **over})
    fast = System(sc)
    monkeypatch.setattr(modes_mod, "COPY_LIMIT_BYTES", 0)  # force the large-floor path
    rep_fast, res_fast = evaluate_report(fast)
    assert fast._gain is None  # the gain matrix was never formed (nor any (L, M) gain copy above the limit)
    monkeypatch.setattr(modes_mod, "COPY_LIMIT_BYTES", 1 << 60)  # reference: copies of dense matrices
    ref = System(sc)
    H, E = _reference_matrices(sc)
    ref.gain, ref.illum_per_w, ref.received_w_per_lx = H, E, None
    res_ref = solve_modes(ref)
    for name in ("uniformity", "enhanced"):
        a, b = res_fast[name], res_ref[name]
        assert a.status == b.status
        np.testing.assert_allclose(a.powers_w, b.powers_w, rtol=1e-9)
        assert a.max_violation == pytest.approx(b.max_violation, rel=1e-9, abs=1e-12)
    p = res_ref["enhanced"].powers_w
    np.testing.assert_allclose(fast.received_power(p), H @ p, rtol=1e-12)
    if over:
        assert res_fast["enhanced"].status == "infeasible"
        d_fast = rep_fast["modes"]["enhanced"]["diagnosis"]
        assert d_fast["failing_families"] == res_ref["enhanced"].diagnosis["failing_families"]


# ---------------------------------------------------------------------------- fingerprint table lattice
@pytest.mark.parametrize("element_m", [0.025, 0.03])
def test_lattice_sums_for_elements_finer_than_the_patches(element_m):
    """0.025 m elements with 0.05 m patches (common lattice pitch 0.025 m, every second point)
    and 0.03 m (pitch 0.01 m, k = 5) stay on the lattice path and equal the direct patch sums."""
    from isci.sensing.body import body_patches, lattice_body_gain, patch_sum_gain
    from isci.sensing.nlos import FloorGrid

    sc = default_scenario()
    s, se, u = System(sc.with_overrides({"receiver.grid_spacing_m": 0.25})), sc.sensing, sc.user
    P = body_patches(sc)
    fov = math.radians(se.fov_deg)
    grid = FloorGrid(0.9, 0.8, element_m)
    lat = lattice_body_gain(grid, P, s.led_xyz, s.pd_xyz, sc.leds.m, u.reflectivity, se.area_m2, fov,
                            se.refractive_index, se.filter_gain)
    assert lat is not None
    ref = patch_sum_gain(grid.xy, P, s.led_xyz, s.pd_xyz, sc.leds.m, u.reflectivity, se.area_m2, fov,
                         se.refractive_index**2 / math.sin(fov) ** 2, se.filter_gain)
    np.testing.assert_allclose(lat, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


# ---------------------------------------------------------------------------- issue 13 must-hold 2: less work
def _numbers_close(a, b, rtol, path=""):
    """Every number of two report dicts equal to ``rtol`` relative (bookkeeping fields skipped)."""
    skip = {"solve_s", "iterations", "rows", "backend", "scp_iterations", "scp_accepted_steps", "starts", "chosen"}
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            if k not in skip:
                _numbers_close(a[k], b[k], rtol, f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _numbers_close(x, y, rtol, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float) and math.isfinite(a):
        assert b == pytest.approx(a, rel=rtol, abs=1e-12), path
    else:
        assert a == b, path


def _grid_leds(n, length_m):
    step = length_m / n
    return [[step * (i + 0.5), step * (j + 0.5)] for j in range(n) for i in range(n)]


@pytest.mark.parametrize("over", [
    # 36 LEDs on a 1.5 m grid: feasible modes and the SNR-dB refinement (chunked Gauss-Newton model)
    {"leds.layout": "explicit", "leds.positions_m": _grid_leds(6, 9.0), "modes.uniformity_objective": "snr_db_variance"},
    # 36 random LEDs: the uniformity QP feasible, the enhanced LP jointly infeasible (the diagnosis LPs)
    {"leds.layout": "random", "leds.count": 36, "leds.seed": 3},
    # stricter bounds: both modes infeasible alone (no solver; the fallback warm-started)
    {"leds.layout": "random", "leds.count": 36, "leds.seed": 3, "modes.e_min_u": 1400.0, "modes.e_min_e": 3000.0,
     "modes.e_max_e": 5000.0},
])
def test_large_floor_path_equals_the_former_path_on_float64_reference(monkeypatch, over):
    """Must-hold 2: the path of the 50 x 50 m floor (row-index blocks, ``warm`` solve_problem,
    16 coarse rows per side, memoised products, no (L, M) Jacobian) gives the whole
    ``isci evaluate`` report of the former path -- dense first-principles float64 matrices,
    copied region slices, every solve from ``max(2 M, 16)`` coarse rows, infeasibility proven by
    the solvers -- to 1e-9 relative, on a 9 x 9 m floor with 36 LEDs (8,100 points) so that the
    row counts differ (16 against 72 coarse rows)."""
    import isci.optimize.modes as modes_mod
    from isci.reporting.report import evaluate_report

    sc = default_scenario().with_overrides({"room.length_m": 9.0, "room.width_m": 9.0,
                                            "receiver.grid_spacing_m": 0.1, **over})
    fast = System(sc)
    monkeypatch.setattr(modes_mod, "COPY_LIMIT_BYTES", 0)  # force the large-floor path
    rep_fast, res_fast = evaluate_report(fast)
    assert fast._gain is None
    monkeypatch.setattr(modes_mod, "COPY_LIMIT_BYTES", 1 << 60)  # reference: the former path on copies
    ref = System(sc)
    H, E = _reference_matrices(sc)
    ref.gain, ref.illum_per_w, ref.received_w_per_lx = H, E, None
    rep_ref, res_ref = evaluate_report(ref)
    assert modes_mod.system_problems(fast)["uniformity"].meta["large"]
    assert "large" not in modes_mod.system_problems(ref)["uniformity"].meta
    _numbers_close(rep_ref, rep_fast, 1e-9)
    if "modes.e_min_e" in over:
        for name in ("uniformity", "enhanced"):
            assert res_fast[name].status == "infeasible"
            assert res_fast[name].diagnosis["conflict"] == "alone"
            assert res_fast[name].iterations < res_ref[name].iterations  # the shortcuts ran
    elif over["leds.layout"] == "random":
        assert res_fast["enhanced"].diagnosis["conflict"] == "joint"
    else:
        assert rep_fast["modes"]["uniformity"]["status"] == "optimal"
        assert rep_fast["modes"]["uniformity"]["refinement"]["scp_accepted_steps"] >= 1


def test_matvec_cache_never_confuses_matrices_or_powers():
    """``matvec_cached`` returns ``A @ p`` exactly: a hit only for the same (live) matrix object
    and the same bytes of p; results are read-only; a dead matrix never matches a new one."""
    from isci.physics import channel

    rng = np.random.default_rng(7)
    A, B = rng.random((50, 4)), rng.random((50, 4))
    p = rng.random(4)
    v = channel.matvec_cached(A, p)
    np.testing.assert_array_equal(v, A @ p)
    assert channel.matvec_cached(A, p.copy()) is v  # same matrix, same powers: the kept product
    assert not v.flags.writeable
    np.testing.assert_array_equal(channel.matvec_cached(B, p), B @ p)  # another matrix
    q = p.copy()
    q[0] = np.nextafter(q[0], 2.0)  # one ulp apart: recomputed
    np.testing.assert_array_equal(channel.matvec_cached(A, q), A @ q)
    for k in range(channel._MATVEC_ENTRIES + 2):  # eviction keeps the newest entries only
        channel.matvec_cached(A, p + k)
    assert len(channel._MATVEC) == channel._MATVEC_ENTRIES
    del A
    C = rng.random((50, 4))
    np.testing.assert_array_equal(channel.matvec_cached(C, p), C @ p)


def test_two_thread_grid_kernel_is_bit_identical(monkeypatch):
    """The two-thread fill of large matrices (``_THREADED_BYTES``, the 50 x 50 m floor) computes
    every entry by the same operations as the one-thread loop: equal bit for bit, and equal to
    the dense pair-vector reference to 2e-15."""
    from isci.physics import channel

    rng = np.random.default_rng(5)
    tx = np.column_stack([rng.uniform(0, 6, 9), rng.uniform(0, 5, 9), np.full(9, 3.0)])
    xs, ys = np.arange(0.05, 6, 0.1), np.arange(0.05, 5, 0.1)
    one = channel.lambertian_factor_grid(tx, xs, ys, 0.85, 1.0)
    monkeypatch.setattr(channel, "_THREADED_BYTES", 0)
    monkeypatch.setattr(channel, "_BLOCK_ELEMS", 9 * len(xs) * 3)  # several blocks per half
    two = channel.lambertian_factor_grid(tx, xs, ys, 0.85, 1.0)
    assert np.array_equal(one, two)
    gx, gy = np.meshgrid(xs, ys)
    rx = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.85)])
    np.testing.assert_allclose(two, _dense_factor(tx, rx, 1.0), rtol=2e-15)  # the separable d^2 (docs: <= 2e-15)
