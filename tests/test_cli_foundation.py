"""The CLI as a user meets it: subprocesses, exit codes, one-line errors, JSON fields."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib

import pytest

from isci.scenario import default_scenario_text

REGION_KEYS = {"points", "snr_db", "snr_above_avg_pct", "snr_below_dev_pct", "illuminance_lx",
               "illum_above_avg_pct", "illum_below_dev_pct", "u0"}


def isci(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "isci", *map(str, args)], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def evaluate_json(tmp_path_factory):
    out = tmp_path_factory.mktemp("ev") / "sub" / "evaluate.json"
    r = isci("evaluate", "--json", out)
    assert r.returncode in (0, 3), r.stderr
    return r, json.loads(out.read_text())


def test_evaluate_prints_table_and_writes_fields(evaluate_json):
    r, d = evaluate_json
    assert "SNR > Lambda_avg [%]" in r.stdout and "receiving (I)" in r.stdout
    assert set(d) >= {"scenario", "geometry", "baseline"}
    g = d["geometry"]
    assert len(g["hull"]) >= 3 and all(len(p) == 2 for p in g["hull"])
    assert set(g["mec"]) == {"center", "radius_m"} and set(g["mic"]) == {"center", "radius_m"}
    assert set(g["area_m2"]) == {"reference", "receiving", "activity"}
    b = d["baseline"]
    assert len(b["powers_w"]) == 8 and b["total_power_w"] == pytest.approx(361.6)
    for reg in b["regions"].values():
        assert set(reg) >= REGION_KEYS
        assert set(reg["snr_db"]) == {"min", "mean", "max", "var_db2"}
        assert set(reg["illuminance_lx"]) == {"min", "mean", "max"}
    assert len(d["scenario"]["leds"]["positions_m"]) == 8


def _write(tmp_path, mutate):
    d = tomllib.loads(default_scenario_text())
    mutate(d)
    import tomli_w

    f = tmp_path / "bad.toml"
    f.write_text(tomli_w.dumps(d))
    return f


BAD = {
    "unknown key": lambda d: d["room"].update(colour="red"),
    "negative power": lambda d: d["leds"].update(p_min_w=-3.0),
    "p_min > p_max": lambda d: d["leds"].update(p_min_w=85.0),
    "LED outside": lambda d: (d["leds"].update(layout="explicit", positions_m=[[1, 1], [2, 7], [4, 1]]),
                              [d["leds"].pop(k, None) for k in ("count", "seed", "wall_margin_m")]),
    "FOV 0": lambda d: d["receiver"].update(fov_deg=0.0),
    "FOV 95": lambda d: d["receiver"].update(fov_deg=95.0),
    "collinear LEDs": lambda d: (d["leds"].update(layout="explicit", positions_m=[[1, 1], [2, 2], [3, 3]]),
                                 [d["leds"].pop(k, None) for k in ("count", "seed", "wall_margin_m")]),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_scenarios_exit_2_one_line_no_output(tmp_path, case):
    f = _write(tmp_path, BAD[case])
    out = tmp_path / "out.json"
    r = isci("evaluate", f, "--json", out)
    assert r.returncode == 2, (case, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("isci: error: "), r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
    assert " = " in lines[0] and ": " in lines[0].split(" = ", 1)[1]  # field = value: rule


def test_missing_and_malformed_files(tmp_path):
    r = isci("evaluate", tmp_path / "missing.toml")
    assert r.returncode == 2 and "file not found" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("this is = = not toml")
    r = isci("scenario", "validate", bad)
    assert r.returncode == 2 and "malformed TOML" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_bad_arguments_exit_2():
    r = isci("evaluate", "--no-such-flag")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_scenario_show_and_validate(tmp_path):
    r = isci("scenario", "show")
    assert r.returncode == 0 and len(tomllib.loads(r.stdout)["leds"]["positions_m"]) == 8
    f = tmp_path / "s.toml"
    f.write_text(r.stdout)
    v = isci("scenario", "validate", f)
    assert v.returncode == 0 and "ok" in v.stdout


def test_closed_stdout_pipe_exits_quietly():
    # the reader of the pipe is gone before isci writes: no traceback, SIGPIPE-like status
    import os

    r, w = os.pipe()
    os.close(r)
    try:
        p = subprocess.run([sys.executable, "-m", "isci", "scenario", "show"], stdout=w, stderr=subprocess.PIPE,
                           text=True)
    finally:
        os.close(w)
    assert p.returncode == 141
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr


def test_reproduce_prints_region_and_paper_tables(tmp_path):
    # make run's command: the region table of issue 2 and the paper comparison of issue 5
    r = isci("reproduce", "--no-figures", "--out", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert "SNR > Lambda_avg [%]" in r.stdout and "receiving (I)" in r.stdout
    assert "paper vs isci" in r.stdout and "energy saving over the trajectory" in r.stdout
    assert (tmp_path / "out" / "report.json").is_file()
