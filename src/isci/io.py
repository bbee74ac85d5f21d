"""Results as data: JSON text and atomic file writes shared by every layer.

Non-finite floats are written as ``null`` (JSON has no NaN); NumPy scalars and arrays are
converted. Files are written to a temporary name in the target folder, flushed, fsync-ed and
renamed, and the folder is fsync-ed too, so a reader (or a process killed at any moment, as
a resumable sweep may be) never sees a half-written file and a completed write survives.
Files get mode ``0o666 & ~umask`` (0644 by default) like any ``open()``-created file.
:func:`atomic_write` is the one writer used for JSON, text, PNG figures and Parquet chunks.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from .errors import IsciIOError

try:  # the C string encoder json itself uses (ensure_ascii)
    from json.encoder import encode_basestring_ascii as _enc_str
except ImportError:  # pragma: no cover
    from json.encoder import py_encode_basestring_ascii as _enc_str

__all__ = ["to_json_text", "write_json", "write_text", "atomic_write", "file_mode", "warn", "TMP_PREFIX"]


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


class _NotFast(Exception):
    """A value the fast writer does not handle: :func:`to_json_text` falls back to ``json``."""


def _fast_scalar(x: Any) -> str:
    t = type(x)
    if t is float:
        return float.__repr__(x) if math.isfinite(x) else "null"
    if t is str:
        return _enc_str(x)
    if x is None:
        return "null"
    if x is True:
        return "true"
    if x is False:
        return "false"
    if t is int:
        return int.__repr__(x)
    if isinstance(x, np.bool_):
        return "true" if x else "false"
    if isinstance(x, np.integer):
        return int.__repr__(int(x))
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return float.__repr__(v) if math.isfinite(v) else "null"
    if isinstance(x, str):
        return _enc_str(x)
    if isinstance(x, int):
        return int.__repr__(x)
    raise _NotFast


def _fast_json(x: Any, ind: str) -> str:
    """``json.dumps(_jsonable(x), indent=2)`` of ``x`` at the indentation ``ind`` ("\n" + spaces)."""
    if isinstance(x, dict):
        if not x:
            return "{}"
        inner = ind + "  "
        return "{" + inner + ("," + inner).join(
            _enc_str(str(k)) + ": " + _fast_json(v, inner) for k, v in x.items()) + ind + "}"
    if isinstance(x, np.ndarray):
        if x.dtype.kind == "f" and x.ndim == 1 and x.size and np.isfinite(x).all():
            return "[" + ind + "  " + ("," + ind + "  ").join(map(float.__repr__, x.tolist())) + ind + "]"
        x = x.tolist()
        if not isinstance(x, list):
            return _fast_json(x, ind)
    if isinstance(x, (list, tuple)):
        if not x:
            return "[]"
        inner = ind + "  "
        parts = []
        add = parts.append
        isfinite, frepr = math.isfinite, float.__repr__
        for v in x:  # the long lists are columns of floats / None / str: those inline
            t = type(v)
            if t is float:
                add(frepr(v) if isfinite(v) else "null")
            elif v is None:
                add("null")
            elif t is str:
                add(_enc_str(v))
            else:
                add(_fast_json(v, inner))
        return "[" + inner + ("," + inner).join(parts) + ind + "]"
    return _fast_scalar(x)


def to_json_text(data: Any) -> str:
    """JSON text with NumPy values converted and non-finite floats written as null.

    The text is ``json.dumps(_jsonable(data), indent=2, allow_nan=False)``, written by a
    direct recursive writer (``json``'s indented encoder is pure Python: the paper report's
    0.2 MB took ~15 ms, issue 13); any value it does not know goes through ``json`` itself
    (same text, same errors).
    """
    try:
        return _fast_json(data, "\n")
    except _NotFast:
        return json.dumps(_jsonable(data), indent=2, allow_nan=False)


def _umask() -> int:
    """The process umask (read from /proc on Linux; otherwise set-and-restore)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):  # pragma: no cover - not Linux
        pass
    old = os.umask(0o022)  # pragma: no cover
    os.umask(old)  # pragma: no cover
    return old  # pragma: no cover


def file_mode() -> int:
    """Mode of every file isci writes: ``0o666 & ~umask`` (0644 with the usual umask 022), as
    ``open()`` would create it; the temporary file's private 0600 must not survive the rename."""
    return 0o666 & ~_umask()


#: Temporary files of :func:`atomic_write` are named ``.tmp-<name>.<random>`` in the target
#: folder; a process killed mid-write leaves one, which no reader ever takes for a result
#: (the sweep removes them on its next start).
TMP_PREFIX = ".tmp-"


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success fsync, chmod, rename it to ``path``.

    ``with atomic_write(p, "wb") as f: f.write(...)``: a reader sees either the old file or the
    complete new one, never a partial file. On any error (a full disk, a kill by Ctrl-C) the
    temporary file is removed and nothing is left at ``path``. The file gets the mode an
    ordinary ``open()`` would give it (:func:`file_mode`). ``OSError`` becomes
    :class:`~isci.errors.IsciIOError` naming ``path`` (exit status 5).
    """
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f"{TMP_PREFIX}{p.name}.", dir=p.parent)
    except OSError as err:
        raise IsciIOError.from_os_error(err, p) from None
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
            os.fchmod(f.fileno(), file_mode())
        os.replace(tmp, p)
    except BaseException as err:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(err, OSError):
            raise IsciIOError.from_os_error(err, p) from None
        raise
    _fsync_dir(p.parent)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` atomically (:func:`atomic_write`)."""
    with atomic_write(path, "w") as f:
        f.write(text)
    return Path(path)


def write_json(path: str | os.PathLike, data: Any) -> Path:
    """Write JSON atomically (temp file in the same folder, then rename): never half-written."""
    text = to_json_text(data)
    return write_text(path, text + "\n")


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


def warn(message: str) -> None:
    """One warning line on stderr (``isci: warning: ...``), e.g. a quarantined sweep chunk."""
    print(f"isci: warning: {' '.join(str(message).split())}", file=sys.stderr)


def save_figure(fig: Any, path: str | os.PathLike, **savefig_kwargs: Any) -> Path:
    """Write a matplotlib figure atomically (:func:`atomic_write`): a full disk or a kill
    leaves no partial PNG. The format is taken from the file name (``.png`` -> PNG)."""
    p = Path(path)
    fmt = savefig_kwargs.pop("format", None) or (p.suffix[1:].lower() or "png")
    with atomic_write(p, "wb") as f:
        fig.savefig(f, format=fmt, **savefig_kwargs)
    return p
