"""The live view in a real headless browser (Chromium over the DevTools protocol).

Skipped with the reason when Chromium, a broker or the websockets package is missing.
Set ``ISCI_LIVE_SCREENSHOT=path.png`` to keep the screenshot (docs/img/live.png is made so), and
``ISCI_LIVE_SCREENSHOT_HEALTH=path.png`` for the safeguarded view with a dead PD (docs/img/live-health.png).
"""

from __future__ import annotations

import base64
import contextlib
import itertools
import json
import os
import shutil
import subprocess
import tempfile
import threading
import time
import urllib.request

import numpy as np
import pytest

from isci.live.broker import LocalBroker, available_brokers, free_port
from isci.live.messages import reading_payload
from isci.live.mqtt import broker_spec
from isci.live.serve import Server, build_room
from isci.live.view import LiveView
from isci.scenario import default_scenario

CHROME = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
pytestmark = [
    pytest.mark.skipif(CHROME is None, reason="no headless browser: install Chromium (apt-get install chromium)"),
    pytest.mark.skipif(not available_brokers(), reason="no MQTT broker: neither mosquitto nor amqtt"),
]


class CDP:
    """A minimal DevTools-protocol client over one page's WebSocket."""

    def __init__(self, ws_url: str):
        from websockets.sync.client import connect

        self.ws = connect(ws_url, max_size=2 ** 26, open_timeout=10)
        self._ids = itertools.count(1)

    def call(self, method: str, timeout_s: float = 10.0, **params) -> dict:
        i = next(self._ids)
        self.ws.send(json.dumps({"id": i, "method": method, "params": params}))
        deadline = time.monotonic() + timeout_s
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.01, deadline - time.monotonic())))
            if msg.get("id") == i:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def js(self, expr: str):
        r = self.call("Runtime.evaluate", expression=expr, returnByValue=True)
        return r.get("result", {}).get("value")

    def wait_for(self, expr: str, timeout_s: float = 15.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            v = self.js(expr)
            if v:
                return v
            time.sleep(0.1)
        raise AssertionError(f"timed out waiting for {expr}")

    def close(self):
        self.ws.close()


@pytest.fixture
def browser():
    pytest.importorskip("websockets", reason="the websockets package drives the DevTools protocol")
    port = free_port()
    # the profile may still be written by Chromium's helper processes while the tree exits
    prof = tempfile.TemporaryDirectory(prefix="isci-chrome-", ignore_cleanup_errors=True)
    proc = subprocess.Popen([CHROME, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
                             "--disable-dev-shm-usage", "--hide-scrollbars", f"--remote-debugging-port={port}",
                             "--remote-debugging-address=127.0.0.1", f"--user-data-dir={prof.name}",
                             "--window-size=900,620", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
                            start_new_session=True)  # its own process group: the renderers stop with it
    try:
        deadline, targets = time.monotonic() + 30, None
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=1) as r:
                    targets = [t for t in json.load(r) if t.get("type") == "page"]
                if targets:
                    break
            except OSError:
                time.sleep(0.2)
        if not targets:
            pytest.skip(f"{CHROME} did not open its DevTools port within 30 s")
        cdp = CDP(targets[0]["webSocketDebuggerUrl"])
        yield cdp
        cdp.close()
    finally:
        _stop_group(proc)
        prof.cleanup()


def _stop_group(proc):
    """SIGTERM to Chromium's process group, SIGKILL to whatever is left after 10 s (or at once
    once the main process is gone), so that no helper process writes into the profile while it
    is removed."""
    import signal

    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=10)


@contextlib.contextmanager
def _served_view(sc, built, client_id: str, **server_kw):
    """A local broker, ``isci serve`` with its live view on a free port, and an MQTT client
    connected to the broker: yields ``(server, client)``; everything is stopped afterwards."""
    import paho.mqtt.client as mqtt

    with LocalBroker() as b:
        srv = Server(sc, broker_spec(b.url), "lab", built=built, log=lambda line: None, **server_kw)
        srv.view = LiveView(srv, "127.0.0.1", 0)
        stop = threading.Event()
        srv.start()
        th = threading.Thread(target=srv.run, args=(stop,), daemon=True)
        th.start()
        c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id)
        c.connect("127.0.0.1", b.port)
        c.loop_start()
        try:
            yield srv, c
        finally:
            c.loop_stop()
            c.disconnect()
            stop.set()
            th.join(timeout=20)


def test_live_view_loads_shows_the_room_and_updates(browser, tmp_path):
    sc = default_scenario()
    built = build_room(sc)
    system, sensing, _ = built
    with _served_view(sc, built, "isci-test-view") as (srv, c):
        browser.call("Page.enable")
        browser.call("Page.navigate", url=srv.view.url)
        assert browser.wait_for("document.getElementById('room').textContent === 'lab'")
        assert browser.js("document.querySelectorAll('#room-svg .led').length") == system.n_leds
        assert browser.js("document.querySelectorAll('#room-svg .pd').length") == len(sc.pd_xy())
        assert browser.js("document.getElementById('seq').textContent") == "-"
        # a person walks from the door side into the activity area: noise-free readings
        # (the change tensor of a body at each point) under the powers in force
        end = np.asarray(srv.system.regions.mic.center, float)
        path = np.linspace([1.0, 0.8], end, 12)
        for k, xy in enumerate(path):
            meas = sensing.features_of(sensing.change_tensor(xy[None, :]), srv.engine.ctl.powers_w)[0]
            c.publish("isci/lab/readings", reading_payload("lab", k, 0.1 * k, meas), qos=1)
            deadline = time.monotonic() + 10
            while srv.engine.last_seq != k and time.monotonic() < deadline:
                time.sleep(0.01)
        last = len(path) - 1
        assert browser.wait_for(f"document.getElementById('seq').textContent === '{last}'")
        mode = browser.js("document.getElementById('mode').textContent")
        assert mode == srv.engine.last_decision["mode"] and mode != "no_user"
        assert browser.js("document.getElementById('estimate-dot').getAttribute('cx')") != "-100"
        assert browser.js("document.querySelector('#room-svg polyline').getAttribute('points').length") > 0
        browser.call("Emulation.setDeviceMetricsOverride", width=980, height=560, deviceScaleFactor=1,
                     mobile=False)
        time.sleep(0.3)
        shot = base64.b64decode(browser.call("Page.captureScreenshot", format="png")["data"])
        assert shot[:8] == b"\x89PNG\r\n\x1a\n"
        (tmp_path / "live.png").write_bytes(shot)
        if os.environ.get("ISCI_LIVE_SCREENSHOT"):
            with open(os.environ["ISCI_LIVE_SCREENSHOT"], "wb") as f:
                f.write(shot)


def test_live_view_shows_pd_health_from_the_safeguarded_controller(browser):
    """With the safeguarded policy the PD health shown is the controller's: a PD that dies
    1 s into the run is excluded by the health monitor and shown as ``dead`` (red), the
    others ``ok``; the LEDs are ``ok``."""
    from isci.live.room import VirtualRoom
    from isci.scenario import Fault
    from isci.control.trajectory import generate_trajectory

    sc = default_scenario()
    built = build_room(sc)
    system, sensing, modes = built
    traj = generate_trajectory(system)
    room = VirtualRoom(system, traj, sensing, modes, sc.rng("noise"), policy="safeguarded",
                       faults=[Fault(kind="pd_dead", target=3, start_s=1.0)])
    with _served_view(sc, built, "isci-test-view-health", policy="safeguarded") as (srv, c):
        browser.call("Page.enable")
        browser.call("Page.navigate", url=srv.view.url)
        assert browser.wait_for("document.getElementById('room').textContent === 'lab'")
        assert browser.wait_for("document.getElementById('policy').textContent === 'safeguarded'")
        n = 40
        for k in range(n):
            r = room.measure(k, srv.engine.ctl.powers_w)
            c.publish("isci/lab/readings", reading_payload("lab", k, float(traj.t_s[k]), r, field="received_w"),
                      qos=1)
            deadline = time.monotonic() + 10
            while srv.engine.last_seq != k and time.monotonic() < deadline:
                time.sleep(0.01)
            room.output(k, srv.engine.ctl.powers_w)
        assert srv.engine.counters["rejected"] == 0
        assert srv.engine.last_decision["excluded_pds"] == [3]
        assert browser.wait_for(f"document.getElementById('seq').textContent === '{n - 1}'")
        health = browser.js("document.getElementById('health').textContent").split()
        assert health[3] == "dead" and all(h == "ok" for j, h in enumerate(health) if j != 3), health
        fills = browser.js("Array.from(document.querySelectorAll('#room-svg .pd')).map(e => e.getAttribute('fill'))")
        assert fills[3] == "#e53935" and fills[0] == "#43a047"
        assert set(browser.js("document.getElementById('led-health').textContent").split()) == {"ok"}
        if os.environ.get("ISCI_LIVE_SCREENSHOT_HEALTH"):  # docs/img/live-health.png is made so
            browser.call("Emulation.setDeviceMetricsOverride", width=980, height=600, deviceScaleFactor=1,
                         mobile=False)
            time.sleep(0.3)
            with open(os.environ["ISCI_LIVE_SCREENSHOT_HEALTH"], "wb") as f:
                f.write(base64.b64decode(browser.call("Page.captureScreenshot", format="png")["data"]))
