"""The ``modes`` section of ``isci evaluate`` (issue 4), as JSON-ready data.

Fields (units in the names or below):

``modes``                       ``{"no_user": MODE, "uniformity": MODE, "enhanced": MODE}``; MODE is
                                :meth:`ModeResult.to_dict` plus ``regions`` = ``system.region_metrics(powers_w)``.
``uniformity_improvement_pct``  ``{"snr_db_var": 100 (1 - var_u / var_b), "snr_linear_var": ...}``: variance
                                over I of the SNR in dB (dB^2, the paper's 1.99 -> 0.84, 57.79 %) and of the
                                linear SNR (scenario noise model), uniformity-mode powers vs every LED at p_fixed_w.
``enhanced_power_saving_pct``   ``100 (1 - sum p_enhanced / (M p_fixed_w))`` (paper: 300.06 W vs 361.60 W,
                                17.02 %); negative when the enhanced mode needs more than the baseline.
``uniformity_objective``        ``"snr_db_variance"`` (variance of the SNR in dB over I, SCP from the QP; the
                                default) or ``"linear_snr_variance"`` (the paper's QP), see docs/optimisation.md.
``baseline_total_power_w``      ``M p_fixed_w``, W.
``power_saving_basis``          ``"optimal"`` or ``"fallback"`` (powers the saving was computed from).
"""

from __future__ import annotations

import numpy as np

from .modes import ModeResult

__all__ = ["modes_section", "uniformity_improvement", "power_saving_pct"]


def _pct_improvement(var_opt: float, var_base: float) -> float | None:
    if not np.isfinite(var_base) or var_base <= 0:
        return None
    return float(100.0 * (1.0 - var_opt / var_base))


def uniformity_improvement(system, powers_w, baseline_w=None) -> dict:
    """``{"snr_db_var": %, "snr_linear_var": %}``: 1 - var_opt / var_baseline over I, in %."""
    I = system.masks["receiving"]
    base = system.baseline_powers() if baseline_w is None else np.asarray(baseline_w, dtype=float)
    s_opt = system.snr(powers_w)[I]
    s_base = system.snr(base)[I]
    with np.errstate(divide="ignore"):
        db_opt, db_base = 10 * np.log10(s_opt), 10 * np.log10(s_base)
    return {"snr_db_var": _pct_improvement(float(np.var(db_opt)), float(np.var(db_base))),
            "snr_linear_var": _pct_improvement(float(np.var(s_opt)), float(np.var(s_base)))}


def power_saving_pct(powers_w, baseline_total_w: float) -> float | None:
    """``100 (1 - sum(powers) / baseline_total)``, %."""
    if baseline_total_w <= 0:
        return None
    return float(100.0 * (1.0 - float(np.sum(powers_w)) / baseline_total_w))


def modes_section(system, results: dict[str, ModeResult]) -> dict:
    """JSON section ``{"modes": {...}, "uniformity_improvement_pct": {...}, "enhanced_power_saving_pct": v}``."""
    modes = {}
    for name, r in results.items():
        d = r.to_dict()
        d["regions"] = system.region_metrics(r.powers_w)
        modes[name] = d
    base_total = float(np.sum(system.baseline_powers()))
    out = {"modes": modes}
    if "uniformity" in results:
        out["uniformity_objective"] = results["uniformity"].extra.get("uniformity_objective", "linear_snr_variance")
        out["uniformity_improvement_pct"] = uniformity_improvement(system, results["uniformity"].powers_w)
    if "enhanced" in results:
        out["enhanced_power_saving_pct"] = power_saving_pct(results["enhanced"].powers_w, base_total)
        out["power_saving_basis"] = "fallback" if results["enhanced"].fallback else "optimal"
    out["baseline_total_power_w"] = base_total
    return out
