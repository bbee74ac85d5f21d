"""Run vlc-rm (recursive model, Barry et al. 1993 as modified by its authors) on a JSON room.

Runs inside benchmarks/.peers/vlc-rm (luxpy 1.9.8, numpy 1.24.4, scipy 1.15.3, matplotlib
3.10.9, vlc-rm 0.1.dev196). Usage: ``python run_vlcrm.py ROOM.json OUT.json`` (format:
room_format.py).

What is called, read from vlc_rm 0.1.dev196 (indoorenv.py, recursivemodel.py):
- ``Indoorenv(name, size, resolution, ceiling, west, north, east, south, floor, no_reflections)``
  tiles every surface with patches of side ``resolution`` (centres at resolution/2 + k
  resolution, stored as float16) and ``create_environment(tx, rx, mode)`` builds the dense
  (N+2) x (N+2) distance and cosine matrices (mode 'new'; 'modified' recomputes only the TX
  and RX rows, used for the second and later receivers). Surfaces: east is y = 0, west
  y = W, south x = 0, north x = L. Reflectances are given per colour channel (3); we give the
  same value to all and read channel 0.
- ``Recursivemodel(name, tx, rx, env)`` then ``_compute_cir()`` and ``_compute_dcgain()``:
  the per-order gains ``h_dcgain[k, c]`` and the per-patch contributions ``h_k[k]`` with delays
  ``delay_hk[k]``. We call these two private steps instead of ``simulate_channel()``, which
  adds luxpy colour computations irrelevant here.
- Its LOS and reflection gains use ``A cos(psi)`` at the receiver without the concentrator
  gain ``n^2 / sin^2(FOV)`` (and without a filter gain): the benchmark multiplies by it.
- For orders >= 2 its delays are a mean over patches (``delay_hlast_er``), not the path
  lengths: only the order-1 impulse response is a like-for-like shape comparison.
- Photodetector FOV must be < 90 deg (its constructor refuses 90).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from room_format import bin_impulse, main  # noqa: E402


def compute(room: dict) -> dict:
    import numpy as np
    import vlc_rm
    from importlib.metadata import version
    from vlc_rm.indoorenv import Indoorenv
    from vlc_rm.photodetector import Photodetector
    from vlc_rm.recursivemodel import Recursivemodel
    from vlc_rm.transmitter import Transmitter

    del vlc_rm
    L, W, H = room["room_m"]
    rho = room["reflectivity"]
    K = int(room["bounces"])
    rec = room["receivers"]
    led = room["led"]
    per = lambda v: [float(v)] * 3  # noqa: E731  (3 colour channels)
    tx = Transmitter("led", position=led["position_m"], normal=[0, 0, -1], wavelengths=[620, 530, 475],
                     fwhm=[20, 30, 20], mlambert=float(led["lambertian_order"]), luminous_flux=1)
    env = Indoorenv("room", size=[L, W, H], resolution=float(room["patch_m"]), ceiling=per(rho["ceiling"]),
                    west=per(rho["y1"]), north=per(rho["x1"]), east=per(rho["y0"]), south=per(rho["x0"]),
                    floor=per(rho["floor"]), no_reflections=K)
    dc = np.zeros((K + 1, len(rec["positions_m"])))
    impulse = [[None] * len(rec["positions_m"]) for _ in range(K + 1)]
    times = []
    for r, pos in enumerate(rec["positions_m"]):
        t0 = time.perf_counter()
        pd = Photodetector("pd", position=pos, normal=[0, 0, 1], area=float(rec["area_m2"]),
                           sensor="TCS3103-04", fov=float(rec["fov_deg"]))
        env.create_environment(tx, pd, mode="new" if r == 0 else "modified")
        rm = Recursivemodel("rm", tx, pd, env)
        rm._compute_cir()
        rm._compute_dcgain()
        times.append(time.perf_counter() - t0)
        dc[:, r] = rm.h_dcgain[:, 0]
        for k in range(K + 1):
            if k == 0:
                w, d = rm.h_k[0][0, 0], rm.delay_hk[0][0, 0]
            else:
                w, d = rm.h_k[k][:-2, 0], np.ravel(rm.delay_hk[k])[:-2]
            impulse[k][r] = bin_impulse(np.atleast_1d(d), np.atleast_1d(w), float(room["ir_bin_s"]))
    return {
        "peer": "vlc-rm", "peer_version": version("vlc-rm"), "numpy": np.__version__,
        "n_patches": int(env.no_points) - 2, "patch_area_m2": float(env.deltaA),
        "dc_gain": dc.tolist(),
        "impulse": {"bin_s": float(room["ir_bin_s"]), "t0_s": 0.0, "per_order": impulse},
        "elapsed_s": {"total": float(sum(times)), "first_receiver": times[0],
                      "per_further_receiver": float(np.mean(times[1:])) if len(times) > 1 else None},
        "notes": "gains as vlc-rm computes them: no concentrator gain; orders >= 2 with mean delays",
    }


if __name__ == "__main__":
    sys.exit(main(compute))
