"""``isci fit-layout [SCENARIO] [--count N] [--seed-start S] [--json FILE]``: recover a paper-like LED layout."""

from __future__ import annotations

from .. import progress
from ..errors import InputError
from ._common import (add_scenario_argument, check_output_path, float_arg, fmt, int_arg, scenario_from_args, table,
                      write_json)


def register(sub) -> None:
    p = sub.add_parser("fit-layout", help="search seeded random layouts for the paper's baseline statistics")
    add_scenario_argument(p)
    p.add_argument("--count", type=int_arg("--count", 0), default=500, metavar="N",
                   help="number of seeded layouts to screen; 0 with --calibrate-eta: calibrate the scenario's "
                        "own layout (default 500)")
    p.add_argument("--seed-start", type=int_arg("--seed-start", 0), default=0, metavar="S",
                   help="first layout seed (default 0)")
    p.add_argument("--leds", type=int_arg("--leds", 3), default=None, metavar="M",
                   help="LEDs per layout, >= 3 (default: as in the scenario)")
    p.add_argument("--wall-margin", type=float_arg("--wall-margin", 0.0, strict=False), default=0.25, metavar="M",
                   help="LED distance from the walls, m (default 0.25)")
    p.add_argument("--screen-spacing", type=float_arg("--screen-spacing", 0.0, strict=True), default=0.1,
                   metavar="M", help="screening grid spacing, m (default 0.1)")
    p.add_argument("--top", type=int_arg("--top", 1), default=10, metavar="N",
                   help="best screened layouts confirmed at full resolution")
    p.add_argument("--calibrate-eta", nargs="?", type=float_arg("--calibrate-eta", 0.0, strict=True), const=300.06, default=None, metavar="WATTS",
                   help="also find the luminous efficacy at which the enhanced mode totals WATTS "
                        "(default: the paper's 300.06 W) on the chosen layout; with --count 0, on the "
                        "scenario's own layout")
    p.add_argument("--json", metavar="FILE", help="write the search result as JSON")
    p.set_defaults(handler=run)


def run(args) -> int:
    from ..reporting.fit_layout import PAPER_BASELINE, fit_layout, leds_toml_lines

    out = check_output_path(args.json) if args.json else None
    if args.count == 0 and args.calibrate_eta is None:
        raise InputError("--count", 0, "must be >= 1 (0 only with --calibrate-eta)")
    sc = scenario_from_args(args)
    if args.count == 0 and args.calibrate_eta is not None:
        from ..reporting.fit_layout import calibrate_efficacy

        cal = calibrate_efficacy(sc, args.calibrate_eta)
        print(f"eta = {cal['eta_lm_per_w']:.2f} lm/W gives an enhanced-mode total of "
              f"{cal['enhanced_total_power_w']:.3f} W (target {cal['target_power_w']:.2f} W)")
        if out is not None:
            write_json(out, {"calibration": cal})
        return 0
    res = fit_layout(sc, args.count, args.seed_start, n_leds=args.leds, wall_margin_m=args.wall_margin,
                     screen_spacing_m=args.screen_spacing, top=args.top, progress=progress.enabled())
    rows = [[k, fmt(PAPER_BASELINE[k]), fmt(res.stats[k])] for k in PAPER_BASELINE]
    print(f"screened {res.screened} layouts; best seed {res.seed}, distance D = {res.distance:.3f}")
    print(table(rows, ["baseline statistic", "paper", "best layout"]))
    print()
    print("[leds] lines for the scenario file:")
    print("\n".join(leds_toml_lines(res)))
    result = res.to_dict()
    if args.calibrate_eta is not None:
        from ..reporting.fit_layout import calibrate_efficacy

        best = sc.with_overrides({"leds.layout": "explicit", "leds.positions_m": res.positions_m, "leds.count": None,
                                  "leds.seed": 0, "leds.wall_margin_m": 0.0})
        cal = calibrate_efficacy(best, args.calibrate_eta)
        result["calibration"] = cal
        print(f"eta_lm_per_w = {cal['eta_lm_per_w']:.2f}   # enhanced-mode total {cal['enhanced_total_power_w']:.3f} W")
    if out is not None:
        write_json(out, result)
    return 0
