"""Helpers shared by the CLI commands: scenario argument, atomic JSON output, tables."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..scenario import Scenario, load_scenario


def add_scenario_argument(parser) -> None:
    parser.add_argument("scenario", nargs="?", default=None,
                        help="scenario TOML file (default: the embedded paper scenario)")


def scenario_from_args(args) -> Scenario:
    return load_scenario(getattr(args, "scenario", None))


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None  # JSON has no NaN/inf: null
    return x


def to_json_text(data: Any) -> str:
    """JSON text with NumPy values converted and non-finite floats written as null."""
    return json.dumps(_jsonable(data), indent=2, allow_nan=False)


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


def write_json(path: str | os.PathLike, data: Any) -> Path:
    """Write JSON atomically (temp file in the same folder, then rename): never half-written."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = to_json_text(data)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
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
