"""Radiosity (issue 12, must-hold 1 and 2): exact form factors, closure, reciprocity, energy
conservation, zero reflectivity = LOS, convergence, and an independent photon tracer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from isci.physics import radiosity as R
from isci.scenario import default_scenario
from isci.system import System

from _photon_tracer import trace


def _rho(v=0.5, **kw):
    d = {k: v for k in R.FACE_NAMES}
    d.update(kw)
    return d


# ----------------------------------------------------------------- catalogue values (Howell)
def test_parallel_unit_squares_catalogue():
    # Howell C-11: two coaxial unit squares one unit apart, F = 0.19982
    assert R.ff_parallel(0, 1, 0, 1, 0, 1, 0, 1, 1.0) == pytest.approx(0.199825, abs=2e-6)


def test_perpendicular_unit_squares_catalogue():
    # Howell C-14: unit squares at 90 deg sharing an edge, F = 0.20004
    assert R.ff_perpendicular(0, 1, 0, 1, 0, 1, 0, 1) == pytest.approx(0.200044, abs=2e-6)


def test_point_factors_catalogue():
    # point below the centre of a square of side 2 at distance 1: 4 corner rectangles (1 x 1 at c = 1)
    # F = (2/pi) [ atan(1/sqrt2) / sqrt2 ] * ... hand value: 4 * (1/2pi) * 2 * (1/sqrt2) atan(1/sqrt2)
    hand = 4 * (1 / (2 * math.pi)) * 2 * (1 / math.sqrt(2)) * math.atan(1 / math.sqrt(2))
    assert 4 * R.point_parallel(1.0, 1.0, 1.0) == pytest.approx(hand, rel=1e-14)
    # an infinite wall in front of a point gives 1/2 of the hemisphere's view factor ... half-plane: 1/2
    big = 1e7
    assert 2 * R.point_perpendicular(big, big, 1.0) == pytest.approx(0.5, abs=1e-6)


# ----------------------------------------------------------------- Toeplitz operator = direct pair sums
@pytest.mark.parametrize("dims,patch", [((2.0, 1.5, 1.2), 0.25), ((1.0, 0.7, 0.9), 0.3)])
def test_dense_F_closure_and_reciprocity(dims, patch):
    S = R.RoomSurfaces(dims, _rho(), patch)
    T = R.Transport(S)
    F = T.dense()
    assert np.abs(T.dense_by_apply() - F).max() < 1e-14  # the FFT operator = the gathered kernels
    assert np.abs(F.sum(axis=1) - 1.0).max() < 1e-12  # closed box: every row sums to 1
    AF = S.areas[:, None] * F
    assert np.abs(AF - AF.T).max() <= 1e-12 * AF.max()  # reciprocity A_i F_ij = A_j F_ji
    assert np.all(F >= -1e-15)
    # coplanar patches see nothing
    for f in S.faces:
        sl = slice(f.offset, f.offset + f.n)
        assert np.abs(F[sl, sl]).max() == 0.0


def _rect(S, k):
    for f in S.faces:
        if f.offset <= k < f.offset + f.n:
            i0, i1 = divmod(k - f.offset, f.shape[1])
            return f, (f.edges[0][i0], f.edges[0][i0 + 1]), (f.edges[1][i1], f.edges[1][i1 + 1])


def test_dense_F_equals_independent_sampling():
    """Entries of the FFT operator against a direct Monte Carlo integral of cos cos / (pi d^2)."""
    S = R.RoomSurfaces((2.0, 1.5, 1.2), _rho(), 0.25)
    F = R.Transport(S).dense()
    rng = np.random.default_rng(3)
    n = 400_000
    for _ in range(6):
        j, k = rng.integers(0, S.n, 2)
        fj, a0, a1 = _rect(S, j)
        fk, b0, b1 = _rect(S, k)
        if fj.axis == fk.axis and fj.plane_m == fk.plane_m:
            continue

        def samp(f, u0, u1):
            p = np.empty((n, 3))
            p[:, f.axis] = f.plane_m
            p[:, f.axes[0]] = rng.uniform(*u0, n)
            p[:, f.axes[1]] = rng.uniform(*u1, n)
            return p

        p, q = samp(fj, a0, a1), samp(fk, b0, b1)
        v = q - p
        d2 = (v * v).sum(1)
        d = np.sqrt(d2)
        val = np.clip(v @ fj.normal / d, 0, None) * np.clip(-(v @ fk.normal) / d, 0, None) / (np.pi * d2)
        mc, se = val.mean() * fk.patch_area_m2, val.std() / math.sqrt(n) * fk.patch_area_m2
        assert abs(F[j, k] - mc) < 5 * se + 1e-12


def test_point_factors_close_and_match_operator():
    S = R.RoomSurfaces((2.0, 1.5, 1.2), _rho(), 0.25)
    rx = np.array([[0.3, 0.4, 0.5], [1.9, 1.2, 0.3], [1.0, 0.05, 1.1], [1.0, 0.75, 0.6]])
    X = np.random.default_rng(0).random((S.n, 3))
    for up in (True, False):
        Fr = R.receiver_factors(S, rx, up)
        assert np.abs(Fr.sum(axis=1) - 1.0).max() < 1e-12  # a point inside a closed box sees all of it
        assert np.abs(R.receiver_irradiance(S, X, rx, up) - Fr @ X).max() < 1e-13
    # FOV quadrature converges to the exact factors at 90 deg (a point away from the walls, its
    # plane on a patch edge: a wall patch cut by the plane is a step inside the quadrature)
    far = np.array([[1.0, 0.75, 0.48]])
    Q = R.receiver_factors_quadrature(S, far, [0, 0, 1.0], math.pi / 2, order=8)
    assert np.abs(Q - R.receiver_factors(S, far, True)).max() < 1e-6


# ----------------------------------------------------------------- energy conservation
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_energy_conservation_closed_room(seed):
    rng = np.random.default_rng(seed)
    rho = {k: float(v) for k, v in zip(R.FACE_NAMES, rng.uniform(0.0, 0.95, 6))}
    S = R.RoomSurfaces((3.0, 2.0, 2.5), rho, 0.2)
    T = R.Transport(S)
    led = np.array([[1.0, 0.7, 2.5], [2.2, 1.4, 2.5]])
    E0 = R.emission_irradiance(S, led, 1.0, order=6)
    injected = (S.areas[:, None] * E0).sum(axis=0)
    assert np.abs(injected - 1.0).max() < 1e-6  # every emitted watt lands on the surfaces
    res = R.solve_radiosity(T, E0, None, tol=1e-13)
    absorbed = (((1 - S.rho) * S.areas)[:, None] * (E0 + T.apply(res.total))).sum(axis=0)
    assert np.abs(absorbed / injected - 1.0).max() < 1e-6


def test_fixed_bounces_sum_to_all():
    S = R.RoomSurfaces((3.0, 2.0, 2.5), _rho(0.7, floor=0.3), 0.25)
    T = R.Transport(S)
    E0 = R.emission_irradiance(S, [[1.5, 1.0, 2.5]], 1.0)
    r3 = R.solve_radiosity(T, E0, 3)
    assert len(r3.orders) == 3
    assert np.allclose(r3.orders[1], S.rho[:, None] * T.apply(r3.orders[0]))
    assert np.allclose(sum(r3.orders), r3.total)
    rall = R.solve_radiosity(T, E0, None, tol=1e-12)
    assert np.all(rall.total >= r3.total - 1e-15)


# ----------------------------------------------------------------- LOS limit
def test_zero_reflectivity_is_today_exactly():
    sc = default_scenario().with_overrides({"receiver.grid_spacing_m": 0.25})
    base = System(sc)
    for model in ("first", "all"):
        z = System(sc.with_overrides({"reflections.model": model, "reflections.patch_m": 0.25,
                                      "surfaces.floor": 0.0, "surfaces.ceiling": 0.0, "surfaces.walls": 0.0}))
        assert np.array_equal(z.gain, base.gain)
        assert np.array_equal(z.illum_per_w, base.illum_per_w)


def test_reflections_add_light_everywhere():
    sc = default_scenario().with_overrides({"receiver.grid_spacing_m": 0.25, "reflections.patch_m": 0.25})
    base = System(sc)
    first = System(sc.with_overrides({"reflections.model": "first"}))
    full = System(sc.with_overrides({"reflections.model": "all"}))
    assert np.all(first.illum_per_w > base.illum_per_w)
    assert np.all(full.illum_per_w > first.illum_per_w)
    # gain and illuminance carry the same reflected irradiance (FOV 90 deg)
    r = sc.receiver
    k = r.area_m2 * r.refractive_index**2 / full.eta_lm_per_w
    assert np.allclose(full.gain - full.gain_los, k * (full.illum_per_w - full.illum_per_w_los), rtol=1e-12)


def test_convergence_with_patch_size():
    """The all-bounce irradiance at fixed points converges as the patch halves (rate in docs)."""
    dims = (3.0, 2.0, 2.5)
    rho = _rho(0.6, floor=0.3, ceiling=0.8)
    led = np.array([[1.1, 0.8, 2.5]])
    rx = np.array([[0.7, 0.5, 0.8], [2.5, 1.6, 0.8], [1.5, 1.0, 0.8]])
    vals = []
    for patch in (0.5, 0.25, 0.125, 0.0625):
        S = R.RoomSurfaces(dims, rho, patch)
        E0 = R.emission_irradiance(S, led, 1.0, order=6)
        B = R.solve_radiosity(R.Transport(S), E0, None, tol=1e-12).total
        vals.append(R.receiver_irradiance(S, B, rx)[:, 0])
    diffs = [np.abs(vals[i + 1] - vals[i]).max() for i in range(3)]
    assert diffs[0] > diffs[1] > diffs[2]
    assert diffs[1] / diffs[2] > 1.8  # at least first order; measured ~4 (second order)


# ----------------------------------------------------------------- independent photon tracer
def test_photon_tracer_agrees():
    dims = (2.0, 1.6, 1.4)
    rho = {"floor": 0.3, "ceiling": 0.8, "x0": 0.6, "x1": 0.5, "y0": 0.7, "y1": 0.6}
    led = np.array([1.2, 0.7, 1.4])
    square = (0.3, 0.7, 0.9, 1.3)
    z_t = 0.5
    mc, se = trace(dims, rho, led, square, z_t, 300_000, seed=7)
    S = R.RoomSurfaces(dims, rho, 0.05)
    E0 = R.emission_irradiance(S, led[None], 1.0, order=6)
    B = R.solve_radiosity(R.Transport(S), E0, None, tol=1e-12).total
    u = (np.arange(20) + 0.5) / 20
    gx, gy = np.meshgrid(square[0] + u * 0.4, square[2] + u * 0.4)
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z_t)])
    refl = R.receiver_irradiance(S, B, pts)[:, 0].mean()
    v = led - pts
    d2 = (v * v).sum(1)
    direct = (2 / (2 * np.pi) * (v[:, 2] / np.sqrt(d2)) * (v[:, 2] / np.sqrt(d2)) / d2).mean()
    assert abs(mc - (direct + refl)) < 3.5 * se
    assert refl > 10 * se  # the reflected part is resolved, not hidden in the noise


def test_illuminance_at_points_includes_reflections():
    """System.illuminance_per_watt_at (used by the closed-loop compliance) = the grid matrix."""
    sc = default_scenario().with_overrides({"receiver.grid_spacing_m": 0.25, "reflections.patch_m": 0.25,
                                            "reflections.model": "all"})
    s = System(sc)
    idx = [0, 37, 150, 399]
    assert np.allclose(s.illuminance_per_watt_at(s.rx_xyz[idx]), s.illum_per_w[idx], rtol=1e-12)


@pytest.mark.parametrize("up", [True, False])
def test_receiver_grid_one_height_fast_path(up):
    """A grid of receivers at one height (the contracted wall path) = the dense exact factors."""
    S = R.RoomSurfaces((2.0, 1.5, 1.2), _rho(), 0.2)
    xs = (np.arange(8) + 0.5) * 0.25
    ys = (np.arange(6) + 0.5) * 0.25
    gx, gy = np.meshgrid(xs, ys)
    rx = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.7)])
    X = np.random.default_rng(4).random((S.n, 2))
    assert np.abs(R.receiver_irradiance(S, X, rx, up) - R.receiver_factors(S, rx, up) @ X).max() < 1e-13


# ----------------------------------------------------------------- scenario sections
@pytest.mark.parametrize("over,field", [
    ({"reflections.bounces": 3}, "reflections.bounces"),  # only with model 'all'
    ({"reflections.model": "first", "reflections.bounces": 2}, "reflections.bounces"),
    ({"reflections.patch_m": 3.5}, "reflections.patch_m"),  # longer than the 3 m height
    ({"reflections.model": "all", "surfaces.floor": 1.0, "surfaces.ceiling": 1.0, "surfaces.walls": 1.0},
     "surfaces.walls"),
    ({"surfaces.ceiling": 1.2}, "surfaces.ceiling"),
    ({"surfaces.x0": -0.1}, "surfaces.x0"),
    ({"reflections.model": "some"}, "reflections.model"),
])
def test_bad_reflection_fields(over, field):
    from isci.errors import InputError

    with pytest.raises(InputError) as err:
        default_scenario().with_overrides(over)
    assert str(err.value).startswith(field)


def test_surface_defaults_and_overrides():
    sc = default_scenario()
    assert sc.surface_reflectivities() == {"floor": 0.54, "ceiling": 0.8, "x0": 0.6, "x1": 0.6, "y0": 0.6, "y1": 0.6}
    sc2 = sc.with_overrides({"surfaces.y1": 0.2, "sensing.floor_reflectivity": 0.3})
    assert sc2.surface_reflectivities()["y1"] == 0.2 and sc2.surface_reflectivities()["floor"] == 0.3
    # all-1 surfaces are fine with a finite bounce count
    sc.with_overrides({"reflections.model": "all", "reflections.bounces": 4, "surfaces.floor": 1.0,
                       "surfaces.ceiling": 1.0, "surfaces.walls": 1.0})
