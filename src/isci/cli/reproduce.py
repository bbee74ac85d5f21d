"""``isci reproduce [SCENARIO] [--out DIR] [--no-figures] [--json FILE]``: the paper reproduction."""

from __future__ import annotations

import sys

from ._common import (add_scenario_argument, check_output_dir, check_output_path, fmt, int_arg, render_trajectory,
                      scenario_from_args, write_json)


def register(sub) -> None:
    p = sub.add_parser("reproduce", help="run the paper reproduction: table, report.json and figures")
    add_scenario_argument(p)
    p.add_argument("--out", metavar="DIR", default="out", help="folder for report.json and the PNGs (default: out)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures (faster)")
    p.add_argument("--json", metavar="FILE", help="also write the report JSON to FILE")
    p.epilog = ("Exit status 3 when a lighting mode is infeasible (its fallback powers are used and every "
                "output is still written), as `isci evaluate`.")
    # issue 11: several occupants (isci.reporting.occupants)
    p.add_argument("--occupants", type=int_arg("--occupants", 1), default=None, metavar="N",
                   help="also run N walkers ([occupants]) under every multi-occupant controller")
    p.set_defaults(handler=run)


def render(report: dict) -> str:
    from ..reporting.report import render_table
    from .evaluate import render as render_evaluate

    t = report["trajectory"]
    lines = [
        render_evaluate(report),  # regions of the baseline and the three modes
        "",
        "paper vs isci",
        render_table(report["paper_comparison"]),
        "",
        render_trajectory(t),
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
    from ..reporting.reproduce import reproduce

    js = check_output_path(args.json) if args.json else None
    out = check_output_dir(args.out, "--out")
    check_output_path(out / "report.json", "--out")
    sc = scenario_from_args(args)
    if args.occupants is not None and args.occupants > 16:
        from ..errors import InputError

        raise InputError("--occupants", args.occupants, "must be an integer in [1, 16]")
    report = reproduce(sc, out_dir=out, figures=not args.no_figures)
    if args.occupants is not None:
        from ..reporting.occupants import occupants_report, render_occupants
        from ..system import System

        report["occupants"] = occupants_report(System(sc), args.occupants, out_dir=out,
                                               figures=not args.no_figures)
        report["figures"] = list(report.get("figures", [])) + report["occupants"]["figures"]
        write_json(out / "report.json", report)
    print(render(report))
    if args.occupants is not None:
        print(render_occupants(report["occupants"]))
    print(f"wrote {out / 'report.json'}")
    if js is not None:
        write_json(js, report)
    # like `isci evaluate`: an infeasible mode is exit status 3, after every output is written
    bad = [(name, m) for name, m in report.get("modes", {}).items() if m.get("status") not in (None, "optimal")]
    for name, m in bad:
        diag = m.get("diagnosis") or {}
        fam = ", ".join(diag.get("failing_families") or []) or "unknown"
        why = " ".join(str(diag.get("message") or m["status"]).split())
        print(f"isci: infeasible: mode {name} {m['status']} [{fam}]: {why}"
              f"{'; its fallback powers were used' if m.get('fallback') else ''} (outputs written to {out})",
              file=sys.stderr)
    return 3 if bad else 0
