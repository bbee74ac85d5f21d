"""Live-controller benchmark (issue 14, must-hold 3): ``isci serve`` over a loopback broker.

For each broker available (mosquitto, amqtt; :class:`isci.live.broker.LocalBroker` on
127.0.0.1), each policy (``safeguarded``, serve's default, and ``paper``) and each phase,
``isci serve --policy P`` (the paper room) runs as its own process and this process publishes
the readings and receives the decisions:

* ``paced``: 6,000 readings published at 600 per second (above the 500/s target) by
  one client; a second client receives the decisions.
* ``flood``: 5,000 readings published as fast as the client can.

Reported per phase: ``serve_p50_ms`` / ``serve_p99_ms`` / ``serve_max_ms`` -- per-sample
processing time inside serve, from the arrival of a reading in its MQTT callback to the
decision and commands handed to the client (validation, controller step, command mapping,
publish calls), as serve reports it in its last ``status`` message; ``processed`` of ``sent``;
``rate_per_s`` -- readings processed per second between the first and the last;
``lag_p50_ms`` / ``lag_p99_ms`` / ``lag_max_ms`` -- end to end, from publishing a reading to
receiving its decision (both clients in this process, ``time.time``). Falling behind would
show as a lag that grows with time: ``lag_last_tenth_p50_ms`` is the median lag of the last
10 % of the readings. Targets: p50 <= 1 ms, p99 <= 5 ms, >= 500 readings/s sustained.

The readings are those of the closed loop on the paper trajectory for that policy
(:class:`isci.live.room.VirtualRoom` under the powers each decision applied, in process:
raw PD powers ``received_w`` for the safeguarded policy, measured changes ``delta_p_w`` for
the paper one), cycled with increasing sequence numbers and times (``t_s`` of the trajectory
plus the trajectory's duration per cycle), so serve does the work of a real run: presence,
localisation, tracking, health tests, mode changes and fades.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np


def _phase(kind, readings, n, rate_hz, policy="safeguarded", field="received_w", times=None, period_s=0.0):
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    import paho.mqtt.client as mqtt

    from isci.live.broker import LocalBroker
    from isci.live.messages import reading_payload

    lag = np.full(n, np.nan)
    sent_at = np.zeros(n)
    status = {}
    with LocalBroker(kind) as b:
        done, online = threading.Event(), threading.Event()
        got = [0]

        def on_msg(c, u, msg):
            if msg.topic.endswith("/status"):
                status.update(json.loads(msg.payload))
                return
            if msg.topic.endswith("/availability"):
                if msg.payload == b"online":
                    online.set()
                return
            d = json.loads(msg.payload)
            k = d["seq"]
            if 0 <= k < n and np.isnan(lag[k]):
                lag[k] = time.time() - sent_at[k]
                got[0] += 1
                if got[0] == n:
                    done.set()

        sub = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="bench-sub")
        sub.on_message = on_msg
        sub.connect("127.0.0.1", b.port)
        for t in ("isci/bench/decision", "isci/bench/status", "isci/bench/availability"):
            sub.subscribe(t)
        sub.loop_start()
        env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
        serve = subprocess.Popen([sys.executable, "-m", "isci", "serve", "--broker", b.url, "--room", "bench",
                                  "--policy", policy],
                                 env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        pub = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="bench-pub")
        pub.max_queued_messages_set(0)
        pub.connect("127.0.0.1", b.port)
        pub.loop_start()
        try:
            if not online.wait(timeout=120):
                raise RuntimeError("isci serve did not come online within 120 s")
            time.sleep(0.5)
            t0 = time.time()
            for k in range(n):
                if rate_hz:
                    delay = t0 + k / rate_hz - time.time()
                    if delay > 0:
                        time.sleep(delay)
                sent_at[k] = time.time()
                T = len(readings)
                t_s = sent_at[k] if times is None else float(times[k % T] + (k // T) * period_s)
                pub.publish("isci/bench/readings", reading_payload("bench", k, t_s, readings[k % T], field=field))
            t_sent = time.time()
            done.wait(timeout=120)
            status.clear()
            serve.send_signal(signal.SIGTERM)  # its last status carries the latency of all samples
            serve.wait(timeout=60)
            deadline = time.time() + 10
            while not status and time.time() < deadline:
                time.sleep(0.05)
        finally:
            if serve.poll() is None:
                serve.kill()
                serve.wait()
            pub.loop_stop()
            pub.disconnect()
            sub.loop_stop()
            sub.disconnect()
    lat = status.get("latency", {})
    ok = np.isfinite(lag)
    last_done = np.nanmax(sent_at + lag) if ok.any() else float("nan")
    tail = lag[int(0.9 * n):]
    return {
        "sent": n, "processed": status.get("counters", {}).get("processed"), "decisions_received": int(ok.sum()),
        "publish_rate_per_s": n / (t_sent - t0), "rate_per_s": float(ok.sum() / (last_done - sent_at[0])),
        "serve_p50_ms": lat.get("p50_ms"), "serve_p99_ms": lat.get("p99_ms"), "serve_max_ms": lat.get("max_ms"),
        "serve_cpu_p50_ms": lat.get("cpu_p50_ms"), "serve_cpu_p99_ms": lat.get("cpu_p99_ms"),
        "lag_p50_ms": float(np.nanpercentile(lag, 50) * 1e3), "lag_p99_ms": float(np.nanpercentile(lag, 99) * 1e3),
        "lag_max_ms": float(np.nanmax(lag) * 1e3),
        "lag_last_tenth_p50_ms": float(np.nanpercentile(tail, 50) * 1e3) if np.isfinite(tail).any() else None,
    }


def run() -> dict:
    from isci.control.trajectory import generate_trajectory
    from isci.live.broker import available_brokers
    from isci.live.serve import build_room
    from isci.scenario import default_scenario

    sc = default_scenario()
    system, sensing, modes = build_room(sc)
    traj = generate_trajectory(system)
    period_s = float(traj.durations_s.sum())
    res: dict = {"target_serve_p50_ms": 1.0, "target_serve_p99_ms": 5.0, "target_rate_per_s": 500,
                 "brokers": available_brokers(), "note": "measured on a shared 2-core machine under load"}
    for policy in ("safeguarded", "paper"):
        readings = _closed_loop_readings(system, sensing, modes, sc, traj, policy)
        field = "received_w" if policy == "safeguarded" else "delta_p_w"
        for kind in available_brokers():
            kw = dict(policy=policy, field=field, times=traj.t_s, period_s=period_s)
            res.setdefault(policy, {})[kind] = {"paced_600_per_s": _phase(kind, readings, 6000, 600.0, **kw),
                                                "flood": _phase(kind, readings, 5000, None, **kw)}
    return res


def _closed_loop_readings(system, sensing, modes, sc, traj, policy):
    """The readings (T, F) W of the in-process closed loop (VirtualRoom + the serve core)."""
    from isci.live.adapter import LiveController
    from isci.live.engine import LiveEngine, Topics
    from isci.live.room import VirtualRoom
    from isci.live.messages import reading_payload

    room = VirtualRoom(system, traj, sensing, modes, sc.rng("noise"), policy=policy)
    eng = LiveEngine(LiveController(system, sensing, modes, policy), Topics("bench"), sc.leds.p_max_w)
    p = room.initial_powers_w
    out = []
    for k in range(len(traj)):
        r = room.measure(k, p)
        out.append(r)
        dec = json.loads(eng.handle(reading_payload("bench", k, traj.t_s[k], r, field=room.field))[0][1])
        p = dec["powers_w"]
        room.output(k, p)
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
