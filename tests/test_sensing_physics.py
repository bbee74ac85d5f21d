"""Physics of the sensing model (paper Eqs. 4-8): hand computations, invariants, two derivations."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from isci.physics.noise import NoiseParams, shot_variance, thermal_variance
from isci.scenario import default_scenario
from isci.sensing import SensingModel
from isci.sensing.body import BodyPatches, patch_sum_gain, shadow_x_intervals
from isci.sensing.nlos import floor_gain, reflection_gain


def small(leds, pds, **over):
    """A 3 x 2.4 x 3 m room with explicit LEDs/PDs, 0.1 m elements and 0.1 m body patches."""
    d = {"room.length_m": 3.0, "room.width_m": 2.4, "room.height_m": 3.0,
         "leds.layout": "explicit", "leds.positions_m": [list(p) for p in leds],
         "sensing.pd_layout": "explicit", "sensing.pd_positions_m": [list(p) for p in pds],
         "sensing.floor_element_m": 0.1, "user.patch_m": 0.1}
    d.update(over)
    return default_scenario().with_overrides(d)


def bare(sc):
    """The three attributes SensingModel reads from a System (System itself needs >= 3 LEDs)."""
    z = sc.room.height_m
    led, pd = sc.led_xy(), sc.pd_xy()
    return SimpleNamespace(scenario=sc, led_xyz=np.column_stack([led, np.full(len(led), z)]),
                           pd_xyz=np.column_stack([pd, np.full(len(pd), z)]))


def segment_hits_box(p, s, lo, hi):
    """Slab test: does the segment p -> s (3-vectors) meet the closed box [lo, hi]?"""
    t0, t1 = 0.0, 1.0
    for a in range(3):
        d = s[a] - p[a]
        if abs(d) < 1e-15:
            if p[a] < lo[a] or p[a] > hi[a]:
                return False
            continue
        ta, tb = (lo[a] - p[a]) / d, (hi[a] - p[a]) / d
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
        if t0 > t1:
            return False
    return True


# ---------------------------------------------------------------------- Eq. 4 by hand
def test_floor_gain_matches_hand_computation_of_eq4():
    # LED (1, 2, 3), element (1.5, 2, 0) of 0.1 x 0.1 m, PD (2, 2.5, 3); m = 1, rho = 0.54,
    # A_s = 1 cm^2, Psi_s = 60 deg, n = 1.5 -> g = 2.25 / 0.75 = 3.
    d1sq = 0.5**2 + 3.0**2  # 9.25
    d2sq = 0.5**2 + 0.5**2 + 3.0**2  # 9.5
    cos1 = 3.0 / math.sqrt(d1sq)  # cos(phi) = cos(alpha)
    cos2 = 3.0 / math.sqrt(d2sq)  # cos(beta) = cos(psi); psi = 13.3 deg < 60 deg
    hand = 0.54 * 2 * 1e-4 * 0.01 / (2 * math.pi**2 * d1sq * d2sq) * cos1 * cos2 * cos1 * cos2 * 1.0 * 3.0
    led, pd, el = [[1.0, 2.0, 3.0]], [[2.0, 2.5, 3.0]], [[1.5, 2.0]]
    h = floor_gain(led, pd, el, 0.01, 0.54, 1.0, 1e-4, math.radians(60), 1.5)
    assert h.shape == (1, 1, 1)
    assert h[0, 0, 0] == pytest.approx(hand, rel=1e-12)
    h2 = reflection_gain(led, [[1.5, 2.0, 0.0]], [0, 0, 1], 0.01, 0.54, pd, 1.0, 1e-4, math.radians(60), 1.5)
    assert h2[0, 0, 0] == pytest.approx(hand, rel=1e-12)


def test_vertical_patch_matches_hand_computation_of_eq5():
    # LED (0, 0, 3), patch (1, 0, 1) facing -x, PD (0, 1, 3), m = 1, rho = 0.61, A = 0.0025 m^2.
    # patch->LED (-1, 0, 2), d^2 = 5: cos(phi) = 2/sqrt5, cos(alpha) = 1/sqrt5;
    # patch->PD (-1, 1, 2), d^2 = 6: cos(beta) = 1/sqrt6, cos(psi) = 2/sqrt6 (35.3 deg < 60 deg).
    hand = 0.61 * 2 * 1e-4 * 0.0025 / (2 * math.pi**2 * 5 * 6) * (2 / 5) * (2 / 6) * 3.0
    h = reflection_gain([[0, 0, 3.0]], [[1.0, 0, 1.0]], [-1.0, 0, 0], 0.0025, 0.61, [[0, 1.0, 3.0]], 1.0, 1e-4,
                        math.radians(60), 1.5)
    assert h[0, 0, 0] == pytest.approx(hand, rel=1e-12)
    # the same patch facing +x faces away from both: no contribution
    h = reflection_gain([[0, 0, 3.0]], [[1.0, 0, 1.0]], [1.0, 0, 0], 0.0025, 0.61, [[0, 1.0, 3.0]], 1.0, 1e-4,
                        math.radians(60), 1.5)
    assert h[0, 0, 0] == 0.0


def test_gain_is_zero_outside_the_fov_and_positive_inside():
    led, pd = [[0.0, 0.0, 3.0]], [[0.0, 0.0, 3.0]]
    fov = math.radians(30.0)
    # psi = atan(2/3) = 33.7 deg > 30 deg; atan(1.5/3) = 26.6 deg < 30 deg
    h = floor_gain(led, pd, [[2.0, 0.0], [1.5, 0.0]], 0.01, 0.54, 1.0, 1e-4, fov, 1.5)
    assert h[0, 0, 0] == 0.0
    assert h[0, 1, 0] > 0.0
    # body patches: a top patch seen at 33.7 deg contributes nothing, at 26.6 deg it does
    one = BodyPatches(0.1, 0.1, 1.0, 0.1)  # keep only its single top patch
    top = one.face == "top"
    for attr in ("offset", "normal", "area", "face"):
        setattr(one, attr, getattr(one, attr)[top])
    g = 1.5**2 / math.sin(fov) ** 2
    # top at z = 1: vertical distance 2 m; horizontal 1.3 m -> 33.0 deg (out), 1.0 m -> 26.6 deg (in)
    out = patch_sum_gain([[1.3, 0.0]], one, led, pd, 1.0, 0.61, 1e-4, fov, g)
    inn = patch_sum_gain([[1.0, 0.0]], one, led, pd, 1.0, 0.61, 1e-4, fov, g)
    assert out[0, 0, 0] == 0.0
    assert inn[0, 0, 0] > 0.0


def test_patch_at_floor_height_with_floor_properties_changes_nothing():
    sc = small([(0.7, 0.6), (2.2, 1.7)], [(0.8, 0.6), (2.1, 1.7)])
    model = SensingModel(bare(sc))
    k = 7 * model.grid.nx + 11
    xy = model.candidates_xy[k]
    patch = BodyPatches(0.1, 0.1, 0.1, 0.1)
    patch.offset = np.zeros((1, 3))
    patch.normal = np.array([[0.0, 0.0, 1.0]])
    patch.area = np.array([model.grid.area_m2])
    s = sc.sensing
    added = patch_sum_gain(xy[None], patch, model.led_xyz, model.pd_xyz, model.m, s.floor_reflectivity,
                           s.area_m2, model.fov_rad, model.g, s.filter_gain)[0]
    removed = model.c * model.a[:, k][:, None] * model.b[k][None, :]  # that element's floor gain
    assert np.all(removed > 0)
    np.testing.assert_allclose(added - removed, 0.0, atol=1e-14 * removed.max())


# ---------------------------------------------------------------------- body & table: two derivations
@pytest.mark.parametrize("element", [0.1, 0.05])
def test_lattice_table_equals_direct_patch_sum(element):
    sc = small([(0.7, 0.6), (2.2, 1.7), (1.4, 1.2)], [(0.8, 0.6), (2.1, 1.7), (1.5, 1.1)],
               **{"sensing.floor_element_m": element, "user.patch_m": 0.05})
    model = SensingModel(bare(sc))
    assert model.table_method == "lattice"
    idx = np.random.default_rng(0).choice(model.K, 60, replace=False)
    direct = model.change_tensor(model.candidates_xy[idx])
    np.testing.assert_allclose(model.D[idx], direct, rtol=1e-9, atol=1e-12 * np.abs(direct).max())


@pytest.mark.parametrize("n", [5, 40])  # flat (B <= 32) and pair-looped intersection terms
def test_ragged_shadow_rows_equal_dense_rows(n):
    sc = small([(0.7, 0.6), (2.2, 1.7), (1.4, 1.2)], [(0.8, 0.6), (2.1, 1.7), (1.5, 1.1)])
    model = SensingModel(bare(sc))
    xy = np.random.default_rng(1).random((n, 2)) * [3.0, 2.4]
    np.testing.assert_allclose(model._removed_shadow(xy), model._removed_shadow_dense(xy), rtol=1e-10, atol=1e-20)


@settings(max_examples=60, deadline=None)
@given(bx=st.floats(0.3, 2.7), by=st.floats(0.3, 2.1), sx=st.floats(0.0, 3.0), sy=st.floats(0.0, 2.4),
       h=st.floats(0.5, 2.5), y=st.floats(0.0, 2.4))
def test_shadow_interval_equals_segment_box_test(bx, by, sx, sy, h, y):
    w, d, H = 0.4, 0.25, 3.0
    xl, xr = shadow_x_intervals([[bx, by]], [[sx, sy, H]], w, d, h, [y])
    xl, xr = xl[0, 0, 0], xr[0, 0, 0]
    lo, hi = (bx - w / 2, by - d / 2, 0.0), (bx + w / 2, by + d / 2, h)
    for x in np.linspace(-1.0, 4.0, 251):
        if min(abs(x - xl), abs(x - xr)) < 1e-7:
            continue
        assert segment_hits_box((x, y, 0.0), (sx, sy, H), lo, hi) == (xl <= x <= xr), (x, xl, xr)


def brute_removed(model, xy, sub=400):
    """Removed gain by brute force: slab-test `sub` points along each element's x-extent on its
    row's centre line, towards LED i and PD j; a point is removed if blocked towards either."""
    u = model.scenario.user
    g = model.grid
    lo = (xy[0] - u.width_m / 2, xy[1] - u.depth_m / 2, 0.0)
    hi = (xy[0] + u.width_m / 2, xy[1] + u.depth_m / 2, u.height_m)
    out = np.zeros((model.M, model.N))
    offs = (np.arange(sub) + 0.5) / sub - 0.5
    for k, (ex, ey) in enumerate(g.xy):
        xs = ex + offs * g.side_m
        bl = np.array([[segment_hits_box((x, ey, 0.0), s, lo, hi) for x in xs] for s in model.led_xyz])
        bp = np.array([[segment_hits_box((x, ey, 0.0), s, lo, hi) for x in xs] for s in model.pd_xyz])
        if not (bl.any() or bp.any()):
            continue
        frac = (bl[:, None, :] | bp[None, :, :]).mean(axis=2)  # (M, N)
        out += model.c * model.a[:, k][:, None] * model.b[k][None, :] * frac
    return out


def test_removed_gain_equals_brute_force_ray_tests():
    sc = small([(0.4, 0.5), (2.5, 1.9)], [(0.5, 0.5), (2.4, 2.0)],
               **{"room.length_m": 3.0, "room.width_m": 2.4, "sensing.floor_element_m": 0.2})
    model = SensingModel(bare(sc))
    for xy in ([1.43, 1.17], [2.05, 0.71]):
        xy = np.array(xy)
        ref = brute_removed(model, xy)
        got = model.removed_gain(np.tile(xy, (40, 1)))[0]  # ragged rows, pair-looped
        np.testing.assert_allclose(got, ref, rtol=5e-3)
        np.testing.assert_allclose(model.removed_gain(xy[None])[0], ref, rtol=5e-3)  # ragged, flat pairs
        np.testing.assert_allclose(model._removed_shadow_dense(xy[None])[0], ref, rtol=5e-3)  # dense rows


def test_shadow_removes_element_behind_tall_body_from_low_led_only():
    # one LED (and its PD) low on the body's left: x = 0.5 vs body at x = 2.5 (1.7 m tall)
    leds, pds = [(0.5, 1.2)], [(0.5, 1.3)]
    base = {"room.length_m": 6.0, "room.width_m": 2.4}
    model = SensingModel(bare(small(leds, pds, **base)))
    foot = SensingModel(bare(small(leds, pds, **base, **{"sensing.occlusion": "footprint"})))
    body = np.array([[2.55, 1.25]])
    g = model.grid
    row = np.argmin(np.abs(g.ys - 1.25))
    xl, xr = shadow_x_intervals(body, model.led_xyz, 0.4, 0.25, 1.7, g.ys[[row]])
    # top far edge x = 2.75 at 1.7 m, from (0.5, 3): shadow ends at 0.5 + 2.25 * 3 / 1.3 = 5.69 m
    assert xr[0, 0, 0] == pytest.approx(0.5 + 2.25 * 3 / 1.3, rel=1e-9)
    assert xl[0, 0, 0] == pytest.approx(2.35, abs=1e-12)
    behind, near, beyond = 3.05, 1.95, 5.85
    assert xl[0, 0, 0] <= behind - g.side_m / 2 and behind + g.side_m / 2 <= xr[0, 0, 0]
    assert not (xl[0, 0, 0] <= near + g.side_m / 2) and not (beyond - g.side_m / 2 <= xr[0, 0, 0])
    # the shadow model removes strictly more floor power than the footprint, by at least the
    # element behind the body
    k = row * g.nx + int(np.argmin(np.abs(g.xs - behind)))
    w_behind = model.c * model.a[0, k] * model.b[k, 0]
    extra = model.removed_gain(body)[0, 0, 0] - foot.removed_gain(body)[0, 0, 0]
    assert extra >= w_behind > 0


@pytest.mark.parametrize("occlusion", ["shadow", "footprint"])
def test_mirror_symmetric_layout_gives_mirror_symmetric_table(occlusion):
    L, W = 3.0, 2.4
    leds = [(0.8, 0.5), (2.2, 0.5), (0.8, 1.9), (2.2, 1.9)]
    pds = [(0.9, 0.55), (2.1, 0.55), (0.9, 1.85), (2.1, 1.85)]
    model = SensingModel(bare(small(leds, pds, **{"sensing.occlusion": occlusion})))
    ny, nx = model.grid.shape
    D = model.D.reshape(ny, nx, 4, 4)
    mx = [1, 0, 3, 2]  # LED/PD partner under x -> L - x
    my = [2, 3, 0, 1]  # under y -> W - y
    scale = np.abs(D).max()
    np.testing.assert_allclose(D[:, ::-1][:, :, mx][:, :, :, mx], D, atol=1e-9 * scale)
    np.testing.assert_allclose(D[::-1][:, :, my][:, :, :, my], D, atol=1e-9 * scale)
    assert np.abs(D).max() > 0


# ---------------------------------------------------------------------- Eq. 8 and noise
def test_predicted_change_follows_the_power_vector():
    sc = small([(0.7, 0.6), (2.2, 1.7)], [(0.8, 0.6), (2.1, 1.7)])
    model = SensingModel(bare(sc))
    p1, p2 = np.array([10.0, 80.0]), np.array([80.0, 10.0])
    t1, t2 = model.predicted(p1), model.predicted(p2)
    np.testing.assert_allclose(model.predicted(2 * p1), 2 * t1, rtol=1e-12)  # linear in p
    assert np.abs(t1 - t2).max() > 0.1 * t1.max()  # another mode, another table
    # Eq. 8 by hand at one candidate
    k = 123
    np.testing.assert_allclose(t1[k], np.abs(10.0 * model.D[k, 0] + 80.0 * model.D[k, 1]), rtol=1e-12)


def test_sample_noise_is_shot_plus_thermal_of_isci_noise():
    sc = small([(0.7, 0.6), (2.2, 1.7)], [(0.8, 0.6), (2.1, 1.7)])
    model = SensingModel(bare(sc))
    npar = NoiseParams.sensing_from_scenario(sc)
    assert npar.bandwidth_hz == sc.sensing.sensing_bandwidth_hz
    pr = np.array([1e-4, 3e-4])
    expect = np.sqrt(shot_variance(pr, npar) + thermal_variance(npar)) / npar.responsivity_a_per_w
    np.testing.assert_allclose(model.sample_sigma(pr), expect, rtol=1e-12)
    # empirical: E[DeltaP^2] in an empty room = sigma0^2 (1 + 1/n_ref)
    p = np.array([45.2, 45.2])
    meas = model.measure_batch(np.full((100_000, 2), np.nan), p, np.random.default_rng(3))
    np.testing.assert_allclose((meas**2).mean(axis=0), model.null_sigma(p) ** 2, rtol=0.03)


def test_measurement_is_exact_at_continuous_positions_not_snapped():
    sc = small([(0.7, 0.6), (2.2, 1.7)], [(0.8, 0.6), (2.1, 1.7)])
    model = SensingModel(bare(sc))
    a, b = model.change_tensor([[1.23, 1.01]]), model.change_tensor([[1.26, 1.01]])
    assert np.abs(a - b).max() > 0  # between two candidates the body really moved
    # continuity along x: a 1 um step changes D by a tiny fraction
    c = model.change_tensor([[1.230001, 1.01]])
    assert np.abs(a - c).max() < 1e-3 * np.abs(a).max()


@settings(max_examples=40, deadline=None)
@given(w=st.floats(0.1, 1.0), d=st.floats(0.1, 1.0), h=st.floats(0.3, 2.5), s=st.floats(0.03, 0.4))
def test_body_patches_tile_the_faces_with_outward_normals(w, d, h, s):
    P = BodyPatches(w, d, h, s)
    assert P.area.sum() == pytest.approx(w * d + 2 * h * (w + d), rel=1e-12)  # top + 4 sides
    centre = np.array([0.0, 0.0, h / 2])
    assert np.all(np.einsum("pk,pk->p", P.offset - centre, P.normal) > 0)  # outward
    assert np.allclose(np.linalg.norm(P.normal, axis=1), 1.0)
    # every patch lies on its face and is no larger than s along any side
    for axis, half in ((0, w / 2), (1, d / 2)):
        side = np.abs(P.normal[:, axis]) > 0
        assert np.allclose(np.abs(P.offset[side, axis]), half)
    assert np.allclose(P.offset[P.normal[:, 2] > 0, 2], h)
    side_x, side_y, side_z = P.pitch
    assert max(side_x, side_y, side_z) <= s * (1 + 1e-9)
    assert np.all((P.offset[:, 2] > 0) & (P.offset[:, 2] <= h + 1e-12))


@pytest.mark.parametrize("m", [1.0, 2.0])
def test_body_gain_equals_general_eq5_summed_over_patches(m):
    # two derivations of the body term: the vectorised ceiling form (vz . n.(S-q) / d^4) and the
    # general Eq. 5 of nlos.reflection_gain applied patch by patch
    sc = small([(0.7, 0.6), (2.2, 1.7), (1.4, 1.2)], [(0.8, 0.6), (2.1, 1.7), (1.5, 1.1)],
               **{"leds.semi_angle_deg": None, "leds.lambertian_order": m, "user.patch_m": 0.05,
                  "sensing.floor_element_m": 0.05})
    model = SensingModel(bare(sc))
    u, s = sc.user, sc.sensing
    for xy in ([1.234, 0.987], [0.6, 1.9]):
        q = model.patches.positions(np.array([xy]))[0]
        h = np.zeros((model.M, model.N))
        for p in range(model.patches.n):
            h += reflection_gain(model.led_xyz, q[p:p + 1], model.patches.normal[p], model.patches.area[p],
                                 u.reflectivity, model.pd_xyz, m, s.area_m2, model.fov_rad, s.refractive_index,
                                 s.filter_gain)[:, 0, :]
        np.testing.assert_allclose(model.body_gain(np.array([xy]))[0], h, rtol=1e-10, atol=1e-25)
    # and the lattice table at candidates, for this m
    idx = np.arange(0, model.K, 97)
    np.testing.assert_allclose(model.D[idx], model.change_tensor(model.candidates_xy[idx]), rtol=1e-9,
                               atol=1e-12 * np.abs(model.D).max())
