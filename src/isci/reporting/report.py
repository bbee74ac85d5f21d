"""The paper-vs-isci table: every number of the paper's Sec. IV beside the project's own.

The paper's values are those listed in ``docs/parameters.md`` ("What the paper
reports"). The project's values are read from a ``report.json`` dict (the sections of
``isci evaluate`` plus ``"trajectory"``), so the table can be rebuilt from a saved report.
"""

from __future__ import annotations

from typing import Any

__all__ = ["PAPER", "evaluate_report", "paper_table", "render_table", "markdown_table"]


def evaluate_report(system, modes: dict | None = None) -> tuple[dict, dict]:
    """The ``isci evaluate`` report of a system: scenario, geometry, baseline and modes.

    Parameters
    ----------
    system : isci.system.System
    modes : dict, optional
        Results of :func:`isci.optimize.solve_modes` when already solved.

    Returns
    -------
    (report, modes) : (dict, dict)
        The JSON-ready report (sections documented in docs/json.md and docs/optimisation.md)
        and the mode results used.
    """
    from ..optimize import modes_section, solve_modes

    modes = solve_modes(system) if modes is None else modes
    report = system.evaluate_dict()
    report.update(modes_section(system, modes))
    alt = _other_uniformity_objective(system, modes)
    if alt is not None:
        report["modes"]["uniformity"]["other_objective"] = alt
    return report, modes


def _other_uniformity_objective(system, modes: dict) -> dict | None:
    """The uniformity mode under the objective *not* in force, for comparison (README "Two
    uniformity objectives"): ``{"uniformity_objective", "snr_db_var_db2" [dB^2],
    "total_power_w" [W], "powers_w" [W]}``, or None when the mode is not optimal.

    Under ``snr_db_variance`` the QP's optimum is already in ``refinement``; under the paper's
    ``linear_snr_variance`` the SNR-dB refinement is solved from the QP optimum (15 ms on the
    paper room)."""
    from ..optimize.modes import uniformity_snr_db

    uni = modes.get("uniformity")
    if uni is None or uni.status != "optimal":
        return None
    if uni.extra.get("uniformity_objective") == "snr_db_variance":
        ref = uni.extra["refinement"]
        return {"uniformity_objective": "linear_snr_variance", "snr_db_var_db2": ref["qp_snr_db_var_db2"],
                "total_power_w": ref["qp_total_power_w"], "powers_w": ref["qp_powers_w"]}
    db = uniformity_snr_db(system, uni)
    return {"uniformity_objective": "snr_db_variance", "snr_db_var_db2": float(db.objective),
            "total_power_w": float(db.total_power_w), "powers_w": [float(x) for x in db.powers_w]}

# (key, quantity, unit, paper value, path into report.json) -- docs/parameters.md, Sec. IV of the paper
PAPER: list[tuple[str, str, str, float, tuple]] = [
    ("ref_above_avg", "reference plane: SNR > Lambda_avg", "%", 57.85,
     ("baseline", "regions", "reference", "snr_above_avg_pct")),
    ("ref_below_dev", "reference plane: SNR < Lambda_dev", "%", 10.91,
     ("baseline", "regions", "reference", "snr_below_dev_pct")),
    ("mec_above_avg", "MEC plane I: SNR > Lambda_avg", "%", 79.31,
     ("baseline", "regions", "receiving", "snr_above_avg_pct")),
    ("mec_below_dev", "MEC plane I: SNR < Lambda_dev", "%", 0.00,
     ("baseline", "regions", "receiving", "snr_below_dev_pct")),
    ("mic_above_avg", "MIC activity area W: SNR > Lambda_avg", "%", 100.0,
     ("baseline", "regions", "activity", "snr_above_avg_pct")),
    ("mic_below_dev", "MIC activity area W: SNR < Lambda_dev", "%", 0.00,
     ("baseline", "regions", "activity", "snr_below_dev_pct")),
    ("var_baseline", "SNR variance on I, baseline", "dB^2", 1.99,
     ("baseline", "regions", "receiving", "snr_db", "var_db2")),
    ("var_uniformity", "SNR variance on I, uniformity mode", "dB^2", 0.84,
     ("modes", "uniformity", "regions", "receiving", "snr_db", "var_db2")),
    ("uniformity_gain", "SNR uniformity improvement", "%", 57.79, None),
    ("var_uniformity_other", "SNR variance on I, uniformity mode, other objective", "dB^2", 0.84,
     ("modes", "uniformity", "other_objective", "snr_db_var_db2")),
    ("uniformity_gain_other", "SNR uniformity improvement, other objective", "%", 57.79, None),
    ("e_min_u", "illuminance min on I, uniformity mode", "lx", 300.00,
     ("modes", "uniformity", "regions", "receiving", "illuminance_lx", "min")),
    ("e_max_u", "illuminance max on I, uniformity mode", "lx", 776.15,
     ("modes", "uniformity", "regions", "receiving", "illuminance_lx", "max")),
    ("e_min_e", "illuminance min on W, enhanced mode", "lx", 1502.87,
     ("modes", "enhanced", "regions", "activity", "illuminance_lx", "min")),
    ("e_max_e", "illuminance max on W, enhanced mode", "lx", 2000.0,
     ("modes", "enhanced", "regions", "activity", "illuminance_lx", "max")),
    ("p_enhanced", "total power, enhanced mode", "W", 300.06, ("modes", "enhanced", "total_power_w")),
    ("p_fixed", "total power, unoptimised (fixed)", "W", 361.60, ("baseline", "total_power_w")),
    ("energy_saving", "energy saving over the trajectory vs fixed power", "%", 53.59,
     ("trajectory", "energy_saving_pct")),
    ("err_mean", "localisation error over the trajectory, mean", "m", 0.071, ("trajectory", "error_m", "mean")),
    ("err_max", "localisation error over the trajectory, max", "m", 0.689, ("trajectory", "error_m", "max")),
]


def _get(d: Any, path: tuple) -> float | None:
    for k in path:
        if not isinstance(d, dict) or k not in d or d[k] is None:
            return None
        d = d[k]
    return float(d) if isinstance(d, (int, float)) else None


_OBJECTIVE_LABEL = {"linear_snr_variance": "paper's QP objective", "snr_db_variance": "SNR-dB objective"}


def _in_force(report: dict) -> str:
    return report.get("uniformity_objective", "linear_snr_variance")


def _other(report: dict) -> str:
    return "snr_db_variance" if _in_force(report) == "linear_snr_variance" else "linear_snr_variance"


def paper_table(report: dict) -> list[dict]:
    """Rows ``{key, quantity, unit, paper, isci, diff}`` (``diff = isci - paper``; None if missing).

    The uniformity improvement is ``100 (1 - var_uniformity / var_baseline)`` on the SNR in dB
    (the paper's 1.99 -> 0.84 dB^2; see docs/parameters.md). The uniformity rows are those of the
    objective in force (``modes.uniformity_objective``, named in the row); the two "other
    objective" rows give the SNR-dB variance and improvement of the objective not in force
    (``modes.uniformity.other_objective``), both beside the paper's 0.84 dB^2 / 57.79 %.
    """
    rows = []
    vals: dict[str, float | None] = {}
    for key, q, unit, paper, path in PAPER:
        if path is None:
            vb = vals.get("var_baseline")
            vu = vals.get("var_uniformity_other" if key == "uniformity_gain_other" else "var_uniformity")
            ours = 100.0 * (1.0 - vu / vb) if vb and vu is not None else None
        else:
            ours = _get(report, path)
        vals[key] = ours
        if key in ("var_uniformity", "uniformity_gain", "var_uniformity_other", "uniformity_gain_other"):
            q = q.replace("other objective", _OBJECTIVE_LABEL[_other(report)])
            if key in ("var_uniformity", "uniformity_gain"):
                q = f"{q}, {_OBJECTIVE_LABEL[_in_force(report)]}"
        rows.append({"key": key, "quantity": q, "unit": unit, "paper": paper, "isci": ours,
                     "diff": None if ours is None else ours - paper})
    return rows


def _fmt(v: float | None, unit: str) -> str:
    if v is None:
        return "-"
    nd = 3 if unit == "m" else 2
    return f"{round(v, nd) + 0.0:.{nd}f}"  # + 0.0: no "-0.00" for a difference that rounds to zero


def render_table(rows: list[dict]) -> str:
    """Plain-text side-by-side table (quantity, unit, paper, isci, isci - paper)."""
    header = ["quantity", "unit", "paper", "isci", "isci - paper"]
    body = [[r["quantity"], r["unit"], _fmt(r["paper"], r["unit"]), _fmt(r["isci"], r["unit"]),
             _fmt(r["diff"], r["unit"])] for r in rows]
    w = [max(len(x[i]) for x in [header] + body) for i in range(len(header))]

    def line(r):
        return "  ".join(c.ljust(w[i]) if i < 2 else c.rjust(w[i]) for i, c in enumerate(r))
    return "\n".join([line(header), "  ".join("-" * x for x in w)] + [line(r) for r in body])


def markdown_table(rows: list[dict]) -> str:
    """The same table as Markdown (for the README)."""
    out = ["| quantity | unit | paper | isci |", "|---|---|---:|---:|"]
    out += [f"| {r['quantity']} | {r['unit']} | {_fmt(r['paper'], r['unit'])} | {_fmt(r['isci'], r['unit'])} |"
            for r in rows]
    return "\n".join(out)
