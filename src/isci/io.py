"""Results as data: JSON text and atomic file writes shared by every layer.

Non-finite floats are written as ``null`` (JSON has no NaN); NumPy scalars and arrays are
converted. Files are written to a temporary name in the target folder, flushed, fsync-ed and
renamed, and the folder is fsync-ed too, so a reader (or a process killed at any moment, as
a resumable sweep may be) never sees a half-written file and a completed write survives.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["to_json_text", "write_json"]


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
    _fsync_dir(p.parent)
    return p


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory descriptors
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)
