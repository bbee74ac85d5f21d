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
    assert np.all(t["T1"] >= 0) and np.all(t["T2"] >= 0)
    assert np.all(t["T3"] <= 0) and np.all(t["T4"] <= 0)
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
    for k in ("T1", "T2"):
        ea = np.einsum("i,bij->bj", p, a[k])
        ex = np.einsum("i,bij->bj", p, x[k])
        assert np.abs(ea - ex).mean() / np.abs(ex).mean() < 0.08
    for k in ("T3", "T4"):
        assert np.array_equal(a[k], x[k])


def test_change_tensor_includes_reflections(refl):
    xy = refl.candidates_xy[[10, 200]]
    D = refl.change_tensor(xy)
    assert np.allclose(D, refl.D[[10, 200]], rtol=1e-10, atol=1e-16)
