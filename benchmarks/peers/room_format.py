"""The JSON room both peer runners read and write (standard library only: it runs in the peers' venvs).

Input (``ROOM.json``)::

    {
      "room_m": [L, W, H],                      # floor [0, L] x [0, W], ceiling at z = H, m
      "patch_m": 0.25,                          # side of the square patches (L, W, H multiples of it), m
      "reflectivity": {"floor": 0.3, "ceiling": 0.8, "x0": 0.6, "x1": 0.6, "y0": 0.6, "y1": 0.6},
      "led": {"position_m": [x, y, z], "lambertian_order": 1.0},   # facing down (0, 0, -1)
      "receivers": {"positions_m": [[x, y, z], ...], "area_m2": 1e-4, "fov_deg": 85.0,
                    "refractive_index": 1.5},                       # facing up (0, 0, 1)
      "bounces": 3,                             # orders 0 (LOS) ... K
      "ir_bin_s": 2.5e-10                       # bin of the impulse responses, s
    }

Output (``OUT.json``)::

    {
      "peer": "vlc-rm", "peer_version": "...", "python": "3.11.7", "numpy": "1.24.4",
      "dc_gain": [[h_0(r) for r in receivers], ..., [h_K(r) ...]],  # (K+1, R), W per W, AS THE PEER
                                                                       # COMPUTES IT (no factor applied)
      "impulse": {"bin_s": dt, "t0_s": 0.0,
                  "per_order": [[[...bins...] for r] for k]},       # h_k(t) of each receiver, 1/s
                                                                       # (bin weight / dt); [] if none
      "elapsed_s": {"total": ..., "first_receiver": ..., "per_further_receiver": ...},
      "peak_rss_mb": ...,
      "notes": "..."
    }

An error inside the runner writes ``{"error": "..."}`` instead and exits 1.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import sys
import time
import traceback

REQUIRED = ("room_m", "patch_m", "reflectivity", "led", "receivers", "bounces")
SURFACES = ("floor", "ceiling", "x0", "x1", "y0", "y1")


def read_room(path: str) -> dict:
    with open(path) as f:
        room = json.load(f)
    missing = [k for k in REQUIRED if k not in room]
    if missing:
        raise ValueError(f"room JSON misses {missing}")
    for s in SURFACES:
        if s not in room["reflectivity"]:
            raise ValueError(f"room JSON reflectivity misses {s!r}")
    room.setdefault("ir_bin_s", 2.5e-10)
    return room


def peak_rss_mb() -> float:
    """Peak resident memory of this process image, MB: VmHWM (reset by exec). ru_maxrss is the
    fallback; on Linux it carries the forked parent's peak over across execve."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0  # KiB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def write_out(path: str, out: dict) -> None:
    out.setdefault("python", platform.python_version())
    out["peak_rss_mb"] = peak_rss_mb()
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(out, f, indent=1)
    os.replace(tmp, path)


def bin_impulse(delays_s, weights, bin_s: float, n_bins: int | None = None):
    """Histogram of (delay, weight) pairs into bins of ``bin_s`` from t = 0, returned per second."""
    import numpy as np

    d = np.asarray(delays_s, dtype=float).ravel()
    w = np.asarray(weights, dtype=float).ravel()
    keep = (w != 0) & np.isfinite(d)
    if not keep.any():
        return []
    idx = np.floor(d[keep] / bin_s).astype(int)
    n = int(idx.max()) + 1 if n_bins is None else n_bins
    idx = np.clip(idx, 0, n - 1)
    h = np.bincount(idx, weights=w[keep], minlength=n)
    return (h / bin_s).tolist()


def main(compute, argv=None) -> int:
    """Runner entry: ``python run_x.py ROOM.json OUT.json``; ``compute(room) -> dict``."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: run_x.py ROOM.json OUT.json", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        out = compute(read_room(argv[0]))
    except Exception as err:  # reported in the JSON, the benchmark records it
        write_out(argv[1], {"error": f"{type(err).__name__}: {err}", "traceback": traceback.format_exc()})
        return 1
    out.setdefault("elapsed_s", {})["wall_total"] = time.perf_counter() - t0
    write_out(argv[1], out)
    return 0
