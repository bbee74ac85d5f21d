"""DALI (IEC 62386-102) arc power levels and fade times for luminaire gateways.

Logarithmic dimming curve (IEC 62386-102, "standard dimming curve"): arc power level
``n = 1 .. 254`` gives the light output

    X(n) = 10 ** ((n - 1) / (253 / 3) - 1)   %   of the maximum,

so ``X(1) = 0.1 %``, ``X(254) = 100 %`` and every level is a constant ratio
``10 ** (3 / 253)`` (about 2.8 %) above the one below; ``n = 0`` is off, 255 is "mask"
(no change) and is never sent.

Fade time (IEC 62386-102, FADE TIME variable, 4 bits): code 0 is "no fade" (< 0.707 s),
codes ``X = 1 .. 15`` fade in ``T(X) = 0.5 * sqrt(2 ** X)`` s, i.e. 0.707, 1.0, 1.41, 2.0,
2.83, 4.0, 5.66, 8.0, 11.3, 16.0, 22.6, 32.0, 45.3, 64.0, 90.5 s.

The optical power share of a luminaire is ``s = p / p_max`` (p its optical power, W, and
p_max the LED's maximum, ``leds.p_max_w``); it is assumed proportional to the DALI light
output (a driver whose output follows the curve). The level sent is the nearest on the
curve in the logarithmic sense (``round`` of the inverse), clipped to 1 .. 254 for
``s > 0``; ``s = 0`` is off (0).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["arc_level_percent", "arc_level_of_share", "fade_time_s", "fade_code_of_time",
           "FADE_TIMES_S", "LEVEL_MIN", "LEVEL_MAX"]

LEVEL_MIN, LEVEL_MAX = 1, 254
_STEP = 253.0 / 3.0  # levels per decade of light output

#: fade time of each 4-bit code, s (code 0: no fade)
FADE_TIMES_S = (0.0,) + tuple(0.5 * math.sqrt(2.0 ** x) for x in range(1, 16))


def arc_level_percent(n) -> np.ndarray:
    """Light output of arc power level ``n`` on the logarithmic curve, % of maximum.

    ``n`` in 1 .. 254 (array or scalar); level 0 is off (0 %).
    """
    n = np.asarray(n, dtype=float)
    return np.where(n >= 1, 10.0 ** ((n - 1.0) / _STEP - 1.0), 0.0)


def arc_level_of_share(share) -> np.ndarray:
    """DALI arc power level (int, 0 .. 254) for an optical power share ``p / p_max`` in [0, 1].

    Inverse of :func:`arc_level_percent`, ``n = 1 + (253/3) (log10(100 s) + 1)``, rounded
    to the nearest integer and clipped to 1 .. 254; share 0 (or below) gives 0 (off).
    """
    s = np.clip(np.asarray(share, dtype=float), 0.0, 1.0)
    pos = s > 0
    with np.errstate(divide="ignore"):
        n = 1.0 + _STEP * (np.log10(np.where(pos, s, 1.0) * 100.0) + 1.0)
    lvl = np.clip(np.rint(n), LEVEL_MIN, LEVEL_MAX).astype(int)
    return np.where(pos, lvl, 0)


def fade_time_s(code: int) -> float:
    """Fade time of a 4-bit DALI fade-time code (0 .. 15), s."""
    if not 0 <= int(code) <= 15:
        raise ValueError(f"fade time code {code} outside 0..15")
    return FADE_TIMES_S[int(code)]


def fade_code_of_time(t_s: float) -> int:
    """The DALI fade-time code nearest to ``t_s`` seconds (logarithmic nearness).

    ``t_s < sqrt(0.5) * 0.707 s`` (half-way, in log, between no fade and the shortest fade)
    gives 0 (no fade); times above 90.5 s give 15.
    """
    t = float(t_s)
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"fade time {t_s!r} must be finite and >= 0")
    if t < FADE_TIMES_S[1] / math.sqrt(2.0):
        return 0
    # T(X) = 0.5 * 2 ** (X / 2)  ->  X = 2 log2(T / 0.5)
    x = int(round(2.0 * math.log2(t / 0.5)))
    return min(max(x, 1), 15)
