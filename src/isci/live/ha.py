"""Home Assistant MQTT discovery configs of one room.

Each payload is published retained to ``<discovery>/<component>/<node>/<object>/config``
(Home Assistant's discovery topic layout) with the room's availability topic, so that the
entities appear without configuration and go unavailable when the controller's last will
(``offline``) is published:

- one ``light`` per luminaire, JSON schema (``schema: json``), brightness 0-255, state on
  ``<prefix>/<room>/light/<i>``;
- a ``binary_sensor`` (device class ``occupancy``) on ``<prefix>/<room>/occupancy``;
- ``sensor`` entities for the estimated position (x, y, m), the active mode and the total
  optical power (W), read from the decision message with value templates.

The payloads follow the schema ``isci/live/schemas/ha_discovery.json`` (the required keys
of Home Assistant's MQTT light / binary_sensor / sensor discovery documentation).
"""

from __future__ import annotations

import json

__all__ = ["discovery_messages"]


def _device(room: str) -> dict:
    return {"identifiers": [f"isci_{room}"], "name": f"isci room {room}", "manufacturer": "isci",
            "model": "adaptive ISCI controller"}


def discovery_messages(topics, n_leds: int) -> list[tuple[str, bytes]]:
    """``[(topic, payload)]`` of every discovery config of the room (publish retained)."""
    room, disc = topics.room, topics.discovery
    node = f"isci_{room}"
    avail = {"availability_topic": topics.availability, "payload_available": "online",
             "payload_not_available": "offline"}
    out = []
    for i in range(n_leds):
        cfg = {"name": f"LED {i}", "unique_id": f"{node}_led{i}", "schema": "json",
               "command_topic": topics.light_set(i), "state_topic": topics.light(i),
               "brightness": True, "brightness_scale": 255, "supported_color_modes": ["brightness"],
               "device": _device(room), **avail}
        out.append((f"{disc}/light/{node}/led{i}/config", cfg))
    out.append((f"{disc}/binary_sensor/{node}/occupancy/config",
                {"name": "occupancy", "unique_id": f"{node}_occupancy", "device_class": "occupancy",
                 "state_topic": topics.occupancy, "payload_on": "ON", "payload_off": "OFF",
                 "device": _device(room), **avail}))
    sensors = [
        ("estimate_x", "estimated x", "{{ value_json.estimate_x_m }}", "m", None),
        ("estimate_y", "estimated y", "{{ value_json.estimate_y_m }}", "m", None),
        ("mode", "mode", "{{ value_json.mode }}", None, None),
        ("total_power", "total optical power", "{{ value_json.total_power_w }}", "W", "power"),
    ]
    for oid, name, tpl, unit, dclass in sensors:
        cfg = {"name": name, "unique_id": f"{node}_{oid}", "state_topic": topics.decision,
               "value_template": tpl, "device": _device(room), **avail}
        if unit:
            cfg["unit_of_measurement"] = unit
            cfg["state_class"] = "measurement"
        if dclass:
            cfg["device_class"] = dclass
        out.append((f"{disc}/sensor/{node}/{oid}/config", cfg))
    return [(t, json.dumps(c).encode()) for t, c in out]
