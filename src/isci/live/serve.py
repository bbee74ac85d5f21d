"""``isci serve``: the long-running controller of one room over MQTT.

:class:`Server` binds a scenario (the room: LEDs, PDs, modes, the sensing model) to a
broker. Per reading it runs :class:`isci.live.engine.LiveEngine` in the network thread
(under a lock) and publishes the decision and the luminaire commands. Around it:

- availability ``online`` (retained) on every connection and ``offline`` as last will and
  on a clean stop; the room's ``info`` (retained) and the HA discovery configs (retained);
- ``status`` every ``status_every_s``: counters, broker connection gaps, latency;
- a state file written atomically (:func:`isci.io.write_json`) every ``state_every_s`` when
  something changed, and on stop; restored at start when it exists and belongs to the same
  room and scenario (its digest), so a restarted controller resumes where it stopped;
- optional live view (:mod:`isci.live.view`).
"""

from __future__ import annotations

import hashlib
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import write_json
from .adapter import LiveController
from .engine import LiveEngine, Topics
from .ha import discovery_messages
from .messages import INFO_SCHEMA, STATUS_SCHEMA
from .mqtt import Link

__all__ = ["Server", "scenario_digest", "build_room", "STATE_SCHEMA"]

STATE_SCHEMA = "isci.state/1"


def scenario_digest(scenario) -> str:
    """Short SHA-256 of the scenario's resolved fields (same scenario -> same digest)."""
    text = json.dumps(scenario.model_dump(mode="json"), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def build_room(scenario):
    """(system, sensing, modes) of a scenario: the expensive, once-per-room part."""
    from ..optimize import solve_modes
    from ..sensing import SensingModel
    from ..system import System

    system = System(scenario)
    sensing = SensingModel(system)
    modes = solve_modes(system)
    return system, sensing, modes


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


class Server:
    """The controller of one room (see module docstring).

    Parameters
    ----------
    scenario : isci.scenario.Scenario
    spec : isci.live.mqtt.BrokerSpec
    room : str
        Topic segment ``[A-Za-z0-9_-]+``.
    state_path : path or None
    transition_s : float
        Fade / transition time sent with the commands, s.
    policy : {"paper", "safeguarded"}, optional
        The controller run (:class:`isci.live.adapter.LiveController`); default the
        scenario's ``[control] policy`` (``isci serve`` defaults to ``"safeguarded"``).
    """

    def __init__(self, scenario, spec, room: str = "room", *, state_path=None, prefix: str = "isci",
                 discovery_prefix: str = "homeassistant", transition_s: float = 0.0,
                 status_every_s: float = 2.0, state_every_s: float = 1.0, connect_timeout_s: float = 10.0,
                 log=_stderr, built=None, policy: str | None = None):
        self.scenario, self.spec, self.room = scenario, spec, room
        self.log = log
        self.topics = Topics(room, prefix, discovery_prefix)
        self.system, self.sensing, self.modes = built if built is not None else build_room(scenario)
        self.digest = scenario_digest(scenario)
        self.engine = LiveEngine(LiveController(self.system, self.sensing, self.modes, policy), self.topics,
                                 scenario.leds.p_max_w, transition_s, log=log)
        self.state_path = Path(state_path) if state_path else None
        self.status_every_s, self.state_every_s = float(status_every_s), float(state_every_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self._lock = threading.Lock()
        self._stopping = False
        self._dirty = False
        self.resumed_from = None
        self.view = None
        self.link: Link | None = None
        if self.state_path is not None and self.state_path.exists():
            self._restore()

    # ------------------------------------------------------------------ state file
    def state_dict(self) -> dict:
        with self._lock:
            eng = self.engine.state_dict()
        return {"schema": STATE_SCHEMA, "room": self.room, "scenario_digest": self.digest,
                "n_features": self.engine.ctl.n_features, "written_at_unix_s": time.time(), "engine": eng}

    def write_state(self) -> None:
        if self.state_path is not None:
            write_json(self.state_path, self.state_dict())
            self._dirty = False

    def _restore(self) -> None:
        p = self.state_path
        try:
            d = json.loads(p.read_text())
        except (OSError, ValueError) as err:
            raise InputError("--state", str(p), f"must be a state file written by isci serve ({err})") from None
        if not isinstance(d, dict) or d.get("schema") != STATE_SCHEMA:
            raise InputError("--state", str(p), f"must be a state file with schema {STATE_SCHEMA}")
        if d.get("room") != self.room:
            raise InputError("--state", str(p), f"belongs to room {d.get('room')!r}, not {self.room!r}")
        if d.get("scenario_digest") != self.digest:
            raise InputError("--state", str(p), "was written for another scenario (digest "
                             f"{d.get('scenario_digest')} != {self.digest}); remove it to start afresh")
        self.engine.load_state_dict(d["engine"])
        self.resumed_from = self.engine.last_seq
        ctl = self.engine.ctl
        extra = ""
        if ctl.policy == "safeguarded":
            c = ctl.controller
            extra = (f", excluded PDs {list(np.flatnonzero(c.health.flagged).tolist())}, flagged LEDs "
                     f"{list(np.flatnonzero(c.led.flagged).tolist())}")
        self.log(f"isci serve: resumed from {p} (last reading seq {self.engine.last_seq}, "
                 f"policy {ctl.policy}, mode {ctl.mode}{extra})")

    # ------------------------------------------------------------------ messages
    def info(self) -> dict:
        sc = self.scenario
        return {"schema": INFO_SCHEMA, "room": self.room, "n_leds": int(self.system.n_leds),
                "n_pds": int(len(sc.pd_xy())), "n_features": int(self.engine.ctl.n_features),
                "features": sc.sensing.features, "input_field": self.engine.ctl.input_field,
                "policy": self.engine.ctl.policy, "scenario_digest": self.digest, "p_max_w": sc.leds.p_max_w}

    def status(self) -> dict:
        with self._lock:
            counters = dict(self.engine.counters)
            last = self.engine.last_seq
            lat = self.engine.latency_summary()
        link = self.link
        return {"schema": STATUS_SCHEMA, "room": self.room, "counters": counters, "last_seq": last,
                "broker_gaps": list(link.gaps) if link else [], "broker_reconnects": link.reconnects if link else 0,
                "latency": lat, "resumed_from_seq": self.resumed_from}

    def _on_message(self, topic: str, payload: bytes) -> None:
        if self._stopping:
            return
        t0, c0 = time.perf_counter(), time.thread_time()
        with self._lock:
            if self._stopping:
                return
            try:
                n_done = self.engine.counters["processed"]
                out = self.engine.handle(payload, record=False)
            except Exception as err:  # a bug must not stop the room: count, log, go on
                self.engine.counters["internal_error"] += 1
                self.engine.log("internal_error", f"isci serve: internal error on a reading "
                                f"({type(err).__name__}: {err}); reading skipped")
                return
            if out:
                self._dirty = True
            for t, p, retain in out:
                self.link.publish(t, p, retain=retain)
            if self.engine.counters["processed"] > n_done:  # validation + step + mapping + publishing
                self.engine.record_latency(time.perf_counter() - t0, time.thread_time() - c0)
        if self.view is not None and out:
            self.view.notify()

    def _on_connect(self) -> None:
        link = self.link
        link.publish(self.topics.availability, b"online", retain=True, qos=1)
        link.publish(self.topics.info, json.dumps(self.info()).encode(), retain=True, qos=1)
        for t, p in discovery_messages(self.topics, self.system.n_leds):
            link.publish(t, p, retain=True, qos=1)

    # ------------------------------------------------------------------ run
    def start(self) -> None:
        self.link = Link(self.spec, f"isci-serve-{self.room}", [self.topics.readings], self._on_message,
                         will=(self.topics.availability, b"offline"), on_connect=self._on_connect, log=self.log)
        self.link.start(self.connect_timeout_s)
        self.log(f"isci serve: room {self.room!r} on {self.spec.where}; policy {self.engine.ctl.policy}; "
                 f"readings ({self.engine.ctl.input_field}) on {self.topics.readings}")

    def run(self, stop: threading.Event) -> int:
        """Serve until ``stop`` is set; then write the state, publish ``offline`` and return 0."""
        if self.link is None:
            self.start()
        next_status = next_state = time.monotonic()
        try:
            while not stop.is_set():
                now = time.monotonic()
                if now >= next_status:
                    if self.link.connected.is_set():
                        self.link.publish(self.topics.status, json.dumps(self.status()).encode())
                    next_status = now + self.status_every_s
                if now >= next_state:
                    if self._dirty:
                        self.write_state()
                    next_state = now + self.state_every_s
                stop.wait(0.05)
        finally:
            self.shutdown()
        return 0

    def shutdown(self) -> None:
        with self._lock:
            self._stopping = True
        self.write_state()
        if self.view is not None:
            self.view.close()
        if self.link is not None:
            try:
                if self.link.connected.is_set():
                    self.link.publish(self.topics.status, json.dumps(self.status()).encode())
            finally:
                self.link.stop(final=(self.topics.availability, b"offline"))
        c = self.engine.counters
        self.log(f"isci serve: stopped; processed {c['processed']}, rejected {c['rejected']}, duplicates "
                 f"{c['duplicate']}, out of order {c['out_of_order']}, missed {c['missed_samples']}, broker gaps "
                 f"{len(self.link.gaps) if self.link else 0}")
