"""``isci serve [SCENARIO] --broker URL [--room NAME] [--state FILE] [--view :PORT] ...``:
the live controller of one room over MQTT (see docs/live.md)."""

from __future__ import annotations

import signal
import threading

from ..errors import InputError
from ._common import add_scenario_argument, check_output_path, scenario_from_args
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
    p.add_argument("--policy", choices=("paper", "safeguarded"), default="safeguarded",
                   help="controller: 'safeguarded' (default: a real room needs the safeguards of "
                   "docs/robustness.md -- its own empty-room reference, PD/LED health, tracker, vacancy hold, "
                   "hysteresis, fades; readings are raw PD powers received_w) or 'paper' (the paper's "
                   "instantaneous controller on measured changes delta_p_w). The scenario's [control] policy "
                   "is not used here, its safeguard settings are")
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
    if args.state:
        check_output_path(args.state, "--state")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):  # from here on a signal stops cleanly (exit 0)
        signal.signal(sig, lambda *_: stop.set())
    sc = scenario_from_args(args)
    server = Server(sc, spec, args.room, state_path=args.state, prefix=args.prefix,
                    discovery_prefix=args.discovery_prefix, transition_s=args.transition_s,
                    connect_timeout_s=args.connect_timeout_s, policy=args.policy)
    if view is not None:
        from ..live.view import LiveView

        try:
            server.view = LiveView(server, *view)
        except OSError as err:
            raise InputError("--view", args.view, f"cannot listen there ({err.strerror or err})") from None
        server.log(f"isci serve: live view at {server.view.url}")
    if stop.is_set():
        server.shutdown()
        return 0
    server.start()
    return server.run(stop)
