"""``isci scenario show|validate``: print the embedded scenario, check a scenario file."""

from __future__ import annotations

from ..scenario import default_scenario_text, load_scenario
from ..system import System


def register(sub) -> None:
    p = sub.add_parser("scenario", help="show the embedded scenario or validate a scenario file")
    s = p.add_subparsers(dest="scenario_command", required=True)
    show = s.add_parser("show", help="print a scenario (default: the embedded paper scenario) as TOML")
    show.add_argument("file", nargs="?", default=None)
    show.add_argument("--resolved", action="store_true", help="print the validated values, defaults filled in")
    show.set_defaults(handler=_show)
    val = s.add_parser("validate", help="validate a scenario file (fields, layout and regions)")
    val.add_argument("file")
    val.set_defaults(handler=_validate)


def _show(args) -> int:
    if args.file is None and not args.resolved:
        print(default_scenario_text(), end="")
    else:
        print(load_scenario(args.file).to_toml(), end="")
    return 0


def _validate(args) -> int:
    sc = load_scenario(args.file)
    system = System(sc)  # builds the geometry: degenerate layouts fail here
    system.check_resources()  # the table and trajectory this scenario implies fit in memory
    g = system.regions
    print(f"{args.file}: ok ({system.n_leds} LEDs, {len(system.pd_xyz)} sensing PDs, {system.n_points} grid points; "
          f"MEC r = {g.mec.radius:.3f} m, MIC r = {g.mic.radius:.3f} m)")
    return 0
