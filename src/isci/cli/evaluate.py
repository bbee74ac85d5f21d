"""``isci evaluate [SCENARIO] [--json FILE]``: regions and lighting modes of one scenario."""

from __future__ import annotations

import sys

from ..system import System
from ._common import add_scenario_argument, check_output_path, fmt, scenario_from_args, table, write_json

REGIONS = ("reference", "receiving", "activity")


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="region statistics of the baseline and the lighting modes")
    add_scenario_argument(p)
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.set_defaults(handler=run)


def evaluate(system: System) -> tuple[dict, list[str]]:
    """The ``isci evaluate`` report of a system and the one-line messages of infeasible modes."""
    from ..optimize import infeasibility_line
    from ..reporting.report import evaluate_report

    report, results = evaluate_report(system)
    return report, [infeasibility_line(r) for r in results.values() if r.status != "optimal"]


def region_table(regions: dict) -> str:
    rows = []
    spec = [
        ("points", lambda r: fmt(r["points"])),
        ("SNR min [dB]", lambda r: fmt(r["snr_db"]["min"])),
        ("SNR mean [dB]", lambda r: fmt(r["snr_db"]["mean"])),
        ("SNR max [dB]", lambda r: fmt(r["snr_db"]["max"])),
        ("SNR variance [dB^2]", lambda r: fmt(r["snr_db"]["var_db2"])),
        ("Lambda_avg [dB] (of reference)", lambda r: fmt(r.get("snr_avg_threshold_db"))),
        ("Lambda_dev [dB] (of reference)", lambda r: fmt(r.get("snr_dev_threshold_db"))),
        ("SNR > Lambda_avg [%]", lambda r: fmt(r["snr_above_avg_pct"])),
        ("SNR < Lambda_dev [%]", lambda r: fmt(r["snr_below_dev_pct"])),
        ("E min [lx]", lambda r: fmt(r["illuminance_lx"]["min"])),
        ("E mean [lx]", lambda r: fmt(r["illuminance_lx"]["mean"])),
        ("E max [lx]", lambda r: fmt(r["illuminance_lx"]["max"])),
        ("E_avg [lx] (of reference)", lambda r: fmt(r.get("illum_avg_threshold_lx"))),
        ("E_dev [lx] (of reference)", lambda r: fmt(r.get("illum_dev_threshold_lx"))),
        ("E > E_avg [%]", lambda r: fmt(r["illum_above_avg_pct"])),
        ("E < E_dev [%]", lambda r: fmt(r["illum_below_dev_pct"])),
        ("U0 = E_min/E_mean", lambda r: fmt(r["u0"], 3)),
    ]
    for name, f in spec:
        rows.append([name] + [f(regions[k]) for k in REGIONS])
    return table(rows, ["", "reference", "receiving (I)", "activity (W)"])


def render(report: dict) -> str:
    g = report["geometry"]
    sc = report["scenario"]
    out = [f"scenario: {sc['name']}  ({len(sc['leds']['positions_m'])} LEDs, grid "
           f"{sc['derived']['grid_nx']} x {sc['derived']['grid_ny']}, noise model {sc['noise']['model']})",
           f"MEC: centre ({g['mec']['center'][0]:.3f}, {g['mec']['center'][1]:.3f}) m, r = {g['mec']['radius_m']:.3f} m;"
           f"  MIC: centre ({g['mic']['center'][0]:.3f}, {g['mic']['center'][1]:.3f}) m, r = {g['mic']['radius_m']:.3f} m",
           f"areas: reference {g['area_m2']['reference']:.2f} m^2, receiving {g['area_m2']['receiving']:.2f} m^2, "
           f"activity {g['area_m2']['activity']:.2f} m^2",
           "",
           f"baseline (every LED at {report['baseline']['powers_w'][0]:.2f} W, total {report['baseline']['total_power_w']:.2f} W)",
           region_table(report["baseline"]["regions"])]
    modes = report.get("modes")
    if modes:
        out.append("")
        rows = []
        for name, m in modes.items():
            reg = m["regions"]
            rows.append([name, m["status"] + (" (fallback)" if m.get("fallback") else ""), fmt(m["total_power_w"]),
                         fmt(reg["receiving"]["snr_db"]["var_db2"]),
                         fmt(reg["receiving"]["illuminance_lx"]["min"]), fmt(reg["receiving"]["illuminance_lx"]["max"]),
                         fmt(reg["activity"]["illuminance_lx"]["min"]), fmt(reg["activity"]["illuminance_lx"]["max"]),
                         f"{m['max_violation']:.1e}" if m.get("max_violation") is not None else "-"])
        out.append(table(rows, ["mode", "status", "P total [W]", "SNR var I [dB^2]", "E min I [lx]", "E max I [lx]",
                                "E min W [lx]", "E max W [lx]", "max viol."]))
        ui = report.get("uniformity_improvement_pct", {})
        if ui:
            out.append(f"uniformity improvement: {fmt(ui.get('snr_db_var'))} % (SNR in dB), "
                       f"{fmt(ui.get('snr_linear_var'))} % (linear SNR); enhanced power saving: "
                       f"{fmt(report.get('enhanced_power_saving_pct'))} %; uniformity objective: "
                       f"{report.get('uniformity_objective', 'linear_snr_variance')}")
    return "\n".join(out)


def run(args) -> int:
    out = check_output_path(args.json) if args.json else None
    sc = scenario_from_args(args)
    system = System(sc)
    report, problems = evaluate(system)
    print(render(report))
    if out is not None:
        write_json(out, report)
    for line in problems:
        print(f"isci: infeasible: {line}", file=sys.stderr)
    return 3 if problems else 0
