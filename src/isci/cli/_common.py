"""Helpers shared by the CLI commands: scenario argument and ``--set``, global options,
output-path checks, atomic JSON output, tables.

A command module registers itself with ``register(sub)`` (``sub.add_parser(...)``); it gets
the global options (``--debug``, ``--progress``, ``--no-progress``) and the help formatter
(every default shown) without code of its own. A command that reads a scenario calls
:func:`add_scenario_argument` (the optional ``SCENARIO`` file and repeatable ``--set``) and
:func:`scenario_from_args`; one that writes files checks their paths up front with
:func:`check_output_path` / :func:`check_output_dir` and writes them with :func:`write_json`
(atomic, mode 0644 under umask 022).
"""

from __future__ import annotations

import argparse
import os
import tomllib
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..io import to_json_text, write_json  # noqa: F401  (re-exported for the commands)
from ..scenario import Scenario, load_scenario

#: Options every (sub)command accepts, before or after its name (``isci --debug evaluate`` or
#: ``isci evaluate --debug``): name -> add_argument keyword arguments.
GLOBAL_OPTIONS: dict[str, dict[str, Any]] = {
    "--debug": dict(action="store_true", help="on an error, print the Python traceback as well as the one-line message"),
    "--progress": dict(action="store_true", help="show progress bars on stderr even when it is not a terminal "
                                                 "(default: only on a terminal)"),
    "--no-progress": dict(action="store_true", help="never show progress bars"),
}


class HelpFormatter(argparse.HelpFormatter):
    """argparse help that appends ``(default: X)`` to every option with a default, unless the
    help text already states it; flags (``store_true``) and options without a default get none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "%(default)" in text or "default" in text.lower():
            return text
        if action.default in (None, False, argparse.SUPPRESS) or isinstance(action.default, list) and not action.default:
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            return f"{text} (default: %(default)s)"
        return text


def add_global_options(parser: argparse.ArgumentParser, *, top: bool) -> None:
    """Add :data:`GLOBAL_OPTIONS` to ``parser``; on sub-command parsers their default is
    ``SUPPRESS``, so an option given before the command name is not reset by the sub-parser."""
    group = parser.add_argument_group("global options")
    for name, kw in GLOBAL_OPTIONS.items():
        if name in parser._option_string_actions:  # the command defines it itself
            continue
        group.add_argument(name, **(kw if top else {**kw, "default": argparse.SUPPRESS}))


def progress_mode(args: argparse.Namespace) -> str:
    """``"on"`` / ``"off"`` / ``"auto"`` from ``--progress`` / ``--no-progress`` (the latter wins)."""
    if getattr(args, "no_progress", False):
        return "off"
    return "on" if getattr(args, "progress", False) else "auto"


def add_scenario_argument(parser) -> None:
    """The optional ``SCENARIO`` file and repeatable ``--set NAME=VALUE``."""
    parser.add_argument("scenario", nargs="?", default=None,
                        help="scenario TOML file (default: the embedded paper scenario)")
    add_set_option(parser)


def add_set_option(parser) -> None:
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="set",
                        help="override a scenario field after the file is read, e.g. receiver.grid_spacing_m=0.1 "
                             "(NAME dotted; VALUE a TOML value, else a string); repeatable")


def parse_set(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` -> ``(name, value)``: NAME a dotted identifier, VALUE parsed as a TOML
    value (``0.1`` -> 0.1, ``8`` -> 8, ``true`` -> True, ``[1, 2]`` -> [1, 2], ``"x"`` -> "x"),
    anything that is not TOML (``weighted``) taken as a string."""
    name, eq, raw = text.partition("=")
    name = name.strip()
    if not eq:
        raise InputError("--set", text, "expected NAME=VALUE (dotted scenario field, e.g. leds.p_max_w=80)")
    if not name or any(not part.isidentifier() for part in name.split(".")):
        raise InputError("--set", text, "NAME must be a dotted scenario field such as receiver.grid_spacing_m")
    raw = raw.strip()
    if not raw:
        raise InputError("--set", text, "VALUE is empty")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return name, value


def overrides_from_args(args) -> dict[str, Any]:
    """``{"dotted.name": value}`` of every ``--set`` (later ones win)."""
    out: dict[str, Any] = {}
    for text in getattr(args, "set", None) or []:
        name, value = parse_set(text)
        out[name] = value
    return out


def int_arg(name: str, minimum: int):
    """argparse ``type=`` for an integer option ``name`` that must be >= ``minimum``;
    bad values raise a one-line :class:`InputError` (exit status 2)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise InputError(name, text, "must be an integer") from None
        if v < minimum:
            raise InputError(name, v, f"must be >= {minimum}")
        return v

    return parse


def float_arg(name: str, minimum: float, strict: bool = False):
    """argparse ``type=`` for a finite number option ``name`` that must be >= ``minimum``
    (> with ``strict``); bad values raise a one-line :class:`InputError` (exit status 2)."""
    import math

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise InputError(name, text, "must be a number") from None
        if not math.isfinite(v):
            raise InputError(name, text, "must be finite")
        if v < minimum or (strict and v == minimum):
            raise InputError(name, v, f"must be {'>' if strict else '>='} {minimum:g}")
        return v

    return parse


def scenario_from_args(args, path_attr: str = "scenario") -> Scenario:
    """The scenario of a command: its file (default: the embedded paper scenario) with the
    ``--set`` overrides applied and validated."""
    return load_with_overrides(getattr(args, path_attr, None), overrides_from_args(args))


def load_with_overrides(path: str | os.PathLike | None, overrides: dict[str, Any]) -> Scenario:
    """``load_scenario(path, overrides)`` where the library takes overrides (issue 9: applied
    before validation, ``base`` resolved first), else ``load_scenario(path).with_overrides()``."""
    import inspect

    if overrides and len(inspect.signature(load_scenario).parameters) >= 2:
        return load_scenario(path, overrides)
    sc = load_scenario(path)
    return sc.with_overrides(overrides) if overrides else sc


def _first_existing(p: Path) -> Path:
    q = p
    while not q.exists() and not q.is_symlink():
        if q.parent == q:
            break
        q = q.parent
    return q


def _check_creatable_folder(folder: Path, path: str | os.PathLike, field: str) -> None:
    """``folder`` exists as a writable directory or can be created under one."""
    anchor = _first_existing(folder)
    if not anchor.is_dir():
        raise InputError(field, str(path), f"{anchor} is not a folder")
    if not os.access(anchor, os.W_OK | os.X_OK):
        raise InputError(field, str(path), f"folder {anchor} is not writable")


def check_output_path(path: str | os.PathLike, field: str = "--json") -> Path:
    """Validate an output file path before any work is done: not a directory, and its folder
    exists as a writable directory or can be created (no file in the way)."""
    p = Path(path)
    if p.is_dir():
        raise InputError(field, str(path), "must be a file path, not a directory")
    if p.exists() and not os.access(p, os.W_OK):
        raise InputError(field, str(path), "file is not writable")
    _check_creatable_folder(p.parent, path, field)
    return p


def check_output_dir(path: str | os.PathLike, field: str = "--out") -> Path:
    """Validate an output folder before any work is done: a writable directory, or creatable."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(field, str(path), "exists and is not a folder")
    _check_creatable_folder(p, path, field)
    return p


def fmt(v: Any, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def table(rows: list[list[str]], header: list[str]) -> str:
    """Plain-text table with right-aligned value columns."""
    cols = [header] + rows
    w = [max(len(r[i]) for r in cols) for i in range(len(header))]
    line = lambda r: "  ".join(c.ljust(w[0]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r))  # noqa: E731
    return "\n".join([line(header), "  ".join("-" * x for x in w)] + [line(r) for r in rows])


def render_trajectory(t: dict) -> str:
    """The trajectory lines of ``isci reproduce`` and ``isci replay`` (one wording and rounding)."""
    e = t["error_m"]
    return "\n".join([
        f"trajectory ({t['kind']}): {t['steps']} steps, {fmt(t['duration_s'], 1)} s; energy {fmt(t['energy_j'], 1)} J "
        f"vs fixed {fmt(t['fixed_energy_j'], 1)} J ({t['energy_window']}); saving {fmt(t['energy_saving_pct'])} % "
        f"(all steps: {fmt(t['energy_all']['energy_saving_pct'])} %)",
        f"localisation error [m]: mean {fmt(e['mean'], 3)}, median {fmt(e['median'], 3)}, p95 {fmt(e['p95'], 3)}, "
        f"max {fmt(e['max'], 3)}; missed detections {t['missed_detections']}, false alarms {t['false_alarms']}",
        f"mode accuracy {fmt(t['mode_accuracy_pct'])} %, illumination compliance {fmt(t['compliance_pct'])} % "
        f"(bounded steps: {fmt(t['compliance_bounded_pct'])} %), fallback steps {t['fallback_steps']}",
    ])
