"""Exceptions that the CLI turns into one-line messages and exit codes.

Every error a user can cause carries the field it concerns, the offending
value and the rule it broke, so that ``str(err)`` is one self-contained line.

Exit statuses of every ``isci`` command (``isci.cli.main``; docs/cli.md):

====  =====================================================================
code  meaning
====  =====================================================================
0     success
1     internal error (a bug, or a sweep worker process that died); also
      ``sweep --rerun`` when the recomputed row differs from the stored one
2     bad input: a scenario field, an argument, an input file or an output
      path detected as unusable before any work (:class:`InputError`)
3     infeasible: a lighting mode whose constraints cannot all be met
      (:class:`InfeasibleError`, or a mode with status "infeasible"); the
      outputs are written first
4     solver / computation failure (:class:`SolverError`; a sweep whose
      runs all failed)
5     I/O failure while working: disk full, permission denied, a file where
      a folder is expected, an unreachable scheduler (:class:`IsciIOError`,
      any ``OSError``)
130   interrupted (Ctrl-C, SIGINT); 143 terminated (SIGTERM)
141   stdout closed by the reader (``isci ... | head``)
====  =====================================================================
"""

from __future__ import annotations

from typing import Any


class IsciError(Exception):
    """Base class for errors that are reported to the user without a traceback."""

    exit_code = 2


class InputError(IsciError):
    """Invalid user input: a scenario field, a CLI argument or a file.

    Parameters
    ----------
    field : str
        Dotted name of the field (``"leds.p_min_w"``) or the argument (``"--positions"``).
    value : Any
        The offending value (shown with ``repr``).
    rule : str
        The rule that was broken, phrased as what must hold (``"must be >= 0"``).
    """

    exit_code = 2

    def __init__(self, field: str, value: Any, rule: str):
        self.field = field
        self.value = value
        self.rule = rule
        super().__init__(f"{field} = {value!r}: {rule}")


class GeometryError(InputError):
    """A layout whose regions cannot be built (too few, collinear or coincident LEDs)."""


class InfeasibleError(IsciError):
    """An optimisation whose constraints cannot all be met.

    The CLI exits with status 3 for this class (distinct from bad input, 2).
    ``diagnosis`` is a JSON-serialisable dict describing what failed and what
    is achievable.
    """

    exit_code = 3

    def __init__(self, message: str, diagnosis: dict | None = None):
        self.diagnosis = diagnosis or {}
        super().__init__(message)


class SolverError(IsciError):
    """A solver reported success but its solution violates the constraints, or crashed."""

    exit_code = 4


class IsciIOError(IsciError):
    """An input/output failure while working (exit status 5): the disk is full, a folder is
    not writable, a file stands where a folder is expected, a scheduler cannot be reached.

    Parameters
    ----------
    path : str
        The file, folder or address concerned.
    action : str
        What was being done (``"cannot write"``, ``"cannot connect to"``).
    reason : str
        Why it failed (usually ``os.strerror(errno)``).
    """

    exit_code = 5

    def __init__(self, path: Any, action: str, reason: str):
        self.path = str(path)
        self.action = action
        self.reason = reason
        super().__init__(f"{action} {self.path}: {reason}")

    @classmethod
    def from_os_error(cls, err: OSError, path: Any = None, action: str = "cannot write") -> "IsciIOError":
        """Wrap an ``OSError``, naming ``path`` (default: the error's own file name)."""
        target = path if path is not None else (err.filename if err.filename is not None else "?")
        reason = err.strerror or str(err) or type(err).__name__
        if err.errno is not None:
            reason = f"{reason} [errno {err.errno}]"
        return cls(target, action, reason)


class Terminated(KeyboardInterrupt):
    """SIGTERM received. Raised in the main thread by the CLI's (and a sweep engine's) signal
    handler so that cleanup runs -- rows written, worker processes stopped -- before the
    process exits with status 143. A ``KeyboardInterrupt`` so code that cleans up after
    Ctrl-C cleans up after SIGTERM too."""

    exit_code = 143


_deferring = 0
_pending_signal: int | None = None


def raise_terminated(signum: int, frame: Any = None) -> None:
    """SIGTERM handler: raise :class:`Terminated` -- or, inside :func:`termination_deferred`,
    remember the signal and raise when the deferred section ends."""
    global _pending_signal
    if _deferring:
        _pending_signal = signum
        return
    raise Terminated(f"terminated by signal {signum}")


class termination_deferred:
    """``with termination_deferred(): ...``: a SIGTERM arriving inside the block is raised as
    :class:`Terminated` when the block ends (used around steps that must not be cut half-way,
    such as starting a Dask cluster). Only effective where :func:`raise_terminated` is the handler."""

    def __enter__(self) -> "termination_deferred":
        global _deferring
        _deferring += 1
        return self

    def __exit__(self, *exc: object) -> None:
        global _deferring, _pending_signal
        _deferring -= 1
        if not _deferring and _pending_signal is not None:
            signum, _pending_signal = _pending_signal, None
            if exc[0] is None:
                raise Terminated(f"terminated by signal {signum}")
