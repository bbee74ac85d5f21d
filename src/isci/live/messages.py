"""Message schemas of the live controller and their validation (JSON over MQTT).

Topic layout (``<prefix>`` defaults to ``isci``, ``<room>`` is ``--room``):

=====================================  =========  ==============================================
topic                                  direction  payload
=====================================  =========  ==============================================
``<prefix>/<room>/readings``           in         :data:`READING_SCHEMA` (one per sample)
``<prefix>/<room>/decision``           out        :data:`DECISION_SCHEMA` (one per sample)
``<prefix>/<room>/light/<i>``          out        HA JSON-schema light state (retained, on change)
``<prefix>/<room>/dali/<i>``           out        DALI arc level + fade code (retained, on change)
``<prefix>/<room>/occupancy``          out        ``ON`` / ``OFF`` (retained, on change)
``<prefix>/<room>/info``               out        :data:`INFO_SCHEMA` (retained; the room's shape)
``<prefix>/<room>/status``             out        :data:`STATUS_SCHEMA` (counters, gaps; periodic)
``<prefix>/<room>/availability``       out        ``online`` / ``offline`` (retained; last will)
``homeassistant/<component>/.../config``  out     HA MQTT discovery (retained)
=====================================  =========  ==============================================

Luminaire ``i`` is LED ``i`` of the scenario (0-based, in the scenario's order); sensing
feature ``j`` is PD ``j`` (aggregate features) or pilot ``i`` at PD ``j`` as index
``i * N + j`` (per-LED features). The JSON Schema files are in ``isci/live/schemas``.

:func:`parse_reading` never raises on bad input: it returns ``(reading, None)`` or
``(None, reason)`` with ``reason`` one of :data:`REJECT_REASONS`, so that every rejected
message is counted by kind.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources

import numpy as np

__all__ = ["READING_SCHEMA", "DECISION_SCHEMA", "INFO_SCHEMA", "STATUS_SCHEMA", "Reading",
           "parse_reading", "reading_payload", "REJECT_REASONS", "load_schema", "MAX_PAYLOAD_BYTES",
           "MAX_DELTA_P_W"]

READING_SCHEMA = "isci.reading/1"
DECISION_SCHEMA = "isci.decision/1"
INFO_SCHEMA = "isci.info/1"
STATUS_SCHEMA = "isci.status/1"

#: payloads above this size are rejected unread (a reading of 64 features is < 2 KiB)
MAX_PAYLOAD_BYTES = 65536
#: a measured power change above this is outside the physical range (the optical power
#: received by a PD is far below 1 W for any lighting LED: Eq. 1-2 with A_PD ~ 1e-4 m^2)
MAX_DELTA_P_W = 1.0

REJECT_REASONS = (
    "too_large", "not_utf8", "not_json", "not_object", "schema_missing", "schema_unknown",
    "room_mismatch", "seq_missing", "seq_type", "seq_range", "t_missing", "t_type", "t_range",
    "values_missing", "values_type", "values_length", "value_type", "value_nonfinite",
    "value_range", "unit_unknown",
)


@dataclass(frozen=True)
class Reading:
    """One validated sample: sequence number, time (s), values (F,) W of the reading's field."""

    seq: int
    t_s: float
    values_w: np.ndarray


def _reject_constant(name):  # JSON NaN / Infinity tokens
    raise ValueError(name)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def parse_reading(payload: bytes, n_features: int, room: str,
                  field: str = "delta_p_w") -> tuple[Reading | None, str | None]:
    """Validate one reading message (:data:`READING_SCHEMA`); never raises.

    Parameters
    ----------
    payload : bytes
        The MQTT payload.
    n_features : int
        F, the number of sensing features the controller expects.
    room : str
        The room served; a message naming another room is rejected.
    field : {"delta_p_w", "received_w"}
        The values the controller consumes: measured changes against the empty-room
        reference (today's controller) or raw received PD powers (a controller that tracks
        its own references); announced in the room's ``info``.

    Returns
    -------
    (Reading, None) or (None, reason)
    """
    if len(payload) > MAX_PAYLOAD_BYTES:
        return None, "too_large"
    try:
        text = payload.decode("utf-8")
    except UnicodeDecodeError:
        return None, "not_utf8"
    try:
        d = json.loads(text, parse_constant=_reject_constant)
    except (ValueError, RecursionError):
        return None, "not_json"
    if not isinstance(d, dict):
        return None, "not_object"
    if "schema" not in d:
        return None, "schema_missing"
    if d["schema"] != READING_SCHEMA:
        return None, "schema_unknown"
    if d.get("room", room) != room:
        return None, "room_mismatch"
    if d.get("unit", "W") != "W":
        return None, "unit_unknown"
    if "seq" not in d:
        return None, "seq_missing"
    seq = d["seq"]
    if not _is_int(seq):
        return None, "seq_type"
    if not 0 <= seq < 2 ** 53:
        return None, "seq_range"
    if "t_s" not in d:
        return None, "t_missing"
    t = d["t_s"]
    if not _is_num(t):
        return None, "t_type"
    if not (math.isfinite(t) and 0 <= t < 1e12):
        return None, "t_range"
    if field not in d:
        return None, "values_missing"
    v = d[field]
    if not isinstance(v, list):
        return None, "values_type"
    if len(v) != n_features:
        return None, "values_length"
    if not all(_is_num(x) for x in v):
        return None, "value_type"
    try:
        a = np.asarray(v, dtype=float)
    except OverflowError:  # an integer too large for a float, e.g. 10**400
        return None, "value_nonfinite"
    if not np.isfinite(a).all():
        return None, "value_nonfinite"
    # |Delta P| is >= 0 by construction; a raw reading near zero (a dark or dead PD) may be
    # slightly negative from the receiver noise, so raw values only need |r| <= 1 W
    lo = 0.0 if field == "delta_p_w" else -MAX_DELTA_P_W
    if (a < lo).any() or (a > MAX_DELTA_P_W).any():
        return None, "value_range"
    return Reading(int(seq), float(t), a), None


def reading_payload(room: str, seq: int, t_s: float, values_w, field: str = "delta_p_w") -> bytes:
    """Serialise one reading (floats as ``repr``: the round trip is exact)."""
    return json.dumps({"schema": READING_SCHEMA, "room": room, "seq": int(seq), "t_s": float(t_s),
                       "unit": "W", field: [float(x) for x in np.asarray(values_w, float)]},
                      allow_nan=False).encode()


def load_schema(name: str) -> dict:
    """The JSON Schema document ``isci/live/schemas/<name>.json``."""
    return json.loads(resources.files(__package__).joinpath("schemas").joinpath(f"{name}.json").read_text())
