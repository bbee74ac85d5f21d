"""``isci serve [SCENARIO] --broker URL [--room NAME] [--state FILE] [--view :PORT] ...``:
the live controller of one room over MQTT (see docs/live.md)."""

from __future__ import annotations

import signal
import threading

from ..errors import InputError
from ._common import add_scenario_argument, scenario_from_args
from ._live import add_broker_arguments, check_topic_segment, spec_from_args


def register(sub) -> None:
    p = sub.add_parser("serve", help="run the controller of one room over MQTT (Home Assistant, DALI gateways)")
    add_scenario_argument(p)
    add_broker_arguments(p)
    p.add_argument("--discovery-prefix", default="homeassistant", help="HA discovery prefix (default: homeassistant)")
    p.add_argument("--state", metavar="FILE", help="state file: restored at start, written atomically while running "
                   "and on exit")
    p.add_argument("--view", metavar="[HOST]:PORT", help="serve the live view at http://HOST:PORT/ (HOST default "
                   "127.0.0.1)")
    p.add_argument("--transition-s", type=float, default=0.0, metavar="S",
                   help="transition (fade) time sent with every command, s (default 0: no fade)")
    p.set_defaults(handler=run)


def parse_view(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep:
        raise InputError("--view", text, "must be [HOST]:PORT")
    try:
        n = int(port)
    except ValueError:
        raise InputError("--view", text, "port must be an integer in 0..65535") from None
    if not 0 <= n <= 65535:
        raise InputError("--view", text, "port must be an integer in 0..65535")
    return host or "127.0.0.1", n


def run(args) -> int:
    from ..live.serve import Server

    spec = spec_from_args(args)
    check_topic_segment("--discovery-prefix", args.discovery_prefix)
    if not (args.transition_s == args.transition_s and 0 <= args.transition_s <= 90.5):
        raise InputError("--transition-s", args.transition_s, "must be in [0, 90.5] (the DALI fade-time range)")
    view = parse_view(args.view) if args.view else None
    sc = scenario_from_args(args)
    stop = threading.Event()
    server = Server(sc, spec, args.room, state_path=args.state, prefix=args.prefix,
                    discovery_prefix=args.discovery_prefix, transition_s=args.transition_s,
                    connect_timeout_s=args.connect_timeout_s)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if view is not None:
        from ..live.view import LiveView

        server.view = LiveView(server, *view)
        server.log(f"isci serve: live view at {server.view.url}")
    server.start()
    return server.run(stop)
