"""``isci locate`` as a user meets it: table on stdout, JSON section, one-line errors (exit 2)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def isci(*args):
    return subprocess.run([sys.executable, "-m", "isci", *map(str, args)], capture_output=True, text=True)


def test_locate_default_scenario_prints_statistics_and_writes_json(tmp_path):
    out = tmp_path / "sub" / "loc.json"
    r = isci("locate", "--positions", 300, "--seed", 1, "--json", out)
    assert r.returncode == 0, r.stderr
    for word in ("mean", "median", "p95", "max", "detected [%]", "2500 candidates"):
        assert word in r.stdout
    d = json.loads(out.read_text())
    loc = d["localization"]
    assert set(loc) == {"positions", "candidates", "floor_element_m", "error_m", "detected_pct", "measured_under"}
    assert loc["measured_under"]["powers_w"] == [45.2] * 8  # the baseline: every LED at p_fixed_w
    assert loc["positions"] == 300 and loc["candidates"] == 2500 and loc["floor_element_m"] == 0.1
    assert set(loc["error_m"]) == {"mean", "median", "p95", "max"}
    assert 0 < loc["error_m"]["mean"] < 0.5 and loc["detected_pct"] == 100.0
    assert "scenario" in d


def test_locate_only_receiving(tmp_path):
    r = isci("locate", "--positions", 50, "--seed", 2, "--only-receiving")
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("args", [("--positions", "0"), ("--positions", "-3"), ("--positions", "many"),
                                  ("--seed", "-1"), ("--seed", "1.5"), ("no_such_file.toml",), ("--bogus",)])
def test_locate_bad_arguments_give_one_line_and_exit_2(args, tmp_path):
    out = tmp_path / "x.json"
    r = isci("locate", *args, "--json", out)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("isci: error:"), r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_locate_json_to_a_directory_is_rejected_before_work(tmp_path):
    r = isci("locate", "--json", tmp_path)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
