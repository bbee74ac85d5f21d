"""Reflections against the peers (issue 12, item 6 / must-hold 3): vlc-rm and vlppy.

Each peer runs in its own virtual environment under ``benchmarks/.peers/`` (created here by
``benchmarks/peers/venvs.py``; never a dependency of isci) through a runner script
(``benchmarks/peers/run_vlcrm.py``, ``run_vlppy.py``) that reads a JSON room and writes the
per-bounce DC gains, impulse responses, time and peak memory as JSON
(``benchmarks/peers/room_format.py``). isci's radiosity (``isci.physics.radiosity``) computes
the same quantities here, in this process. A peer that does not install is skipped with the
reason recorded.

The room: 5 x 5 x 3 m (the paper's), floor 0.3, ceiling 0.8, walls 0.6; one LED (m = 1)
facing down at (1.78125, 2.3125, 3.0) m (on no patch centre for patches of 0.25, 0.2, 0.125,
0.1 or 0.05 m); three receivers facing up at z = 0.75 m, A = 1 cm^2, FOV 85 deg (vlc-rm
refuses 90), n = 1.5. Coordinates are exact in float16 (vlc-rm stores its grid points as
float16) and patch sizes divide the room sides, so every tool tiles the room with the same
patch centres.

Constant factors (read from the peers' code, see the runners' docstrings):
* vlc-rm omits the receiver's concentrator gain: its gains are multiplied by ``g = n^2 /
  sin^2(FOV)`` = 2.267 before comparing.
* vlppy's first-bounce gain lacks the ``1/pi`` of the Lambertian reflection: divided by pi.

Agreement is reported per bounce order as ``max_r |peer_r / isci_r - 1|``, at the same patch
size and against isci at 0.1 m (isci is converged there: 0.1 vs 0.05 m is reported too).
The peers use point-to-point (patch-centre, "midpoint") kernels, isci exact patch form factors
and quadrature; ``midpoint_room`` re-implements the peers' kernel here in float64 so that the
report separates the peers' discretisation error (midpoint vs isci, shrinking with the patch
size) from any difference in the physics (peer vs midpoint: rounding only).
Impulse responses: per order, mean delay, RMS delay spread and the L1 distance of the
unit-area shapes on 1 ns bins, against :class:`isci.physics.impulse.TimeModel` on the same
patches. Order 1 is the like-for-like comparison: vlc-rm's orders >= 2 use mean delays.

Speed: isci (surfaces, transport, direct irradiance, 3 bounces, receiver factors, LOS) vs
vlc-rm (its run for the same three receivers and 3 bounces) at the same patch sizes, side by
side on this machine; by default at 0.25, 0.2 and 0.1 m (vlc-rm at 0.1 m: about 80 s and
5.4 GB here). If vlc-rm's largest run is coarser than 0.1 m (``ISCI_BENCH_PEERS_PATCHES``, e.g.
"0.25,0.2" on a small machine), its 0.1 m time is extrapolated with the power law t ~ N^b fitted
to the measured points (N patches) and flagged ``vlcrm_0p1m_is_extrapolated``. Timings on the
shared machine are under load.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "peers"))
sys.path.insert(0, str(HERE))  # _timing (run.py adds it too)

import venvs  # noqa: E402  (benchmarks/peers/venvs.py)
from _timing import timings  # noqa: E402  (benchmarks/_timing.py)

ROOM = {
    "room_m": [5.0, 5.0, 3.0],
    "patch_m": 0.25,
    "reflectivity": {"floor": 0.3, "ceiling": 0.8, "x0": 0.6, "x1": 0.6, "y0": 0.6, "y1": 0.6},
    "led": {"position_m": [1.78125, 2.3125, 3.0], "lambertian_order": 1.0},
    "receivers": {"positions_m": [[2.5, 2.5, 0.75], [1.0, 4.0, 0.75], [4.25, 0.5, 0.75]],
                  "area_m2": 1e-4, "fov_deg": 85.0, "refractive_index": 1.5},
    "bounces": 3,
    "ir_bin_s": 2.5e-10,
}
RUNNERS = {"vlc-rm": HERE / "peers" / "run_vlcrm.py", "vlppy": HERE / "peers" / "run_vlppy.py"}
TOL_VLCRM = 0.01  # must-hold 3: per bounce, after the concentrator gain
IR_MIN_PATCH_M = 0.2  # impulse responses compared at these coarse grids only (isci's TimeModel is dense P^2)


def n_patches(room: dict, patch_m: float) -> int:
    L, W, H = room["room_m"]
    n = [max(1, math.ceil(d / patch_m - 1e-9)) for d in (L, W, H)]
    return 2 * (n[0] * n[1] + n[0] * n[2] + n[1] * n[2])


def concentrator_gain(room: dict) -> float:
    rec = room["receivers"]
    return rec["refractive_index"] ** 2 / math.sin(math.radians(rec["fov_deg"])) ** 2


def corrected(peer: str, dc_gain, room: dict) -> np.ndarray:
    """A peer's per-order gains (K+1, R) with its documented constant factor applied."""
    h = np.asarray(dc_gain, float)
    if peer == "vlc-rm":
        return h * concentrator_gain(room)  # every order lacks g(psi)
    if peer == "vlppy":
        out = h.copy()
        out[1:] = h[1:] / math.pi  # first bounce pi times too large; LOS is right
        return out
    raise ValueError(peer)


def agreement(peer_h: np.ndarray, isci_h: np.ndarray) -> list[float]:
    """``max over receivers |peer / isci - 1|`` per bounce order."""
    K = min(len(peer_h), len(isci_h))
    return [float(np.max(np.abs(peer_h[k] / isci_h[k] - 1.0))) for k in range(K)]


def run_peer(peer: str, room: dict, timeout_s: float = 3600.0) -> dict:
    """Run one peer's runner on ``room`` in its venv; the runner's JSON, or ``{"skipped": reason}``."""
    py, why = venvs.ensure(peer)
    if py is None:
        return {"skipped": why}
    with tempfile.TemporaryDirectory() as tmp:
        fin, fout = Path(tmp) / "room.json", Path(tmp) / "out.json"
        fin.write_text(json.dumps(room))
        t0 = time.perf_counter()
        try:
            r = subprocess.run([str(py), str(RUNNERS[peer]), str(fin), str(fout)], capture_output=True, text=True,
                               timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return {"skipped": f"timed out after {timeout_s:.0f} s"}
        if not fout.exists():
            return {"skipped": f"runner wrote nothing (exit {r.returncode}): {r.stderr.strip()[-300:]}"}
        out = json.loads(fout.read_text())
        out["process_wall_s"] = time.perf_counter() - t0
        return out


# ---------------------------------------------------------------------------- isci
def isci_room(room: dict, patch_m: float | None = None) -> dict:
    """isci's per-order DC gains (K+1, R) and timings for a JSON room (same meaning as a peer)."""
    from isci.physics.channel import los_gain
    from isci.physics.radiosity import (RoomSurfaces, Transport, emission_irradiance, receiver_factors_quadrature,
                                        solve_radiosity)

    p = float(patch_m or room["patch_m"])
    rec = room["receivers"]
    led = np.asarray(room["led"]["position_m"], float)[None, :]
    rx = np.asarray(rec["positions_m"], float)
    m = float(room["led"]["lambertian_order"])
    fov = math.radians(rec["fov_deg"])
    K = int(room["bounces"])
    t0 = time.perf_counter()
    S = RoomSurfaces(room["room_m"], room["reflectivity"], p)
    T = Transport(S)
    E0 = emission_irradiance(S, led, m)  # (P, 1)
    res = solve_radiosity(T, E0, bounces=K)
    R = receiver_factors_quadrature(S, rx, (0.0, 0.0, 1.0), fov)  # (R, P)
    g = concentrator_gain(room)
    h = [los_gain(led, rx, m, rec["area_m2"], fov, rec["refractive_index"])[:, 0]]
    h += [rec["area_m2"] * g * (R @ B)[:, 0] for B in res.orders]
    elapsed = time.perf_counter() - t0
    return {"n_patches": int(S.n), "dc_gain": np.array(h), "elapsed_s": elapsed}


def midpoint_room(room: dict, patch_m: float, block: int = 512) -> dict:
    """The peers' discretisation, re-implemented here in float64: per-order gains with
    point-to-point (patch-centre) kernels, as vlc-rm computes them (times its missing g).

    ``E0_k = (m+1)/(2 pi) cos^m(phi) cos(alpha) / d^2`` at the centre,
    ``F_kj = A_j cos(theta_kj) cos(theta_jk) / (pi d_kj^2)``, ``B^(1) = rho E0``,
    ``B^(n+1) = rho F B^(n)``, ``h_n = A g sum_k B^(n)_k A_k cos(beta) cos(psi) [FOV] / (pi d^2)``.
    It separates the two causes of a peer-vs-isci difference: this agrees with the peer to its
    float16/float32 rounding, and converges to isci's exact-form-factor result as the patches
    shrink. Memory: F is P x P float32 (0.1 m: 11,000^2 x 4 B = 0.48 GB), built in row blocks of
    ``block`` (temporaries block x P x 3 float64, 135 MB).
    """
    from isci.physics.radiosity import RoomSurfaces

    rec = room["receivers"]
    S = RoomSurfaces(room["room_m"], room["reflectivity"], patch_m)
    c, nrm, A, rho = S.centres, S.normals, S.areas, S.rho
    P = S.n
    s = np.asarray(room["led"]["position_m"], float)
    m = float(room["led"]["lambertian_order"])
    v = c - s
    d2 = (v * v).sum(1)
    cphi = np.clip(-v[:, 2] / np.sqrt(d2), 0.0, None)
    calpha = np.clip(-(v * nrm).sum(1) / np.sqrt(d2), 0.0, None)
    E0 = (m + 1) / (2 * math.pi) * cphi**m * calpha / d2
    F = np.empty((P, P), np.float32)
    for i0 in range(0, P, block):
        u = c[None, :, :] - c[i0:i0 + block, None, :]  # (b, P, 3) from k to j
        dd = (u * u).sum(2)
        np.fill_diagonal(dd[:, i0:i0 + block], np.inf)
        ck = np.clip((u * nrm[i0:i0 + block, None, :]).sum(2), 0.0, None)
        cj = np.clip(-(u * nrm[None, :, :]).sum(2), 0.0, None)
        F[i0:i0 + block] = (A[None, :] * ck * cj / (math.pi * dd * dd)).astype(np.float32)
    rx = np.asarray(rec["positions_m"], float)
    w = c[None, :, :] - rx[:, None, :]  # (R, P, 3) receiver -> patch
    dr2 = (w * w).sum(2)
    cpsi = w[..., 2] / np.sqrt(dr2)
    cbeta = np.clip(-(w * nrm[None]).sum(2) / np.sqrt(dr2), 0.0, None)
    fov_ok = cpsi >= math.cos(math.radians(rec["fov_deg"]))
    Rk = np.where(fov_ok, A[None, :] * cbeta * cpsi / (math.pi * dr2), 0.0)  # (R, P)
    g = concentrator_gain(room)
    B = rho * E0
    h = []
    for _ in range(int(room["bounces"])):
        h.append(rec["area_m2"] * g * (Rk @ B))
        B = rho * (F @ B.astype(np.float32)).astype(float)
    rows = F.sum(axis=1, dtype=float)  # closed box: exactly 1 for exact form factors
    closure = {"mean_row_sum": float((A * rows).sum() / A.sum()), "max_row_sum": float(rows.max())}
    return {"n_patches": int(P), "dc_gain_reflected": np.array(h), "closure": closure}


def isci_impulse(room: dict, patch_m: float, bin_s: float) -> np.ndarray:
    """isci's impulse responses per order (R, K+1, T) in 1/s (bin weight / bin width), from
    :class:`isci.physics.impulse.TimeModel` (radiosity in time, Barry et al. 1993) on the same
    patches, no rescale to a finer grid, no LOS term."""
    from isci.physics.impulse import TimeModel

    rec = room["receivers"]
    tm = TimeModel(room["room_m"], room["reflectivity"], np.asarray(room["led"]["position_m"], float)[None, :],
                   float(room["led"]["lambertian_order"]), [1.0], patch_m, bin_s, int(room["bounces"]))
    res = tm.responses(np.asarray(rec["positions_m"], float), (0.0, 0.0, 1.0), rec["area_m2"],
                       math.radians(rec["fov_deg"]), rec["refractive_index"])
    return res.h / bin_s


def shape_stats(h, bin_s: float) -> dict:
    """Mean delay and RMS delay spread of a binned impulse response (bin centres), s."""
    h = np.asarray(h, float)
    if h.size == 0 or h.sum() <= 0:
        return {"mean_delay_s": None, "rms_delay_spread_s": None}
    t = (np.arange(len(h)) + 0.5) * bin_s
    p = h / h.sum()
    mu = float((t * p).sum())
    return {"mean_delay_s": mu, "rms_delay_spread_s": float(math.sqrt(max(((t - mu) ** 2 * p).sum(), 0.0)))}


def l1_shape_distance(a, b, bin_s: float, coarse_s: float = 1e-9) -> float:
    """``0.5 sum |a/|a| - b/|b||`` after re-binning both to ``coarse_s`` (0: same shape, 1: disjoint)."""
    f = max(1, int(round(coarse_s / bin_s)))
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(len(a), len(b))
    n += (-n) % f
    A = np.zeros(n)
    A[:len(a)] = a
    B = np.zeros(n)
    B[:len(b)] = b
    A, B = A.reshape(-1, f).sum(1), B.reshape(-1, f).sum(1)
    return float(0.5 * np.abs(A / A.sum() - B / B.sum()).sum())


def _patches() -> list[float]:
    env = os.environ.get("ISCI_BENCH_PEERS_PATCHES")
    return [float(x) for x in env.split(",")] if env else [0.25, 0.2, 0.1]


def run() -> dict:
    room = dict(ROOM)
    patches = _patches()
    res: dict = {"room": room, "concentrator_gain_vlcrm_factor": concentrator_gain(room),
                 "vlppy_first_bounce_factor": 1.0 / math.pi, "tolerance_vlcrm_per_bounce": TOL_VLCRM,
                 "load_note": "timed on the shared 2-core machine under load; the lead re-measures"}
    # isci at every patch size and at 0.1 m (the must-hold's size)
    isci = {}
    for p in sorted(set(patches + [0.1]), reverse=True):
        isci[p] = isci_room(room, p)
    for p in isci:  # median of 5 (the first call also imports and warms up)
        isci[p]["elapsed_s"] = float(np.median(timings(lambda: isci_room(room, p), 5)))
    res["isci"] = {f"{p:g}": {"n_patches": v["n_patches"], "elapsed_median_s": v["elapsed_s"],
                              "dc_gain": v["dc_gain"].tolist()} for p, v in isci.items()}
    ref = isci[0.1]["dc_gain"]
    fine = isci_room(room, 0.05)
    res["isci_convergence"] = {"rel_diff_0p1m_vs_0p05m_per_order": agreement(ref, fine["dc_gain"]),
                               "elapsed_0p05m_s": fine["elapsed_s"], "n_patches_0p05m": fine["n_patches"]}
    # the peers' point-to-point discretisation, re-implemented (float64): separates the peer's
    # discretisation error from any difference in the physics
    mid, closure = {}, {}
    for p in sorted(set(patches + [0.1]), reverse=True):
        mr = midpoint_room(room, p)
        mid[p], closure[p] = mr["dc_gain_reflected"], mr["closure"]
    res["midpoint_reference"] = {
        f"{p:g}": {"rel_diff_vs_isci_same_patch_orders_1_to_K": agreement(h, isci[p]["dc_gain"][1:]),
                   "rel_diff_vs_isci_0p1m_orders_1_to_K": agreement(h, ref[1:]),
                   "closure_area_weighted_mean_row_sum_of_F": closure[p]["mean_row_sum"],
                   "closure_max_row_sum_of_F": closure[p]["max_row_sum"]}
        for p, h in mid.items()}

    # ---- vlc-rm
    vr: dict = {"patches": {}}
    times = []
    for p in patches:
        out = run_peer("vlc-rm", {**room, "patch_m": p})
        if "skipped" in out or "error" in out:
            vr["patches"][f"{p:g}"] = out
            if "skipped" in out:
                break
            continue
        h = corrected("vlc-rm", out["dc_gain"], room)
        same = agreement(h, isci[p]["dc_gain"])
        entry = {"n_patches": out["n_patches"], "dc_gain_raw": out["dc_gain"], "dc_gain_corrected": h.tolist(),
                 "rel_diff_vs_isci_same_patch": same, "rel_diff_vs_isci_0p1m": agreement(h, ref),
                 "rel_diff_vs_midpoint_reference_orders_1_to_K": agreement(h[1:], mid[p]),
                 "elapsed_s": out["elapsed_s"], "peak_rss_mb": out["peak_rss_mb"],
                 "isci_elapsed_s": isci[p]["elapsed_s"],
                 "speed_ratio_same_patch": out["elapsed_s"]["total"] / isci[p]["elapsed_s"],
                 "agree_within_tol": bool(max(same) <= TOL_VLCRM)}
        # impulse-response shapes, per order (order 1 is the like-for-like one, see the docstring)
        ir_peer = out["impulse"]["per_order"]
        if p >= IR_MIN_PATCH_M and len(ir_peer) > 1:
            ir_isci = isci_impulse(room, p, room["ir_bin_s"])  # (R, K+1, T)
            entry["impulse"] = [[
                {"vlcrm": shape_stats(ir_peer[k][r], room["ir_bin_s"]),
                 "isci": shape_stats(ir_isci[r, k], room["ir_bin_s"]),
                 "l1_shape_distance_1ns": l1_shape_distance(ir_peer[k][r], ir_isci[r, k], room["ir_bin_s"])}
                for r in range(len(ir_isci))] for k in range(1, len(ir_peer))]
        vr["patches"][f"{p:g}"] = entry
        times.append((out["n_patches"], out["elapsed_s"]["total"]))
    if times:
        if len(times) >= 2:
            b = float(np.polyfit(np.log([t[0] for t in times]), np.log([t[1] for t in times]), 1)[0])
        else:
            b = 2.0
        n01 = n_patches(room, 0.1)
        measured = {int(n): t for n, t in times}
        t01 = measured.get(n01)
        vr["time_exponent_b"] = b
        vr["vlcrm_0p1m_s"] = t01 if t01 is not None else times[-1][1] * (n01 / times[-1][0]) ** b
        vr["vlcrm_0p1m_is_extrapolated"] = t01 is None
        vr["isci_0p1m_s"] = isci[0.1]["elapsed_s"]
        vr["speed_ratio_0p1m"] = vr["vlcrm_0p1m_s"] / isci[0.1]["elapsed_s"]
        vr["speed_ratio_target"] = 100.0
    res["vlc-rm"] = vr

    # ---- vlppy (LOS + first bounce)
    vp: dict = {"patches": {}}
    for p in sorted(set(patches + [0.1]), reverse=True):
        out = run_peer("vlppy", {**room, "patch_m": p})
        if "skipped" in out or "error" in out:
            vp["patches"][f"{p:g}"] = out
            if "skipped" in out:
                break
            continue
        h = corrected("vlppy", out["dc_gain"], room)
        vp["patches"][f"{p:g}"] = {
            "dc_gain_raw": out["dc_gain"], "dc_gain_corrected": h.tolist(),
            "rel_diff_vs_isci_same_patch": agreement(h, isci[p]["dc_gain"]),
            "rel_diff_raw_first_bounce": agreement(np.asarray(out["dc_gain"]), isci[p]["dc_gain"])[1:],
            "elapsed_s": out["elapsed_s"], "peak_rss_mb": out["peak_rss_mb"]}
    res["vlppy"] = vp
    return res


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))
