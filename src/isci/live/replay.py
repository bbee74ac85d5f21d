"""``isci replay``: a virtual room that talks to ``isci serve`` through an MQTT broker.

Per step ``k`` of the scenario's trajectory the replay measures the sensing PDs under the
powers of the last decision received (:class:`isci.live.room.VirtualRoom`, the
simulation's noise streams and order: raw PD powers ``received_w`` for the safeguarded
policy, measured changes ``delta_p_w`` for the paper one, as the served room's ``info``
announces), publishes the reading ``seq = k`` and waits for the decision answering it. A reading that is not answered within ``step_timeout_s`` is sent
again (the controller answers a duplicate with its last decision, so the loop never steps
twice); after ``max_wait_s`` without an answer the replay gives up
(:class:`isci.live.mqtt.BrokerUnreachable`, exit 5). At the end the decisions are summarised
by the simulation's own accounting (:class:`isci.live.record.DecisionLog`), with the LEDs'
actual outputs (LED faults) and the fault flags the decisions carry.

Before the first step the replay waits for the room's retained ``info`` from a running
``isci serve`` and checks that both sides have the same room shape (LEDs, PDs, features).
"""

from __future__ import annotations

import json
import queue
import sys
import time

import numpy as np

from ..errors import InputError
from .engine import Topics
from .messages import INFO_SCHEMA, reading_payload
from .mqtt import BrokerUnreachable, Link
from .record import DecisionLog
from .room import VirtualRoom
from .serve import build_room, scenario_digest

__all__ = ["run_replay"]


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run_replay(scenario, spec, room: str = "room", *, prefix: str = "isci", trajectory=None,
               step_timeout_s: float = 0.5, max_wait_s: float = 30.0, wait_serve_s: float = 10.0,
               connect_timeout_s: float = 10.0, realtime: bool = False, log=_stderr, built=None,
               on_step=None, policy: str | None = None):
    """Run the virtual room to the end of the trajectory; return ``(SimulationResult, stats)``.

    Parameters
    ----------
    scenario : isci.scenario.Scenario
    spec : isci.live.mqtt.BrokerSpec
    trajectory : TrajectoryData, optional
        Default: the scenario's trajectory (as ``simulate``).
    on_step : callable(k), optional
        Called after step ``k`` is answered (tests inject faults here).
    policy : {"paper", "safeguarded"}, optional
        The policy expected of ``isci serve`` (it decides the readings produced: raw PD
        powers or measured changes). Default: the one serve announces in the room's
        ``info``; a different one is refused (:class:`isci.errors.InputError`).
    """
    from ..control.trajectory import generate_trajectory

    system, sensing, modes = built if built is not None else build_room(scenario)
    traj = generate_trajectory(system) if trajectory is None else trajectory
    topics = Topics(room, prefix)
    decisions: queue.Queue = queue.Queue()
    info: queue.Queue = queue.Queue()
    avail = {"state": None}

    def on_message(topic, payload):
        if topic == topics.decision:
            decisions.put(payload)
        elif topic == topics.info:
            info.put(payload)
        elif topic == topics.availability:
            avail["state"] = payload.decode(errors="replace")

    link = Link(spec, f"isci-replay-{room}", [topics.decision, topics.info, topics.availability],
                on_message, log=log)
    link.start(connect_timeout_s)
    stats = {"resent": 0, "stale_decisions": 0, "max_step_wait_s": 0.0}
    try:
        served = _check_info(info, avail, topics, system, sensing, scenario, wait_serve_s, policy)
        vroom = VirtualRoom(system, traj, sensing, modes, scenario.rng("noise"), policy=served)
        T, M = len(traj), system.n_leds
        dlog = DecisionLog(T, M, sensing.N)
        powers = vroom.initial_powers_w
        t_start = time.monotonic()
        for k in range(T):
            if realtime:
                delay = t_start + (traj.t_s[k] - traj.t_s[0]) - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            payload = reading_payload(room, k, traj.t_s[k], vroom.measure(k, powers), field=vroom.field)
            t0 = time.monotonic()
            deadline = t0 + max_wait_s
            link.publish(topics.readings, payload)
            dec = None
            while dec is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise BrokerUnreachable(f"no decision for reading {k} of room {room!r} within "
                                            f"{max_wait_s:g} s (is isci serve running on {spec.where}?)")
                try:
                    raw = decisions.get(timeout=min(step_timeout_s, left))
                except queue.Empty:
                    if link.connected.is_set():
                        link.publish(topics.readings, payload)
                    stats["resent"] += 1
                    continue
                try:
                    d = json.loads(raw)
                except ValueError:
                    d = None
                if isinstance(d, dict) and d.get("seq") == k and isinstance(d.get("powers_w"), list):
                    dec = d
                else:
                    stats["stale_decisions"] += 1
            stats["max_step_wait_s"] = max(stats["max_step_wait_s"], time.monotonic() - t0)
            p_dec = np.asarray(dec["powers_w"], dtype=float)
            powers = dlog.record(k, dec, vroom.output(k, p_dec))
            if on_step is not None:
                on_step(k)
        stats["fresh_draws"] = vroom.fresh_draws
        stats["broker_gaps"] = list(link.gaps)
        stats["policy"] = served
        return dlog.result(system, traj, fault_set=vroom.fault_set, policy=served), stats
    finally:
        link.stop()


def _check_info(info, avail, topics, system, sensing, scenario, wait_s, policy=None) -> str:
    """Check the served room against this one; return the policy served."""
    deadline = time.monotonic() + wait_s
    got = None
    while time.monotonic() < deadline:
        try:
            got = json.loads(info.get(timeout=0.1))
        except queue.Empty:
            continue
        except ValueError:
            continue
        if isinstance(got, dict) and got.get("schema") == INFO_SCHEMA:
            break
        got = None
    if got is None:
        raise InputError("--room", topics.room, f"no isci serve publishes this room on the broker (no retained "
                         f"{topics.info} within {wait_s:g} s)")
    mine = {"n_leds": int(system.n_leds), "n_pds": int(len(scenario.pd_xy())), "n_features": int(sensing.n_features)}
    theirs = {k: got.get(k) for k in mine}
    if mine != theirs:
        raise InputError("scenario", mine, f"does not match the room served as {topics.room!r}: isci serve has "
                         f"{theirs}; run serve and replay on the same scenario")
    served = got.get("policy", "paper")
    if served not in ("paper", "safeguarded"):
        raise InputError("--room", topics.room, f"isci serve for this room runs an unknown policy {served!r}")
    if policy is not None and policy != served:
        raise InputError("--policy", policy, f"isci serve runs the {served!r} policy for room {topics.room!r}; "
                         f"replay with --policy {served} (or restart serve with --policy {policy})")
    want_field = "received_w" if served == "safeguarded" else "delta_p_w"
    if got.get("input_field", "delta_p_w") != want_field:
        raise InputError("--room", topics.room, f"isci serve for this room consumes {got.get('input_field')!r} "
                         f"readings; the {served!r} policy takes {want_field!r}")
    if got.get("scenario_digest") != scenario_digest(scenario):
        print(f"isci replay: warning: the served scenario differs from this one (digest "
              f"{got.get('scenario_digest')} != {scenario_digest(scenario)}); the loop runs but need not "
              "match the in-process simulation", file=sys.stderr)
    while avail["state"] != "online" and time.monotonic() < deadline:
        time.sleep(0.05)
    if avail["state"] != "online":
        raise InputError("--room", topics.room, f"isci serve for this room is {avail['state'] or 'not online'}")
    return served
