"""Sensing with room reflections (issue 12, item 4)."""

from __future__ import annotations

import numpy as np
import pytest

from isci.scenario import default_scenario
from isci.sensing import SensingModel
from isci.sensing.reflections import floor_shadow_mask
from isci.system import System

_FAST = {"sensing.floor_element_m": 0.25, "reflections.patch_m": 0.25, "reflections.sensing_patch_m": 0.5,
         "receiver.grid_spacing_m": 0.25}


@pytest.fixture(scope="module")
def base():
    return SensingModel(System(default_scenario().with_overrides(_FAST)))


@pytest.fixture(scope="module")
def refl():
    return SensingModel(System(default_scenario().with_overrides({**_FAST, "reflections.model": "all"})))


def test_off_means_no_hook(base):
    assert base.reflections is None


def test_zero_reflectivity_bit_identical(base):
    sc = default_scenario().with_overrides({**_FAST, "reflections.model": "all", "surfaces.floor": 0.0,
                                            "surfaces.ceiling": 0.0, "surfaces.walls": 0.0,
                                            "sensing.floor_reflectivity": 0.54})
    m = SensingModel(System(sc))
    # the Eq. 4 floor keeps its own reflectivity (sensing.floor_reflectivity); the room adds exactly 0
    assert np.array_equal(m.empty_gain, base.empty_gain)
    assert np.array_equal(m.D, base.D)


def test_floor_only_adds_nothing_to_the_empty_room(base):
    sc = default_scenario().with_overrides({**_FAST, "reflections.model": "all", "surfaces.ceiling": 0.0,
                                            "surfaces.walls": 0.0})
    m = SensingModel(System(sc))
    # the floor cannot light itself: all its light is the first bounce, which is Eq. 4
    assert np.array_equal(m.empty_gain, base.empty_gain)


def test_term_signs_and_size(refl, base):
    t = refl.reflections.terms(refl.candidates_xy[::7])
    assert np.all(t["T1"] >= 0) and np.all(t["T2"] >= 0) and np.all(t["T5"] >= 0)
    assert np.all(t["T3"] <= 0) and np.all(t["T4"] <= 0) and np.all(t["T6"] <= 0) and np.all(t["T7"] <= 0)
    assert np.all(refl.empty_gain > base.empty_gain)


def test_shadow_coverage_matches_slab_test(refl):
    """Closed-form coverage (shadow_x_intervals, exact in x) = independent segment-box slab test."""
    br = refl.reflections
    xy = np.array([[1.3, 2.2], [3.7, 0.9], [2.5, 2.5]])
    cov = br._coverage(xy, refl.pd_xyz)  # (B, N, Kf)
    fl = br.S.face("floor")
    n0, n1 = fl.shape
    q = 20
    e0, e1 = fl.edges
    u = (np.arange(q) + 0.5) / q
    sx = (e0[:-1, None] + np.diff(e0)[:, None] * u).ravel()
    sy = (e1[:-1, None] + np.diff(e1)[:, None] * u).ravel()
    gx, gy = np.meshgrid(sx, sy, indexing="ij")
    usr = refl.scenario.user
    m = floor_shadow_mask(xy, refl.pd_xyz, np.column_stack([gx.ravel(), gy.ravel()]), usr.width_m, usr.depth_m,
                          usr.height_m)
    ref = m.reshape(3, -1, n0, q, n1, q).mean(axis=(3, 5)).reshape(3, -1, n0 * n1)
    assert np.abs(cov - ref).max() < 0.1  # y sampled on 10 rows against 20 x 20 points
    assert abs(cov.sum() - ref.sum()) / ref.sum() < 0.02


def test_interpolated_fields_match_exact(refl):
    br = refl.reflections
    xy = refl.candidates_xy[::5] + 0.031
    a, x = br.terms(xy), br.terms(xy, exact=True)
    p = refl.system.baseline_powers()
    for k in ("T1", "T2", "T5", "T6"):
        ea = np.einsum("i,bij->bj", p, a[k])
        ex = np.einsum("i,bij->bj", p, x[k])
        assert np.abs(ea - ex).mean() / np.abs(ex).mean() < 0.2  # 0.5 m lattice here; 0.25 m default: ~3 %
    for k in ("T3", "T4", "T7"):
        assert np.array_equal(a[k], x[k])


def test_change_tensor_includes_reflections(refl):
    xy = refl.candidates_xy[[10, 200]]
    D = refl.change_tensor(xy)
    assert np.allclose(D, refl.D[[10, 200]], rtol=1e-10, atol=1e-16)


def test_against_brute_force_reference():
    """The reflection part of the signature (everything beyond the paper's first order) against an
    independent brute-force radiosity with the body inside (all orders, explicit visibility):
    the full first-order-in-body model (T1..T7) agrees far better than the strict second order
    (T1..T4, which even has the wrong sign); docs/reflections.md gives the numbers."""
    import math
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from _body_reference import delta_by_order

    from isci.physics import radiosity as R
    from isci.sensing.reflections import BodyReflections, body_lumps

    sc = default_scenario()
    m0 = SensingModel(System(sc.with_overrides({"sensing.floor_element_m": 0.25})))
    br = BodyReflections(m0, System(sc.with_overrides({"reflections.model": "all", "reflections.patch_m": 0.25,
                                                       "receiver.grid_spacing_m": 0.25})))
    S = R.RoomSurfaces((5, 5, 3), sc.surface_reflectivities(), 0.25)
    off, nor, ar = body_lumps(0.4, 0.25, 1.7, 0.2)
    w = m0.system.baseline_powers()
    s = sc.sensing
    g = s.area_m2 * s.refractive_index**2 / math.sin(math.radians(s.fov_deg)) ** 2
    pts = np.array([[2.6, 2.3], [4.0, 1.0]])
    T = br.terms(pts, exact=True)
    for b, (x, y) in enumerate(pts):
        lo, hi = np.array([x - 0.2, y - 0.125, 0.0]), np.array([x + 0.2, y + 0.125, 1.7])
        r = delta_by_order(S.centres, S.normals, S.areas, S.rho, np.array([x, y, 0.0]) + off, nor, ar,
                           sc.user.reflectivity, lo, hi, m0.led_xyz, w, 1.0, m0.pd_xyz, g, math.radians(s.fov_deg))
        ref = (r[1] - r[0])[1:].sum(axis=0)  # orders >= 2 of the reference
        full = sum(w @ v[b] for v in T.values())
        second = sum(w @ T[k][b] for k in ("T1", "T2", "T3", "T4"))
        e_full = np.abs(full - ref).sum() / np.abs(ref).sum()
        e_second = np.abs(second - ref).sum() / np.abs(ref).sum()
        assert e_full < 0.6
        assert e_full < 0.5 * e_second


def test_ray_continuation_hits_the_right_patch(refl):
    """_hit: the returned patch lies in the plane where the ray leaves the room and contains the
    exit point (checked against the patch rectangles directly)."""
    br = refl.reflections
    S = br.S
    rng = np.random.default_rng(2)
    c = rng.uniform([0.2, 0.2, 0.1], [4.8, 4.8, 2.9], (500, 3))
    v = rng.normal(size=(500, 3))
    k = br._hit(c, v)
    for ci, vi, ki in zip(c, v, k):
        f = next(f for f in S.faces if f.offset <= ki < f.offset + f.n)
        t = (f.plane_m - ci[f.axis]) / vi[f.axis]
        assert t > 0
        p = ci + t * vi
        assert np.all((p >= -1e-9) & (p <= S.dims + 1e-9))  # the first plane the ray meets
        i0, i1 = divmod(ki - f.offset, f.shape[1])
        e0, e1 = f.edges
        assert e0[i0] - 1e-9 <= p[f.axes[0]] <= e0[i0 + 1] + 1e-9
        assert e1[i1] - 1e-9 <= p[f.axes[1]] <= e1[i1 + 1] + 1e-9
