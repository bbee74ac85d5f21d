"""``isci reproduce [SCENARIO] [--out DIR] [--no-figures] [--json FILE]``: the paper reproduction."""

from __future__ import annotations

import sys

from ._common import add_scenario_argument, check_output_path, fmt, scenario_from_args, write_json


def register(sub) -> None:
    p = sub.add_parser("reproduce", help="run the paper reproduction: table, report.json and figures")
    add_scenario_argument(p)
    p.add_argument("--out", metavar="DIR", default="out", help="folder for report.json and the PNGs (default: out)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures (faster)")
    p.add_argument("--json", metavar="FILE", help="also write the report JSON to FILE")
    p.set_defaults(handler=run)


def render(report: dict) -> str:
    from ..reporting.report import render_table
    from .evaluate import render as render_evaluate

    t = report["trajectory"]
    e = t["error_m"]
    lines = [
        render_evaluate(report),  # regions of the baseline and the three modes
        "",
        "paper vs isci",
        render_table(report["paper_comparison"]),
        "",
        f"trajectory ({t['kind']}): {t['steps']} steps, {fmt(t['duration_s'], 1)} s; energy {fmt(t['energy_j'], 1)} J "
        f"vs fixed {fmt(t['fixed_energy_j'], 1)} J ({t['energy_window']}); saving {fmt(t['energy_saving_pct'])} % "
        f"(all steps: {fmt(t['energy_all']['energy_saving_pct'])} %)",
        f"localisation error [m]: mean {fmt(e['mean'], 3)}, median {fmt(e['median'], 3)}, p95 {fmt(e['p95'], 3)}, "
        f"max {fmt(e['max'], 3)}; missed detections {t['missed_detections']}, false alarms {t['false_alarms']}",
        f"mode accuracy {fmt(t['mode_accuracy_pct'])} %, illumination compliance {fmt(t['compliance_pct'])} % "
        f"(bounded steps: {fmt(t['compliance_bounded_pct'])} %), fallback steps {t['fallback_steps']}",
    ]
    sg = report.get("trajectory_safeguarded")
    if sg:
        lines.append(f"safeguarded controller (hold, hysteresis, fades, tracking, health): energy {fmt(sg['energy_j'], 1)} J, "
                     f"saving {fmt(sg['energy_saving_pct'])} %, error mean {fmt(sg['error_m']['mean'], 3)} m, "
                     f"compliance {fmt(sg['compliance_pct'])} %")
    if report.get("figures"):
        lines.append(f"figures: {', '.join(report['figures'])}")
    return "\n".join(lines)


def run(args) -> int:
    from pathlib import Path

    from ..reporting.reproduce import reproduce

    js = check_output_path(args.json) if args.json else None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        from ..errors import InputError

        raise InputError("--out", args.out, "must be a folder")
    check_output_path(out / "report.json", "--out")
    sc = scenario_from_args(args)
    report = reproduce(sc, out_dir=out, figures=not args.no_figures)
    print(render(report))
    print(f"wrote {out / 'report.json'}")
    for name, m in report.get("modes", {}).items():
        if m.get("status") not in (None, "optimal"):
            print(f"isci: warning: mode {name} is {m['status']}; its fallback powers were used"
                  f"{' (fallback)' if m.get('fallback') else ''}", file=sys.stderr)
    if js is not None:
        write_json(js, report)
    return 0
