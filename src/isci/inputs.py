"""Input files: regular-file checks and track files (``t, x, y`` CSV rows, s, m, m).

Layer 0, below :mod:`isci.scenario`, so that a scenario with ``trajectory.kind = "csv"`` is
checked line by line when it is loaded, before any command creates output; the trajectory
generator (:func:`isci.control.trajectory.load_csv_trajectory`) reads the same way.

Rules: the file is a regular UTF-8 text file (a BOM is accepted, NUL bytes are not); an
optional header line; each line has three cells t, x, y; t is a finite number and the times
strictly increase; x and y are both finite numbers or both empty (nobody in the room) —
``inf``, ``nan`` and text are errors, never "nobody"; positions lie on the room's floor plan.
"""

from __future__ import annotations

import csv
import math
import os
import stat
from pathlib import Path

import numpy as np

from .errors import InputError
from .resources import require, trajectory_bytes

__all__ = ["check_input_file", "read_track_csv"]


def check_input_file(field: str, path: str | os.PathLike | None) -> Path:
    """The path of an input file that must exist and be a readable regular file.

    Raises :class:`InputError` naming ``field``: "file not found", "not a regular file"
    (a directory, ``/dev/null``, a FIFO), "not readable".
    """
    if path is None or str(path) == "":
        raise InputError(field, path, "a file path is required")
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InputError(field, str(path), "file not found") from None
    except OSError as err:
        raise InputError(field, str(path), f"cannot be read ({err.strerror or err})") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "a device, FIFO or socket"
        raise InputError(field, str(path), f"not a regular file (it is {kind})")
    if not os.access(p, os.R_OK):
        raise InputError(field, str(path), "not readable (permission denied)")
    return p


def _csv_number(cell: str) -> float | None:
    """A finite float of a CSV cell, ``nan`` for an empty cell, None if it is not a finite number."""
    if not cell:
        return math.nan
    try:
        v = float(cell)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def read_track_csv(path: str | os.PathLike, room=None) -> tuple[np.ndarray, np.ndarray]:
    """Read a ``t, x, y`` CSV track (s, m, m); an empty x and y cell = nobody in the room.

    A first line that does not parse as numbers is taken as a header. Every time must be a
    finite number and the times strictly increasing; x and y are both finite numbers or both
    empty (``inf``, ``nan`` or text are rejected, never read as "nobody"); positions, when
    ``room`` (:class:`isci.scenario.Room`) is given, lie on its floor plan. The file must be a
    UTF-8 text file (a BOM is accepted) and its implied size within the memory limit
    (:mod:`isci.resources`).

    Returns
    -------
    t_s : ndarray (T,), s
    xy : ndarray (T, 2), m; NaN rows = nobody in the room

    Raises
    ------
    InputError
        One line naming the field, the file and line, the offending text and the rule:
        ``trajectory.csv_path track.csv:3 = '0.1,inf,inf': x and y must be finite numbers ...``.
    """
    field = "trajectory.csv_path"
    p = check_input_file(field, path)
    require(field, str(path), trajectory_bytes(p.stat().st_size / 4.0 + 1),
                      f"the trajectory (up to {p.stat().st_size // 4:,} CSV lines)", "use a shorter track file")
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise InputError(field, str(path), f"cannot be read ({err.strerror or err})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = raw[:err.start].count(b"\n") + 1
        raise InputError(f"{field} {path}:{line}", f"byte {err.start}", "not a UTF-8 text file") from None
    if "\x00" in text:
        line = text[:text.index("\x00")].count("\n") + 1
        raise InputError(f"{field} {path}:{line}", "NUL byte", "not a text file (a CSV of t,x,y numbers)")
    t: list[float] = []
    xy: list[tuple[float, float]] = []
    for k, line in enumerate(text.splitlines()):
        where = f"{field} {path}:{k + 1}"
        shown = line if len(line) <= 60 else line[:57] + "..."
        try:
            rows = list(csv.reader([line]))
        except csv.Error as err:
            raise InputError(where, shown, f"not a CSV line ({err})") from None
        row = rows[0] if rows else []
        if not row or all(not c.strip() for c in row):
            continue
        cells = [c.strip() for c in row]
        if len(cells) > 3 and any(cells[3:]):
            raise InputError(where, shown, "expected 3 columns t,x,y")
        cells += ["", ""]
        tk, x, y = (_csv_number(c) for c in cells[:3])
        if tk is None or not math.isfinite(tk) or x is None or y is None:
            if k == 0 and _csv_number(cells[0]) is None:
                continue  # header
            if tk is None or not math.isfinite(tk):
                raise InputError(where, shown, "must be numbers t,x,y: t a finite time in s")
            raise InputError(where, shown, "must be numbers t,x,y: x and y finite (m), or both empty for nobody in the room")
        if math.isfinite(x) != math.isfinite(y):
            raise InputError(where, shown, "x and y must be both given or both empty (nobody in the room)")
        if room is not None and math.isfinite(x) and not (0 <= x <= room.length_m and 0 <= y <= room.width_m):
            raise InputError(where, shown,
                             f"position must lie inside the room [0, {room.length_m}] x [0, {room.width_m}] m")
        if t and tk <= t[-1]:
            raise InputError(where, shown, f"times must be strictly increasing (previous t = {t[-1]!r} s)")
        t.append(tk)
        xy.append((x, y))
    if not t:
        raise InputError(field, str(path), "has no t,x,y rows")
    return np.asarray(t, dtype=float), np.asarray(xy, dtype=float).reshape(-1, 2)


