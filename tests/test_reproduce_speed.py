"""Issue 13 must-hold 3 (``isci reproduce --no-figures`` <= 0.7 s): the faster paths equal the
former ones. No test here is timed (the wall time is ``benchmarks/bench_reproduce.py``).

- imports: ``isci`` and ``isci.cli`` (and the modules of the reproduce path) load no SciPy,
  pandas, pyarrow or matplotlib; the CLI registers only the command it runs;
- the paper loop: ``Controller.decide`` (one batched localisation per mode) equals
  ``Controller.step`` row by row, and ``simulate`` equals the step-by-step loop on the same
  measurements;
- the fingerprint table: the LED-by-LED intersection term equals a pair-by-pair loop to the
  last bit, the slice-loop prefix sums equal ``np.cumsum``, the column form of the body patch
  sums equals the patch-by-patch form;
- the JSON writer writes the text of ``json.dumps(indent=2)``.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from isci.control import MODES, Controller
from isci.scenario import default_scenario
from isci.system import System

FAST = {"receiver.grid_spacing_m": 0.2, "sensing.floor_element_m": 0.2, "trajectory.wander_s": 6.0,
        "trajectory.dwell_s": 4.0, "trajectory.wander_back_s": 4.0, "trajectory.empty_before_s": 1.0,
        "trajectory.empty_after_s": 1.0}
HEAVY = ("scipy", "pandas", "pyarrow", "matplotlib")


@pytest.fixture(scope="module")
def stack():
    from isci.optimize import solve_modes
    from isci.sensing import SensingModel

    system = System(default_scenario().with_overrides(FAST))
    return system, SensingModel(system), solve_modes(system)


def test_importing_isci_the_cli_and_the_reproduce_path_loads_no_heavy_library():
    heavy = f"sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r})"
    code = (f"import sys, json\nimport isci, isci.cli\na = {heavy}\n"
            "import isci.cli.reproduce, isci.reporting.reproduce, isci.control.safeguarded, isci.control.simulation, "
            f"isci.sensing, isci.optimize, isci.system\nprint(json.dumps([a, {heavy}]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == [[], []]


def test_cli_registers_only_the_command_it_runs():
    code = ("import sys, io, contextlib\nimport isci.cli\nbuf = io.StringIO()\n"
            "with contextlib.redirect_stdout(buf):\n    rc = isci.cli.main(['--debug', 'scenario', 'show'])\n"
            "assert rc == 0 and 'paper' in buf.getvalue()\n"
            "print([c for c in isci.cli.COMMANDS if c != 'scenario' and 'isci.cli.' + c in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_full_parser_for_help_and_unknown_names(capsys):
    from isci.cli import main

    assert main(["bogus"]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'bogus'" in err and "'sweep-report'" in err and "'reproduce'" in err
    assert main(["sweep-report", "--help"]) == 0  # a second parser of the sweep module
    assert "isci sweep-report" in capsys.readouterr().out
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("isci ")


# ---------------------------------------------------------------------------- the paper loop
def test_decide_equals_step_row_by_row(stack):
    system, sensing, modes = stack
    from isci.control.simulation import _premeasure
    from isci.control.trajectory import generate_trajectory

    traj = generate_trajectory(system)
    ctl = Controller(system, sensing, modes)
    pre = _premeasure(sensing, traj.xy, traj.occupied, {m: ctl.mode_powers(m) for m in MODES},
                      np.random.default_rng(3))
    for m in MODES:
        det, est, reg = ctl.decide(pre[m], m)
        for k in range(len(traj)):
            ctl.mode = m
            d = ctl.step(pre[m][k])
            assert d.detected == det[k] and d.region == reg[k]
            np.testing.assert_array_equal(d.estimate_xy, est[k])  # NaN where not detected
    assert ctl.decide(pre["no_user"][:0], "no_user")[0].shape == (0,)


def test_decide_with_a_duck_typed_localiser(stack):
    """A localiser without ``n_features`` (any object with ``locate``): rows as ``step`` sees them."""
    from types import SimpleNamespace

    system, _, _ = stack

    class Echo:  # the measurement is the estimate; NaN = nobody
        def localizer(self, powers):
            def locate(m):
                det = np.isfinite(m).all(axis=1)
                return SimpleNamespace(detected=det, xy=np.where(det[:, None], m, np.nan))
            return SimpleNamespace(locate=locate)

    modes = {m: SimpleNamespace(powers_w=np.full(system.n_leds, 10.0 * (i + 1)), fallback=False)
             for i, m in enumerate(MODES)}
    ctl = Controller(system, Echo(), modes)
    meas = np.array([system.regions.mic.center, [np.nan, np.nan], [0.1, 0.1]])
    det, est, reg = ctl.decide(meas, "uniformity")
    for k in range(len(meas)):
        ctl.mode = "uniformity"
        d = ctl.step(meas[k])
        assert (d.detected, d.region) == (det[k], reg[k])
        np.testing.assert_array_equal(d.estimate_xy, est[k])
    assert list(reg) == ["activity", "none", "outside"]


def test_simulate_equals_the_step_by_step_loop(stack):
    system, sensing, modes = stack
    from isci.control.simulation import _premeasure, simulate
    from isci.control.trajectory import generate_trajectory

    traj = generate_trajectory(system)
    sim = simulate(system, traj, rng=np.random.default_rng(11), sensing=sensing, modes=modes)
    ctl = Controller(system, sensing, modes)
    pre = _premeasure(sensing, traj.xy, traj.occupied, {m: ctl.mode_powers(m) for m in MODES},
                      np.random.default_rng(11))  # the same draws as simulate's
    tl = sim.timeline
    assert len(set(tl["mode"].tolist())) >= 2  # the walk switches modes
    for k in range(len(traj)):
        d = ctl.step(pre[ctl.mode][k])
        assert (d.detected, d.region, d.mode, d.fallback) == (tl["detected"][k], tl["region"][k], tl["mode"][k],
                                                             tl["fallback"][k])
        np.testing.assert_array_equal(d.estimate_xy, tl["est_xy"][k])
        np.testing.assert_array_equal(d.powers_w, tl["powers_w"][k])


def test_batched_localisation_equals_one_query_at_a_time(stack):
    _, sensing, modes = stack
    loc = sensing.localizer(modes["uniformity"].powers_w)
    rng = np.random.default_rng(4)
    T = loc.table
    q = np.abs(T[rng.integers(0, len(T), 300)] + rng.normal(0.0, 1.0, (300, T.shape[1])) * loc.sigma0)
    q[:5] = T[:5]  # exact fingerprints
    batch = loc.locate(q)
    for b in range(len(q)):
        one = loc.locate(q[b:b + 1])
        assert one.detected[0] == batch.detected[b] and one.index[0] == batch.index[b]
        np.testing.assert_array_equal(one.xy[0], batch.xy[b])
        assert one.loss[0] == batch.loss[b] or (np.isnan(one.loss[0]) and np.isnan(batch.loss[b]))


# ---------------------------------------------------------------------------- the fingerprint table
def _pairs_pair_by_pair(model, B, r0L, nL, sL, ulL, urL, r0P, nP, sP, ulP, urP):
    """The intersection term pair (i, j) by pair: the loop the LED-by-LED form replaced."""
    ny, nx = model.grid.shape
    t3 = np.zeros((B, model.M, model.N))
    for i in range(model.M):
        for j in range(model.N):
            for b in range(B):
                a0 = max(r0L[b, i], r0P[b, j])
                a1 = min(r0L[b, i] + nL[b, i], r0P[b, j] + nP[b, j])
                if a1 <= a0:
                    continue
                row = np.arange(a0, a1)
                eL = sL[b, i] + row - r0L[b, i]
                eP = sP[b, j] + row - r0P[b, j]
                ul = np.maximum(ulL[eL], ulP[eP])
                ur = np.maximum(np.minimum(urL[eL], urP[eP]), ul)
                base = ((i * model.N + j) * ny + row) * (nx + 1)
                vals = model._F(model._W_pair, base, ur) - model._F(model._W_pair, base, ul)
                t3[b, i, j] = np.add.reduceat(vals, [0])[0]
    return t3


def test_led_by_led_intersection_term_is_bit_identical(stack):
    _, model, _ = stack
    xy = np.vstack([model.candidates_xy[::7][:40], np.random.default_rng(5).uniform(0.2, 4.8, (30, 2))])
    segL = model._segments(xy, model.led_xyz)
    segP = model._segments(xy, model.pd_xyz)
    args = (len(xy), *segL[:3], *segL[4:6], *segP[:3], *segP[4:6])
    ref = _pairs_pair_by_pair(model, *args)
    np.testing.assert_array_equal(model._pairs_looped(*args), ref)
    np.testing.assert_array_equal(model._pairs_flat(*args), ref)
    assert np.abs(ref).max() > 0


def test_slice_loop_prefix_sums_equal_numpy_cumsum():
    from isci.sensing.body import _cumsum0

    rng = np.random.default_rng(6)
    X = rng.normal(size=(13, 7, 4, 3))
    X[0, 0, 0, 0] = -0.0
    np.testing.assert_array_equal(_cumsum0(X, np.empty_like(X)), np.cumsum(X, axis=0))
    Y = X.copy()
    Yt = np.moveaxis(Y, 1, 0)
    _cumsum0(Yt, Yt)  # in place along axis 1
    np.testing.assert_array_equal(Y, np.cumsum(X, axis=1))
    assert math.copysign(1.0, _cumsum0(X, np.empty_like(X))[0, 0, 0, 0]) == -1.0
    assert _cumsum0(X[:0], X[:0]).shape == (0, 7, 4, 3)


@pytest.mark.parametrize("m", [1.0, 1.7])
def test_column_form_of_the_body_sums_equals_patch_by_patch(stack, monkeypatch, m):
    from isci.sensing import body

    _, model, _ = stack
    u, s = model.scenario.user, model.scenario.sensing
    P = body.BodyPatches(u.width_m, u.depth_m, u.height_m, u.patch_m)
    xy = np.random.default_rng(7).uniform(0.1, 4.9, (21, 2))
    args = (P, model.led_xyz, model.pd_xyz, m, u.reflectivity, s.area_m2, model.fov_rad, model.g, s.filter_gain)
    assert body._side_columns(P) is not None
    fast = body.patch_sum_gain(xy, *args)
    monkeypatch.setattr(body, "_side_columns", lambda patches: None)
    ref = body.patch_sum_gain(xy, *args)
    np.testing.assert_allclose(fast, ref, rtol=1e-13, atol=1e-14 * np.abs(ref).max())
    np.testing.assert_allclose(fast[3:4], ref[3:4], rtol=1e-13, atol=1e-14 * np.abs(ref).max())


def test_table_with_a_worker_thread_equals_the_sequential_build(stack, monkeypatch):
    from isci.sensing import SensingModel, table

    system, ref, _ = stack
    xy = np.random.default_rng(8).uniform(0.3, 4.7, (40, 2))
    want = ref._change_tensor(xy)
    for threads in (True, False):
        monkeypatch.setattr(table, "_TABLE_THREADS", threads)
        m = SensingModel(system, prefetch_xy=xy)
        np.testing.assert_array_equal(m.D, ref.D)
        assert m._ct_last[0] == xy.tobytes()
        np.testing.assert_array_equal(m.change_tensor(xy), want)  # the prefetched tensor, from the cache


def test_an_error_in_the_table_worker_reaches_the_caller(stack, monkeypatch):
    import threading

    from isci.sensing import SensingModel, table

    def boom(*args, **kwargs):
        raise MemoryError("lattice")

    monkeypatch.setattr(table, "_TABLE_THREADS", True)
    monkeypatch.setattr(table, "lattice_body_gain", boom)
    with pytest.raises(MemoryError, match="lattice"):
        SensingModel(stack[0], prefetch_xy=[[1.0, 1.0]])
    assert not [t for t in threading.enumerate() if t.name == "isci-table"]


# ---------------------------------------------------------------------------- JSON
def test_json_writer_writes_the_text_of_json_dumps():
    from isci.io import _jsonable, to_json_text

    data = {"a": [], "b": {}, "c": [1, 2.5, float("nan"), float("inf"), None, True, False, "\u00fc\n\"x", -0.0],
            "d": (1, (2, [])), "e": np.arange(3), "f": np.array([1.0, np.nan]), "g": np.float32(0.1),
            "h": np.int64(7), "i": np.bool_(True), "j": np.array(2.5), "k": np.zeros((2, 2)),
            "l": np.array([True, False]), 3: "int key", "m": np.array([]), "n": [np.float64(1e300) * 10],
            "p": np.array([1.5, 2.0, 1e-300]), "q": np.str_("s"), "r": 10**30, "s": {"t": [{"u": [[]]}]}}
    with np.errstate(over="ignore"):
        assert to_json_text(data) == json.dumps(_jsonable(data), indent=2, allow_nan=False)
    with pytest.raises(TypeError, match="set is not JSON serializable"):
        to_json_text({"x": {1, 2}})


def _alpha_beta_vector_reference(trk, z, dt):
    """The alpha-beta step in its vector form (module docstring of ``isci.control.tracker``),
    written independently of the scalar code: predict, gate, re-acquire, update, clip."""
    z = np.asarray(z, float)
    trk.jumped = False
    if not np.isfinite(trk.x).all():
        if np.isfinite(z).all():
            trk.x, trk.v = z.copy(), np.zeros(2)
        return trk.x.copy()
    xp = trk.x + trk.v * dt
    if not np.isfinite(z).all():
        trk.x, trk.v = xp, trk.v * math.exp(-dt * math.log(2.0))
        return trk.x.copy()
    r = z - xp
    if math.hypot(*r) > trk.gate_m:
        trk.rejected += 1
        if trk.outliers and math.hypot(*(z - np.asarray(trk.outliers[-1]))) > trk.gate_m:
            trk.outliers = []
        trk.outliers.append([float(z[0]), float(z[1])])
        if len(trk.outliers) >= trk.reacquire_steps:
            trk.jumped, trk.x, trk.v, trk.outliers = True, z.copy(), np.zeros(2), []
        else:
            trk.x = xp
        return trk.x.copy()
    trk.outliers = []
    trk.x = xp + trk.alpha * r
    trk.v = trk.v + (trk.beta / max(dt, 1e-12)) * r
    sp = math.hypot(*trk.v)
    if sp > trk.v_max:
        trk.v = trk.v * (trk.v_max / sp)
    return trk.x.copy()


def test_scalar_alpha_beta_update_equals_the_vector_form_bit_for_bit():
    """The tracker's scalar update (issue 13: fewer NumPy calls per safeguarded step) gives the
    same bits as the vector form, over walks with missed fixes, outliers, jumps and fast runs."""
    from isci.control.tracker import AlphaBetaTracker

    rng = np.random.default_rng(7)
    for trial in range(20):
        fast, ref = AlphaBetaTracker(gate_m=0.75, v_max_m_s=1.5), AlphaBetaTracker(gate_m=0.75, v_max_m_s=1.5)
        x = rng.uniform(0, 5, 2)
        for k in range(300):
            x = x + rng.normal(0, 0.08 if trial % 2 else 0.3, 2)
            z = x.copy()
            u = rng.random()
            if u < 0.1:
                z[:] = np.nan  # missed fix
            elif u < 0.15:
                z = z + rng.uniform(-3, 3, 2)  # outlier
            dt = float(rng.choice([0.1, 0.1, 0.25, 1e-13]))
            a, b = fast.update(z, dt), _alpha_beta_vector_reference(ref, z, dt)
            assert a.tobytes() == b.tobytes() and fast.v.tobytes() == ref.v.tobytes()
            assert (fast.jumped, fast.rejected, fast.outliers) == (ref.jumped, ref.rejected, ref.outliers)
