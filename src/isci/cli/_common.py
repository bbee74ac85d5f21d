"""Helpers shared by the CLI commands: scenario argument, atomic JSON output, tables."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..io import to_json_text, write_json  # noqa: F401  (re-exported for the commands)
from ..scenario import Scenario, load_scenario


def add_scenario_argument(parser) -> None:
    parser.add_argument("scenario", nargs="?", default=None,
                        help="scenario TOML file (default: the embedded paper scenario)")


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


def scenario_from_args(args) -> Scenario:
    return load_scenario(getattr(args, "scenario", None))


def check_output_path(path: str | os.PathLike, field: str = "--json") -> Path:
    """Validate an output path before any work is done (its folder must be creatable)."""
    p = Path(path)
    if p.exists() and p.is_dir():
        raise InputError(field, str(path), "must be a file path, not a directory")
    parent = p.parent
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK):
        raise InputError(field, str(path), "folder is not writable")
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
