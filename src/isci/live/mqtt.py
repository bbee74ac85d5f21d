"""MQTT transport of the live commands (paho-mqtt >= 2, callback API version 2).

- :func:`parse_broker` reads ``mqtt://HOST:PORT`` / ``mqtts://HOST:PORT``;
- :func:`credentials` takes the user name from ``--username`` or ``ISCI_MQTT_USERNAME`` and
  the password **only** from ``--password-file`` or ``ISCI_MQTT_PASSWORD`` (never from the
  command line, never logged; errors name the user, not the password);
- :class:`Link` connects within a bounded time (:class:`BrokerUnreachable`, exit 5, when
  the broker cannot be reached; :class:`isci.errors.InputError`, exit 2, when it refuses
  the credentials), subscribes again on every (re)connection, reconnects with exponential
  backoff (``reconnect_delay_set``) and records the connection gaps.
"""

from __future__ import annotations

import os
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from ..errors import InputError, IsciError

__all__ = ["BrokerUnreachable", "BrokerSpec", "parse_broker", "credentials", "Link"]


class BrokerUnreachable(IsciError):
    """The MQTT broker could not be reached within the bounded wait (I/O failure, exit 5).

    Defined here until the package has a general I/O error class with exit status 5.
    """

    exit_code = 5


@dataclass(frozen=True)
class BrokerSpec:
    host: str
    port: int
    tls: bool
    username: str | None = None
    password: str | None = None
    ca_file: str | None = None

    def __repr__(self) -> str:  # never show the password
        return f"BrokerSpec({self.host}:{self.port}, tls={self.tls}, user={self.username!r})"

    @property
    def where(self) -> str:
        return f"{'mqtts' if self.tls else 'mqtt'}://{self.host}:{self.port}"


def parse_broker(url: str) -> tuple[str, int, bool]:
    """``mqtt://HOST[:PORT]`` (1883) or ``mqtts://HOST[:PORT]`` (8883) -> (host, port, tls)."""
    u = urlsplit(url if "://" in url else f"mqtt://{url}")
    if u.scheme not in ("mqtt", "mqtts", "tcp", "ssl"):
        raise InputError("--broker", url, "must be mqtt://HOST:PORT or mqtts://HOST:PORT")
    if u.username or u.password:
        raise InputError("--broker", f"{u.scheme}://…@{u.hostname}", "must not carry credentials "
                         "(use --username and --password-file or ISCI_MQTT_PASSWORD)")
    try:
        port = u.port
    except ValueError:
        raise InputError("--broker", url, "port must be an integer in 1..65535") from None
    if not u.hostname:
        raise InputError("--broker", url, "must name a host")
    tls = u.scheme in ("mqtts", "ssl")
    return u.hostname, port or (8883 if tls else 1883), tls


def credentials(username: str | None, password_file: str | None) -> tuple[str | None, str | None]:
    """(user, password) from the options or the environment; see module docstring."""
    user = username or os.environ.get("ISCI_MQTT_USERNAME") or None
    pw = None
    if password_file:
        p = Path(password_file)
        try:
            pw = p.read_text().rstrip("\r\n")
        except OSError as err:
            raise InputError("--password-file", str(p), f"cannot be read ({err.strerror})") from None
    elif os.environ.get("ISCI_MQTT_PASSWORD"):
        pw = os.environ["ISCI_MQTT_PASSWORD"]
    if pw is not None and user is None:
        raise InputError("--username", None, "is required with a password")
    return user, pw


def broker_spec(url: str, username=None, password_file=None, tls=False, ca_file=None) -> BrokerSpec:
    host, port, url_tls = parse_broker(url)
    user, pw = credentials(username, password_file)
    return BrokerSpec(host, port, bool(tls or url_tls), user, pw, ca_file)


_AUTH_CODES = {4, 5, 134, 135}  # MQTT 3.1.1 CONNACK 4/5 and their MQTT 5 reason codes


class Link:
    """One MQTT connection with resubscription, backoff and gap accounting.

    Parameters
    ----------
    spec : BrokerSpec
    client_id : str
        Prefix of the MQTT client id (a random suffix keeps two instances apart).
    subscriptions : list of str
        Topics subscribed on every (re)connection.
    on_message : callable(topic, payload bytes)
        Called from the network thread.
    will : (topic, payload) or None
        Last will, retained, QoS 1 (``availability`` -> ``offline``).
    on_connect : callable(), optional
        Called (network thread) after every (re)connection, after subscribing.
    log : callable(line)
    """

    def __init__(self, spec: BrokerSpec, client_id: str, subscriptions, on_message, will=None,
                 on_connect=None, log=None, min_backoff_s: float = 0.25, max_backoff_s: float = 4.0):
        import paho.mqtt.client as mqtt

        self.spec = spec
        self.subscriptions = list(subscriptions)
        self._on_message_cb = on_message
        self._on_connect_cb = on_connect
        self.log = log or (lambda line: None)
        self.connected = threading.Event()
        #: every subscription of the current connection acknowledged by the broker (SUBACK):
        #: before that, readings published by others may be dropped by the broker
        self.subscribed = threading.Event()
        self._pending_subs: set[int] = set()
        self._sub_refused = None
        self._first = threading.Event()
        self._auth_failed = None
        self.gaps: list[dict] = []
        self.reconnects = 0
        self._lost_at = None
        self._closing = False
        self._ever = False
        c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"{client_id}-{uuid.uuid4().hex[:8]}",
                        protocol=mqtt.MQTTv311, clean_session=True)
        if spec.username is not None:
            c.username_pw_set(spec.username, spec.password)
        if spec.tls:
            try:
                c.tls_set(ca_certs=spec.ca_file)
            except (OSError, ValueError) as err:  # ssl.SSLError is an OSError
                raise InputError("--ca-file", spec.ca_file, f"cannot be used for TLS ({err})") from None
        if will is not None:
            c.will_set(will[0], will[1], qos=1, retain=True)
        c.reconnect_delay_set(min_backoff_s, max_backoff_s)
        c.on_connect = self._on_connect
        c.on_disconnect = self._on_disconnect
        c.on_message = self._on_message
        c.on_subscribe = self._on_subscribe
        self.client = c

    # ------------------------------------------------------------------ callbacks (network thread)
    def _on_connect(self, client, userdata, flags, reason_code, properties):
        rc = getattr(reason_code, "value", reason_code)
        if getattr(reason_code, "is_failure", rc != 0):
            if rc in _AUTH_CODES:
                self._auth_failed = str(reason_code)
            self._first.set()
            return
        # the SUBACKs are handled on this (network) thread after this callback returns
        self.subscribed.clear()
        self._pending_subs = set()
        for t in self.subscriptions:
            _, mid = client.subscribe(t, qos=0)
            self._pending_subs.add(mid)
        if not self._pending_subs:
            self.subscribed.set()
        now = time.monotonic()
        if self._lost_at is not None:
            gap = {"lost_at_unix_s": time.time() - (now - self._lost_at), "duration_s": now - self._lost_at}
            self.gaps.append(gap)
            self.reconnects += 1
            self.log(f"isci: reconnected to {self.spec.where} after a gap of {gap['duration_s']:.2f} s; "
                     "subscriptions renewed")
            self._lost_at = None
        self._ever = True
        self.connected.set()
        self._first.set()
        if self._on_connect_cb is not None:
            self._on_connect_cb()

    def _on_subscribe(self, client, userdata, mid, reason_code_list, properties):
        for rc in reason_code_list:
            if getattr(rc, "is_failure", False):
                self._sub_refused = str(rc)
                self.log(f"isci: broker {self.spec.where} refused a subscription ({rc})")
        self._pending_subs.discard(mid)
        if not self._pending_subs:
            self.subscribed.set()
            self._first.set()

    def _on_disconnect(self, client, userdata, flags, reason_code, properties):
        self.connected.clear()
        self.subscribed.clear()
        if self._closing or not self._ever:  # before the first connection start() reports
            return
        if self._lost_at is None:
            self._lost_at = time.monotonic()
            self.log(f"isci: connection to {self.spec.where} lost ({reason_code}); reconnecting with backoff")

    def _on_message(self, client, userdata, msg):
        self._on_message_cb(msg.topic, msg.payload)

    # ------------------------------------------------------------------ API
    def start(self, timeout_s: float) -> None:
        """Connect and have every subscription acknowledged within ``timeout_s`` seconds, or
        raise (see class docstring): when this returns, readings published from now on reach
        this client."""
        try:
            self.client.connect_async(self.spec.host, self.spec.port, keepalive=10)
        except (OSError, ValueError) as err:
            raise BrokerUnreachable(f"broker {self.spec.where} unreachable: {err}") from None
        self.client.loop_start()
        deadline = time.monotonic() + timeout_s
        while not (self.connected.is_set() and self.subscribed.is_set()):
            left = deadline - time.monotonic()
            if self._sub_refused is not None:
                self.stop()
                raise BrokerUnreachable(f"broker {self.spec.where} refused the subscription to "
                                        f"{', '.join(self.subscriptions)} ({self._sub_refused})")
            if self._auth_failed is not None:
                self.stop()
                raise InputError("--username", self.spec.username,
                                 f"broker {self.spec.where} refused the credentials ({self._auth_failed})")
            if left <= 0:
                self.stop()
                what = ("no acknowledgement of the subscriptions" if self.connected.is_set()
                        else "no connection")
                raise BrokerUnreachable(f"broker {self.spec.where} unreachable: {what} within {timeout_s:g} s")
            self._first.wait(min(left, 0.1))
            self._first.clear()

    def publish(self, topic: str, payload, retain: bool = False, qos: int = 0):
        return self.client.publish(topic, payload, qos=qos, retain=retain)

    def stop(self, final: tuple | None = None) -> None:
        """Publish ``final`` (topic, payload) retained if connected, disconnect, stop the thread."""
        self._closing = True
        if final is not None and self.connected.is_set():
            info = self.client.publish(final[0], final[1], qos=1, retain=True)
            try:
                info.wait_for_publish(timeout=2.0)
            except (RuntimeError, ValueError):
                pass
        try:
            self.client.disconnect()
        finally:
            self.client.loop_stop()
