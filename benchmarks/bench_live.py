"""Live-controller benchmark (issue 14, must-hold 3): ``isci serve`` over a loopback broker.

For each broker available (mosquitto, amqtt; :class:`isci.live.broker.LocalBroker` on
127.0.0.1) an ``isci serve`` core (:class:`isci.live.serve.Server`, the paper room) runs in
this process and two phases are timed:

* ``paced``: 6,000 readings published at 600 per second (above the 500/s target) by
  one client; a second client receives the decisions.
* ``flood``: 5,000 readings published as fast as the client can.

Reported per phase: ``serve_p50_ms`` / ``serve_p99_ms`` / ``serve_max_ms`` -- per-sample
processing time inside serve (validation, controller step, command mapping and queuing the
publishes; :meth:`isci.live.engine.LiveEngine.latency_summary`); ``processed`` of ``sent``;
``rate_per_s`` -- readings processed per second between the first and the last;
``lag_p50_ms`` / ``lag_p99_ms`` / ``lag_max_ms`` -- end to end, from publishing a reading to
receiving its decision (both clients in this process, ``time.time``). Falling behind would
show as a lag that grows with time: ``lag_last_tenth_p50_ms`` is the median lag of the last
10 % of the readings. Targets: p50 <= 1 ms, p99 <= 5 ms, >= 500 readings/s sustained.

The readings are the paper trajectory's measurements (:class:`isci.live.room.VirtualRoom`
under the no-user powers), cycled with increasing sequence numbers.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np


def _phase(kind, sc, built, readings, n, rate_hz):
    import paho.mqtt.client as mqtt

    from isci.live.broker import LocalBroker
    from isci.live.messages import reading_payload
    from isci.live.mqtt import broker_spec
    from isci.live.serve import Server

    lag = np.full(n, np.nan)
    sent_at = np.zeros(n)
    with LocalBroker(kind) as b:
        srv = Server(sc, broker_spec(b.url), "bench", built=built, log=lambda line: None, status_every_s=3600)
        stop = threading.Event()
        srv.start()
        th = threading.Thread(target=srv.run, args=(stop,), daemon=True)
        th.start()
        done = threading.Event()
        got = [0]

        def on_msg(c, u, msg):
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
        sub.subscribe("isci/bench/decision")
        sub.loop_start()
        pub = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="bench-pub")
        pub.max_queued_messages_set(0)
        pub.connect("127.0.0.1", b.port)
        pub.loop_start()
        time.sleep(0.5)
        payloads = [None] * n
        t0 = time.time()
        try:
            for k in range(n):
                if rate_hz:
                    delay = t0 + k / rate_hz - time.time()
                    if delay > 0:
                        time.sleep(delay)
                sent_at[k] = time.time()
                payloads[k] = reading_payload("bench", k, sent_at[k], readings[k % len(readings)])
                pub.publish("isci/bench/readings", payloads[k])
            t_sent = time.time()
            done.wait(timeout=60)
        finally:
            pub.loop_stop()
            pub.disconnect()
            sub.loop_stop()
            sub.disconnect()
            stop.set()
            th.join(timeout=20)
        eng = srv.engine
        lat = eng.latency_summary()
    ok = np.isfinite(lag)
    first = sent_at[0]
    last_done = np.nanmax(sent_at + lag) if ok.any() else float("nan")
    tail = lag[int(0.9 * n):]
    return {
        "sent": n, "processed": int(eng.counters["processed"]), "decisions_received": int(ok.sum()),
        "publish_rate_per_s": n / (t_sent - t0), "rate_per_s": float(ok.sum() / (last_done - first)),
        "serve_p50_ms": lat["p50_ms"], "serve_p99_ms": lat["p99_ms"], "serve_max_ms": lat["max_ms"],
        "lag_p50_ms": float(np.nanpercentile(lag, 50) * 1e3), "lag_p99_ms": float(np.nanpercentile(lag, 99) * 1e3),
        "lag_max_ms": float(np.nanmax(lag) * 1e3),
        "lag_last_tenth_p50_ms": float(np.nanpercentile(tail, 50) * 1e3) if np.isfinite(tail).any() else None,
    }


def run() -> dict:
    from isci.control.trajectory import generate_trajectory
    from isci.live.broker import available_brokers
    from isci.live.room import VirtualRoom
    from isci.live.serve import build_room
    from isci.scenario import default_scenario

    sc = default_scenario()
    built = build_room(sc)
    system, sensing, modes = built
    traj = generate_trajectory(system)
    room = VirtualRoom(system, traj, sensing, modes, sc.rng("noise"))
    readings = [room.measure(k, room.initial_powers_w) for k in range(len(traj))]
    res: dict = {"target_serve_p50_ms": 1.0, "target_serve_p99_ms": 5.0, "target_rate_per_s": 500,
                 "brokers": available_brokers(), "note": "measured on a shared 2-core machine under load"}
    for kind in available_brokers():
        res[kind] = {"paced_600_per_s": _phase(kind, sc, built, readings, 6000, 600.0),
                     "flood": _phase(kind, sc, built, readings, 5000, None)}
    return res


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
