"""``isci channel [SCENARIO] [--json FILE] [--figure PNG] [--bounces K] [--map-spacing M]``.

The optical channel with room reflections (docs/reflections.md): per-bounce DC gains over the
receiving-plane grid, RMS delay spread, mean excess delay and 3-dB bandwidth over a map of the
room, and an example impulse response. Works whatever ``reflections.model`` says (the
channel is always computed with the surfaces of ``[surfaces]``).
"""

from __future__ import annotations

from ..errors import InputError
from ..system import System
from ._common import add_scenario_argument, check_output_path, int_arg, scenario_from_args, write_json


def _spacing(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputError("--map-spacing", text, "must be a number of metres") from None
    if not v > 0 or v != v or v == float("inf"):
        raise InputError("--map-spacing", text, "must be a finite number > 0")
    return v


def register(sub) -> None:
    p = sub.add_parser("channel", help="multi-bounce channel: DC gain per bounce, delay spread, bandwidth")
    add_scenario_argument(p)
    p.add_argument("--json", metavar="FILE", help="write {'scenario', 'channel'} as JSON")
    p.add_argument("--figure", metavar="PNG", help="write the delay-spread map and an example h(t)")
    p.add_argument("--bounces", type=int_arg("--bounces", 1), default=None, metavar="K",
                   help="bounces of the impulse response (default reflections.channel_bounces)")
    p.add_argument("--map-spacing", type=_spacing, default=None, metavar="M",
                   help="spacing of the delay-spread map, m (default reflections.map_spacing_m)")
    p.set_defaults(handler=run)


def run(args) -> int:
    from ..reporting.channel import channel_figure, channel_section, render_channel

    out = check_output_path(args.json) if args.json else None
    fig = check_output_path(args.figure, "--figure") if args.figure else None
    sc = scenario_from_args(args)
    if args.bounces is not None and args.bounces > 10:
        raise InputError("--bounces", args.bounces, "must be <= 10")
    if args.map_spacing is not None:
        short = min(sc.room.length_m, sc.room.width_m)
        if args.map_spacing > short:
            raise InputError("--map-spacing", args.map_spacing, f"must not exceed the shorter room side ({short} m)")
    system = System(sc)
    ch = channel_section(system, bounces=args.bounces, map_spacing_m=args.map_spacing)
    print(render_channel(ch))
    if fig is not None:
        channel_figure(ch, fig)
    if out is not None:
        write_json(out, {"scenario": system.resolved_scenario(), "channel": ch})
    return 0
