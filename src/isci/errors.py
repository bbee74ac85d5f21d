"""Exceptions that the CLI turns into one-line messages and exit codes.

Every error a user can cause carries the field it concerns, the offending
value and the rule it broke, so that ``str(err)`` is one self-contained line.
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
