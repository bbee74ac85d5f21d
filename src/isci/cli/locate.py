"""``isci locate [SCENARIO] [--positions N] [--seed S] [--only-receiving] [--json FILE]``.

Draws N random true positions (in the room, or only in the receiving plane I), simulates
the sensing measurement of a person standing at each under the baseline powers (every LED at
``leds.p_fixed_w``; paper Eq. 8 with receiver noise), locates them (Eqs. 9-10) and prints the
error statistics and the powers measured under (JSON: ``localization.measured_under``).
"""

from __future__ import annotations

from ..system import System
from ._common import add_scenario_argument, check_output_path, fmt, int_arg, scenario_from_args, table, write_json


def register(sub) -> None:
    p = sub.add_parser("locate", help="device-free localisation error at random positions")
    add_scenario_argument(p)
    p.add_argument("--positions", type=int_arg("--positions", 1), default=1000, metavar="N",
                   help="number of random true positions (default 1000)")
    p.add_argument("--seed", type=int_arg("--seed", 0), default=None, metavar="S",
                   help="seed of positions and noise (default: the scenario's 'locate' stream)")
    p.add_argument("--only-receiving", action="store_true",
                   help="draw positions only inside the receiving plane I (MEC n room)")
    p.add_argument("--json", metavar="FILE", help="write {'scenario', 'localization'} as JSON")
    # issue 11: several occupants (isci.sensing.multi)
    p.add_argument("--occupants", type=int_arg("--occupants", 1), default=None, metavar="N",
                   help="place N standing people per placement and count/locate them (1..sensing.max_occupants)")
    p.add_argument("--min-separation-m", type=float, default=1.0, metavar="D",
                   help="with --occupants: least distance between two people, m (default 1.0)")
    p.set_defaults(handler=run)


def render(loc: dict, sc) -> str:
    s = sc.sensing
    e = loc["error_m"]
    head = (f"localisation: {loc['positions']} positions, {loc['candidates']} candidates "
            f"({loc['floor_element_m']:.3f} m elements), occlusion '{s.occlusion}', features '{s.features}', "
            f"refine '{s.refine}'")
    rows = [["error [m]", fmt(e["mean"], 4), fmt(e["median"], 4), fmt(e["p95"], 4), fmt(e["max"], 4),
             fmt(loc["detected_pct"], 2)]]
    return head + "\n" + table(rows, ["", "mean", "median", "p95", "max", "detected [%]"])


def run(args) -> int:
    from ..sensing import localization_study

    out = check_output_path(args.json) if args.json else None
    sc = scenario_from_args(args)
    system = System(sc)
    p = system.baseline_powers()
    if args.occupants is not None:
        from ..sensing.multi import multi_localization_study, render_multi

        loc = multi_localization_study(system, args.occupants, positions=args.positions, seed=args.seed,
                                       min_separation_m=args.min_separation_m, gospa_c_m=sc.occupants.gospa_c_m,
                                       gospa_p=sc.occupants.gospa_p, powers_w=p)
        print(render(loc, sc))
        print(render_multi(loc))
    else:
        loc = localization_study(system, positions=args.positions, seed=args.seed, only_receiving=args.only_receiving,
                                 powers_w=p)
        print(render(loc, sc))
    loc["measured_under"] = {"powers": "baseline", "rule": "every LED at leds.p_fixed_w",
                             "powers_w": [float(x) for x in p], "total_power_w": float(p.sum())}
    print(f"measured under the baseline powers: every LED at leds.p_fixed_w = {sc.leds.p_fixed_w:g} W "
          f"(total {float(p.sum()):.2f} W)")
    if out is not None:
        write_json(out, {"scenario": system.resolved_scenario(), "localization": loc})
    return 0
