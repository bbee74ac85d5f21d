"""``isci day [SCENARIO] [--json FILE] [--figure PNG] [--strategies ...]``: the working-day comparison.

Runs the four lighting strategies of issue 13 over one seeded working day of an open-plan floor
(docs/building.md) with oracle occupancy, prints the comparison table and writes the JSON
document ``{"day": {"occupants", "duration_s", "strategies": {name: {"energy_kwh", "saving_pct",
"compliance_pct", "switching_events_per_occupant_hour", ...}}, ...}}`` and the figure (energy
per hour and cumulative). Default SCENARIO: the embedded copy of ``examples/office.toml``
(``isci/data/office.toml``, identical by test), so the command works from an installed package.
"""

from __future__ import annotations

import tomllib
from importlib import resources

from ..scenario import load_scenario, scenario_from_dict
from ._common import check_output_path, fmt, table, write_json

STRATEGY_NAMES = ("fixed", "zone_occupancy", "paper_rule", "personal_zones")


def register(sub) -> None:
    p = sub.add_parser("day", help="working-day energy of four lighting strategies on an office floor")
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario TOML with an [office] section (default: the embedded examples/office.toml)")
    p.add_argument("--json", metavar="FILE", help="write the {'day': ...} document as JSON")
    p.add_argument("--figure", metavar="PNG", help="write the energy figure (per hour and cumulative)")
    p.set_defaults(handler=run)


def default_office():
    text = resources.files("isci").joinpath("data", "office.toml").read_text()
    return scenario_from_dict(tomllib.loads(text))


def render(day: dict) -> str:
    rows = []
    for name, r in day["strategies"].items():
        rows.append([name, fmt(r["energy_kwh"], 2), fmt(r["saving_pct"], 1), fmt(r["compliance_pct"], 1),
                     fmt(r["switching_events_per_occupant_hour"], 2)])
    head = (f"working day: {day['occupants']} occupants, {day['desks']} desks, {day['luminaires']} luminaires, "
            f"{day['duration_s'] / 3600:g} h at {day['step_s']:g} s, {day['person_hours']:.1f} person-hours; "
            f"occupancy input: {day['occupancy_input']}")
    return head + "\n" + table(rows, ["strategy", "energy [kWh]", "saving [%]", "desk compliance [%]",
                                      "visible switches / occupant-h"])


def run(args) -> int:
    from ..building import run_day

    out = check_output_path(args.json) if args.json else None
    fig = check_output_path(args.figure, "--figure") if args.figure else None
    sc = load_scenario(args.scenario) if args.scenario else default_office()
    doc = run_day(sc)
    print(render(doc["day"]))
    if fig is not None:
        from ..building.figure import day_figure

        day_figure(doc["day"], fig)
    if out is not None:
        write_json(out, doc)
    return 0
