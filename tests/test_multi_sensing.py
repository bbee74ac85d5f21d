"""Several occupants (issue 11): joint forward model against brute force, estimator, CLI, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from isci.errors import InputError
from isci.scenario import default_scenario
from isci.sensing import SensingModel, localization_study
from isci.sensing.multi import (JointModel, MultiLocalizer, gospa, multi_localization_study, sample_separated,
                                segments_hit_boxes, sum_vs_joint)
from isci.system import System


@pytest.fixture(scope="module")
def model10():
    sc = default_scenario().with_overrides({"sensing.features": "per-led"})
    return SensingModel(System(sc))


# ---------------------------------------------------------------------------- brute force (independent)
def _hit(p0, p1, box):
    """Explicit slab test of one family of segments against one box [x0,x1]x[y0,y1]x[z0,z1]."""
    t0 = np.zeros(p0.shape[:-1])
    t1 = np.ones(p0.shape[:-1])
    for ax in range(3):
        lo, hi = box[2 * ax], box[2 * ax + 1]
        a = p0[..., ax]
        d = p1[..., ax] - a
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo - a) / d
            tb = (hi - a) / d
        par = d == 0
        inside = (a > lo) & (a < hi)
        tmin = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(ta, tb))
        tmax = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(ta, tb))
        t0 = np.maximum(t0, tmin)
        t1 = np.minimum(t1, tmax)
    return t1 > t0 + 1e-12


def brute_force_joint(model, xy, sizes, sub=40):
    """D (M, N) of several cuboid bodies: every floor element (sub points on its row's centre
    line, each tested against every body for the LED and PD segments) and every body patch
    (Eq. 5 by hand, blocked when a segment to the LED or PD passes through another body)."""
    sc = model.scenario
    s, u = sc.sensing, sc.user
    led, pd = model.led_xyz, model.pd_xyz
    M, N = len(led), len(pd)
    mm = float(sc.leds.m)
    fov = math.radians(s.fov_deg)
    g = s.refractive_index**2 / math.sin(fov) ** 2
    boxes = [(x - w / 2, x + w / 2, y - d / 2, y + d / 2, 0.0, h) for (x, y), (w, d, h) in zip(xy, sizes)]
    # ---- floor: element centres, Eq. 4 weights, removed fraction from sub-point tests
    grid = model.grid
    e = grid.side_m
    q = grid.xy  # (K, 2)
    offs = (np.arange(sub) + 0.5) / sub * e - e / 2
    pts = np.stack([q[:, None, 0] + offs[None, :], np.repeat(q[:, None, 1], sub, 1), np.zeros((len(q), sub))], -1)
    blockL = np.zeros((len(q), sub, M), bool)
    blockP = np.zeros((len(q), sub, N), bool)
    for bx in boxes:
        blockL |= _hit(pts[:, :, None, :], led[None, None, :, :], bx)
        blockP |= _hit(pts[:, :, None, :], pd[None, None, :, :], bx)
    frac = (blockL[:, :, :, None] | blockP[:, :, None, :]).mean(axis=1)  # (K, M, N)
    q3 = np.column_stack([q, np.zeros(len(q))])
    dL = led[None, :, :] - q3[:, None, :]  # (K, M, 3)
    dP = pd[None, :, :] - q3[:, None, :]
    rL = np.linalg.norm(dL, axis=2)
    rP = np.linalg.norm(dP, axis=2)
    cos_phi = dL[..., 2] / rL  # LED faces down, element faces up: cos(phi) = cos(alpha)
    cos_psi = dP[..., 2] / rP
    gP = np.where(cos_psi >= math.cos(fov) - 1e-12, g, 0.0)
    h = (s.floor_reflectivity * (mm + 1) * s.area_m2 * e * e / (2 * math.pi**2)
         * (cos_phi**mm * cos_phi / rL**2)[:, :, None] * (cos_psi * cos_psi * gP * s.filter_gain / rP**2)[:, None, :])
    removed = np.sum(h * frac, axis=0)
    # ---- body patches
    from isci.sensing.body import BodyPatches

    gain = np.zeros((M, N))
    for b, ((x, y), (w, d, hh)) in enumerate(zip(xy, sizes)):
        pt = BodyPatches(w, d, hh, u.patch_m)
        c = pt.offset + np.array([x, y, 0.0])
        nrm = pt.normal
        for i in range(M):
            vi = led[i] - c
            di = np.linalg.norm(vi, axis=1)
            cphi = vi[:, 2] / di
            calpha = np.einsum("pk,pk->p", nrm, vi) / di
            okL = (cphi > 0) & (calpha > 0)
            for ob, bx in enumerate(boxes):
                if ob != b:
                    okL &= ~_hit(c, np.broadcast_to(led[i], c.shape), bx)
            for j in range(N):
                vj = pd[j] - c
                dj = np.linalg.norm(vj, axis=1)
                cbeta = np.einsum("pk,pk->p", nrm, vj) / dj
                cpsi = vj[:, 2] / dj
                ok = okL & (cbeta > 0) & (cpsi >= math.cos(fov) - 1e-12)
                for ob, bx in enumerate(boxes):
                    if ob != b:
                        ok &= ~_hit(c, np.broadcast_to(pd[j], c.shape), bx)
                hp = (u.reflectivity * (mm + 1) * s.area_m2 * pt.area / (2 * math.pi**2 * di**2 * dj**2)
                      * cphi**mm * calpha * cbeta * cpsi * s.filter_gain * g)
                gain[i, j] += np.sum(np.where(ok, hp, 0.0))
    return gain - removed


@pytest.mark.parametrize("xy", [
    [(2.0, 2.5), (2.3, 2.6)],  # two bodies overlapping in space
    [(1.6, 2.0), (2.2, 2.3), (2.0, 2.9)],  # three bodies with overlapping shadows
])
def test_joint_model_equals_brute_force(model10, xy):
    J = JointModel(model10)
    u = model10.scenario.user
    sizes = [(u.width_m, u.depth_m, u.height_m)] * len(xy)
    D = J.change_tensor(np.array(xy))
    ref = brute_force_joint(model10, np.array(xy), sizes)
    scale = np.abs(ref).max()
    assert np.abs(D - ref).max() <= 1e-2 * scale  # sub-point sampling of the fractional x-coverage
    assert np.linalg.norm(D - ref) <= 5e-3 * np.linalg.norm(ref)
    # the naive sum differs from both by more than that (the bodies interact here)
    S = J.sum_tensor(np.array(xy))
    assert np.linalg.norm(S - ref) > 3 * np.linalg.norm(D - ref)


def test_joint_model_sitting_body_brute_force(model10):
    J = JointModel(model10)
    u, o = model10.scenario.user, model10.scenario.occupants
    xy = np.array([(3.0, 2.0), (3.4, 2.2)])
    D = J.change_tensor(xy, ["standing", "sitting"])
    ref = brute_force_joint(model10, xy, [(u.width_m, u.depth_m, u.height_m),
                                          (o.sit_width_m, o.sit_depth_m, o.sit_height_m)])
    assert np.linalg.norm(D - ref) <= 5e-3 * np.linalg.norm(ref)


def test_joint_of_one_body_is_the_single_model(model10):
    J = JointModel(model10)
    x = np.array([[1.234, 3.21]])
    assert np.array_equal(J.change_tensor(x), model10.change_tensor(x)[0])
    # the general path (removed gain by union of intervals, patches with no blocker) agrees too
    gen = J.body_gain(x) - J.removed_gain(x)
    assert np.allclose(gen, model10.change_tensor(x)[0], rtol=1e-10, atol=1e-12 * np.abs(gen).max())


def test_far_apart_bodies_add(model10):
    J = JointModel(model10)
    p = model10.system.baseline_powers()
    # two bodies in opposite corners: shadows apart -> the sum is (nearly) exact
    assert sum_vs_joint(J, np.array([(0.5, 0.5), (4.5, 4.5)]), p)["rel_l2"] < 1e-2


def test_segment_box_slab():
    box = np.array([[0.0, 1.0, 0.0, 1.0, 0.0, 1.0]])
    assert segments_hit_boxes(np.array([-1.0, 0.5, 0.5]), np.array([2.0, 0.5, 0.5]), box)[0]
    assert not segments_hit_boxes(np.array([-1.0, 1.5, 0.5]), np.array([2.0, 1.5, 0.5]), box)[0]
    assert not segments_hit_boxes(np.array([-1.0, 0.5, 0.5]), np.array([-0.5, 0.5, 0.5]), box)[0]
    assert segments_hit_boxes(np.array([0.5, 0.5, 0.5]), np.array([0.5, 0.5, 3.0]), box)[0]  # starts inside


# ---------------------------------------------------------------------------- GOSPA by hand
def test_gospa_hand_values():
    d, e, miss, false = gospa([(0, 0), (3, 0)], [(0.3, 0.4)], c=1.0, p=2.0)
    assert math.isclose(d, math.sqrt(0.25 + 0.5)) and miss == 1 and false == 0
    d, *_ = gospa(np.zeros((0, 2)), np.zeros((0, 2)))
    assert d == 0.0
    d, *_ = gospa([(0, 0)], [(5, 5)], c=2.0, p=1.0)
    assert math.isclose(d, 2.0)  # one miss + one false: 2 * c / 2


# ---------------------------------------------------------------------------- estimator
def test_two_people_seeded_small_set():
    """Paper room, per-LED features, 0.05 m elements, two people >= 1 m apart (small seeded set)."""
    sc = default_scenario().with_overrides({"sensing.features": "per-led", "sensing.floor_element_m": 0.05})
    system = System(sc)
    loc = multi_localization_study(system, 2, positions=60, seed=3, min_separation_m=1.0)
    assert loc["count_accuracy_pct"] >= 95.0  # must-hold 1 threshold (here 58 of 60)
    assert loc["error_m"]["mean"] <= 0.10
    assert set(loc["count_confusion"]) == {"2"}
    assert math.isclose(sum(loc["count_confusion"]["2"].values()), 1.0)


def test_one_occupant_equals_single_user(model10):
    system = model10.system
    single = localization_study(system, positions=300, seed=7, model=model10)
    multi = multi_localization_study(system, 1, positions=300, seed=7, model=model10)
    assert multi["error_m"] == single["error_m"]
    assert multi["detected_pct"] == single["detected_pct"]


def test_empty_room_counts_zero(model10):
    p = model10.system.baseline_powers()
    rng = np.random.default_rng(0)
    J = JointModel(model10)
    meas = np.stack([J.measure(np.zeros((0, 2)), p, rng) for _ in range(200)])
    res = MultiLocalizer(model10, p, mismatch=0.1).locate(meas)
    assert np.mean(res.count == 0) >= 0.98  # false-alarm rate alpha = 1e-3


def test_noise_free_two_people_on_candidates(model10):
    """Two people on candidate centres far apart, no noise: the sum model is exact up to the
    interaction, the estimator finds both within one element."""
    p = model10.system.baseline_powers()
    J = JointModel(model10)
    xy = model10.candidates_xy[[5 * 50 + 8, 40 * 50 + 41]]
    D = J.change_tensor(xy)
    from isci.sensing.measure import signed_change

    meas = np.abs(signed_change(model10, D[None], p))
    res = MultiLocalizer(model10, p, mismatch=0.2).locate(meas)
    assert res.count[0] == 2
    _, err, miss, false = gospa(xy, res.positions(0))
    assert miss == 0 and false == 0 and err.max() <= 0.11


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("over", [{"sensing.max_occupants": 0}, {"sensing.max_occupants": 1000},
                                  {"room.length_m": 1.5, "room.width_m": 1.5, "leds.count": 2,
                                   "occupants.walkers": 4}])
def test_bad_occupant_config(over):
    with pytest.raises(InputError):
        default_scenario().with_overrides(over)


def test_people_that_do_not_fit(model10):
    with pytest.raises(InputError):
        sample_separated(model10.system, 4, 6.0, np.random.default_rng(0), tries=200)


def test_cli_locate_occupants(tmp_path, capsys):
    from isci.cli import main

    out = tmp_path / "loc.json"
    rc = main(["locate", "--occupants", "2", "--min-separation-m", "1.0", "--positions", "12", "--seed", "1",
               "--json", str(out)])
    assert rc == 0
    loc = json.loads(out.read_text())["localization"]
    for k in ("positions", "candidates", "floor_element_m", "error_m", "detected_pct", "occupants",
              "count_accuracy_pct", "count_confusion", "gospa_m"):
        assert k in loc
    assert loc["occupants"] == 2 and {"mean", "p95", "c_m", "p", "alpha"} <= set(loc["gospa_m"])
    bad = tmp_path / "bad.json"
    assert main(["locate", "--occupants", "9", "--positions", "3", "--json", str(bad)]) == 2
    assert not bad.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--occupants" in err[0]


def test_backward_step_drops_the_phantom(model10):
    """Forward-backward: from a 4-fit of three true candidates + one phantom, dropping each
    occupant and refining recovers the three (a sum-model measurement: their loss is 0)."""
    p = model10.system.baseline_powers()
    loc = MultiLocalizer(model10, p, mismatch=0.1)
    true = np.array([6 * 50 + 9, 25 * 50 + 38, 42 * 50 + 12])
    m = np.abs(loc.S[true].sum(axis=0))[None, :]  # exactly the sum model, no noise
    phantom = 30 * 50 + 25
    fit = np.array([[true[0], phantom, true[1], true[2]]])
    back, L = loc._drop_one(m, fit, 4)
    assert sorted(back[0].tolist()) == sorted(true.tolist())
    assert L[0] <= 1e-6 * float(np.sum(m * m))
    assert loc._loss(m, fit)[0] > L[0]  # the phantom made the fit worse


def test_refinement_of_one_fix_equals_the_batch_refinement(model10):
    # the closed loop refines one fix at a time on a path without the batch axis: it must pick
    # exactly the candidates the batch path picks for the same fix (here: the fix twice in a batch)
    loc = MultiLocalizer(model10, model10.system.baseline_powers())
    joint, rng = JointModel(model10), np.random.default_rng(8)
    for t in range(40):
        n = 1 + t % 4
        x = sample_separated(model10.system, n, 1.0, rng)
        m = joint.measure(x, model10.system.baseline_powers(), rng)[None, :]
        start = rng.integers(0, len(loc.S), size=(1, n))
        one = loc._refine(m.copy(), start.copy(), n)
        two = loc._refine(np.vstack([m, m]), np.vstack([start, start]), n)
        assert np.array_equal(one[0], two[0]) and np.array_equal(two[0], two[1])


def _plain_descent(loc, m, idx, n, sweeps):
    """Coordinate descent written out: every occupant of every fix evaluated in every sweep over
    its (2w+1)^2 window (invalid candidates barred, staying allowed), one fix at a time."""
    S = loc.S
    out = idx.copy()
    c = len(loc._du) // 2
    for b in range(len(m)):
        cur = out[b]
        for _ in range(sweeps):
            moved = False
            for q in range(n):
                other = S[cur].sum(axis=0) - S[cur[q]]
                win = loc._nbr[cur[q]]
                L = np.array([np.sum((m[b] - np.abs(other + S[k])) ** 2) for k in win], dtype=float)
                L[~loc.valid[win]] = np.inf
                L[c] = np.sum((m[b] - np.abs(other + S[win[c]])) ** 2)
                k = win[int(np.argmin(L))]
                if k != cur[q]:
                    cur[q], moved = k, True
            if not moved:
                break
    return out


def test_refinement_equals_plain_coordinate_descent(model10):
    # the refinement skips occupants that cannot move (their last evaluation kept them, nobody
    # moved since) and keeps running sums; it must end where the plain descent ends
    p = model10.system.baseline_powers()
    loc = MultiLocalizer(model10, p, mismatch=0.05)
    joint, rng = JointModel(model10), np.random.default_rng(21)
    for t in range(24):
        n = 1 + t % 4
        x = sample_separated(model10.system, n, 1.0, rng)
        m = joint.measure(x, p, rng)[None, :]
        start = rng.integers(0, len(loc.S), size=(1, n))
        got = loc._refine(m.copy(), start.copy(), n, sweeps=3)
        ref = _plain_descent(loc, m, start.copy(), n, sweeps=3)
        assert np.array_equal(got, ref)


def test_locate_does_not_depend_on_the_block_size(model10):
    p = model10.system.baseline_powers()
    loc = MultiLocalizer(model10, p)
    joint, rng = JointModel(model10), np.random.default_rng(5)
    meas = np.stack([joint.measure(sample_separated(model10.system, 1 + k % 3, 1.0, rng), p, rng) for k in range(48)])
    a, b = loc.locate(meas, block=16), loc.locate(meas, block=64)
    assert np.array_equal(a.count, b.count) and np.array_equal(a.index, b.index)


def test_order_thresholds_are_the_chi_square_quantiles(model10):
    # the thresholds come from isci.physics.noise.chi2_isf (no SciPy special functions); they are
    # the chi-square quantiles of SciPy to ~1e-14
    from scipy.special import chdtri

    loc = MultiLocalizer(model10, model10.system.baseline_powers(), mismatch=0.05)
    assert loc.threshold == pytest.approx(float(chdtri(loc.F, loc.alpha)), rel=1e-13)
    assert loc.cap == pytest.approx(float(chdtri(1, loc.alpha)), rel=1e-13)


def test_serial_matmul_equals_the_plain_product():
    """The screening products split for single-threaded BLAS equal ``a @ b.T`` (both branches:
    GEMV for one measurement, GEMM column blocks for a batch; a block size that does not divide K)."""
    from isci.sensing.multi import _serial_matmul

    rng = np.random.default_rng(7)
    for A, K, F in ((1, 1001, 64), (37, 613, 64), (3, 5, 8)):
        a, b = rng.normal(size=(A, F)), rng.normal(size=(K, F))
        got = _serial_matmul(a, b)
        assert got.shape == (A, K)
        np.testing.assert_allclose(got, a @ b.T, rtol=1e-12, atol=1e-12)
