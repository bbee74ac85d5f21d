"""isci.live: DALI mapping, message validation, HA discovery, the per-sample core, and the
serve/replay loop through a real MQTT broker (mosquitto or amqtt on 127.0.0.1)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from isci.control.simulation import simulate
from isci.errors import InputError
from isci.io import to_json_text
from isci.live.adapter import LiveController
from isci.live.broker import LocalBroker, available_brokers, free_port
from isci.live.dali import FADE_TIMES_S, arc_level_of_share, arc_level_percent, fade_code_of_time
from isci.live.engine import LiveEngine, RateLimitedLog, Topics
from isci.live.ha import discovery_messages
from isci.live.messages import REJECT_REASONS, load_schema, parse_reading, reading_payload
from isci.live.mqtt import BrokerUnreachable, Link, broker_spec, parse_broker
from isci.live.record import DecisionLog
from isci.live.replay import run_replay
from isci.live.room import VirtualRoom
from isci.live.serve import Server, build_room
from isci.scenario import Fault, default_scenario

SRC = str(Path(__file__).resolve().parents[1] / "src")
BROKERS = available_brokers()
needs_broker = pytest.mark.skipif(not BROKERS, reason="no MQTT broker: neither mosquitto on PATH nor the "
                                  "amqtt package (pip install -e '.[test]' or apt-get install mosquitto)")
needs_mosquitto = pytest.mark.skipif("mosquitto" not in BROKERS, reason="mosquitto is not installed "
                                     "(apt-get install mosquitto); password files are tested with it only")


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def short():
    """The paper room with a short representative trajectory (about 230 steps)."""
    sc = default_scenario().with_overrides({"trajectory.wander_s": 3.0, "trajectory.dwell_s": 2.0,
                                            "trajectory.wander_back_s": 2.0})
    return sc, build_room(sc)


@pytest.fixture(scope="module")
def reference(short):
    sc, (system, sensing, modes) = short
    return simulate(system, rng=sc.rng("noise"), sensing=sensing, modes=modes)


@pytest.fixture(scope="module")
def paper_room(paper):
    built = build_room(paper)
    system, sensing, modes = built
    return paper, built, simulate(system, rng=paper.rng("noise"), sensing=sensing, modes=modes)


@pytest.fixture(scope="module")
def reference_safe(short):
    sc, (system, sensing, modes) = short
    return simulate(system, rng=sc.rng("noise"), sensing=sensing, modes=modes, policy="safeguarded")


@pytest.fixture(scope="module")
def paper_room_safe(paper_room):
    paper, built, _ = paper_room
    system, sensing, modes = built
    return paper, built, simulate(system, rng=paper.rng("noise"), sensing=sensing, modes=modes,
                                  policy="safeguarded")


@pytest.fixture(params=BROKERS or ["none"])
def broker(request):
    if request.param == "none":
        pytest.skip("no MQTT broker: neither mosquitto on PATH nor the amqtt package")
    b = LocalBroker(request.param).start()
    yield b
    b.close()


class ServerThread:
    def __init__(self, sc, built, url, room="lab", **kw):
        self.server = Server(sc, broker_spec(url), room, built=built, log=lambda line: None, **kw)
        self.stop = threading.Event()
        self.server.start()
        self.thread = threading.Thread(target=self.server.run, args=(self.stop,), daemon=True)
        self.thread.start()

    def close(self):
        self.stop.set()
        self.thread.join(timeout=20)
        assert not self.thread.is_alive()


def _json_equal(a, b):
    return json.loads(to_json_text(a)) == json.loads(to_json_text(b))


# --------------------------------------------------------------------------- DALI (must-hold 5)
def test_dali_curve_end_points_and_midpoints():
    # IEC 62386-102: X(n) = 10^((n-1)/(253/3) - 1) %, written out independently here
    x = lambda n: 10.0 ** ((n - 1) * 3.0 / 253.0 - 1.0)  # noqa: E731
    assert arc_level_percent(1) == pytest.approx(0.1, rel=1e-12)
    assert arc_level_percent(254) == pytest.approx(100.0, rel=1e-12)
    assert arc_level_percent(0) == 0.0
    # n = 85.33 and 169.67 are one and two decades up: 1 % and 10 %
    assert x(1 + 253 / 3) == pytest.approx(1.0) and x(1 + 2 * 253 / 3) == pytest.approx(10.0)
    for n in (1, 2, 127, 128, 170, 228, 253, 254):
        assert arc_level_percent(n) == pytest.approx(x(n), rel=1e-12)
        assert arc_level_of_share(x(n) / 100.0) == n  # a level's own output maps back to it
    # the geometric midpoint between two levels is the rounding boundary (log-nearest)
    for n in (1, 127, 253):
        mid = math.sqrt(x(n) * x(n + 1)) / 100.0
        assert arc_level_of_share(mid * (1 - 1e-9)) == n
        assert arc_level_of_share(mid * (1 + 1e-9)) == n + 1
    assert arc_level_of_share(0.10) == 170  # 10 %: 1 + 2 * 253/3 = 169.67
    assert arc_level_of_share(0.5) == 229  # 1 + (253/3)(log10 50 + 1) = 228.59
    assert arc_level_of_share(0.0) == 0 and arc_level_of_share(1.0) == 254
    assert arc_level_of_share(1e-6) == 1  # below the curve's 0.1 %: its lowest level


def test_dali_fade_codes():
    # IEC 62386-102 fade time T = 0.5 sqrt(2^X) s: 0.7 s ... 90.5 s
    table = [0.707, 1.0, 1.414, 2.0, 2.828, 4.0, 5.657, 8.0, 11.314, 16.0, 22.627, 32.0, 45.255, 64.0, 90.510]
    assert FADE_TIMES_S[1:] == pytest.approx(table, abs=1e-3)
    for code, t in enumerate(table, start=1):
        assert fade_code_of_time(t) == code
    assert fade_code_of_time(0.0) == 0 and fade_code_of_time(0.49) == 0
    assert fade_code_of_time(0.51) == 1 and fade_code_of_time(1000) == 15
    for code in range(1, 15):  # the geometric midpoint between two codes is the boundary
        mid = math.sqrt(table[code - 1] * table[code])
        assert fade_code_of_time(mid * 0.999) == code and fade_code_of_time(mid * 1.001) == code + 1


# --------------------------------------------------------------------------- messages
def _malformed(F):
    """20 kinds of bad readings, each with the reason it must be rejected for."""
    ok = {"schema": "isci.reading/1", "room": "lab", "seq": 5, "t_s": 0.5, "unit": "W", "delta_p_w": [1e-6] * F}
    bad = lambda **kw: json.dumps({**ok, **kw}).encode()  # noqa: E731
    drop = lambda key: json.dumps({k: v for k, v in ok.items() if k != key}).encode()  # noqa: E731
    return [
        (b"x" * 70000, "too_large"), (b"\xff\xfe{", "not_utf8"), (b"{not json", "not_json"),
        (b"[1, 2]", "not_object"), (drop("schema"), "schema_missing"), (bad(schema="isci.reading/9"), "schema_unknown"),
        (bad(room="kitchen"), "room_mismatch"), (drop("seq"), "seq_missing"), (bad(seq="5"), "seq_type"),
        (bad(seq=-1), "seq_range"), (drop("t_s"), "t_missing"), (bad(t_s=True), "t_type"),
        (bad(t_s=-3.0), "t_range"), (drop("delta_p_w"), "values_missing"), (bad(delta_p_w="1,2"), "values_type"),
        (bad(delta_p_w=[0.0] * (F + 1)), "values_length"), (bad(delta_p_w=[None] * F), "value_type"),
        (json.dumps({**ok, "delta_p_w": [10 ** 400] * F}).encode(), "value_nonfinite"),  # > float max
        (bad(delta_p_w=[-1e-6] + [0.0] * (F - 1)), "value_range"), (bad(unit="lx"), "unit_unknown"),
    ]


def test_twenty_kinds_of_malformed_readings_are_rejected_by_kind():
    F = 8
    cases = _malformed(F)
    assert len(cases) == 20
    for payload, reason in cases:
        r, why = parse_reading(payload, F, "lab")
        assert r is None and why == reason, (payload[:60], why, reason)
    assert sorted(r for _, r in cases) == sorted(REJECT_REASONS)  # one kind per reason
    nan = json.dumps({"schema": "isci.reading/1", "seq": 1, "t_s": 0, "delta_p_w": [0.0] * F}).replace("0.0]", "NaN]")
    assert parse_reading(nan.encode(), F, "lab") == (None, "not_json")  # JSON has no NaN token
    raw = reading_payload("lab", 1, 0.1, [1e-6] * F, field="received_w")
    assert parse_reading(raw, F, "lab") == (None, "values_missing")
    assert parse_reading(raw, F, "lab", field="received_w")[0].values_w.tolist() == [1e-6] * F
    dark = reading_payload("lab", 1, 0.1, [-1e-9] * F, field="received_w")  # noise around a dead PD
    assert parse_reading(dark, F, "lab", field="received_w")[1] is None
    assert parse_reading(reading_payload("lab", 1, 0.1, [-1e-9] * F), F, "lab")[1] == "value_range"
    r, why = parse_reading(reading_payload("lab", 3, 0.3, [2e-7] * F), F, "lab")
    assert why is None and r.seq == 3 and r.values_w.tolist() == [2e-7] * F


def test_reading_and_decision_payloads_follow_their_schemas(short):
    jsonschema = pytest.importorskip("jsonschema")
    sc, (system, sensing, modes) = short
    eng = LiveEngine(LiveController(system, sensing, modes), Topics("lab"), sc.leds.p_max_w, transition_s=1.0)
    pl = reading_payload("lab", 0, 0.0, np.full(sensing.n_features, 1e-7))
    jsonschema.validate(json.loads(pl), load_schema("reading"))
    out = eng.handle(pl)
    by_topic = {t: json.loads(p) if p[:1] == b"{" else p for t, p, _ in out}
    jsonschema.validate(by_topic["isci/lab/decision"], load_schema("decision"))
    for i in range(system.n_leds):
        jsonschema.validate(by_topic[f"isci/lab/light/{i}"], load_schema("light_state"))
        jsonschema.validate(by_topic[f"isci/lab/dali/{i}"], load_schema("dali"))
        d = by_topic[f"isci/lab/dali/{i}"]
        assert d["fade_time_code"] == 2 and d["arc_level"] == arc_level_of_share(d["power_w"] / sc.leds.p_max_w)
    for bad in (json.loads(pl) | {"seq": -1}, json.loads(pl) | {"delta_p_w": [-1.0]}):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, load_schema("reading"))


def test_ha_discovery_payloads_validate_against_the_schema():
    jsonschema = pytest.importorskip("jsonschema")
    schema = load_schema("ha_discovery")
    jsonschema.Draft202012Validator.check_schema(schema)
    msgs = discovery_messages(Topics("lab"), 8)
    assert len(msgs) == 8 + 1 + 4
    kinds = {}
    for topic, payload in msgs:
        cfg = json.loads(payload)
        jsonschema.validate(cfg, schema)
        comp = topic.split("/")[1]
        kinds[comp] = kinds.get(comp, 0) + 1
        assert topic.startswith("homeassistant/") and topic.endswith("/config")
        assert cfg["availability_topic"] == "isci/lab/availability"
    assert kinds == {"light": 8, "binary_sensor": 1, "sensor": 4}
    light = json.loads(msgs[0][1])
    for broken in ({**light, "schema": "template"}, {k: v for k, v in light.items() if k != "command_topic"},
                   {**light, "state_topic": "isci/#"}):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(broken, schema)


def test_engine_orders_duplicates_gaps_and_maps_levels(short):
    sc, (system, sensing, modes) = short
    eng = LiveEngine(LiveController(system, sensing, modes), Topics("lab"), sc.leds.p_max_w)
    F = sensing.n_features
    first = eng.handle(reading_payload("lab", 10, 1.0, np.zeros(F)))
    assert first[0][0] == "isci/lab/decision" and eng.counters["processed"] == 1
    dec = json.loads(first[0][1])
    p = np.asarray(dec["powers_w"])
    assert dec["brightness"] == [round(255 * v / sc.leds.p_max_w) for v in p]
    again = eng.handle(reading_payload("lab", 10, 1.0, np.zeros(F)))
    assert again == [first[0]] and eng.counters["duplicate"] == 1  # answered, not stepped twice
    assert eng.handle(reading_payload("lab", 9, 0.9, np.zeros(F))) == [] and eng.counters["out_of_order"] == 1
    assert eng.handle(reading_payload("lab", 11, 0.5, np.zeros(F))) == [] and eng.counters["time_backwards"] == 1
    eng.handle(reading_payload("lab", 14, 1.4, np.zeros(F)))
    assert eng.counters["missed_samples"] == 3 and eng.counters["processed"] == 2
    # unchanged lights are not re-sent (only the decision)
    assert [t for t, _, _ in eng.handle(reading_payload("lab", 15, 1.5, np.zeros(F)))] == ["isci/lab/decision"]
    # seq 0 after a larger one: the sender restarted (a new stream, even with an earlier time)
    assert eng.handle(reading_payload("lab", 0, 0.0, np.zeros(F))) and eng.counters["stream_restarts"] == 1
    assert eng.last_seq == 0 and eng.counters["processed"] == 4


def test_rate_limited_log_counts_suppressed_lines():
    lines, now = [], [0.0]
    log = RateLimitedLog(lines.append, interval_s=10, clock=lambda: now[0])
    for _ in range(5):
        log("a", "bad")
    now[0] = 11.0
    log("a", "bad")
    assert lines == ["bad", "bad (4 similar suppressed)"]


# --------------------------------------------------------------------------- exactness in process
def test_virtual_room_loop_equals_simulate_on_the_paper_trajectory(paper_room):
    """Must-hold 1, in process: VirtualRoom + the serve core (JSON both ways) == simulate()."""
    paper, (system, sensing, modes), ref = paper_room
    traj = ref.trajectory
    room = VirtualRoom(system, traj, sensing, modes, paper.rng("noise"))
    eng = LiveEngine(LiveController(system, sensing, modes), Topics("lab"), paper.leds.p_max_w)
    log = DecisionLog(len(traj), system.n_leds)
    p = room.initial_powers_w
    for k in range(len(traj)):
        out = eng.handle(reading_payload("lab", k, traj.t_s[k], room.measure(k, p)))
        p = log.record(k, json.loads(out[0][1]))
    res = log.result(system, traj)
    assert room.fresh_draws == 0
    assert res.summary == ref.summary
    assert np.array_equal(res.timeline["mode"], ref.timeline["mode"])
    assert np.array_equal(res.timeline["est_xy"], ref.timeline["est_xy"], equal_nan=True)


def test_broker_url_and_credentials(monkeypatch, tmp_path):
    assert parse_broker("mqtt://127.0.0.1:1884") == ("127.0.0.1", 1884, False)
    assert parse_broker("mqtts://h") == ("h", 8883, True)
    for bad in ("http://h:1", "mqtt://u:pw@h:1", "mqtt://h:99999", "mqtt://:5"):
        with pytest.raises(InputError) as e:
            parse_broker(bad)
        assert "pw" not in str(e.value)
    pw = tmp_path / "pw"
    pw.write_text("s3cret\n")
    spec = broker_spec("mqtt://h:1", "alice", str(pw))
    assert spec.password == "s3cret" and "s3cret" not in repr(spec)
    monkeypatch.setenv("ISCI_MQTT_USERNAME", "bob")
    monkeypatch.setenv("ISCI_MQTT_PASSWORD", "envpw")
    assert broker_spec("mqtt://h:1").username == "bob" and broker_spec("mqtt://h:1").password == "envpw"


# --------------------------------------------------------------------------- through a real broker
@needs_broker
def test_round_trip_through_the_broker_equals_simulate(paper_room, broker):
    """Must-hold 1: serve + replay through a real broker == the in-process closed loop, on the
    paper scenario's whole trajectory (801 steps)."""
    sc, built, reference = paper_room
    st = ServerThread(sc, built, broker.url)
    try:
        res, stats = run_replay(sc, broker_spec(broker.url), "lab", built=built, log=lambda line: None)
    finally:
        st.close()
    assert stats["fresh_draws"] == 0
    assert res.summary == reference.summary
    assert st.server.engine.counters["processed"] == reference.summary["steps"]


@needs_broker
def test_broker_killed_and_restarted_mid_run(short, reference, broker):
    """Must-hold 2: the broker dies at step 60 and comes back on the same port 0.5 s later."""
    sc, built = short
    st = ServerThread(sc, built, broker.url)

    def fault(k):
        if k == 60:
            broker.kill()
            time.sleep(0.5)
            broker.start()

    try:
        res, stats = run_replay(sc, broker_spec(broker.url), "lab", built=built, log=lambda line: None,
                                on_step=fault, step_timeout_s=0.3)
        status = st.server.status()
    finally:
        st.close()
    assert res.summary == reference.summary  # continued without a wrong step
    assert status["broker_reconnects"] >= 1 and len(status["broker_gaps"]) >= 1
    assert status["broker_gaps"][0]["duration_s"] > 0.3  # the gap is reported
    # replay saw the gap too; whether it had to resend a reading depends on where in a step the
    # broker died (timing), so the count of resends is not asserted
    assert stats["broker_gaps"]


@needs_broker
def test_link_start_returns_once_its_subscriptions_are_acknowledged(broker):
    """``Link.start`` (and so ``isci serve``'s start) returns only after the broker's SUBACK: a
    reading published from then on by another client is delivered (before, start returned at
    CONNACK and a reading published right away could arrive before the subscription)."""
    import paho.mqtt.client as mqtt

    got = threading.Event()
    link = Link(broker_spec(broker.url), "isci-test-suback", ["isci/suback/#"], lambda t, p: got.set())
    link.start(20.0)
    try:
        assert link.connected.is_set() and link.subscribed.is_set()
        c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="isci-test-suback-pub")
        c.connect("127.0.0.1", broker.port)
        c.loop_start()
        try:
            c.publish("isci/suback/x", b"1", qos=1).wait_for_publish(timeout=20)
            assert got.wait(20)
        finally:
            c.loop_stop()
            c.disconnect()
    finally:
        link.stop()


@needs_broker
def test_thousand_malformed_messages_counted_valid_ones_processed(short, broker):
    """Must-hold 2: 1,000 malformed messages of 20 kinds between 50 valid readings."""
    import paho.mqtt.client as mqtt

    sc, built = short
    system, sensing, modes = built
    F = sensing.n_features
    cases = _malformed(F)
    st = ServerThread(sc, built, broker.url)
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="isci-test-fuzz")
    c.connect("127.0.0.1", broker.port)
    c.loop_start()
    try:
        for i in range(1000):
            c.publish("isci/lab/readings", cases[i % 20][0], qos=1)
            if i % 20 == 19:
                k = i // 20
                c.publish("isci/lab/readings", reading_payload("lab", k, 0.1 * k, np.full(F, 1e-9)), qos=1)
        deadline = time.monotonic() + 120  # a bounded wait for delivery, generous on a loaded machine
        eng = st.server.engine
        while eng.counters["received"] < 1050 and time.monotonic() < deadline:
            time.sleep(0.05)
        counters = dict(eng.counters)
        assert st.thread.is_alive()
    finally:
        c.loop_stop()
        c.disconnect()
        st.close()
    assert counters["received"] == 1050
    assert counters["rejected"] == 1000 and counters["processed"] == 50
    expect = {}
    for _, reason in cases:
        expect[reason] = expect.get(reason, 0) + 50
    for reason, n in expect.items():
        assert counters[f"rejected_{reason}"] == n, reason


@needs_broker
def test_controller_restarted_mid_run_resumes_from_its_state_file(short, reference, broker, tmp_path):
    """Must-hold 2: serve is stopped at step 80 and a new one resumes from the state file."""
    sc, built = short
    state = tmp_path / "state.json"
    holder = {"st": ServerThread(sc, built, broker.url, state_path=state)}

    def restart(k):
        if k == 80:
            holder["st"].close()
            d = json.loads(state.read_text())
            assert d["engine"]["last_seq"] == 80
            holder["st"] = ServerThread(sc, built, broker.url, state_path=state)
            assert holder["st"].server.resumed_from == 80

    try:
        res, _ = run_replay(sc, broker_spec(broker.url), "lab", built=built, log=lambda line: None, on_step=restart)
    finally:
        holder["st"].close()
    assert res.summary == reference.summary


@needs_broker
def test_scenario_mismatch_and_unknown_room_are_clear_errors(short, broker):
    sc, built = short
    st = ServerThread(sc, built, broker.url)
    try:
        seven = sc.with_overrides({"sensing.pd_layout": "explicit",
                                   "sensing.pd_positions_m": [tuple(p) for p in sc.pd_xy()[:7]]})
        with pytest.raises(InputError, match="does not match the room served") as e:
            run_replay(seven, broker_spec(broker.url), "lab", log=lambda line: None)
        assert "'n_pds': 7" in str(e.value) and "'n_pds': 8" in str(e.value)
        with pytest.raises(InputError, match="no isci serve publishes this room"):
            run_replay(sc, broker_spec(broker.url), "kitchen", built=built, wait_serve_s=0.5, log=lambda line: None)
    finally:
        st.close()


def test_unreachable_broker_raises_exit_5_in_bounded_time():
    port = free_port()
    from isci.live.mqtt import Link

    t0 = time.monotonic()
    with pytest.raises(BrokerUnreachable) as e:
        Link(broker_spec(f"mqtt://127.0.0.1:{port}"), "t", [], lambda *a: None).start(timeout_s=0.5)
    assert time.monotonic() - t0 < 10 and e.value.exit_code == 5  # bounded (0.5 s asked)


# --------------------------------------------------------------------------- the CLI end to end
def _cli(*args, **kw):
    env = {**os.environ, "PYTHONPATH": SRC}
    return subprocess.Popen([sys.executable, "-m", "isci", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _readline(f, timeout_s):
    """One line from a pipe, waiting at most ``timeout_s`` seconds ("" when none came)."""
    import select

    ready, _, _ = select.select([f], [], [], timeout_s)
    return f.readline() if ready else ""


def _finish(p, timeout_s=60):
    """communicate() with a bound; the process is killed if it overruns."""
    try:
        return p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        raise


@pytest.fixture(scope="module")
def short_toml(short, tmp_path_factory):
    p = tmp_path_factory.mktemp("live") / "short.toml"
    short[0].to_toml(p)
    return p


@needs_broker
@pytest.mark.parametrize("broker", BROKERS[:1], indirect=True)  # the CLI path once; the loop is tested per broker
def test_cli_serve_replay_json_and_sigterm(short_toml, reference_safe, broker, tmp_path):
    """Must-hold 6: replay --json has reproduce's trajectory fields; serve exits 0 on SIGTERM
    after writing its state. serve runs its default policy, the safeguarded one; replay
    follows it, and refuses another one with one line, exit 2."""
    reference = reference_safe
    state, out = tmp_path / "state.json", tmp_path / "replay.json"
    serve = _cli("serve", str(short_toml), "--broker", broker.url, "--room", "lab", "--state", str(state))
    try:
        bad = _cli("replay", str(short_toml), "--broker", broker.url, "--room", "lab", "--policy", "paper",
                   "--wait-serve-s", "30")
        b_out, b_err = _finish(bad, 120)
        assert bad.returncode == 2, b_err
        assert len(b_err.strip().splitlines()) == 1 and "--policy" in b_err and "safeguarded" in b_err, b_err
        rep = _cli("replay", str(short_toml), "--broker", broker.url, "--room", "lab", "--json", str(out),
                   "--wait-serve-s", "30")
        so, se = _finish(rep, 120)
        assert rep.returncode == 0, se
        assert "trajectory (representative)" in so and "mode accuracy" in so
        serve.send_signal(signal.SIGTERM)
        s_out, s_err = serve.communicate(timeout=30)
    finally:
        if serve.poll() is None:
            serve.kill()
            serve.communicate()
    assert serve.returncode == 0, s_err
    # a second serve resumes from the state file and stops on SIGINT, exit 0 again
    again = _cli("serve", str(short_toml), "--broker", broker.url, "--room", "lab", "--state", str(state))
    try:
        line = _readline(again.stderr, 60)  # "resumed from ..." is its first line
        again.send_signal(signal.SIGINT)
        a_out, a_err = _finish(again, 30)
    finally:
        if again.poll() is None:
            again.kill()
            again.communicate()
    assert again.returncode == 0, a_err
    assert "resumed from" in line and f"seq {reference.summary['steps'] - 1}" in line
    assert "policy safeguarded" in line and "policy safeguarded" in so
    got = json.loads(out.read_text())
    assert set(got) == {"trajectory"} and set(got["trajectory"]) == set(reference.summary)
    assert _json_equal(got["trajectory"], reference.summary)
    st = json.loads(state.read_text())
    assert st["engine"]["last_seq"] == reference.summary["steps"] - 1 and st["room"] == "lab"


def test_cli_unreachable_broker_exit_5_one_line():
    p = _cli("serve", "--broker", f"mqtt://127.0.0.1:{free_port()}", "--connect-timeout-s", "1")
    out, err = _finish(p)
    assert p.returncode == 5
    assert len(err.strip().splitlines()) == 1 and "unreachable" in err and "Traceback" not in err


@needs_mosquitto
def test_cli_bad_credentials_exit_2_one_line_password_never_shown(tmp_path):
    pw = tmp_path / "pw"
    pw.write_text("wrong-s3cret\n")
    with LocalBroker("mosquitto", users={"alice": "right-pw"}) as b:
        p = _cli("serve", "--broker", b.url, "--username", "alice", "--password-file", str(pw),
                 "--connect-timeout-s", "5")
        out, err = _finish(p)
    assert p.returncode == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "refused the credentials" in lines[0] and "alice" in lines[0]
    assert "wrong-s3cret" not in out + err


def test_an_internal_error_on_one_reading_is_counted_not_fatal(short):
    sc, built = short
    lines = []
    srv = Server(sc, broker_spec("mqtt://127.0.0.1:1"), "lab", built=built, log=lines.append)

    def boom(*a):
        raise ValueError("injected")

    srv.engine.ctl.step = boom
    pl = reading_payload("lab", 0, 0.0, np.zeros(built[1].n_features))
    srv._on_message("isci/lab/readings", pl)
    srv._on_message("isci/lab/readings", pl)
    assert srv.engine.counters["internal_error"] == 2
    assert len(lines) == 1 and "injected" in lines[0]  # rate-limited: one line


def test_state_file_of_another_scenario_is_refused(short, tmp_path):
    sc, built = short
    st = tmp_path / "s.json"
    srv = Server(sc, broker_spec("mqtt://127.0.0.1:1"), "lab", built=built, state_path=st, log=lambda line: None)
    srv.write_state()
    d = json.loads(st.read_text())
    assert d["schema"] == "isci.state/1" and d["engine"]["controller"]["mode"] == "no_user"
    with pytest.raises(InputError, match="belongs to room 'lab'"):
        Server(sc, broker_spec("mqtt://127.0.0.1:1"), "kitchen", built=built, state_path=st)
    other = sc.with_overrides({"trajectory.dwell_s": 9.0})
    with pytest.raises(InputError, match="another scenario"):
        Server(other, broker_spec("mqtt://127.0.0.1:1"), "lab", built=built, state_path=st)
    st.write_text("{half")
    with pytest.raises(InputError, match="state file"):
        Server(sc, broker_spec("mqtt://127.0.0.1:1"), "lab", built=built, state_path=st)


@needs_broker
def test_discovery_retained_and_last_will_marks_the_room_offline(short, broker):
    """HA sees the configs (retained) and the room goes unavailable when serve dies uncleanly."""
    import paho.mqtt.client as mqtt

    sc, built = short
    st = ServerThread(sc, built, broker.url)
    seen, lock = {}, threading.Lock()

    def on_msg(c, u, msg):
        with lock:
            seen[msg.topic] = msg.payload

    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="isci-test-ha")
    c.on_message = on_msg
    c.connect("127.0.0.1", broker.port)
    c.subscribe("homeassistant/#")
    c.subscribe("isci/lab/availability")
    c.loop_start()
    try:
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            with lock:
                n = sum(t.startswith("homeassistant/") for t in seen)
                if n == 13 and seen.get("isci/lab/availability") == b"online":
                    break
            time.sleep(0.05)
        assert n == 13 and seen["isci/lab/availability"] == b"online"
        # die without a clean disconnect: stop the network thread, drop the socket
        link = st.server.link
        link._closing = True
        link.client.loop_stop()
        link.client.socket().close()
        deadline = time.monotonic() + 120  # a bounded wait for delivery, generous on a loaded machine
        while time.monotonic() < deadline:
            with lock:
                if seen.get("isci/lab/availability") == b"offline":
                    break
            time.sleep(0.05)
        assert seen["isci/lab/availability"] == b"offline"  # the broker published the last will
    finally:
        c.loop_stop()
        c.disconnect()
        st.stop.set()
        st.thread.join(timeout=20)


def test_virtual_room_loop_equals_simulate_with_per_led_pilot_features(short):
    """The same exactness with M x N per-LED pilot features (F = 64) and relative noise."""
    sc = short[0].with_overrides({"sensing.features": "per-led", "sensing.relative_noise": 0.02})
    system, sensing, modes = build_room(sc)
    assert sensing.n_features == system.n_leds * len(sc.pd_xy())
    ref = simulate(system, rng=sc.rng("noise"), sensing=sensing, modes=modes)
    traj = ref.trajectory
    room = VirtualRoom(system, traj, sensing, modes, sc.rng("noise"))
    eng = LiveEngine(LiveController(system, sensing, modes), Topics("lab"), sc.leds.p_max_w)
    log = DecisionLog(len(traj), system.n_leds)
    p = room.initial_powers_w
    for k in range(len(traj)):
        out = eng.handle(reading_payload("lab", k, traj.t_s[k], room.measure(k, p)))
        p = log.record(k, json.loads(out[0][1]))
    assert room.fresh_draws == 0 and log.result(system, traj).summary == ref.summary


# --------------------------------------------------------------------------- the safeguarded policy
def _inprocess(system, sensing, modes, sc, traj, policy, faults=None):
    """VirtualRoom + the serve core (JSON both ways), as run_replay does, without a broker."""
    room = VirtualRoom(system, traj, sensing, modes, sc.rng("noise"), policy=policy, faults=faults)
    eng = LiveEngine(LiveController(system, sensing, modes, policy), Topics("lab"), sc.leds.p_max_w)
    log = DecisionLog(len(traj), system.n_leds, sensing.N)
    p = room.initial_powers_w
    decs = []
    eng.occupancy_log = []  # (step, "ON" | "OFF") of every occupancy message
    for k in range(len(traj)):
        out = eng.handle(reading_payload("lab", k, traj.t_s[k], room.measure(k, p), field=room.field))
        eng.occupancy_log += [(k, pl.decode()) for t, pl, _ in out if t == eng.topics.occupancy]
        dec = json.loads(out[0][1])
        decs.append(dec)
        p = log.record(k, dec, room.output(k, dec["powers_w"]))
    return log.result(system, traj, fault_set=room.fault_set, policy=policy), room, eng, decs


def test_virtual_room_loop_equals_simulate_safeguarded_on_the_paper_trajectory(paper_room_safe):
    """Must-hold 1 for the safeguarded policy, in process: raw readings under the powers
    actually applied (fades included) == simulate(policy="safeguarded"), field by field."""
    paper, (system, sensing, modes), ref = paper_room_safe
    traj = ref.trajectory
    res, room, eng, decs = _inprocess(system, sensing, modes, paper, traj, "safeguarded")
    assert room.field == "received_w" and eng.ctl.input_field == "received_w"
    assert eng.counters["processed"] == len(traj) and eng.counters["rejected"] == 0
    assert res.summary == ref.summary and res.summary["policy"] == "safeguarded"
    for key in ("mode", "region", "detected", "present"):
        assert np.array_equal(res.timeline[key], ref.timeline[key]), key
    for key in ("est_xy", "fix_xy", "powers_w", "commanded_w"):
        assert np.array_equal(res.timeline[key], ref.timeline[key], equal_nan=True), key
    # occupancy (HA binary sensor) follows presence, the vacancy hold included
    # (published on change: the state after step k is that of the last message up to k)
    occ = dict(eng.occupancy_log)
    assert set(occ.values()) == {"ON", "OFF"}
    state = None
    for k in range(len(traj)):
        state = occ.get(k, state)
        assert state == ("ON" if ref.timeline["present"][k] else "OFF"), k
    # fades: the safeguarded controller ramps, so powers that are none of the three mode
    # vectors are applied (and the room measured under them)
    assert sum(room.mode_of(d["powers_w"]) is None for d in decs) > 0


def test_virtual_room_safeguarded_with_faults_equals_simulate_and_reports_health(short):
    """Faults in the virtual room (a dead PD, a noisy PD drawing from the fault stream, a
    dead LED): the loop still equals simulate, and the decisions name the excluded PD."""
    sc, (system, sensing, modes) = short
    faults = [Fault(kind="pd_dead", target=3, start_s=4.0), Fault(kind="led_dead", target=5, start_s=9.0),
              Fault(kind="pd_noise", target=6, start_s=2.0, noise_factor=3.0, burst_s=0.5, period_s=2.0)]
    ref = simulate(system, rng=sc.rng("noise"), sensing=sensing, modes=modes, policy="safeguarded", faults=faults)
    res, room, eng, decs = _inprocess(system, sensing, modes, sc, ref.trajectory, "safeguarded", faults)
    assert res.summary == ref.summary
    assert np.array_equal(res.timeline["powers_w"], ref.timeline["powers_w"])  # actual outputs (LED dead)
    assert np.array_equal(res.timeline["excluded_pds"], ref.timeline["excluded_pds"])
    assert 3 in decs[-1]["excluded_pds"], decs[-1]["excluded_pds"]
    assert any(ev.get("pd") == 3 for ev in res.summary["events"])
    assert res.timeline["powers_w"][-1][5] == 0.0


def test_paper_policy_with_faults_in_the_virtual_room_equals_simulate(short):
    """The paper controller on raw readings with faults (its fixed references) is also exact."""
    sc, (system, sensing, modes) = short
    faults = [Fault(kind="pd_gain", target=2, start_s=3.0, gain_pct=-30.0)]
    ref = simulate(system, rng=sc.rng("noise"), sensing=sensing, modes=modes, policy="paper", faults=faults)
    res, room, _, _ = _inprocess(system, sensing, modes, sc, ref.trajectory, "paper", faults)
    assert room.fresh_draws == 0 and res.summary == ref.summary


def test_live_controller_state_survives_json_and_refuses_the_other_policy(short):
    sc, (system, sensing, modes) = short
    a = LiveController(system, sensing, modes, "safeguarded")
    s = a.state_dict()
    assert s["policy"] == "safeguarded"
    assert {"reference", "health", "led_monitor", "tracker", "controller"} <= set(s["state"])
    b = LiveController(system, sensing, modes, "safeguarded")
    b.load_state_dict(json.loads(json.dumps(s)))
    assert b.state_dict() == s
    with pytest.raises(InputError) as e:
        LiveController(system, sensing, modes, "paper").load_state_dict(s)
    assert "safeguarded" in str(e.value)
    with pytest.raises(InputError):
        LiveController(system, sensing, modes, "safeguarded").load_state_dict({"kind": "isci.control.Controller",
                                                                              "mode": "no_user"})
    with pytest.raises(InputError):
        LiveController(system, sensing, modes, "nope")
    per_led = short[0].with_overrides({"sensing.features": "per-led"})
    s2, se2, m2 = build_room(per_led)
    with pytest.raises(InputError) as e:
        LiveController(s2, se2, m2, "safeguarded")
    assert "aggregate" in str(e.value)


@needs_broker
def test_round_trip_through_the_broker_equals_simulate_safeguarded(paper_room_safe, broker):
    """Must-hold 1 with the safeguarded policy: serve + replay through a real broker ==
    simulate(policy="safeguarded") on the paper scenario's whole trajectory."""
    sc, built, reference = paper_room_safe
    st = ServerThread(sc, built, broker.url, policy="safeguarded")
    try:
        res, stats = run_replay(sc, broker_spec(broker.url), "lab", built=built, log=lambda line: None)
    finally:
        st.close()
    assert stats["policy"] == "safeguarded"
    assert res.summary == reference.summary
    assert st.server.engine.counters["processed"] == reference.summary["steps"]
    assert st.server.info()["policy"] == "safeguarded" and st.server.info()["input_field"] == "received_w"


@needs_broker
def test_safeguarded_controller_restarted_mid_run_resumes_from_its_state_file(short, reference_safe, broker,
                                                                              tmp_path):
    """Must-hold 2 with the safeguarded policy: serve is stopped twice and a new one resumes
    from the state file each time -- at step 84 in the middle of a fade (the LED test's sums
    running) and at step 145 with a change to a lower mode pending (time hysteresis) -- and the
    run still equals the uninterrupted one."""
    sc, built = short
    state = tmp_path / "state.json"
    holder = {"st": ServerThread(sc, built, broker.url, state_path=state, policy="safeguarded")}
    seen = {}

    def restart(k):
        if k in (84, 145):
            live = holder["st"].server.engine.ctl.state_dict()
            holder["st"].close()
            d = json.loads(state.read_text())
            assert d["engine"]["last_seq"] == k
            ctl = d["engine"]["controller"]
            assert ctl["policy"] == "safeguarded" and ctl == json.loads(json.dumps(live))
            seen[k] = ctl["state"]
            holder["st"] = ServerThread(sc, built, broker.url, state_path=state, policy="safeguarded")
            assert holder["st"].server.resumed_from == k

    try:
        res, _ = run_replay(sc, broker_spec(broker.url), "lab", built=built, log=lambda line: None,
                            on_step=restart, policy="safeguarded")
    finally:
        holder["st"].close()
    assert {"reference", "health", "led_monitor", "tracker"} <= set(seen[84])
    assert seen[84]["controller"]["fade"] is not None and seen[84]["controller"]["led_test_sum"] is not None
    assert seen[145]["controller"]["pending"] is not None
    assert res.summary == reference_safe.summary


@needs_broker
def test_replay_refuses_a_policy_mismatch(short, broker):
    sc, built = short
    st = ServerThread(sc, built, broker.url, policy="paper")
    try:
        with pytest.raises(InputError) as e:
            run_replay(sc, broker_spec(broker.url), "lab", built=built, log=lambda line: None,
                       policy="safeguarded", wait_serve_s=10)
    finally:
        st.close()
    assert e.value.field == "--policy" and "'paper'" in str(e.value)


def test_state_file_of_the_other_policy_is_refused(short, tmp_path):
    sc, built = short
    state = tmp_path / "state.json"
    srv = Server(sc, broker_spec("mqtt://127.0.0.1:1"), "lab", built=built, state_path=state, log=lambda line: None,
                 policy="paper")
    srv.write_state()
    with pytest.raises(InputError) as e:
        Server(sc, broker_spec("mqtt://127.0.0.1:1"), "lab", built=built, state_path=state, log=lambda line: None,
               policy="safeguarded")
    assert "paper" in str(e.value)
