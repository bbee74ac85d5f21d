"""``isci faults [SCENARIO] [--fault KIND[:PARAMS]]... [--json FILE]``: the fault matrix (issue 10)."""

from __future__ import annotations

from ._common import add_scenario_argument, check_output_path, fmt, scenario_from_args, table, write_json


def register(sub) -> None:
    p = sub.add_parser("faults", help="fault matrix: every fault on every PD / LED, before and after the safeguards")
    add_scenario_argument(p)
    p.add_argument("--fault", action="append", default=[], metavar="KIND[:PARAMS]",
                   help="run only these faults, e.g. pd_gain:3,gain_pct=-20 or led_dead:target=1 "
                        "(default: the standard matrix)")
    p.add_argument("--pds", default=None, help="standard matrix on these PDs only, e.g. 0,3 (default all)")
    p.add_argument("--leds", default=None, help="standard matrix on these LEDs only (default all)")
    p.add_argument("--empty-s", type=float, default=30.0, help="length of the empty-room run, s (default 30)")
    p.add_argument("--still", type=int, default=4, help="standing-still positions (default 4, half in W)")
    p.add_argument("--still-s", type=float, default=20.0, help="seconds per standing-still position (default 20)")
    p.add_argument("--json", metavar="FILE", help="write the JSON (docs/robustness.md) to FILE")
    p.set_defaults(handler=run)


def _idx(text, field, n):
    from ..errors import InputError

    if text is None:
        return None
    try:
        out = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(field, text, "must be comma-separated integers") from None
    for v in out:
        if not 0 <= v < n:
            raise InputError(field, v, f"no index {v} (0..{n - 1})")
    return out


def render(res: dict) -> str:
    rows = []
    for name in ("before", "after"):
        if name not in res:
            continue
        for c in [res[name]["healthy"]] + res[name]["cases"]:
            rows.append([f"{c['fault']} {c['target']}", name, fmt(c["false_vacancy_pct"]), fmt(c["false_alarm_pct"]),
                         fmt(c["detection_delay_s"], 1), (c.get("flag_class") or "-") if c["flagged"] else "no",
                         fmt(c["error_m"]["mean"], 3), fmt(c["error_m"]["max"], 2), fmt(c["compliance_pct"], 1),
                         fmt(c["energy_j"], 0)])
    return table(rows, ["fault", "ctl", "false vacancy %", "false alarm %", "delay s", "flagged", "err mean m",
                        "err max m", "compliance %", "energy J"])


def render_costs(c: dict) -> str:
    rows = [["paper controller", fmt(c["paper"]["energy_j"], 0), fmt(c["paper"]["energy_all_j"], 0)],
            ["safeguarded (all on)", fmt(c["safeguarded"]["energy_j"], 0), fmt(c["safeguarded"]["energy_all_j"], 0)]]
    rows += [[f"  cost of {k}", fmt(v["energy_j"], 0), fmt(v["energy_all_j"], 0)] for k, v in c["cost_j"].items()]
    return ("energy of the healthy walk + 60 s empty room [J]\n"
            + table(rows, ["controller", "entry to exit", "all steps"]))


def run(args) -> int:
    from ..control.robustness import fault_study, safeguard_costs, standard_faults
    from ..optimize import solve_modes
    from ..sensing import SensingModel
    from ..errors import InputError
    from ..faults import parse_fault_arg
    from ..scenario import PD_FAULT_KINDS
    from ..system import System

    js = check_output_path(args.json) if args.json else None
    if not args.empty_s > 0:
        raise InputError("--empty-s", args.empty_s, "must be > 0")
    if args.still < 0:
        raise InputError("--still", args.still, "must be >= 0")
    if not args.still_s > 0:
        raise InputError("--still-s", args.still_s, "must be > 0")
    sc = scenario_from_args(args)
    M, N = len(sc.led_xy()), len(sc.pd_xy())
    faults = [parse_fault_arg(t, k) for k, t in enumerate(args.fault)]
    for k, f in enumerate(faults):
        is_pd = f.kind in PD_FAULT_KINDS
        n = N if is_pd else M
        if f.target is not None and f.target >= n:
            raise InputError(f"--fault[{k}].target", f.target, f"no {'sensing PD' if is_pd else 'LED'} with this "
                             f"index (0..{n - 1})")
        if f.target is None and f.kind in PD_FAULT_KINDS + ("led_dead", "led_stuck"):
            raise InputError(f"--fault[{k}].target", None, f"kind {f.kind!r} needs a target index")
    if not faults:
        faults = standard_faults(N, M, pds=_idx(args.pds, "--pds", N), leds=_idx(args.leds, "--leds", M))
    system = System(sc)
    sensing, modes = SensingModel(system), solve_modes(system)
    res = fault_study(system, faults, sensing=sensing, modes=modes, empty_s=args.empty_s, still=args.still,
                      still_s=args.still_s)
    costs = safeguard_costs(system, sensing=sensing, modes=modes)
    print(render(res))
    print()
    print(render_costs(costs))
    if js is not None:
        after = res["after"]
        write_json(js, {"scenario": system.resolved_scenario() if hasattr(system, "resolved_scenario") else sc.to_dict(),
                        "faults": {"healthy": after["healthy"], "cases": after["cases"], "before": res["before"],
                                   "safeguard_energy": costs}})
    return 0
