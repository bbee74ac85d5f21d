"""Issue 9: every hostile scenario of the issue gives exit 2, one line naming the field and the
rule, nothing written — and the resource cases are refused before anything big is allocated.

Each case runs ``isci.cli.main`` in-process on a file in tmp_path. The paper scenario is the
base of every case file (``base = "paper"``), so each file holds only the one change.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from isci import geometry, resources
from isci.cli import main
from isci.errors import GeometryError, InputError
from isci.scenario import default_scenario, load_scenario

#: peak traced memory of a refused case: far below any refused allocation (the paper's own
#: table needs ~90 MiB, every refused size is >= GiB)
REFUSED_PEAK = 64 * 2**20


def _run(capsys, argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _file(tmp_path, body: str, name: str = "case.toml"):
    f = tmp_path / name
    f.write_text('base = "paper"\n' + body + "\n")
    return f


def _assert_refused(rc, err, field, rule, out_file=None):
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("isci: error: "), err
    assert field in lines[0], err
    assert rule in lines[0], err
    assert "Traceback" not in err
    if out_file is not None:
        assert not out_file.exists()


# (id, scenario body, command, field, rule)
CASES = [
    ("snr-inf", "[modes]\nsnr_threshold_db = inf", "evaluate", "modes.snr_threshold_db", "finite"),
    ("snr-nan", "[modes]\nsnr_threshold_db = nan", "evaluate", "modes.snr_threshold_db", "finite"),
    ("snr-1e308", "[modes]\nsnr_threshold_db = 1e308", "evaluate", "modes.snr_threshold_db", "less than or equal to 200"),
    ("pmax-inf", "[leds]\np_max_w = inf", "evaluate", "leds.p_max_w", "finite"),
    ("pfixed-inf", "[leds]\np_fixed_w = inf", "evaluate", "leds.p_fixed_w", "finite"),
    ("length-inf", "[room]\nlength_m = inf", "evaluate", "room.length_m", "finite"),
    ("length-bool", "[room]\nlength_m = true", "evaluate", "room.length_m", "must be a number"),
    ("eta-string", '[leds]\neta_lm_per_w = "171.5"', "evaluate", "leds.eta_lm_per_w", "must be a number"),
    ("eta-above-683", "[leds]\neta_lm_per_w = 700.0", "evaluate", "leds.eta_lm_per_w", "683"),
    ("count-float", '[leds]\nlayout = "random"\ncount = 8.0', "evaluate", "leds.count", "must be an integer"),
    ("seed-bool", "seed = true", "evaluate", "seed", "must be an integer"),
    ("semi-angle-1e-7", "[leds]\nsemi_angle_deg = 1e-7", "evaluate", "leds.semi_angle_deg", "greater than or equal to 1"),
    ("body-larger-than-room", "[user]\nwidth_m = 100", "evaluate", "user.width_m", "must fit in the room"),
    ("three-leds-within-1um",
     "[leds]\npositions_m = [[1.0, 1.0], [1.0000005, 1.0], [1.0, 1.0000008], [4.0, 4.0], [1.0, 4.0]]",
     "evaluate", "leds.positions_m", "coincide"),
    ("three-leds-within-1um-locate",
     "[leds]\npositions_m = [[1.0, 1.0], [1.0000005, 1.0], [1.0, 1.0000008], [4.0, 4.0], [1.0, 4.0]]",
     "locate", "leds.positions_m", "coincide"),
    ("collinear-1e-9", "[leds]\npositions_m = [[1.0, 1.0], [2.0, 2.000000001], [3.0, 3.0], [4.0, 4.0]]",
     "evaluate", "leds.positions_m", "collinear"),
    ("hull-negligible-area", "[leds]\npositions_m = [[1.0, 1.0], [1.001, 1.0], [1.0, 1.001]]",
     "evaluate", "leds.positions_m", "negligible area"),
    ("activity-area-without-grid-point", "[leds]\npositions_m = [[1.0, 1.0], [4.0, 1.0], [2.5, 1.02]]",
     "evaluate", "receiver.grid_spacing_m", "holds no point"),
    ("dt-1e-7", "[trajectory]\ndt_s = 1e-7", "evaluate", "trajectory.dt_s", "greater than or equal to 0.001"),
    ("wander-1e9", "[trajectory]\nwander_s = 1e9", "evaluate", "trajectory.wander_s", "less than or equal to"),
    ("walk-speed-zero", "[trajectory]\nwalk_speed_m_s = 1e-300", "evaluate", "trajectory.walk_speed_m_s",
     "greater than or equal to 0.01"),
    ("fov-tiny", "[receiver]\nfov_deg = 1e-300", "evaluate", "receiver.fov_deg", "greater than or equal to 1"),
    ("unknown-base", 'base = "komine"', "evaluate", "base", "must be 'paper'"),
    # found by tests/test_fuzz.py: HiGHS rejected the model (exit 4) for e_min_u = 2.8e-131 lx
    ("vanishing-illuminance", "[modes]\ne_min_u = 2.766832845694764e-131", "evaluate", "modes.e_min_u",
     "must be 0 or at least 1e-30"),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_scenario_value_exits_2(capsys, tmp_path, case):
    _, body, cmd, field, rule = case
    if body.startswith("base"):
        f = tmp_path / "case.toml"
        f.write_text(body + "\n")
    else:
        f = _file(tmp_path, body)
    out = tmp_path / "out" / "r.json"
    argv = [cmd, f, "--json", out] + (["--positions", "5"] if cmd == "locate" else [])
    rc, _, err = _run(capsys, argv)
    _assert_refused(rc, err, field, rule, out)


# ---------------------------------------------------------------------------- resource guards
RESOURCE_CASES = [
    ("grid-1e-5", "[receiver]\ngrid_spacing_m = 1e-5", ["evaluate"], "receiver.grid_spacing_m",
     "for the receiving-plane grid"),
    ("room-1km", "[room]\nlength_m = 1000.0\nwidth_m = 1000.0", ["evaluate"], "receiver.grid_spacing_m",
     "L = 400,000,000 points"),
    ("floor-element-1e-4", "[sensing]\nfloor_element_m = 1e-4", ["locate", "--positions", "5"],
     "sensing.floor_element_m", "for the fingerprint table"),
    ("floor-element-1e-4-validate", "[sensing]\nfloor_element_m = 1e-4", ["scenario", "validate"],
     "sensing.floor_element_m", "for the fingerprint table"),
    ("patch-1e-5", "[user]\npatch_m = 1e-5", ["locate", "--positions", "5"], "user.patch_m", "body patches"),
    ("trajectory-steps", "[trajectory]\ndwell_s = 1e6\ndt_s = 1e-3", ["scenario", "validate"],
     "trajectory.dwell_s", "steps"),
    ("rwp-steps", '[trajectory]\nkind = "rwp"\nduration_s = 1e6\ndt_s = 1e-3', ["scenario", "validate"],
     "trajectory.duration_s", "steps"),
]


def _traced(fn):
    tracemalloc.start()
    try:
        r = fn()
        return r, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("case", RESOURCE_CASES, ids=[c[0] for c in RESOURCE_CASES])
def test_resource_case_refused_before_allocation(capsys, tmp_path, case, monkeypatch):
    monkeypatch.setenv(resources.ENV_VAR, "4GiB")  # the same verdict on every machine
    _, body, cmd, field, rule = case
    f = _file(tmp_path, body)
    argv = cmd[:1] + ([cmd[1]] if cmd[0] == "scenario" else []) + [f] + (cmd[1:] if cmd[0] != "scenario" else [])
    out = tmp_path / "out" / "r.json"
    if cmd[0] != "scenario":
        argv += ["--json", out]
    (rc, _, err), peak = _traced(lambda: _run(capsys, argv))
    _assert_refused(rc, err, field, rule, out)
    assert "implies" in err and "ISCI_MEMORY_LIMIT" in err
    assert peak < REFUSED_PEAK, f"{peak / 2**20:.0f} MiB traced before the refusal"


def test_locate_positions_1e8_refused_before_allocation(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv(resources.ENV_VAR, "4GiB")
    out = tmp_path / "loc.json"
    (rc, _, err), peak = _traced(lambda: _run(capsys, ["locate", "--positions", "100000000", "--json", out]))
    _assert_refused(rc, err, "--positions", "located positions", out)
    assert peak < REFUSED_PEAK


def test_memory_limit_from_environment(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv(resources.ENV_VAR, "1MiB")  # below the paper grid's ~8 MiB
    rc, _, err = _run(capsys, ["evaluate"])
    _assert_refused(rc, err, "receiver.grid_spacing_m", "the memory limit is 1.0 MiB (ISCI_MEMORY_LIMIT)")
    monkeypatch.setenv(resources.ENV_VAR, "lots")
    rc, _, err = _run(capsys, ["evaluate"])
    _assert_refused(rc, err, "ISCI_MEMORY_LIMIT", "must be bytes")


@pytest.mark.parametrize("text, expect", [("2GiB", 2 * 2**30), ("500M", 500 * 2**20), ("1.5GB", 1.5e9),
                                          ("1e9", 1e9), ("4096", 4096), ("50%", 500), ("100 %", 1000)])
def test_parse_limit(text, expect):
    assert resources.parse_limit(text, available=1000) == int(expect)


@pytest.mark.parametrize("text", ["", "-1G", "0", "5 parsecs", "150%", "0%", "nanG"])
def test_parse_limit_rejects(text):
    with pytest.raises(InputError, match="ISCI_MEMORY_LIMIT"):
        resources.parse_limit(text, available=1000)


def test_default_limit_is_half_the_available_memory(monkeypatch):
    monkeypatch.delenv(resources.ENV_VAR, raising=False)
    monkeypatch.setattr(resources, "available_memory_bytes", lambda: 10 * 2**30)
    assert resources.memory_limit_bytes() == 5 * 2**30


def test_available_memory_is_positive():
    assert resources.available_memory_bytes() > 0


# ---------------------------------------------------------------------------- the estimates are upper bounds
@pytest.mark.parametrize("over", [
    {"receiver.grid_spacing_m": 0.1},
    {"receiver.grid_spacing_m": 0.025},
    {"receiver.grid_spacing_m": 0.05, "leds.layout": "random", "leds.positions_m": None, "leds.count": 16,
     "leds.wall_margin_m": 0.25, "leds.seed": 5},
])
def test_grid_estimate_bounds_the_measured_peak(paper, over):
    from isci.system import System

    sc = paper.with_overrides(over)
    System(sc)  # warm imports and caches outside the measurement
    system, peak = _traced(lambda: System(sc))
    assert peak <= resources.grid_bytes(system.n_points, system.n_leds)


@pytest.mark.parametrize("over", [
    {"sensing.floor_element_m": 0.2},                                # lattice body sums
    {"sensing.floor_element_m": 0.25, "user.patch_m": 0.025},        # finer patches
    {"sensing.floor_element_m": 0.2, "user.patch_m": 0.07},          # direct body sums
])
def test_table_estimate_bounds_the_measured_peak(paper, over):
    from isci.sensing.table import SensingModel
    from isci.system import System

    sc = paper.with_overrides({"receiver.grid_spacing_m": 0.1, **over})
    system = System(sc)
    SensingModel(System(paper.with_overrides({"receiver.grid_spacing_m": 0.1})))  # warm up
    model, peak = _traced(lambda: SensingModel(system))
    assert peak <= resources.table_bytes(sc, system.n_leds, len(system.pd_xyz))


# ---------------------------------------------------------------------------- files
def test_directory_and_dev_null_are_not_regular_files(capsys, tmp_path):
    rc, _, err = _run(capsys, ["evaluate", tmp_path])
    _assert_refused(rc, err, "scenario", "not a regular file")
    rc, _, err = _run(capsys, ["evaluate", "/dev/null"])
    _assert_refused(rc, err, "scenario", "not a regular file")
    rc, _, err = _run(capsys, ["evaluate", tmp_path / "missing.toml"])
    _assert_refused(rc, err, "scenario", "file not found")


def test_utf8_bom_scenario_is_accepted(capsys, tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + b'base = "paper"\n[sensing]\nrefine = "weighted"\n')
    rc, out, err = _run(capsys, ["scenario", "validate", f])
    assert rc == 0, err
    assert load_scenario(f).sensing.refine == "weighted"


def test_binary_scenario_is_refused(capsys, tmp_path):
    f = tmp_path / "bin.toml"
    f.write_bytes(bytes(range(256)) * 4)
    rc, _, err = _run(capsys, ["evaluate", f])
    _assert_refused(rc, err, "scenario", "not a UTF-8 text file")


def _csv_case(tmp_path, content: bytes | None, name="track.csv"):
    track = tmp_path / name
    if content is not None:
        track.write_bytes(content)
    return _file(tmp_path, f'[trajectory]\nkind = "csv"\ncsv_path = "{track}"'), track


@pytest.mark.parametrize("content, line, rule", [
    (b"t,x,y\n0,1,1\n0.1,inf,inf\n", 3, "x and y finite"),
    (b"0,1,1\n0.1,nan,nan\n", 2, "x and y finite"),
    (b"0,1,1\ninf,1,1\n", 2, "t a finite time"),
    (b"0,1,1\n0.1,1,1,7\n", 2, "3 columns"),
    (b"0,1,1\n0.1,1\n", 2, "both given or both empty"),
    (b"0,1,1\n0,2,2\n", 2, "strictly increasing"),
    (b"0,1,1\n1,2,2\n\xff\xfe\x00garbage", 3, "not a UTF-8 text file"),
    (b"0,1,1\n1,2\x00,2\n", 2, "not a text file"),
])
def test_bad_csv_track_names_file_line_and_rule(capsys, tmp_path, content, line, rule):
    f, track = _csv_case(tmp_path, content)
    out = tmp_path / "o.json"
    rc, _, err = _run(capsys, ["evaluate", f, "--json", out])
    _assert_refused(rc, err, f"trajectory.csv_path {track}:{line}", rule, out)


def test_csv_track_path_not_a_regular_file(capsys, tmp_path):
    (tmp_path / "dir.csv").mkdir()
    f, _ = _csv_case(tmp_path, None, "dir.csv")
    rc, _, err = _run(capsys, ["scenario", "validate", f])
    _assert_refused(rc, err, "trajectory.csv_path", "not a regular file")
    f, _ = _csv_case(tmp_path, None, "missing.csv")
    rc, _, err = _run(capsys, ["scenario", "validate", f])
    _assert_refused(rc, err, "trajectory.csv_path", "file not found")


def test_good_csv_track_with_bom_and_empty_rows_is_read(tmp_path):
    from isci.control.trajectory import load_csv_trajectory

    track = tmp_path / "t.csv"
    track.write_bytes(b"\xef\xbb\xbft_s,x_m,y_m\n0,1,1\n0.5,,\n\n1.0,2.5,3\n")
    tr = load_csv_trajectory(track, default_scenario().room)
    assert tr.occupied.tolist() == [True, False, True]
    np.testing.assert_array_equal(tr.t_s, [0.0, 0.5, 1.0])


# ---------------------------------------------------------------------------- base and overrides
def test_base_paper_with_one_change_is_the_paper_scenario_with_that_change(tmp_path, paper):
    f = _file(tmp_path, '[sensing]\nrefine = "weighted"')
    sc = load_scenario(f)
    assert sc == paper.with_overrides({"sensing.refine": "weighted"})
    np.testing.assert_array_equal(sc.led_xy(), paper.led_xy())


def test_partial_file_without_base_warns_and_keeps_the_defaults(tmp_path):
    from isci.scenario import PartialScenarioWarning

    f = tmp_path / "partial.toml"
    f.write_text('[sensing]\nrefine = "weighted"\n')
    with pytest.warns(PartialScenarioWarning, match=r"base = \"paper\""):
        sc = load_scenario(f)
    assert sc.leds.layout == "random"  # the built-in default, as documented
    f.write_text('base = "none"\n[sensing]\nrefine = "weighted"\n')
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_scenario(f).leds.layout == "random"


def test_base_paper_alternatives_replace_each_other(tmp_path, paper):
    f = _file(tmp_path, "[leds]\nlambertian_order = 2.0\nintensity_cd_per_w = 50.0\n[room]\nreceiver_height_m = 0.8")
    sc = load_scenario(f)
    assert sc.leds.semi_angle_deg is None and sc.leds.m == 2.0
    assert sc.leds.eta_lm_per_w is None and sc.leds.intensity_per_watt_cd == 50.0
    assert sc.room.h_below_ceiling_m is None and sc.room.receiver_z_m == 0.8
    f = _file(tmp_path, '[leds]\nlayout = "random"\ncount = 6')
    assert load_scenario(f).led_xy().shape == (6, 2)


def test_overrides_apply_after_the_merge_and_validate_once(tmp_path, paper):
    f = _file(tmp_path, '[sensing]\nrefine = "weighted"')
    sc = load_scenario(f, {"sensing.refine": "quadratic", "room.length_m": 6})
    assert sc.sensing.refine == "quadratic" and sc.room.length_m == 6.0
    assert load_scenario(None, {"seed": 7}).seed == 7
    for bad, field in [({"sensing.nope": 1}, "sensing.nope"), ({"nosection.x": 1}, "nosection.x"),
                       ({"room": 3}, "room"), ({"a.b.c": 1}, "a.b.c"), ({"base": "paper"}, "base")]:
        with pytest.raises(InputError) as ei:
            load_scenario(f, bad)
        assert str(ei.value).startswith(field) and "\n" not in str(ei.value)
    with pytest.raises(InputError, match=r"^room\.length_m = True: must be a number"):
        load_scenario(f, {"room.length_m": True})


def test_parse_assignment_reads_toml_values():
    from isci.scenario import parse_assignment

    assert parse_assignment("sensing.refine=weighted") == ("sensing.refine", "weighted")
    assert parse_assignment("room.length_m = 6") == ("room.length_m", 6)
    assert parse_assignment("leds.positions_m=[[1, 2], [3, 4.5]]") == ("leds.positions_m", [[1, 2], [3, 4.5]])
    assert parse_assignment('name="x=y"') == ("name", "x=y")
    assert parse_assignment("noise.bandwidth_hz=1e8") == ("noise.bandwidth_hz", 1e8)
    for bad in ["novalue", "=3", "a.b="]:
        with pytest.raises(InputError):
            parse_assignment(bad)


def test_resolved_show_round_trips_a_base_file(capsys, tmp_path, paper):
    f = _file(tmp_path, '[sensing]\nrefine = "weighted"')
    rc, out, err = _run(capsys, ["scenario", "show", f, "--resolved"])
    assert rc == 0, err
    g = tmp_path / "resolved.toml"
    g.write_text(out)
    assert "base" not in out.split("[")[0]
    assert load_scenario(g) == load_scenario(f)


def test_with_overrides_still_works(paper):
    assert paper.with_overrides({"sensing.floor_element_m": 0.2}).sensing.floor_element_m == 0.2
    rnd = paper.with_overrides({"leds.layout": "random", "leds.count": 5})  # positions dropped by the rule
    assert rnd.led_xy().shape == (5, 2)


# ---------------------------------------------------------------------------- geometric sanity (properties)
ROOM = 5.0
TOL = geometry.COINCIDENT_REL * ROOM


def _spread_layout(draw, n):
    """n LEDs in the room, pairwise >= 20 TOL apart and clearly not collinear."""
    pts = draw(st.lists(st.tuples(st.floats(0.2, 4.8), st.floats(0.2, 4.8)), min_size=n, max_size=n))
    p = np.asarray(pts)
    d = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1)) + np.eye(n) * 1e9
    if d.min() < 20 * TOL:
        return None
    a, b = p[0], p[np.argmax(((p - p[0]) ** 2).sum(1))]
    u = b - a
    off = np.abs(u[0] * (p[:, 1] - a[1]) - u[1] * (p[:, 0] - a[0])) / np.hypot(*u)
    if off.max() < 0.05:
        return None
    return p


@st.composite
def layouts(draw):
    n = draw(st.integers(3, 9))
    p = _spread_layout(draw, n)
    if p is None:
        p = np.array([[1.0, 1.0], [4.0, 1.2], [2.5, 4.0]])
    return p


def _verdict(pts, scale):
    try:
        geometry.check_layout(pts, scale=scale)
        return "ok"
    except GeometryError as err:
        return "coincide" if "coincide" in str(err) else "collinear" if "collinear" in str(err) else str(err)


@given(layouts(), st.integers(0, 2**32 - 1), st.floats(0.0, 0.4), st.floats(0, 2 * np.pi),
       st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1)))
@settings(max_examples=80, deadline=None)
def test_near_duplicate_detected_under_permutation_and_translation(p, seed, frac, angle, shift):
    """A copy of one LED moved by less than the tolerance is always found, whatever the order
    of the LEDs and wherever the layout sits; without it the layout passes."""
    rng = np.random.default_rng(seed)
    assert _verdict(p, ROOM) == "ok"
    k = int(rng.integers(len(p)))
    dup = p[k] + frac * TOL * np.array([np.cos(angle), np.sin(angle)])
    q = np.vstack([p, dup])[rng.permutation(len(p) + 1)] + np.asarray(shift)
    assert _verdict(q, ROOM) == "coincide"
    assert _verdict(p[rng.permutation(len(p))] + np.asarray(shift), ROOM) == "ok"


@given(st.integers(3, 8), st.floats(0.0, 0.45), st.floats(1.5, 10.0), st.floats(0.01, 200.0),
       st.integers(0, 2**32 - 1))
@settings(max_examples=80, deadline=None)
def test_collinearity_tolerance_scales_with_the_room(n, below, above, k, seed):
    """LEDs within ``below`` x tolerance of a line are collinear, ``above`` x tolerance (one
    LED off the line) are not, and both verdicts hold when room and layout scale by k."""
    rng = np.random.default_rng(seed)
    t = 0.5 + np.cumsum(rng.uniform(0.05, 0.5, n))  # LEDs >= 5 cm apart along the line
    d = np.array([np.cos(0.3), np.sin(0.3)])
    nrm = np.array([-d[1], d[0]])
    tol = geometry.COLLINEAR_REL * ROOM
    base = np.array([0.3, 0.3]) + t[:, None] * d
    near = base + (rng.uniform(-1, 1, n) * below * tol)[:, None] * nrm
    off = base.copy()
    off[n // 2] += 2 * above * tol * nrm  # an inner LED: the line through the extremes stays put
    for scale in (1.0, k):
        assert _verdict(near * scale, ROOM * scale) == "collinear"
        assert _verdict(off * scale, ROOM * scale) == "ok"


@given(layouts(), st.floats(0.05, 20.0))
@settings(max_examples=40, deadline=None)
def test_verdict_is_invariant_under_scaling_room_and_layout(p, k):
    assert _verdict(p * k, ROOM * k) == _verdict(p, ROOM)


def test_activity_area_too_small_for_the_grid_is_a_geometry_error(paper):
    from isci.system import System

    # a flat triangle: base 3 m, height 0.1 m, inscribed radius 0.15 / 3.0033 = 0.050 m
    sc = paper.with_overrides({"leds.positions_m": [[1.0, 1.0], [4.0, 1.0], [2.5, 1.1]],
                               "receiver.grid_spacing_m": 0.25})
    with pytest.raises(GeometryError, match="holds no point"):
        System(sc)  # grid rows at y = 0.875, 1.125: both > 0.05 m from the centre (y = 1.05)
    fine = sc.with_overrides({"receiver.grid_spacing_m": 0.02})
    assert System(fine).masks["activity"].any()


def test_batch_and_trajectory_estimates_bound_the_measured_peak(paper):
    from isci.control.simulation import simulate
    from isci.control.trajectory import generate_trajectory
    from isci.optimize import solve_modes
    from isci.sensing import localization_study
    from isci.sensing.table import SensingModel
    from isci.system import System

    sc = paper.with_overrides({"receiver.grid_spacing_m": 0.1, "trajectory.dwell_s": 10.0})
    system = System(sc)
    model = SensingModel(system)
    localization_study(system, 10, model=model)  # warm caches (localiser of the baseline powers)
    n = 1500
    _, peak = _traced(lambda: localization_study(system, n, model=model))
    P = resources.body_patch_count(sc.user.width_m, sc.user.depth_m, sc.user.height_m, sc.user.patch_m)[0]
    assert peak <= resources.batch_bytes(n, system.n_leds, len(system.pd_xyz), P, model.grid.ny)
    modes = solve_modes(system)
    steps = resources.trajectory_steps(sc)[0]
    res, peak = _traced(lambda: simulate(system, generate_trajectory(system), sensing=model, modes=modes))
    assert peak <= resources.trajectory_bytes(steps)


@pytest.mark.parametrize("over, expect", [
    ({"leds.positions_m": [[1.0, 2.0, 3.0], [2.0, 2.0], [3.0, 1.0]]}, "leds.positions_m[0] = [1.0, 2.0, 3.0]: must be an (x, y) pair"),
    ({"leds.positions_m": [[1.0], [2.0, 2.0], [3.0, 1.0]]}, "leds.positions_m[0] = [1.0]: must be an (x, y) pair"),
    ({"sensing.pd_offset_m": [0.1]}, "sensing.pd_offset_m = [0.1]: must be an (x, y) pair"),
    ({"leds.positions_m": [[1.0, 1.0]] * 1001}, "leds.positions_m = '[...]': must have at most 1000 items"),
    ({"leds.count": 2**70, "leds.layout": "random"}, "leds.count = 1180591620717411303424: must be less than or equal to 1000"),
    ({"room.length_m": {"a": 1}}, "room.length_m = '{...}': must be a number"),
    ({"noise.model": "x"}, "noise.model = 'x': must be 'full' or 'shot-limited'"),
])
def test_pydantic_errors_read_as_one_rule(paper, over, expect):
    with pytest.raises(InputError) as ei:
        paper.with_overrides(over)
    assert str(ei.value).startswith(expect), str(ei.value)


def test_optional_time_limit_refuses_long_work(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv(resources.TIME_ENV_VAR, "1")
    out = tmp_path / "l.json"
    rc, _, err = _run(capsys, ["locate", "--positions", "100000", "--json", out])
    _assert_refused(rc, err, "--positions", "the time limit is 1 s (ISCI_TIME_LIMIT)", out)
    f = _file(tmp_path, "[sensing]\nfloor_element_m = 0.01")
    monkeypatch.setenv(resources.TIME_ENV_VAR, "1min")
    rc, _, err = _run(capsys, ["scenario", "validate", f])
    _assert_refused(rc, err, "sensing.floor_element_m", "(estimate); the time limit is 60 s")
    monkeypatch.setenv(resources.TIME_ENV_VAR, "soon")
    rc, _, err = _run(capsys, ["scenario", "validate", f])
    _assert_refused(rc, err, "ISCI_TIME_LIMIT", "positive duration")
    monkeypatch.delenv(resources.TIME_ENV_VAR)
    assert resources.time_limit_s() is None  # no default time limit


def test_check_scenario_without_building_anything(paper, monkeypatch):
    monkeypatch.setenv(resources.ENV_VAR, "4GiB")
    assert resources.scenario_sizes(paper) == (8, 8)
    resources.check_scenario(paper)  # the paper scenario fits
    for over, field in [({"receiver.grid_spacing_m": 1e-5}, "receiver.grid_spacing_m"),
                        ({"sensing.floor_element_m": 1e-4}, "sensing.floor_element_m"),
                        ({"trajectory.dwell_s": 1e6, "trajectory.dt_s": 1e-3}, "trajectory.dwell_s")]:
        with pytest.raises(InputError, match=rf"^{field.replace('.', r'[.]')} = .*implies"):
            resources.check_scenario(paper.with_overrides(over))
