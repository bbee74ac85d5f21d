"""``isci sweep-report``: statistics of a sweep, feasibility shares, where the paper falls.

For every parameter combination (``combo_index``):

- **metrics** -- for every numeric metric column (not identification, parameter or timing
  columns): ``n`` (non-null values), ``median``, ``q25``, ``q75``, ``iqr = q75 - q25``,
  ``p05``, ``p95``, ``mean``, ``min``, ``max`` (numpy ``percentile``, linear interpolation).
  A column of one mode (``<mode>_...``, e.g. ``enhanced_total_power_w``) is described over
  the layouts where that mode is feasible (``<mode>_feasible``), because an infeasible mode's
  columns describe the solver's minimum-violation fallback, not a solution; the same
  statistics over all layouts are under ``metrics_all``. Other columns use every run.
- **feasible_pct** -- share of the combination's layouts (runs) where each mode's
  ``<mode>_feasible`` is true; runs that failed (``status = "error"``) count as not
  feasible. ``status_counts`` gives ok / infeasible / error.
- **paper** -- for each headline number of the paper (``docs/parameters.md``, "What the paper
  reports"), the column it corresponds to, the paper's value and its percentile among our
  layouts: ``100 (#{x < v} + #{x = v} / 2) / n`` (mid-rank, so a value equal to every
  layout is at 50 %, and values outside the range are at 0 % or 100 %).
- **timing** -- the same statistics for the ``time_*_s`` columns (seconds per run).

Outputs in ``--out`` (default ``DIR/report``): ``report.json`` (the above), ``report.md``
(tables), ``figures/*.png`` (histogram and empirical CDF of every headline metric with the
paper's value marked, one curve per combination; a feasibility bar chart).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import save_figure, write_text
from .pipeline import UNIT_SUFFIXES
from .spec import SweepSpec
from .storage import ID_COLUMNS, TIMING_PREFIX, read_rows, write_json_atomic

__all__ = ["sweep_report", "PAPER_HEADLINES", "percentile_of", "describe", "column_unit", "bin_edges"]

#: (key, column, paper value, description) -- parameters.md "What the paper reports".
PAPER_HEADLINES: list[tuple[str, str, float, str]] = [
    ("reference_above_avg", "baseline_reference_snr_above_avg_pct", 57.85, "reference plane: PDs with SNR > Lambda_avg, %"),
    ("reference_below_dev", "baseline_reference_snr_below_dev_pct", 10.91, "reference plane: PDs with SNR < Lambda_dev, %"),
    ("mec_above_avg", "baseline_receiving_snr_above_avg_pct", 79.31, "MEC plane: PDs with SNR > Lambda_avg, %"),
    ("mec_below_dev", "baseline_receiving_snr_below_dev_pct", 0.00, "MEC plane: PDs with SNR < Lambda_dev, %"),
    ("mic_above_avg", "baseline_activity_snr_above_avg_pct", 100.0, "MIC activity area: PDs with SNR > Lambda_avg, %"),
    ("mic_below_dev", "baseline_activity_snr_below_dev_pct", 0.00, "MIC activity area: PDs with SNR < Lambda_dev, %"),
    ("baseline_snr_var", "baseline_receiving_snr_db_var_db2", 1.99, "SNR variance of the MEC plane, baseline, dB^2"),
    ("uniformity_snr_var", "uniformity_receiving_snr_db_var_db2", 0.84, "SNR variance of the MEC plane, uniformity mode, dB^2"),
    ("uniformity_improvement", "uniformity_improvement_snr_db_var_pct", 57.79, "uniformity improvement of the SNR (dB) variance, %"),
    ("uniformity_illum_min", "uniformity_receiving_illuminance_min_lx", 300.00, "uniformity mode: minimum illuminance, lx"),
    ("uniformity_illum_max", "uniformity_receiving_illuminance_max_lx", 776.15, "uniformity mode: maximum illuminance, lx"),
    ("enhanced_illum_min", "enhanced_activity_illuminance_min_lx", 1502.87, "enhanced mode: minimum illuminance in the activity area, lx"),
    ("enhanced_illum_max", "enhanced_activity_illuminance_max_lx", 2000.0, "enhanced mode: maximum illuminance in the activity area, lx"),
    ("enhanced_total_power", "enhanced_total_power_w", 300.06, "enhanced mode: total power, W (unoptimised 361.60 W)"),
    ("energy_saving", "energy_saving_pct", 53.59, "energy saving over the trajectory vs fixed power, %"),
    ("error_mean", "error_mean_m", 0.071, "localisation error over the trajectory, mean, m"),
    ("error_max", "error_max_m", 0.689, "localisation error over the trajectory, max, m"),
]

_STATS = ("n", "median", "q25", "q75", "iqr", "p05", "p95", "mean", "min", "max")


def column_unit(name: str) -> str:
    """Unit of a column from its suffix (``_pct`` -> ``%``, ``_db2`` -> ``dB^2``, none -> ``-``)."""
    suffix = name.rsplit("_", 1)[-1] if "_" in name else ""
    return {"pct": "%", "db": "dB", "db2": "dB^2", "m2": "m^2", "lx": "lx", "w": "W", "j": "J", "s": "s",
            "m": "m", "hz": "Hz", "deg": "deg", "k": "K", "a": "A"}.get(suffix, "-") if suffix in UNIT_SUFFIXES else "-"


def describe(values: np.ndarray) -> dict[str, float | int | None]:
    """``n, median, q25, q75, iqr, p05, p95, mean, min, max`` of the finite values."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {k: (0 if k == "n" else None) for k in _STATS}
    q05, q25, q50, q75, q95 = np.percentile(x, [5, 25, 50, 75, 95])
    return {"n": int(x.size), "median": float(q50), "q25": float(q25), "q75": float(q75), "iqr": float(q75 - q25),
            "p05": float(q05), "p95": float(q95), "mean": float(x.mean()), "min": float(x.min()), "max": float(x.max())}


def percentile_of(values: np.ndarray, v: float) -> float | None:
    """Mid-rank percentile of ``v`` among the finite ``values``: ``100 (#{x<v} + #{x=v}/2) / n``."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return None
    return float(100.0 * (np.count_nonzero(x < v) + 0.5 * np.count_nonzero(x == v)) / x.size)


def _columns(table) -> tuple[list[str], list[str], list[str]]:
    """(numeric metric columns, boolean columns, timing columns)."""
    import pyarrow.types as pat

    metrics, bools, timing = [], [], []
    for name in table.column_names:
        if name in ID_COLUMNS or name.startswith("param."):
            continue
        t = table.schema.field(name).type
        if name.startswith(TIMING_PREFIX):
            if pat.is_integer(t) or pat.is_floating(t):
                timing.append(name)
        elif pat.is_boolean(t):
            bools.append(name)
        elif pat.is_integer(t) or pat.is_floating(t):
            metrics.append(name)
    return metrics, bools, timing


def _condition(col: str, bools: list[str]) -> str | None:
    """``<mode>_feasible`` when ``col`` belongs to a mode with a feasibility column."""
    for b in bools:
        if b.endswith("_feasible"):
            mode = b[: -len("_feasible")]
            if col.startswith(mode + "_") and col != b:
                return b
    return None


def _as_float(col) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in col.to_pylist()], dtype=float)


def sweep_report(directory: str | Path, out: str | Path | None = None, plots: bool = True) -> dict[str, Any]:
    """Compute the report of a sweep directory and write it to ``out``.

    Returns the report dict (as written to ``report.json``) plus ``"text"``, the Markdown
    summary also written to ``report.md``.
    """
    d = Path(directory)
    spec = SweepSpec.load(d)  # InputError when DIR is missing or not a sweep
    table = read_rows(d)
    if table.num_rows == 0:
        raise InputError("DIR", str(d), "the sweep holds no rows yet")
    out = Path(out) if out is not None else d / "report"
    if out.exists() and not out.is_dir():
        raise InputError("--out", str(out), "exists and is not a directory")
    metrics, bools, timing = _columns(table)
    combo = np.asarray(table.column("combo_index").to_pylist())
    status = np.asarray(table.column("status").to_pylist(), dtype=object)
    num = {c: _as_float(table.column(c)) for c in metrics + timing}
    bol = {c: np.array([bool(v) if v is not None else False for v in table.column(c).to_pylist()]) for c in bools}
    bol_defined = {c: np.array([v is not None for v in table.column(c).to_pylist()]) for c in bools}

    cond = {c: _condition(c, bools) for c in metrics}
    cmask = {c: bol[cond[c]] if cond[c] else np.ones(table.num_rows, bool) for c in metrics}
    combos = []
    for ci in range(spec.n_combos):
        sel = combo == ci
        n = int(sel.sum())
        if n == 0:
            continue
        st = {s: int(np.count_nonzero(status[sel] == s)) for s in ("ok", "infeasible", "error")}
        feas = {c[: -len("_feasible")]: 100.0 * float(bol[c][sel].sum()) / n for c in bools if c.endswith("_feasible")}
        shares = {c: (100.0 * float(bol[c][sel].sum()) / int(bol_defined[c][sel].sum())) if bol_defined[c][sel].any() else None
                  for c in bools if not c.endswith("_feasible")}
        keep = {c: sel & cmask[c] for c in metrics}
        paper = []
        for key, col, value, desc in PAPER_HEADLINES:
            if col not in num:
                continue
            x = num[col][keep[col]]
            st_x = describe(x)
            paper.append({"key": key, "column": col, "unit": column_unit(col), "description": desc, "paper": value,
                          "over": f"layouts with {cond[col]}" if cond[col] else "all layouts",
                          "percentile": percentile_of(x, value), "n": st_x["n"], "median": st_x["median"],
                          "p05": st_x["p05"], "p95": st_x["p95"]})
        combos.append({
            "combo_index": ci,
            "params": spec.combo_params(ci),
            "runs": n,
            "status_counts": st,
            "feasible_pct": feas,
            "true_pct": shares,
            "paper": paper,
            "metrics": {c: describe(num[c][keep[c]]) for c in metrics},
            "metrics_conditioned_on": {c: cond[c] for c in metrics if cond[c]},
            "metrics_all": {c: describe(num[c][sel]) for c in metrics if cond[c]},
            "timing_s": {c: describe(num[c][sel]) for c in timing},
        })
    report = {
        "sweep": {"directory": str(d), "layouts": spec.layouts, "seed": spec.seed, "pipeline": spec.pipeline,
                  "params": [[n, v] for n, v in spec.params], "n_combos": spec.n_combos, "runs_expected": spec.n_runs,
                  "runs_stored": int(table.num_rows), "scenario_source": spec.scenario_source},
        "definitions": {
            "stats": "n non-null values; median, q25, q75, p05, p95 by numpy.percentile (linear); iqr = q75 - q25",
            "feasible_pct": "100 * runs with <mode>_feasible true / runs of the combination (errors count as infeasible)",
            "percentile": "mid-rank percentile of the paper value among the layouts: 100 (#{x<v} + #{x=v}/2) / n",
        },
        "units": {c: column_unit(c) for c in metrics + timing},
        "combos": combos,
    }
    text = _markdown(report)
    out.mkdir(parents=True, exist_ok=True)
    figures: list[str] = []
    if plots:
        figures = _plots(out / "figures", combo, num, cmask, cond, combos)
    report["figures"] = figures
    write_json_atomic(out / "report.json", report)
    write_text(out / "report.md", text)
    report["text"] = text
    return report


def _fmt(v: Any, nd: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.{nd}g}" if abs(v) >= 1e4 or (abs(v) < 1e-2 and v != 0) else f"{v:.{nd}f}".rstrip("0").rstrip(".")
    return str(v)


def _markdown(rep: dict) -> str:
    s = rep["sweep"]
    lines = [f"# Sweep report: {s['directory']}", "",
             f"{s['runs_stored']} of {s['runs_expected']} runs stored; {s['layouts']} layouts x {s['n_combos']} "
             f"combination(s); sweep seed {s['seed']}; pipeline {s['pipeline']}; scenario {s['scenario_source']}.", ""]
    for c in rep["combos"]:
        params = ", ".join(f"{k} = {v}" for k, v in c["params"].items()) or "base scenario"
        st = c["status_counts"]
        lines += [f"## Combination {c['combo_index']}: {params}", "",
                  f"runs {c['runs']}: ok {st['ok']}, infeasible {st['infeasible']}, error {st['error']}", ""]
        if c["feasible_pct"]:
            lines += ["| mode | feasible layouts |", "|---|---|"]
            lines += [f"| {m} | {v:.1f} % |" for m, v in c["feasible_pct"].items()]
            lines.append("")
        if c["paper"]:
            lines += ["| paper headline | paper | our median | our 5th-95th pct | paper's percentile | over |",
                      "|---|---|---|---|---|---|"]
            for h in c["paper"]:
                pct = "-" if h["percentile"] is None else f"{h['percentile']:.1f}"
                lines.append(f"| {h['description']} | {_fmt(h['paper'])} | {_fmt(h['median'])} | "
                             f"{_fmt(h['p05'])} - {_fmt(h['p95'])} | {pct} | {h['over']} (n = {h['n']}) |")
            lines.append("")
        if c["timing_s"]:
            lines += ["| stage time per run | median s | p95 s |", "|---|---|---|"]
            for k, v in c["timing_s"].items():
                lines.append(f"| {k} | {_fmt(v['median'])} | {_fmt(v['p95'])} |")
            lines.append("")
    lines.append("All metrics (median, IQR, 5th/95th percentiles): see report.json.")
    return "\n".join(lines) + "\n"


def bin_edges(x: np.ndarray, max_bins: int = 40) -> np.ndarray:
    """Histogram edges shared by all combinations: ~sqrt(n) bins (5..max_bins) over the data.

    A (nearly) constant metric -- e.g. an illuminance pinned at its bound, equal up to
    round-off -- gets one bin of width ``max(1e-6 |x|, 1e-9)`` around its value.
    """
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return np.array([0.0, 1.0])
    lo, hi = float(x.min()), float(x.max())
    n = min(max_bins, max(5, int(np.sqrt(x.size))))
    scale = max(abs(lo), abs(hi))
    if hi - lo <= 1e-9 * max(scale, 1.0):
        half = max(1e-6 * scale, 1e-9)
        return np.array([lo - half, hi + half])
    return np.linspace(lo, hi, n + 1)


def _axis_label(desc: str, col: str) -> str:
    """Axis label in words with the unit: the headline's description without its trailing unit."""
    words = desc.rsplit(", ", 1)[0] if ", " in desc else desc
    return f"{words} [{column_unit(col)}]"


_MODE_WORDS = {"no_user": "no-user", "uniformity": "uniformity", "enhanced": "enhanced"}


def _cond_words(c: str) -> str:
    """``"uniformity_feasible"`` -> ``"layouts where the uniformity mode is feasible"``."""
    if c.endswith("_feasible"):
        m = c[: -len("_feasible")]
        return f"layouts where the {_MODE_WORDS.get(m, m)} mode is feasible"
    return f"layouts with {c}"


def _plots(fig_dir: Path, combo: np.ndarray, num: dict, cmask: dict, cond: dict, combos: list[dict]) -> list[str]:
    """Histogram + empirical CDF of every headline metric, and the feasibility bar chart.

    Both panels of a metric share the x range (the data and the paper's value, padded 3 %); the
    ECDF starts at 0 at the left edge and reaches 1 at the right; labels are words with units;
    one legend per figure, below the panels (outside the data)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig_dir.mkdir(parents=True, exist_ok=True)
    written = []
    varying = [k for k in (combos[0]["params"] if combos else {}) if len({json.dumps(c["params"][k]) for c in combos}) > 1]
    labels = {c["combo_index"]: (", ".join(f"{k} = {c['params'][k]}" for k in varying) or "all layouts") for c in combos}
    for key, col, value, desc in PAPER_HEADLINES:
        if col not in num or not np.isfinite(num[col]).any():
            continue
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.0, 3.8), dpi=110)
        pooled = num[col][cmask[col]]
        pooled = pooled[np.isfinite(pooled)]
        edges = bin_edges(pooled)
        lo, hi = min(float(edges[0]), value), max(float(edges[-1]), value)
        pad = 0.03 * (hi - lo) if hi > lo else max(1e-6 * abs(hi), 1e-9)
        lo, hi = lo - pad, hi + pad
        for ci, lab in labels.items():
            x = num[col][(combo == ci) & cmask[col]]
            x = np.sort(x[np.isfinite(x)])
            if x.size == 0:
                continue
            ax1.hist(x, bins=edges, histtype="step", lw=1.4, label=f"{lab} (n = {x.size})")
            ecdf_y = np.arange(1, x.size + 1) / x.size
            ax2.step(np.r_[lo, x, hi], np.r_[0.0, ecdf_y, 1.0], where="post", lw=1.4)
        for ax in (ax1, ax2):
            ax.axvline(value, color="k", ls="--", lw=1.2)
            ax.set_xlim(lo, hi)
            ax.ticklabel_format(axis="x", useOffset=False)
            ax.set_xlabel(_axis_label(desc, col), fontsize=8.5)
            ax.tick_params(labelsize=8)
            ax.grid(alpha=0.3)
        ax1.set_ylim(bottom=0)
        ax1.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax1.set_ylabel("layouts (count per bin)", fontsize=8.5)
        ax2.set_ylim(0, 1.02)
        ax2.set_ylabel("share of layouts <= x (empirical CDF)", fontsize=8.5)
        from matplotlib.lines import Line2D

        h, lab_ = ax1.get_legend_handles_labels()
        h.append(Line2D([], [], color="k", ls="--", lw=1.2))
        lab_.append(f"paper: {value:g} {column_unit(col)}")
        fig.legend(h, lab_, loc="lower center", ncol=min(4, len(h)), fontsize=8, frameon=False)
        fig.suptitle(desc + (f" ({_cond_words(cond[col])})" if cond.get(col) else ""), fontsize=9.5)
        fig.tight_layout(rect=(0, 0.1, 1, 1))
        name = f"{key}.png"
        _save(fig, fig_dir / name)
        written.append(f"figures/{name}")
    feas = [(c["combo_index"], c["feasible_pct"]) for c in combos if c["feasible_pct"]]
    if feas:
        modes = sorted({m for _, f in feas for m in f}, key=lambda m: list(_MODE_WORDS).index(m) if m in _MODE_WORDS else 9)
        fig, ax = plt.subplots(figsize=(7.0, 3.8), dpi=110)
        w = 0.8 / max(1, len(feas))
        for j, (ci, f) in enumerate(feas):
            vals = [f.get(m, 0.0) for m in modes]
            bars = ax.bar(np.arange(len(modes)) + j * w, vals, width=w, label=labels[ci])
            ax.bar_label(bars, fmt="%.1f", fontsize=7, padding=1)
        ax.set_xticks(np.arange(len(modes)) + 0.4 - w / 2, [f"{_MODE_WORDS.get(m, m)} mode" for m in modes])
        ax.set_ylabel("layouts where the mode is feasible [%]", fontsize=8.5)
        ax.set_ylim(0, 110)
        ax.grid(axis="y", alpha=0.3)
        ax.set_title("Feasibility of each lighting mode over the layouts", fontsize=9.5)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        fig.tight_layout()
        _save(fig, fig_dir / "feasibility.png")
        written.append("figures/feasibility.png")
    return written


def _save(fig, path: Path) -> None:
    """Write one figure atomically (no partial PNG on a full disk) and free it."""
    import matplotlib.pyplot as plt

    try:
        save_figure(fig, path)
    finally:
        plt.close(fig)


def load_report(path: str | Path) -> dict:
    """Read a ``report.json``."""
    return json.loads(Path(path).read_text())
