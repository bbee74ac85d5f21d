"""Every command runs on every file in examples/ with exit status 0 (issue 9, "What must hold" 4).

Each example is first validated and evaluated as shipped (the grid of the file itself); the
heavier commands run on a coarse copy (``Scenario.with_overrides`` + ``to_toml`` in tmp_path:
0.1 m grid, 0.25 m floor elements, a short trajectory), which changes sizes only, never the
physics, the layout or the bounds, so a file whose sensing, modes or trajectory are broken
still fails here.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from isci.cli import main
from isci.scenario import load_scenario

# issue 13: a floor with an [office] section (examples/office.toml, 150 luminaires) is run by
# `isci day` in tests/test_building.py; the single-room pipeline below does not scale to it yet
# (its enhanced mode is infeasible in the floor's corners, and D at 0.25 m would be 1.7 GB)
EXAMPLES = sorted(p for p in (Path(__file__).resolve().parents[1] / "examples").rglob("*.toml")
                  if "\n[office]" not in p.read_text())

COARSE = {"receiver.grid_spacing_m": 0.1, "sensing.floor_element_m": 0.25, "trajectory.wander_s": 6.0,
          "trajectory.dwell_s": 4.0, "trajectory.wander_back_s": 4.0, "trajectory.empty_before_s": 0.5,
          "trajectory.empty_after_s": 0.5}


def test_there_are_examples():
    assert EXAMPLES, "examples/ holds no scenario file"


@pytest.fixture(scope="module", params=EXAMPLES, ids=lambda p: p.name)
def example(request, tmp_path_factory):
    """(the shipped file, a coarse copy of it in a temporary folder)."""
    path = request.param
    d = tmp_path_factory.mktemp(path.stem)
    sc = load_scenario(path)
    ov = {k: v for k, v in COARSE.items() if k.split(".")[0] != "trajectory" or sc.trajectory.kind == "representative"}
    coarse = d / f"{path.stem}_coarse.toml"
    sc.with_overrides(ov).to_toml(coarse)
    return path, coarse, d


def _ok(argv, capsys) -> str:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, f"isci {' '.join(map(str, argv))} exited {code}: {err.strip()}"
    return out


def test_validate_and_evaluate_as_shipped(example, capsys):
    path, _, d = example
    _ok(["scenario", "validate", path], capsys)
    js = d / "evaluate.json"
    out = _ok(["evaluate", path, "--json", js], capsys)
    rep = json.loads(js.read_text())
    assert "uniformity improvement" in out
    assert all(m["status"] == "optimal" for m in rep["modes"].values())  # nothing infeasible in a shipped example
    assert rep["uniformity_improvement_pct"]["snr_db_var"] >= -1e-9  # never worse than the baseline


def test_locate(example, capsys):
    _, coarse, d = example
    js = d / "locate.json"
    out = _ok(["locate", coarse, "--positions", 20, "--json", js], capsys)
    loc = json.loads(js.read_text())["localization"]
    assert "measured under" in out and loc["measured_under"]["powers"] == "baseline"
    assert loc["detected_pct"] > 50  # the sensing works: people are detected


def test_reproduce(example, capsys):
    _, coarse, d = example
    out = _ok(["reproduce", coarse, "--out", d / "repro", "--no-figures"], capsys)
    rep = json.loads((d / "repro" / "report.json").read_text())
    t = rep["trajectory"]
    assert "paper" in out
    # a person who is never detected would give a "100 % saving" with mode accuracy ~ the empty share
    assert t["mode_accuracy_pct"] > 80 and t["energy_saving_pct"] < 100


@pytest.mark.parametrize("pipeline", ["stand-in", "paper"])
def test_sweep_and_report(example, pipeline, capsys):
    _, coarse, d = example
    out_dir = d / f"sweep-{pipeline}"
    _ok(["sweep", coarse, "--layouts", 2, "--workers", 1, "--out", out_dir, "--pipeline", pipeline,
         "--no-progress"], capsys)
    _ok(["sweep-report", out_dir, "--no-plots"], capsys)
    assert (out_dir / "report" / "report.json").exists()


def test_fit_layout(example, capsys):
    _, coarse, d = example
    js = d / "fit.json"
    _ok(["fit-layout", coarse, "--count", 2, "--top", 1, "--no-progress", "--json", js], capsys)
    assert js.exists()


def test_dark_no_user_mode_is_refused_with_exit_2(tmp_path, capsys):
    """The bug the issue reports: p_min_w = 0 leaves the sensing PDs dark (nobody detected,
    "100 % saving" with exit 0). Now locate and reproduce refuse it: exit 2, one line naming
    leds.p_min_w and the level that works, nothing written."""
    src = [p for p in EXAMPLES if p.name == "komine2004.toml"]
    if not src:
        pytest.skip("examples/komine2004.toml absent")
    sc = load_scenario(src[0]).with_overrides({**COARSE, "leds.p_min_w": 0.0})
    f = tmp_path / "dark.toml"
    sc.to_toml(f)
    for argv in (["reproduce", f, "--out", tmp_path / "o", "--no-figures"],
                 ["locate", f, "--positions", 5, "--json", tmp_path / "l.json"]):
        code = main([str(a) for a in argv])
        err = capsys.readouterr().err.strip()
        assert code == 2, err
        assert len(err.splitlines()) == 1 and "leds.p_min_w" in err and "dark" in err and "W" in err
    assert not (tmp_path / "o" / "report.json").exists() and not (tmp_path / "l.json").exists()
