"""``isci replay [SCENARIO] --broker URL [--room NAME] [--json FILE]``: a virtual room over MQTT;
prints the same trajectory summary as ``isci reproduce``."""

from __future__ import annotations

from ._common import add_scenario_argument, check_output_path, render_trajectory, scenario_from_args, write_json
from ._live import add_broker_arguments, positive, spec_from_args


def register(sub) -> None:
    p = sub.add_parser("replay", help="simulate the room's sensing PDs against isci serve over MQTT")
    add_scenario_argument(p)
    add_broker_arguments(p)
    p.add_argument("--json", metavar="FILE", help='write {"trajectory": {...}} (the fields of isci reproduce)')
    p.add_argument("--realtime", action="store_true", help="pace the readings at the trajectory's time step")
    p.add_argument("--step-timeout-s", type=float, default=0.5, metavar="S",
                   help="resend a reading not answered within S seconds (default 0.5)")
    p.add_argument("--max-wait-s", type=float, default=30.0, metavar="S",
                   help="give up (exit 5) when a reading is not answered within S seconds (default 30)")
    p.add_argument("--wait-serve-s", type=float, default=10.0, metavar="S",
                   help="wait up to S seconds for isci serve to announce the room (default 10)")
    p.add_argument("--policy", choices=("paper", "safeguarded"), default=None,
                   help="the policy isci serve must run (default: the one it announces); a mismatch is "
                   "refused (exit 2). The readings follow it: raw PD powers for 'safeguarded', measured "
                   "changes for 'paper'")
    p.set_defaults(handler=run)


def run(args) -> int:
    from ..live.replay import run_replay

    spec = spec_from_args(args)
    for name in ("step_timeout_s", "max_wait_s", "wait_serve_s"):
        positive("--" + name.replace("_", "-"), getattr(args, name))
    js = check_output_path(args.json) if args.json else None
    sc = scenario_from_args(args)
    res, stats = run_replay(sc, spec, args.room, prefix=args.prefix, step_timeout_s=args.step_timeout_s,
                            max_wait_s=args.max_wait_s, wait_serve_s=args.wait_serve_s,
                            connect_timeout_s=args.connect_timeout_s, realtime=args.realtime,
                            policy=args.policy)
    print(render_trajectory(res.summary))
    gaps = stats.get("broker_gaps") or []
    print(f"replay: policy {stats['policy']}, {res.summary['steps']} readings, {stats['resent']} resent, broker gaps {len(gaps)}"
          + (" (" + ", ".join("%.2f s" % g["duration_s"] for g in gaps) + ")" if gaps else ""))
    if js is not None:
        write_json(js, {"trajectory": res.summary})
    return 0
