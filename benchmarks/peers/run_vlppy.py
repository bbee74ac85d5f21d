"""Run vlppy (LOS + first wall reflection) on a JSON room.

Runs inside benchmarks/.peers/vlppy (vlppy 0.1.16 with numpy, scipy, pandas, openpyxl,
matplotlib: vlppy declares no dependencies). Usage: ``python run_vlppy.py ROOM.json OUT.json``.

What is called, read from vlppy 0.1.16 (model/led.py, model/pd.py, model/room.py):
- ``LED(fov=90, theta=Phi_1/2, pos, Nv=(0, 0, -1), signal="DC", Pt=1)``: ``m`` is derived from
  the half-power semi-angle theta, so we pass ``theta = arccos(2^(-1/m))``.
- ``Room(L, W, H, reflect_wall=[0..5], wall_gap=patch, rho=[...])``: walls 0 floor, 1 y = 0,
  2 x = L, 3 y = W, 4 x = 0, 5 ceiling; patch centres at gap/2 + k gap. It writes (and re-reads)
  the patch normals as one Excel file per wall at ``wall_args_path`` (a temporary folder here).
- ``PD(n, fov, Ar, Ts=1, pos=(R, 3), Nv=(0, 0, 1))``: ``recv_los_led_signal(led)`` is Eq. 1
  with the concentrator gain; ``recv_nlos_led_signal(led, room)`` the first bounce, computed as
  ``(m+1) A rho A_w cos^m cos cos cos T_s g / (2 pi d1^2 d2^2)``: the Lambertian reflection's
  ``1/pi`` is missing, so it is pi times too large (the benchmark divides by pi).
- ``PD.pos`` treats any array of length 3 as (x, y, z) columns, so exactly three receivers
  would be transposed: with three receivers we add a copy of the first and drop its result.
- vlppy has no higher orders and no impulse response: ``dc_gain`` has orders 0 and 1 only.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from room_format import main  # noqa: E402


def compute(room: dict) -> dict:
    import io
    import contextlib
    from importlib.metadata import version

    import numpy as np
    from vlppy.model import LED, PD, Room

    L, W, H = room["room_m"]
    rho = room["reflectivity"]
    rec = room["receivers"]
    m = float(room["led"]["lambertian_order"])
    theta = math.degrees(math.acos(2.0 ** (-1.0 / m)))
    g = float(room["patch_m"])
    walls = [0, 1, 2, 3, 4, 5]
    rhos = [rho["floor"], rho["y0"], rho["x1"], rho["y1"], rho["x0"], rho["ceiling"]]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
        led = LED(fov=90, theta=theta, pos=tuple(room["led"]["position_m"]), Nv=(0, 0, -1), signal="DC", Pt=1.0)
        rm = Room(L, W, H, reflect_wall=walls, wall_gap=(g, g, g), rho=rhos)
        rm.wall_args_path = str(Path(tmp) / "wall_args.xlsx")
        pos = np.asarray(rec["positions_m"], float).reshape(-1, 3)
        n_rx = len(pos)
        if n_rx == 3:  # vlppy would read a (3, 3) array as x, y, z columns
            pos = np.vstack([pos, pos[:1]])
        pd = PD(n=float(rec["refractive_index"]), fov=float(rec["fov_deg"]), Ar=float(rec["area_m2"]), Ts=1.0,
                pos=pos, Nv=(0, 0, 1))
        h0 = np.atleast_1d(pd.recv_los_led_signal(led))[:n_rx]
        h1 = np.atleast_1d(pd.recv_nlos_led_signal(led, rm))[:n_rx]
    elapsed = time.perf_counter() - t0
    return {
        "peer": "vlppy", "peer_version": version("vlppy"), "numpy": np.__version__,
        "n_patches": int(2 * (L * W + L * H + W * H) / g**2 + 0.5),
        "dc_gain": [h0.tolist(), h1.tolist()],
        "impulse": {"bin_s": float(room.get("ir_bin_s", 0.0)), "t0_s": 0.0, "per_order": []},
        "elapsed_s": {"total": elapsed, "first_receiver": elapsed, "per_further_receiver": None},
        "notes": "gains as vlppy computes them: first bounce pi times too large; orders 0 and 1 only",
    }


if __name__ == "__main__":
    sys.exit(main(compute))
