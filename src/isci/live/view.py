"""The live view of ``isci serve --view [HOST]:PORT``: one HTML page and server-sent events.

Standard library only (:mod:`http.server`), no front-end build step. Routes:

- ``/`` -- the page (``isci/live/static/view.html``: inline SVG and JavaScript);
- ``/geometry.json`` -- the room (length, width, m), LED and PD positions (m), MEC and MIC;
- ``/state.json`` -- the current snapshot (see :meth:`LiveView.snapshot`);
- ``/events`` -- ``text/event-stream``: one ``data:`` snapshot per change (at most 10 per
  second), a comment line every 5 s to keep the connection open.

The server binds the given host (default 127.0.0.1) and runs in daemon threads; every
stream loop ends when the view is closed.
"""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

import numpy as np

__all__ = ["LiveView"]

_MIN_INTERVAL_S = 0.1
_STALE_S = 5.0


class LiveView:
    """HTTP server of the live view of one :class:`isci.live.serve.Server`."""

    def __init__(self, server, host: str = "127.0.0.1", port: int = 0):
        self.server = server
        self._version = 0
        self._cond = threading.Condition()
        self._closed = False
        self._page = resources.files(__package__).joinpath("static").joinpath("view.html").read_bytes()
        self._geometry = json.dumps(self.geometry()).encode()
        view = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # quiet
                pass

            def _send(self, body: bytes, ctype: str):
                self.send_response(200)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self):
                path = self.path.split("?", 1)[0]
                if path in ("/", "/index.html"):
                    self._send(view._page, "text/html; charset=utf-8")
                elif path == "/geometry.json":
                    self._send(view._geometry, "application/json")
                elif path == "/state.json":
                    self._send(json.dumps(view.snapshot()).encode(), "application/json")
                elif path == "/events":
                    view._stream(self)
                else:
                    self.send_error(404)

        self.httpd = ThreadingHTTPServer((host, port), Handler)
        self.httpd.daemon_threads = True
        self.host, self.port = self.httpd.server_address[:2]
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="isci-view", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    # ------------------------------------------------------------------ data
    def geometry(self) -> dict:
        s = self.server.system
        sc = self.server.scenario
        r = s.regions
        return {"room": self.server.room, "length_m": float(sc.room.length_m), "width_m": float(sc.room.width_m),
                "led_xy_m": np.asarray(sc.led_xy()).tolist(), "pd_xy_m": np.asarray(sc.pd_xy()).tolist(),
                "mec": {"x_m": float(r.mec.center[0]), "y_m": float(r.mec.center[1]), "r_m": float(r.mec.radius)},
                "mic": {"x_m": float(r.mic.center[0]), "y_m": float(r.mic.center[1]), "r_m": float(r.mic.radius)},
                "p_max_w": float(sc.leds.p_max_w)}

    def snapshot(self) -> dict:
        """Current state: decision, LED levels and health, PD values and health, track, counters.

        PD health comes from the controller: with the safeguarded policy a PD the health
        monitor excluded shows its fault class (``dead``, ``stuck``, ``noisy``, ``drift``,
        ...) and an LED the LED monitor flagged shows its class; otherwise ``ok``. With the
        paper policy (no health monitor) a PD is ``ok``. Either way a PD is ``stale`` when
        no reading arrived for ``_STALE_S`` s and ``none`` before the first reading.
        """
        srv = self.server
        eng = srv.engine
        ctl = eng.ctl
        n_pd = len(srv.scenario.pd_xy())
        pd_kind = [""] * n_pd
        led_kind = [""] * int(ctl.n_leds)
        with srv._lock:
            dec = dict(eng.last_decision) if eng.last_decision else None
            vals = np.asarray(eng.last_values, float)
            t_vals = eng.last_values_t
            track = list(eng.track)
            counters = dict(eng.counters)
            powers = np.asarray(ctl.powers_w, float)
            if getattr(ctl, "policy", "paper") == "safeguarded":
                c = ctl.controller
                for j in np.flatnonzero(c.health.flagged):
                    pd_kind[int(j)] = c.health.kind[int(j)] or "excluded"
                for i in np.flatnonzero(c.led.flagged):
                    led_kind[int(i)] = c.led.kind[int(i)] or "flagged"
        if vals.size != n_pd:  # per-LED pilots: M x N features -> sum over LEDs per PD
            vals = vals.reshape(-1, n_pd).sum(axis=0) if vals.size % n_pd == 0 else np.full(n_pd, np.nan)
        age = None if t_vals is None else time.monotonic() - t_vals
        fresh = "none" if age is None else ("ok" if age < _STALE_S else "stale")
        link = srv.link
        pmax = srv.scenario.leds.p_max_w
        return {
            "decision": dec,
            "policy": getattr(ctl, "policy", "paper"),
            "leds": [{"power_w": float(p), "share": float(p / pmax), "health": led_kind[i] or "ok"}
                     for i, p in enumerate(powers)],
            "pds": [{"value_w": None if not np.isfinite(v) else float(v), "field": ctl.input_field,
                     "health": pd_kind[j] or fresh} for j, v in enumerate(vals)],
            "track": track, "counters": counters,
            "connected": bool(link and link.connected.is_set()),
            "broker_gaps": len(link.gaps) if link else 0,
            "mode": dec["mode"] if dec else ctl.mode,
            "total_power_w": float(powers.sum()),
        }

    # ------------------------------------------------------------------ events
    def notify(self) -> None:
        with self._cond:
            self._version += 1
            self._cond.notify_all()

    def _stream(self, h) -> None:
        h.send_response(200)
        h.send_header("Content-Type", "text/event-stream")
        h.send_header("Cache-Control", "no-store")
        h.send_header("Connection", "keep-alive")
        h.end_headers()
        sent, last_beat = -1, time.monotonic()
        try:
            while not self._closed:
                with self._cond:
                    if self._version == sent:
                        self._cond.wait(timeout=1.0)
                    v = self._version
                if self._closed:
                    break
                now = time.monotonic()
                if v != sent:
                    h.wfile.write(b"data: " + json.dumps(self.snapshot()).encode() + b"\n\n")
                    h.wfile.flush()
                    sent, last_beat = v, now
                    time.sleep(_MIN_INTERVAL_S)
                elif now - last_beat > 5.0:
                    h.wfile.write(b": keep-alive\n\n")
                    h.wfile.flush()
                    last_beat = now
        except (BrokenPipeError, ConnectionResetError, OSError):
            return

    def close(self) -> None:
        self._closed = True
        self.notify()
        self.httpd.shutdown()
        self.httpd.server_close()
