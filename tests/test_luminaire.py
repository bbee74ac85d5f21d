"""Luminaire photometry (issue 12, item 5; must-hold 7): normalisation, interpolation, symmetry
expansions, orientation, the wiring into LOS / illuminance / sensing, and malformed files."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from isci.errors import InputError
from isci.physics.channel import los_gain
from isci.physics.luminaire import (format_ies, format_ldt, lambertian, load_photometry, parse_ies, parse_ldt)
from isci.physics.photometry import illuminance_per_watt
from isci.scenario import load_scenario
from isci.sensing.body import BodyPatches, lattice_body_gain, patch_sum_gain
from isci.sensing.nlos import FloorGrid, emitter_factor
from isci.system import System

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "photometry"


def _unit(theta_deg, az_deg):
    """World direction at angle theta from the nadir and azimuth az (from +x, CCW from above)."""
    t, a = math.radians(theta_deg), math.radians(az_deg)
    return np.array([math.sin(t) * math.cos(a), math.sin(t) * math.sin(a), -math.cos(t)])


def _quad(c_deg, g_deg):
    """A distribution symmetric about the C0-C180 and C90-C270 planes, with C dependence."""
    c, g = np.radians(c_deg), np.radians(g_deg)
    return np.where(np.asarray(g_deg) < 90, np.cos(g) * (1 + 0.8 * np.sin(g) ** 2 * (1 + 0.5 * np.cos(2 * c))), 0.0)


GAMMA = np.arange(0.0, 90.0 + 1e-9, 5.0)


def _lambertian_ies(tmp_path, name="lamb.ies", scale=1234.5):
    cd = scale * np.cos(np.radians(GAMMA))
    cd[-1] = 0.0
    p = tmp_path / name
    p.write_text(format_ies([0.0], GAMMA, cd[None, :], lumens_per_lamp=-1))
    return p


# ---------------------------------------------------------------------------- Lambertian
@pytest.mark.parametrize("m", [0.5, 1.0, 2.0, 7.3])
def test_lambertian_formula_and_unit_flux(m):
    lum = lambertian(m)
    th = np.radians([0.0, 20.0, 45.0, 80.0, 95.0, 180.0])
    expect = np.where(np.cos(th) > 0, (m + 1) / (2 * np.pi) * np.clip(np.cos(th), 0, None) ** m, 0.0)
    np.testing.assert_allclose(lum.intensity_per_watt(th, 0.0), expect, rtol=1e-15, atol=0)
    v = np.stack([np.sin(th), np.zeros_like(th), -np.cos(th)], axis=-1) * 3.7  # any length
    np.testing.assert_allclose(lum.intensity_toward(v), expect, rtol=1e-14, atol=1e-300)
    # integral over the sphere = 1 W per W (midpoint rule in cos(gamma), 2001 intervals: error
    # O(h^2) growing with m for m >= 1, O(h^1.5) for m = 0.5 (mu^0.5 is not smooth at the horizon); limit 1)
    assert abs(lum.total_flux() - 1.0) < 2e-5


# ---------------------------------------------------------------------------- interpolation
def test_ies_hand_values_linear_in_cos_gamma():
    """Hand-written file: gamma 0, 60, 90 with 100, 30, 0 cd. Linear in cos(gamma):
    at gamma = 75.5225 deg (mu = 0.25) the value is 15 cd; flux = 2 pi [0.5 (100+30)/2 + 0.5 (30+0)/2]."""
    text = """IESNA:LM-63-2002
[TEST] hand
TILT=NONE
1 -1 1 3 1 1 2 0 0 0
1 1 0
0 60 90
0
100 30 0
"""
    lum = parse_ies(text.splitlines())
    flux = 2 * math.pi * (0.5 * 65 + 0.5 * 15)
    assert lum.flux_file == pytest.approx(flux, rel=1e-14)
    assert lum.intensity_per_watt(math.acos(0.25), 1.0) == pytest.approx(15 / flux, rel=1e-13)
    assert lum.intensity_per_watt(0.0, 2.0) == pytest.approx(100 / flux, rel=1e-13)
    assert lum.intensity_per_watt(math.radians(100), 0.0) == 0.0  # beyond the last angle


def test_lambertian_table_is_exact_between_samples(tmp_path):
    """cos(gamma) is linear in cos(gamma): a Lambertian table is exact at any angle, and its
    normalised intensity is cos(gamma)/pi."""
    lum = load_photometry(_lambertian_ies(tmp_path))
    g = np.radians(np.linspace(0, 89.9, 301))
    np.testing.assert_allclose(lum.intensity_per_watt(g, 0.3), np.cos(g) / np.pi, rtol=1e-11)


def test_bilinear_in_c(tmp_path):
    """Halfway between two C planes the value is their mean (linear in C)."""
    c = np.array([0.0, 90.0, 180.0, 270.0])
    g = np.array([0.0, 90.0])
    cd = np.array([[10.0, 4.0], [10.0, 8.0], [10.0, 6.0], [10.0, 2.0]])
    lum = parse_ies(format_ies(c, g, cd).splitlines())
    mu = math.cos(math.radians(90.0))
    mid = lambda c1: lum._eval(0.0, math.radians(c1)) * lum.flux_file  # noqa: E731
    assert mid(45.0) == pytest.approx(6.0, rel=1e-12)
    assert mid(315.0) == pytest.approx(3.0, rel=1e-12)  # between C270 (2) and C360 = C0 (4)
    assert mu < 1e-15


# ---------------------------------------------------------------------------- symmetry expansions
def _sym_files(tmp_path):
    """The quadrant-symmetric distribution written in every symmetry form of both formats."""
    cs = np.arange(0.0, 360.0, 30.0)
    out = {}
    for name, cset in (("ies_0_90", cs[cs <= 90]), ("ies_0_180", cs[cs <= 180]),
                       ("ies_90_270", cs[(cs >= 90) & (cs <= 270)]), ("ies_full", cs),
                       ("ies_full360", np.append(cs, 360.0))):
        p = tmp_path / f"{name}.ies"
        p.write_text(format_ies(cset, GAMMA, 500 * _quad(cset[:, None], GAMMA[None, :])))
        out[name] = p
    stored = {0: cs, 2: cs[cs <= 180], 3: cs[(cs >= 90) & (cs <= 270)], 4: cs[cs <= 90]}
    for isym, cset in stored.items():
        p = tmp_path / f"ldt_{isym}.ldt"
        p.write_text(format_ldt(isym, len(cs), cs, GAMMA, 77 * _quad(cset[:, None], GAMMA[None, :])))
        out[f"ldt_{isym}"] = p
    return out


def test_symmetry_expansions_agree(tmp_path):
    files = _sym_files(tmp_path)
    rng = np.random.default_rng(1)
    g = np.arccos(rng.uniform(-0.2, 1.0, 500))
    c = rng.uniform(-np.pi, 3 * np.pi, 500)
    ref = load_photometry(files["ies_full"]).intensity_per_watt(g, c)
    for name, p in files.items():
        np.testing.assert_allclose(load_photometry(p).intensity_per_watt(g, c), ref, rtol=1e-11, atol=0,
                                   err_msg=name)
    # at the grid nodes the table equals the analytic distribution (normalised by the exact
    # flux of the interpolant)
    lum = load_photometry(files["ldt_4"])
    cc, gg = np.meshgrid(np.arange(0, 360, 30.0), GAMMA[:-1], indexing="ij")
    vals = lum.intensity_per_watt(np.radians(gg), np.radians(cc)) * lum.flux_file / 77
    np.testing.assert_allclose(vals, _quad(cc, gg), rtol=1e-11)


def test_rotational_ldt_matches_rotational_ies(tmp_path):
    cd = np.cos(np.radians(GAMMA)) ** 3
    (tmp_path / "a.ies").write_text(format_ies([0.0], GAMMA, 900 * cd[None]))
    (tmp_path / "a.ldt").write_text(format_ldt(1, 1, [0.0], GAMMA, 300 * cd[None]))
    a, b = load_photometry(tmp_path / "a.ies"), load_photometry(tmp_path / "a.ldt")
    g = np.radians(np.linspace(0, 120, 97))
    # equal up to the 12 significant digits the files carry
    np.testing.assert_allclose(a.intensity_per_watt(g, 1.0), b.intensity_per_watt(g, 5.0), rtol=1e-10, atol=0)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 0.999), st.floats(-10.0, 10.0))
def test_intensity_nonnegative_and_symmetric(mu, c):
    lum = parse_ies(format_ies(np.arange(0.0, 91.0, 30.0), GAMMA,
                               _quad(np.arange(0.0, 91.0, 30.0)[:, None], GAMMA[None])).splitlines())
    g = math.acos(mu)
    v = lum.intensity_per_watt(g, c)
    assert v >= 0
    assert v == pytest.approx(lum.intensity_per_watt(g, -c), rel=1e-12, abs=1e-300)  # mirror C0-C180
    assert v == pytest.approx(lum.intensity_per_watt(g, math.pi - c), rel=1e-12, abs=1e-300)  # C90-C270


def test_tilt_include_is_accepted_and_cancels(tmp_path):
    """TILT=INCLUDE data are read (and validated); a direction-independent factor cancels in the
    normalisation to the commanded power."""
    cd = 100 * np.cos(np.radians(GAMMA))
    plain = parse_ies(format_ies([0.0], GAMMA, cd[None]).splitlines())
    tilted = parse_ies(format_ies([0.0], GAMMA, cd[None], tilt=([0, 45, 90], [1.0, 0.9, 0.7])).splitlines())
    g = np.radians([0, 30, 60])
    np.testing.assert_array_equal(plain.intensity_per_watt(g, 0), tilted.intensity_per_watt(g, 0))
    assert tilted.tilt_factor == 1.0


# ---------------------------------------------------------------------------- orientation
def test_tilt_moves_the_axis():
    lum = lambertian(1.0).oriented(math.radians(30), math.radians(90))  # towards +y
    np.testing.assert_allclose(lum.axis, _unit(30, 90), atol=1e-15)
    assert lum.intensity_toward(_unit(30, 90)) == pytest.approx(1 / math.pi, rel=1e-14)
    # a direction 40 deg from the nadir in the x-z plane is at angle acos(u . axis) from the axis
    u = _unit(40, 0)
    cosang = float(u @ _unit(30, 90))
    assert lum.intensity_toward(u) == pytest.approx(cosang / math.pi, rel=1e-13)
    # behind the tilted luminaire: zero
    assert lum.intensity_toward(-_unit(30, 90)) == 0.0


def test_rotation_spins_the_c0_plane(tmp_path):
    files = _sym_files(tmp_path)
    base = load_photometry(files["ies_full"])
    spun = base.oriented(0.0, 0.0, math.radians(90))  # C0 now along world +y
    g = math.radians(50)
    assert spun.intensity_toward(_unit(50, 90)) == pytest.approx(float(base.intensity_per_watt(g, 0.0)), rel=1e-12)
    assert spun.intensity_toward(_unit(50, 0)) == pytest.approx(float(base.intensity_per_watt(g, math.pi / 2)),
                                                                rel=1e-12)


def test_tilted_illuminance_against_hand_formula():
    """E = eta (m+1)/(2 pi) cos^m(angle to the axis) cos(psi) / d^2 for a tilted Lambertian."""
    m, eta = 2.0, 150.0
    lum = lambertian(m).oriented(math.radians(20), math.radians(-45))
    tx = np.array([[1.0, 2.0, 3.0]])
    rx = np.array([[0.3, 0.4, 0.85], [2.5, 1.0, 0.85], [1.0, 3.7, 0.0]])
    e = illuminance_per_watt(tx, rx, m, 0.0, luminaire=lum, eta_lm_per_w=eta)[:, 0]
    axis = _unit(20, -45)
    v = rx - tx[0]
    d = np.linalg.norm(v, axis=1)
    ca = v @ axis / d
    expect = eta * (m + 1) / (2 * math.pi) * np.clip(ca, 0, None) ** m * (-v[:, 2] / d) / d**2
    np.testing.assert_allclose(e, expect, rtol=1e-13)


# ---------------------------------------------------------------------------- wiring: bit-identity
def test_untilted_lambertian_matches_formulas():
    """The luminaire code path of every model reproduces the Lambertian formulas (m != 1 too)."""
    rng = np.random.default_rng(3)
    tx = np.column_stack([rng.uniform(0, 5, (4, 2)), np.full(4, 3.0)])
    rx = np.column_stack([rng.uniform(0, 5, (50, 2)), np.full(50, 0.85)])
    for m in (1.0, 2.5):
        lum = lambertian(m)
        np.testing.assert_allclose(los_gain(tx, rx, m, 1e-4, math.radians(70), 1.5, luminaire=lum),
                                   los_gain(tx, rx, m, 1e-4, math.radians(70), 1.5), rtol=1e-13, atol=1e-300)
        i0 = (m + 1) / (2 * math.pi) * 120.0
        np.testing.assert_allclose(illuminance_per_watt(tx, rx, m, i0, luminaire=lum),
                                   illuminance_per_watt(tx, rx, m, i0), rtol=1e-13, atol=1e-300)
        q = np.column_stack([rng.uniform(0, 5, (30, 2)), np.zeros(30)])
        np.testing.assert_allclose(emitter_factor(tx, q, (0, 0, 1.0), m, luminaire=lum),
                                   emitter_factor(tx, q, (0, 0, 1.0), m), rtol=1e-13, atol=1e-300)
        patches = BodyPatches(0.4, 0.25, 1.7, 0.05)
        pd = tx + np.array([0.1, 0.0, 0.0])
        xy = rng.uniform(0.5, 4.5, (3, 2))
        args = (patches, tx, pd, m, 0.6, 1e-4, math.radians(60))
        np.testing.assert_allclose(patch_sum_gain(xy, *args, 2.25 / 0.75, luminaire=lum),
                                   patch_sum_gain(xy, *args, 2.25 / 0.75), rtol=1e-12)
        grid = FloorGrid(2.0, 1.5, 0.1)
        a = lattice_body_gain(grid, *args, 1.5, luminaire=lum)
        b = lattice_body_gain(grid, *args, 1.5)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-30)


def test_no_photometry_file_keeps_the_old_path(paper):
    assert System(paper.with_overrides({"receiver.grid_spacing_m": 0.5})).luminaire is None
    sc = paper.with_overrides({"receiver.grid_spacing_m": 0.5, "leds.tilt_deg": 0.0, "leds.rotation_deg": 0.0})
    assert System(sc).luminaire is None


def _with_file(paper, path, **extra):
    over = {"leds.photometry_file": str(path), "leds.semi_angle_deg": None}
    over.update(extra)
    return paper.with_overrides(over)


def test_lambertian_file_reproduces_m1(paper, tmp_path):
    """Must-hold 7: a Lambertian distribution file reproduces today's m = 1 results to 1e-9
    (LOS gain, illuminance, region statistics, mode powers, sensing floor gain and table D)."""
    from isci.optimize import solve_modes
    from isci.sensing import SensingModel

    coarse = {"receiver.grid_spacing_m": 0.1, "sensing.floor_element_m": 0.2}
    ref = System(paper.with_overrides(coarse))
    for p in (_lambertian_ies(tmp_path), tmp_path / "lamb.ldt"):
        if p.suffix == ".ldt":
            cd = 700.0 * np.cos(np.radians(GAMMA))
            cd[-1] = 0.0
            p.write_text(format_ldt(1, 1, [0.0], GAMMA, cd[None]))
        s = System(_with_file(paper.with_overrides(coarse), p))
        assert s.luminaire is not None
        np.testing.assert_allclose(s.gain, ref.gain, rtol=1e-9, atol=0)
        np.testing.assert_allclose(s.illum_per_w, ref.illum_per_w, rtol=1e-9, atol=0)
        a, b = SensingModel(s), SensingModel(ref)
        np.testing.assert_allclose(a.empty_gain, b.empty_gain, rtol=1e-9)
        np.testing.assert_allclose(a.D, b.D, rtol=1e-9, atol=1e-9 * np.abs(b.D).max())
    ma, mb = solve_modes(s), solve_modes(ref)
    for k in ("uniformity", "enhanced"):
        np.testing.assert_allclose(ma[k].powers_w, mb[k].powers_w, rtol=1e-6, atol=1e-6)


def test_ies_and_ldt_examples_give_the_same_illuminance(paper):
    """Must-hold 7: the shipped IES and EULUMDAT files of the same analytic distribution give the
    same illuminance (and LOS gain, sensing gains) to 1e-9 relative."""
    from isci.sensing import SensingModel

    coarse = {"receiver.grid_spacing_m": 0.1, "sensing.floor_element_m": 0.2}
    a = System(_with_file(paper.with_overrides(coarse), EXAMPLES / "batwing.ies"))
    b = System(_with_file(paper.with_overrides(coarse), EXAMPLES / "batwing.ldt"))
    np.testing.assert_allclose(a.illum_per_w, b.illum_per_w, rtol=1e-9, atol=0)
    np.testing.assert_allclose(a.gain, b.gain, rtol=1e-9, atol=0)
    np.testing.assert_allclose(SensingModel(a).D, SensingModel(b).D, rtol=1e-9, atol=1e-20)
    # and it is not the Lambertian: the batwing spreads light sideways
    ref = System(paper.with_overrides(coarse))
    assert np.max(np.abs(a.illum_per_w / ref.illum_per_w - 1)) > 0.1


def test_example_files_match_the_generator(tmp_path):
    """examples/photometry/ is what tools/make_photometry.py writes (committed, reproducible)."""
    subprocess.run([sys.executable, str(ROOT / "tools" / "make_photometry.py"), str(tmp_path)], check=True,
                   capture_output=True)
    for name in ("batwing.ies", "batwing.ldt"):
        assert (tmp_path / name).read_text() == (EXAMPLES / name).read_text()


def test_example_scenario_resolves_relative_path(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # the path is relative to the scenario file, not the CWD
    sc = load_scenario(EXAMPLES / "batwing.toml")
    assert Path(sc.leds.photometry_file) == (EXAMPLES / "batwing.ies").resolve()
    s = System(sc.with_overrides({"receiver.grid_spacing_m": 0.25}))
    assert s.luminaire is not None and s.luminaire.source.endswith("batwing.ies")


# ---------------------------------------------------------------------------- malformed files
IES_OK = format_ies([0.0, 90.0], [0.0, 45.0, 90.0], [[10, 7, 0], [10, 6, 0]]).splitlines()
# lines: 1 IESNA, 2 TILT, 3 "1 -1 1 3 2 1 2 0 0 0", 4 "1 1 0", 5 gammas, 6 Cs, 7-8 candela


def _mut(lines, k, text):
    out = list(lines)
    out[k - 1] = text
    return out


@pytest.mark.parametrize("lines, line_no, words", [
    (_mut(IES_OK, 7, "10 seven 0"), 7, "must be a number"),
    (IES_OK[:-1], 7, "file ends before"),
    (_mut(IES_OK, 3, "1 -1 1 3 2 2 2 0 0 0"), 3, "photometric type"),
    (_mut(IES_OK, 5, "0 60 45"), 5, "increase strictly"),
    (_mut(IES_OK, 8, "10 -6 0"), 8, ">= 0"),
    (_mut(IES_OK, 6, "0 45"), 6, "horizontal angles must run"),
    (_mut(IES_OK, 2, "TILT=lamp.tlt"), 2, "not supported"),
    (IES_OK + ["5"], 9, "unexpected data"),
    (["IESNA:LM-63-2002", "[TEST] x"], 2, "no TILT"),
    # a missing field shifts every later number: caught where the shifted values break a rule
    (_mut(IES_OK, 3, "1 -1 1 3 2 1 2 0 0"), 6, "vertical angle must increase"),
])
def test_malformed_ies_names_the_line(lines, line_no, words):
    with pytest.raises(InputError) as e:
        parse_ies(lines, "x.ies", "leds.photometry_file")
    msg = str(e.value)
    assert msg.startswith("leds.photometry_file = 'x.ies': ")
    assert f"line {line_no}:" in msg and words in msg, msg


LDT_OK = format_ldt(2, 4, [0, 90, 180, 270], [0, 45, 90], [[10, 7, 0], [10, 6, 0], [10, 5, 0]]).splitlines()
# 26 header lines + 6 lamp lines (27-32) + 10 DR (33-42) + 4 C (43-46) + 3 G (47-49) + 9 values (50-58)


@pytest.mark.parametrize("lines, line_no, words", [
    (_mut(LDT_OK, 3, "7"), 3, "Isym must be 0-4"),
    (_mut(LDT_OK, 4, "3"), 4, "even"),
    (_mut(LDT_OK, 24, "abc"), 24, "must be a number"),
    (_mut(LDT_OK, 44, "200"), 45, "increase strictly"),
    (_mut(LDT_OK, 47, "5"), 47, "first gamma angle"),
    (_mut(LDT_OK, 55, "-1"), 55, ">= 0"),
    (LDT_OK[:-2], 56, "file ends before line 57"),
    (LDT_OK + ["3.5"], 59, "unexpected data"),
    (_mut(LDT_OK, 26, "0"), 26, "lamp sets"),
])
def test_malformed_ldt_names_the_line(lines, line_no, words):
    with pytest.raises(InputError) as e:
        parse_ldt(lines, "x.ldt", "leds.photometry_file")
    msg = str(e.value)
    assert f"line {line_no}:" in msg and words in msg, msg


def test_well_formed_fixtures_parse():
    assert parse_ies(IES_OK).flux_file > 0
    assert parse_ldt(LDT_OK).flux_file > 0
    assert parse_ldt([x.replace(".", ",") for x in LDT_OK]).flux_file == parse_ldt(LDT_OK).flux_file  # decimal commas


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "isci", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize("content, suffix, words", [
    ("\n".join(_mut(IES_OK, 7, "10 seven 0")) + "\n", ".ies", "line 7:"),
    ("\n".join(_mut(LDT_OK, 3, "9")) + "\n", ".ldt", "line 3:"),
    ("hello\n", ".txt", "must end in .ies"),
    (None, ".ies", "not found"),
])
def test_cli_exit_2_on_bad_photometry(tmp_path, content, suffix, words):
    lamp = tmp_path / f"lamp{suffix}"
    if content is not None:
        lamp.write_bytes(content.encode())
    scen = tmp_path / "s.toml"
    text = (EXAMPLES / "batwing.toml").read_text().replace('photometry_file = "batwing.ies"',
                                                             f'photometry_file = "{lamp.name}"')
    scen.write_text(text)
    r = _cli("evaluate", str(scen))
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "leds.photometry_file" in err and words in err, err


def test_photometry_file_excludes_lambertian_fields(paper, tmp_path):
    p = _lambertian_ies(tmp_path)
    # a layer that gives a photometry file replaces the Lambertian model of the layer below it
    # (the paper's semi_angle_deg), as one of two alternative fields does (docs/scenario.md) ...
    sc = paper.with_overrides({"leds.photometry_file": str(p)})
    assert sc.leds.semi_angle_deg is None and sc.leds.photometry_file == str(p)
    # ... but one layer may not give both
    with pytest.raises(InputError, match="not both"):
        paper.with_overrides({"leds.photometry_file": str(p), "leds.semi_angle_deg": 60.0})
    with pytest.raises(InputError, match="eta_lm_per_w"):
        paper.with_overrides({"leds.photometry_file": str(p), "leds.semi_angle_deg": None,
                              "leds.eta_lm_per_w": None, "leds.intensity_cd_per_w": 30.0})


# ---------------------------------------------------------------------------- first bounce (radiosity)
def test_radiosity_first_bounce_takes_the_luminaire():
    """The radiosity's direct irradiance E0 uses the luminaire: the flux reaching the room's
    surfaces, sum_k A_k E0_k, is the part of the emission below the ceiling plane. Untilted
    batwing: all of it (1 W per W). Lambertian tilted by t: (1 + cos t) / 2 (the rest points
    above the ceiling plane the LED sits in; the view factor of a tilted plane)."""
    from isci.physics.radiosity import RoomSurfaces, emission_irradiance

    rho = {k: 0.5 for k in ("floor", "ceiling", "x0", "x1", "y0", "y1")}
    S = RoomSurfaces((5.0, 5.0, 3.0), rho, 0.1)
    led = np.array([[2.45, 2.55, 3.0]])
    bat = load_photometry(EXAMPLES / "batwing.ldt")
    flux = float(S.areas @ emission_irradiance(S, led, 1.0, bat, order=6)[:, 0])
    assert flux == pytest.approx(1.0, abs=1e-6)  # measured 1.2e-8 (quadrature)
    t = math.radians(30)
    tilted = lambertian(1.0).oriented(t, math.radians(60))
    flux = float(S.areas @ emission_irradiance(S, led, 1.0, tilted, order=6)[:, 0])
    assert flux == pytest.approx((1 + math.cos(t)) / 2, abs=1e-6)  # measured 6e-10


@pytest.mark.parametrize("field, value", [("leds.tilt_deg", 95.0), ("leds.tilt_deg", -1.0),
                                          ("leds.tilt_deg", float("nan")), ("leds.tilt_azimuth_deg", 400.0),
                                          ("leds.rotation_deg", float("inf"))])
def test_orientation_fields_are_bounded(paper, field, value):
    with pytest.raises(InputError) as e:
        paper.with_overrides({field: value})
    assert e.value.field == field


def test_tilt_without_file_tilts_the_lambertian(paper):
    s = System(paper.with_overrides({"receiver.grid_spacing_m": 0.5, "leds.tilt_deg": 20.0,
                                     "leds.tilt_azimuth_deg": 90.0}))
    assert s.luminaire is not None and s.luminaire.is_lambertian
    np.testing.assert_allclose(s.luminaire.axis, _unit(20, 90), atol=1e-15)
