"""The CLI's rough edges a first-time user meets (issue 9, item 5): --version, plain `isci`,
every option documented with its default, --set on every command that reads a scenario,
global options before or after the command, progress bars only when asked for."""

from __future__ import annotations

import argparse
import subprocess
import sys
import tomllib
from importlib import metadata

import pytest

from isci import progress
from isci.cli import GLOBAL_OPTIONS, build_parser, iter_parsers, main, options_table
from isci.cli._common import parse_set
from isci.errors import InputError

SCENARIO_COMMANDS = {"isci evaluate", "isci locate", "isci reproduce", "isci fit-layout", "isci sweep",
                     "isci scenario show", "isci scenario validate"}


def run(capsys, *argv):
    capsys.readouterr()
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_version_from_package_metadata(capsys):
    code, out, _ = run(capsys, "--version")
    assert code == 0
    try:
        expected = metadata.version("isci")
    except metadata.PackageNotFoundError:
        import isci

        expected = isci.__version__
    assert out.strip() == f"isci {expected}"


def test_plain_isci_prints_the_help_and_exits_0(capsys):
    # not an error (every exit-2 message is one line, docs/cli.md): the usage and the commands
    code, out, err = run(capsys)
    assert code == 0 and err == ""
    assert out.startswith("usage: isci") and "evaluate" in out and "sweep-report" in out and "Exit status" in out
    r = subprocess.run([sys.executable, "-m", "isci"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("usage: isci") and r.stderr == ""


def test_help_exits_0(capsys):
    for argv in (["--help"], ["sweep", "--help"], ["scenario", "show", "--help"]):
        code, out, _ = run(capsys, *argv)
        assert code == 0 and out.startswith("usage: isci")


def _actions(parser):
    for a in parser._actions:
        if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        yield a


def test_every_option_has_help_mentioning_its_default():
    missing = []
    for prog, parser in [("isci", build_parser()), *iter_parsers()]:
        fmt = parser._get_formatter()
        for a in _actions(parser):
            if isinstance(a, argparse._VersionAction):
                continue
            text = fmt._expand_help(a) if a.help else ""
            if not text.strip():
                missing.append(f"{prog} {a.option_strings or a.dest}: no help")
                continue
            has_default = a.default not in (None, False, argparse.SUPPRESS, [])
            if has_default and "default" not in text:
                missing.append(f"{prog} {a.option_strings}: default {a.default!r} not in help {text!r}")
    assert not missing, missing


def test_options_table_lists_every_option():
    table = options_table()
    for prog, parser in iter_parsers():
        assert f"`{prog}`" in table
        for a in _actions(parser):
            for name in a.option_strings:
                assert name in table, (prog, name)
    assert "`--set NAME=VALUE`" in table and "(default: 5.0)" in table


def test_required_options_are_shown_as_required(capsys):
    code, out, _ = run(capsys, "sweep", "--help")
    assert out.count("required (except with --rerun)") == 2  # --layouts and --out
    code, _, err = run(capsys, "sweep", "--layouts", "2")
    assert code == 2 and "--out" in err and "required" in err


def test_every_scenario_command_takes_set():
    progs = {prog: p for prog, p in iter_parsers()}
    assert SCENARIO_COMMANDS <= set(progs)
    for prog in SCENARIO_COMMANDS:
        assert "--set" in progs[prog]._option_string_actions, prog


def test_global_options_on_every_command():
    for prog, p in iter_parsers():
        for name in GLOBAL_OPTIONS:
            assert name in p._option_string_actions, (prog, name)


@pytest.mark.parametrize("text, expected", [
    ("receiver.grid_spacing_m=0.1", ("receiver.grid_spacing_m", 0.1)),
    ("leds.count=8", ("leds.count", 8)),
    ("sensing.refine=weighted", ("sensing.refine", "weighted")),
    ('sensing.refine="weighted"', ("sensing.refine", "weighted")),
    ("trajectory.loop=true", ("trajectory.loop", True)),
    ("leds.positions_m=[[1, 1], [2, 3.5]]", ("leds.positions_m", [[1, 1], [2, 3.5]])),
    ("name = my room", ("name", "my room")),
])
def test_parse_set_values_are_toml(text, expected):
    assert parse_set(text) == expected


@pytest.mark.parametrize("text", ["noequals", "=1", "a..b=1", "leds.p max=1", "leds.p_max_w="])
def test_parse_set_rejects_malformed(text):
    with pytest.raises(InputError, match="--set"):
        parse_set(text)


def test_set_overrides_the_scenario(capsys, tmp_path):
    code, out, _ = run(capsys, "scenario", "show", "--set", "leds.p_max_w=70", "--set", "name=\"mine\"")
    assert code == 0
    d = tomllib.loads(out)
    assert d["leds"]["p_max_w"] == 70.0 and d["name"] == "mine"
    f = tmp_path / "s.toml"
    f.write_text(out)
    code, out, _ = run(capsys, "scenario", "validate", f, "--set", "receiver.grid_spacing_m=0.25")
    assert code == 0 and "ok" in out and " 400 grid points" in out  # 5 m / 0.25 m = 20 x 20
    code, out, _ = run(capsys, "evaluate", "--set", "receiver.grid_spacing_m=0.25")
    assert code in (0, 3) and "grid 20 x 20" in out


@pytest.mark.parametrize("argv, field", [
    (["evaluate", "--set", "leds.p_max_w=abc"], "leds.p_max_w"),
    (["evaluate", "--set", "nope.x=1"], "nope.x"),
    (["locate", "--set", "receiver"], "--set"),
    (["sweep", "--layouts", "1", "--out", "{d}", "--set", "leds.nope=3"], "leds.nope"),
])
def test_bad_set_exits_2_one_line(capsys, tmp_path, argv, field):
    code, _, err = run(capsys, *[a.format(d=tmp_path / "s") for a in argv])
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in err
    assert not (tmp_path / "s").exists()


def test_sweep_stores_the_set_overrides(capsys, tmp_path):
    from isci.sweep import SweepSpec

    d = tmp_path / "s"
    code, _, err = run(capsys, "sweep", "--pipeline", "stand-in", "--layouts", "1", "--workers", "1", "--no-progress",
                       "--set", "sensing.floor_element_m=0.2", "--set", "leds.wall_margin_m=0.25", "--out", d)
    assert code == 0, err
    assert SweepSpec.load(d).scenario["sensing"]["floor_element_m"] == 0.2


def test_progress_modes(capsys, monkeypatch):
    from isci.cli import evaluate

    seen = {}

    def spy(args):
        seen["mode"] = progress.mode()
        return 0

    monkeypatch.setattr(evaluate, "run", spy)
    for argv, mode in ((["evaluate"], "auto"), (["evaluate", "--progress"], "on"), (["--progress", "evaluate"], "on"),
                       (["evaluate", "--no-progress"], "off"), (["--progress", "evaluate", "--no-progress"], "off")):
        assert main(argv) == 0
        assert seen["mode"] == mode, argv
    assert progress.mode() == "off"  # restored: library use stays silent


def test_progress_bar_is_silent_unless_enabled(capsys):
    calls = []
    with progress.bar(total=3, desc="x", callback=lambda n, t, d: calls.append((n, t, d))) as b:
        for _ in range(3):
            b.update()
    assert calls == [(1, 3, "x"), (2, 3, "x"), (3, 3, "x")]
    assert capsys.readouterr().err == ""
    old = progress.configure("on")
    try:
        assert list(progress.wrap(range(4), desc="stage")) == [0, 1, 2, 3]
    finally:
        progress.configure(old)
    assert "stage" in capsys.readouterr().err
    with pytest.raises(ValueError):
        progress.configure("sometimes")


def test_isci_warnings_are_one_line(capsys, monkeypatch):
    import warnings

    from isci.cli import evaluate

    class SomeIsciWarning(UserWarning):
        __module__ = "isci.scenario"

    def warns(args):
        warnings.warn(SomeIsciWarning("the file omits [trajectory];\n the defaults apply"))
        return 0

    monkeypatch.setattr(evaluate, "run", warns)
    code, _, err = run(capsys, "evaluate")
    assert code == 0 and err == "isci: warning: the file omits [trajectory]; the defaults apply\n"
