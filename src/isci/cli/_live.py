"""Options shared by ``isci serve`` and ``isci replay`` (broker, credentials, room)."""

from __future__ import annotations

import re

from ..errors import InputError

_ROOM = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def add_broker_arguments(p) -> None:
    p.add_argument("--broker", metavar="URL", required=True, help="mqtt://HOST:PORT or mqtts://HOST:PORT")
    p.add_argument("--room", default="room", help="room name, the topic segment isci/<room>/... (default: room)")
    p.add_argument("--prefix", default="isci", help="topic prefix (default: isci)")
    p.add_argument("--username", help="MQTT user name (or ISCI_MQTT_USERNAME)")
    p.add_argument("--password-file", metavar="FILE",
                   help="file holding the MQTT password (or ISCI_MQTT_PASSWORD); never on the command line")
    p.add_argument("--tls", action="store_true", help="connect with TLS (implied by mqtts://)")
    p.add_argument("--ca-file", metavar="FILE", help="CA certificates for --tls (default: the system's)")
    p.add_argument("--connect-timeout-s", type=float, default=10.0, metavar="S",
                   help="give up (exit 5) when the broker cannot be reached within S seconds (default 10)")


def check_topic_segment(field: str, value: str) -> str:
    if not _ROOM.match(value or ""):
        raise InputError(field, value, "must be 1-64 characters of A-Z a-z 0-9 _ -")
    return value


def positive(field: str, value: float, upper: float = 3600.0) -> float:
    if not (value == value and 0 < value <= upper):
        raise InputError(field, value, f"must be in (0, {upper:g}]")
    return value


def spec_from_args(args):
    from ..live.mqtt import broker_spec

    check_topic_segment("--room", args.room)
    check_topic_segment("--prefix", args.prefix)
    positive("--connect-timeout-s", args.connect_timeout_s)
    return broker_spec(args.broker, args.username, args.password_file, args.tls, args.ca_file)
