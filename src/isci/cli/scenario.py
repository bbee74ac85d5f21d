"""``isci scenario show|validate``: print the embedded scenario, check a scenario file."""

from __future__ import annotations

from ..scenario import default_scenario_text
from ..system import System
from ._common import add_set_option, overrides_from_args, scenario_from_args


def register(sub) -> None:
    p = sub.add_parser("scenario", help="show the embedded scenario or validate a scenario file")
    s = p.add_subparsers(dest="scenario_command", required=True, metavar="{show,validate}")
    show = s.add_parser("show", help="print a scenario (default: the embedded paper scenario) as TOML")
    show.add_argument("file", nargs="?", default=None, help="scenario TOML file (default: the embedded paper scenario)")
    show.add_argument("--resolved", action="store_true", help="print the validated values, defaults filled in")
    add_set_option(show)
    show.set_defaults(handler=_show)
    val = s.add_parser("validate", help="validate a scenario file (fields, layout and regions)")
    val.add_argument("file", help="scenario TOML file")
    add_set_option(val)
    val.set_defaults(handler=_validate)


def _show(args) -> int:
    if args.file is None and not args.resolved and not args.set:
        print(default_scenario_text(), end="")
    else:
        print(scenario_from_args(args, "file").to_toml(), end="")
    return 0


def _validate(args) -> int:
    sc = scenario_from_args(args, "file")
    system = System(sc)  # builds the geometry: degenerate layouts fail here
    system.check_resources()  # the table and trajectory this scenario implies fit in memory
    g = system.regions
    print(f"{args.file}: ok ({system.n_leds} LEDs, {len(system.pd_xyz)} sensing PDs, {system.n_points} grid points; "
          f"MEC r = {g.mec.radius:.3f} m, MIC r = {g.mic.radius:.3f} m)")
    return 0
