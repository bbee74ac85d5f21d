"""Region statistics of SNR and illuminance maps (paper Sec. IV-A).

Thresholds (paper Sec. IV-A), computed over the *reference* plane and reused for every region:

    Lambda_avg = mean_l Lambda_l,     Lambda_dev = Lambda_avg - (Lambda_avg - Lambda_min) / 2,

on the linear SNR; ``E_avg`` and ``E_dev`` likewise on the illuminance. A point "meets the
high-performance requirement" if ``Lambda_l > Lambda_avg`` and "violates uniformity" if
``Lambda_l < Lambda_dev``.
"""

from __future__ import annotations

import numpy as np

from .physics.noise import snr_db

__all__ = ["thresholds", "region_stats", "region_metrics"]


def thresholds(values) -> tuple[float, float]:
    """``(avg, dev)`` of paper Sec. IV-A for a 1-D array of linear values."""
    v = np.asarray(values, dtype=float)
    avg = float(v.mean())
    return avg, avg - (avg - float(v.min())) / 2.0


def _pct(mask) -> float:
    return float(100.0 * np.count_nonzero(mask) / mask.size) if mask.size else float("nan")


def region_stats(snr_lin, illum_lx, snr_thr: tuple[float, float], illum_thr: tuple[float, float]) -> dict:
    """REGION dict for the points of one region.

    Parameters
    ----------
    snr_lin : ndarray (n,)
        Linear SNR at the region's points.
    illum_lx : ndarray (n,)
        Illuminance at the same points, lx.
    snr_thr, illum_thr : (avg, dev)
        Thresholds from the reference plane (:func:`thresholds`).

    Returns
    -------
    dict
        ``points``; ``snr_db`` {min, mean, max, var_db2} (mean and population variance of the
        SNR in dB); ``snr_above_avg_pct``, ``snr_below_dev_pct`` (% of points);
        ``illuminance_lx`` {min, mean, max}; ``illum_above_avg_pct``, ``illum_below_dev_pct``;
        ``u0 = E_min / E_mean``; the thresholds used, ``snr_avg_threshold_db``,
        ``snr_dev_threshold_db`` (10 log10 of Lambda_avg, Lambda_dev, dB) and
        ``illum_avg_threshold_lx``, ``illum_dev_threshold_lx`` (E_avg, E_dev, lx), the same in
        every region (taken over the reference plane). Statistics of an empty region are ``None``.
    """
    s = np.asarray(snr_lin, dtype=float)
    e = np.asarray(illum_lx, dtype=float)
    n = int(s.size)
    with np.errstate(divide="ignore"):
        thr = {"snr_avg_threshold_db": float(snr_db(snr_thr[0])), "snr_dev_threshold_db": float(snr_db(snr_thr[1])),
               "illum_avg_threshold_lx": float(illum_thr[0]), "illum_dev_threshold_lx": float(illum_thr[1])}
    if n == 0:
        none3 = {"min": None, "mean": None, "max": None}
        return {"points": 0, "snr_db": {**none3, "var_db2": None}, "snr_above_avg_pct": None,
                "snr_below_dev_pct": None, "illuminance_lx": none3, "illum_above_avg_pct": None,
                "illum_below_dev_pct": None, "u0": None, **thr}
    sdb = snr_db(s)
    emean = float(e.mean())
    with np.errstate(invalid="ignore"):  # a dark point (SNR 0, -inf dB) gives a NaN variance, no warning
        var_db2 = float(sdb.var())
    return {
        "points": n,
        "snr_db": {"min": float(sdb.min()), "mean": float(sdb.mean()), "max": float(sdb.max()),
                   "var_db2": var_db2},
        "snr_above_avg_pct": _pct(s > snr_thr[0]),
        "snr_below_dev_pct": _pct(s < snr_thr[1]),
        "illuminance_lx": {"min": float(e.min()), "mean": emean, "max": float(e.max())},
        "illum_above_avg_pct": _pct(e > illum_thr[0]),
        "illum_below_dev_pct": _pct(e < illum_thr[1]),
        "u0": float(e.min() / emean) if emean > 0 else None,
        **thr,
    }


def region_metrics(snr_lin, illum_lx, masks: dict, ref: str = "reference") -> dict:
    """REGION statistics for every mask, with thresholds from the ``ref`` region."""
    s = np.asarray(snr_lin, dtype=float)
    e = np.asarray(illum_lx, dtype=float)
    sthr = thresholds(s[masks[ref]])
    ethr = thresholds(e[masks[ref]])
    return {name: region_stats(s[m], e[m], sthr, ethr) for name, m in masks.items()}
