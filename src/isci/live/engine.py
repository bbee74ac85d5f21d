"""The per-sample core of ``isci serve``, independent of the MQTT transport.

:class:`LiveEngine` takes a raw reading payload and returns the messages to publish. It
validates (:func:`isci.live.messages.parse_reading`), orders (sequence numbers), runs the
controller (:class:`isci.live.adapter.LiveController`) and maps the decision to
luminaire commands:

- Home Assistant JSON-schema light state ``{"state", "brightness" 0-255, "transition" s}``
  with ``brightness = round(255 p_i / p_max)`` (at least 1 when ``p_i > 0``);
- DALI arc power level on the logarithmic curve of the share ``p_i / p_max``
  (:mod:`isci.live.dali`) and the fade-time code of the transition time.

Ordering: a reading whose ``seq`` equals the last processed one is a **duplicate**: it is
counted and the last decision is published again (so a sender that retries after losing a
decision is answered, and the controller does not step twice); a smaller ``seq`` is
**out of order** and is dropped; a larger ``seq`` with a gap counts the missed samples.
A reading whose time goes backwards with a larger ``seq`` is rejected (``time_backwards``).
``seq = 0`` after a larger one starts a new stream (the sender restarted; ``stream_restarts``);
the controller keeps its state (the lights in force do not change when a sender restarts).
Nothing here raises on bad input.
"""

from __future__ import annotations

import json
import time
from collections import deque

import numpy as np

from .dali import arc_level_of_share, fade_code_of_time, fade_time_s
from .messages import DECISION_SCHEMA, REJECT_REASONS, parse_reading

__all__ = ["LiveEngine", "RateLimitedLog", "Topics"]


class Topics:
    """Topic names of one room (see :mod:`isci.live.messages`)."""

    def __init__(self, room: str, prefix: str = "isci", discovery_prefix: str = "homeassistant"):
        self.room, self.prefix, self.discovery = room, prefix, discovery_prefix
        base = f"{prefix}/{room}"
        self.base = base
        self.readings = f"{base}/readings"
        self.decision = f"{base}/decision"
        self.occupancy = f"{base}/occupancy"
        self.info = f"{base}/info"
        self.status = f"{base}/status"
        self.availability = f"{base}/availability"

    def light(self, i: int) -> str:
        return f"{self.base}/light/{i}"

    def light_set(self, i: int) -> str:
        return f"{self.base}/light/{i}/set"

    def dali(self, i: int) -> str:
        return f"{self.base}/dali/{i}"


class RateLimitedLog:
    """At most one line per key every ``interval_s`` seconds; suppressed lines are counted
    and reported with the next line of that key."""

    def __init__(self, write, interval_s: float = 10.0, clock=time.monotonic):
        self.write, self.interval_s, self.clock = write, float(interval_s), clock
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def __call__(self, key: str, line: str) -> bool:
        now = self.clock()
        last = self._last.get(key)
        if last is not None and now - last < self.interval_s:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return False
        n = self._suppressed.pop(key, 0)
        self._last[key] = now
        self.write(line + (f" ({n} similar suppressed)" if n else ""))
        return True


def _jsonable_event(ev: dict) -> dict:
    """A fault flag raised by the safeguarded controller (``{"pd" | "led", "class", "t_s", ...}``)."""
    def conv(v):
        if isinstance(v, (np.integer,)):
            return int(v)
        if isinstance(v, (np.floating,)):
            return float(v)
        return v

    return {k: conv(v) for k, v in ev.items()}


class LiveEngine:
    """Per-sample processing of one room.

    Parameters
    ----------
    controller : isci.live.adapter.LiveController
    topics : Topics
    p_max_w : float
        LED maximum optical power (``leds.p_max_w``), W: brightness and DALI share scale.
    transition_s : float
        Transition (fade) time sent with each command, s (HA ``transition``; DALI fade code).
    log : callable, optional
        Line sink for the rate-limited log (default: nothing).
    track_len : int
        Estimates kept for the live view's track.
    """

    COUNTERS = ("received", "processed", "duplicate", "out_of_order", "time_backwards",
                "missed_samples", "stream_restarts", "internal_error", "rejected") + tuple(f"rejected_{r}" for r in REJECT_REASONS)

    def __init__(self, controller, topics: Topics, p_max_w: float, transition_s: float = 0.0,
                 log=None, track_len: int = 200, latency_samples: int = 100_000):
        self.ctl = controller
        self.topics = topics
        self.p_max_w = float(p_max_w)
        self.transition_s = float(transition_s)
        self.fade_code = fade_code_of_time(self.transition_s)
        self.log = RateLimitedLog(log or (lambda line: None))
        self.counters = {k: 0 for k in self.COUNTERS}
        self.last_seq: int | None = None
        self.last_t_s: float | None = None
        self.last_decision: dict | None = None
        self._last_payload: bytes | None = None
        self._light_sent: list = [None] * controller.n_leds
        self._dali_sent: list = [None] * controller.n_leds
        self._occ_sent = None
        self.last_values = np.full(controller.n_features, np.nan)
        self.last_values_t = None
        self.track = deque(maxlen=track_len)
        # per-sample processing time, s (ring buffer; 100k float64 = 0.8 MB)
        self._lat = np.zeros(latency_samples)
        self._cpu = np.full(latency_samples, np.nan)  # CPU time of the processing thread, s
        self._lat_n = 0

    # ------------------------------------------------------------------ mapping
    def brightness(self, powers_w) -> np.ndarray:
        """HA brightness 0..255 of each LED: ``round(255 p / p_max)``, >= 1 when p > 0."""
        p = np.asarray(powers_w, float)
        b = np.clip(np.rint(255.0 * p / self.p_max_w), 0, 255).astype(int)
        return np.where((p > 0) & (b == 0), 1, b)

    def dali_levels(self, powers_w) -> np.ndarray:
        """DALI arc level 0..254 of each LED for the share ``p / p_max``."""
        return arc_level_of_share(np.asarray(powers_w, float) / self.p_max_w)

    # ------------------------------------------------------------------ one message
    def handle(self, payload: bytes, record: bool = True) -> list[tuple[str, bytes, bool]]:
        """Process one raw reading payload; return ``[(topic, payload, retain), ...]`` to publish.

        With ``record`` the processing time of a processed reading is recorded (a caller that
        also publishes records the whole time itself with :meth:`record_latency`).
        """
        t0, c0 = time.perf_counter(), time.thread_time()
        c = self.counters
        c["received"] += 1
        reading, reason = parse_reading(payload, self.ctl.n_features, self.topics.room, self.ctl.input_field)
        if reading is None:
            c["rejected"] += 1
            c[f"rejected_{reason}"] += 1
            self.log(f"reject:{reason}", f"isci serve: rejected a reading ({reason}); "
                     f"{c['rejected']} rejected so far")
            return []
        if self.last_seq is not None and reading.seq == 0 and self.last_seq > 0:
            # the sender restarted its count (a new replay, a rebooted front end): a new stream
            c["stream_restarts"] += 1
            self.log("stream_restart", f"isci serve: reading seq 0 after seq {self.last_seq}: "
                     "the sender restarted; a new stream begins (controller state kept)")
            self.last_seq = self.last_t_s = None
        if self.last_seq is not None:
            if reading.seq == self.last_seq:
                c["duplicate"] += 1
                self.log("duplicate", f"isci serve: duplicate reading seq {reading.seq}; "
                         "the last decision is published again")
                return [(self.topics.decision, self._last_payload, False)] if self._last_payload else []
            if reading.seq < self.last_seq:
                c["out_of_order"] += 1
                self.log("out_of_order", f"isci serve: out-of-order reading seq {reading.seq} "
                         f"< {self.last_seq} dropped")
                return []
            if self.last_t_s is not None and reading.t_s < self.last_t_s:
                c["time_backwards"] += 1
                self.log("time_backwards", f"isci serve: reading seq {reading.seq} has t_s "
                         f"{reading.t_s} < {self.last_t_s}; dropped")
                return []
            if reading.seq > self.last_seq + 1:
                c["missed_samples"] += reading.seq - self.last_seq - 1
        out = self._step(reading)
        c["processed"] += 1
        if record:
            self.record_latency(time.perf_counter() - t0, time.thread_time() - c0)
        return out

    def record_latency(self, seconds: float, cpu_seconds: float | None = None) -> None:
        """Record the processing time of one processed reading, s: wall time (what the room
        sees, including any time the process was descheduled) and, when given, the CPU time of
        the processing thread (``time.thread_time``: the work itself)."""
        i = self._lat_n % len(self._lat)
        self._lat[i] = seconds
        self._cpu[i] = np.nan if cpu_seconds is None else cpu_seconds
        self._lat_n += 1

    def _step(self, reading) -> list[tuple[str, bytes, bool]]:
        d = self.ctl.step(reading.values_w, reading.t_s)
        self.last_seq, self.last_t_s = reading.seq, reading.t_s
        self.last_values, self.last_values_t = reading.values_w, time.monotonic()
        p = d.powers_w
        bri = self.brightness(p)
        lvl = self.dali_levels(p)
        est = d.estimate_xy
        det = bool(d.detected)
        tracked = getattr(d, "tracked_xy", None)  # the safeguarded controller's track
        shown = tracked if tracked is not None else est
        if det and np.isfinite(shown).all():
            self.track.append((float(shown[0]), float(shown[1])))
        dec = {
            "schema": DECISION_SCHEMA, "room": self.topics.room, "seq": reading.seq, "t_s": reading.t_s,
            "detected": det,
            "estimate_x_m": float(est[0]) if det else None, "estimate_y_m": float(est[1]) if det else None,
            "region": d.region, "mode": d.mode, "fallback": bool(d.fallback),
            "powers_w": [float(x) for x in p], "total_power_w": float(p.sum()),
            "brightness": [int(b) for b in bri], "dali_level": [int(v) for v in lvl],
            "transition_s": self.transition_s, "fade_time_code": self.fade_code,
            "policy": getattr(self.ctl, "policy", "paper"),
        }
        if tracked is not None:  # SafeDecision: track, presence (vacancy hold), health of PDs and LEDs
            ok = bool(np.isfinite(tracked).all())
            dec.update({
                "present": bool(d.present),
                "tracked_x_m": float(tracked[0]) if ok else None, "tracked_y_m": float(tracked[1]) if ok else None,
                "excluded_pds": [int(j) for j in d.excluded_pds], "flagged_leds": [int(i) for i in d.flagged_leds],
                "events": [_jsonable_event(ev) for ev in d.events],
            })
        self.last_decision = dec
        payload = json.dumps(dec, allow_nan=False).encode()
        self._last_payload = payload
        out = [(self.topics.decision, payload, False)]
        for i in range(len(p)):
            light = (int(bri[i]),)
            if self._light_sent[i] != light:
                self._light_sent[i] = light
                out.append((self.topics.light(i), json.dumps(
                    {"state": "ON" if bri[i] > 0 else "OFF", "brightness": int(bri[i]),
                     "transition": self.transition_s}).encode(), True))
            if self._dali_sent[i] != int(lvl[i]):
                self._dali_sent[i] = int(lvl[i])
                out.append((self.topics.dali(i), json.dumps(
                    {"arc_level": int(lvl[i]), "fade_time_code": self.fade_code,
                     "fade_time_s": fade_time_s(self.fade_code), "power_w": float(p[i]),
                     "share": float(p[i] / self.p_max_w)}).encode(), True))
        # occupancy: someone detected (paper); with the safeguarded controller someone present,
        # i.e. detected within the vacancy hold hold_s (what keeps the lights on)
        occ = "ON" if (bool(d.present) if tracked is not None else det) else "OFF"
        if occ != self._occ_sent:
            self._occ_sent = occ
            out.append((self.topics.occupancy, occ.encode(), True))
        return out

    # ------------------------------------------------------------------ state, stats
    def latency_s(self) -> np.ndarray:
        """Per-sample processing times recorded so far (most recent ``latency_samples``), s."""
        return self._lat[: min(self._lat_n, len(self._lat))].copy()

    def latency_summary(self) -> dict:
        lat = self.latency_s()
        if lat.size == 0:
            return {"samples": 0, "p50_ms": None, "p99_ms": None, "max_ms": None,
                    "cpu_p50_ms": None, "cpu_p99_ms": None}
        cpu = self._cpu[: lat.size]
        cpu = cpu[np.isfinite(cpu)]
        return {"samples": int(lat.size), "p50_ms": float(np.percentile(lat, 50) * 1e3),
                "p99_ms": float(np.percentile(lat, 99) * 1e3), "max_ms": float(lat.max() * 1e3),
                "cpu_p50_ms": float(np.percentile(cpu, 50) * 1e3) if cpu.size else None,
                "cpu_p99_ms": float(np.percentile(cpu, 99) * 1e3) if cpu.size else None}

    def state_dict(self) -> dict:
        return {"controller": self.ctl.state_dict(), "last_seq": self.last_seq, "last_t_s": self.last_t_s,
                "last_decision": self.last_decision, "counters": dict(self.counters)}

    def load_state_dict(self, d: dict) -> None:
        self.ctl.load_state_dict(d["controller"])
        self.last_seq = d.get("last_seq")
        self.last_t_s = d.get("last_t_s")
        self.last_decision = d.get("last_decision")
        if self.last_decision is not None:
            self._last_payload = json.dumps(self.last_decision, allow_nan=False).encode()
        for k, v in (d.get("counters") or {}).items():
            if k in self.counters and isinstance(v, int):
                self.counters[k] = v
