"""Fault and disturbance models: what the sensing PDs read and the LEDs emit when the room
is not the commissioned one.

Reading of sensing PD j at step k (W, optical power equivalent at the PD):

    rx_j   = sum_i a_i (G_ij + D_ij(x_k)) + A_j(t_k)                  (paper Eqs. 4-8, 6)
    r_j    = g_j(t) (rx_j + sigma_j(rx_j) z_j) + o_j(t) + n_j          healthy: g = 1, o = n = 0
    dead   : r_j = 0 (the dark reading; the dark current is part of the noise floor)
    stuck  : r_j = value_w, or the reading at the onset
    gain   : g_j(t) = 1 + gain_pct/100 * u(t)      u(t) = clip((t - start_s)/ramp_s, 0, 1) (step if ramp_s = 0)
    offset : o_j(t) = offset_w * u(t)
    noise  : n_j ~ N(0, (noise_factor sigma_j)^2), continuously, or during bursts of burst_s every period_s

with ``a`` the LEDs' actual optical output for the commanded powers ``p`` (W):

    stuck        : a_i = power_w, or the output at the onset
    dead         : a_i = 0
    depreciation : a_i = p_i (1 - (1 - output_pct/100) u(t))   (lumen depreciation, a slow ramp)

and ``A_j(t)`` the ambient light reflected by the floor to PD j: an extra floor illuminance
``E(t, x)`` (lx) that is uniform or decays from a window wall, ``E = E0(t) exp(-d_wall/depth_m)``,
converted to irradiance with the LEDs' luminous efficacy (lm per optical W; daylight's own
efficacy differs, a documented simplification) and reflected by the first-order floor model
of :mod:`isci.sensing.nlos` (paper Eq. 4 with a Lambertian floor of reflectivity rho):

    A_j = sum_k rho E_k / (pi eta) A_k A_s b_kj           b from SensingModel (cos beta cos psi T_s g / d^2)

The body's own interaction with ambient light (its shadow on the daylit floor) is not
modelled. The ambient light also adds to the illuminance at the occupant (compliance).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..scenario import AMBIENT_FAULT_KINDS, FAULT_KINDS, LED_FAULT_KINDS, PD_FAULT_KINDS, Fault

__all__ = ["FaultSet", "ambient_floor_lx", "ambient_pd_gain", "ramp_level", "fault_label", "parse_fault_arg",
           "FAULT_KINDS"]


def ramp_level(t_s, start_s: float, ramp_s: float) -> np.ndarray:
    """Onset profile u(t): 0 before ``start_s``, a linear ramp over ``ramp_s`` (a step if 0), then 1."""
    t = np.asarray(t_s, float)
    if ramp_s <= 0:
        return (t >= start_s).astype(float)
    return np.clip((t - start_s) / ramp_s, 0.0, 1.0)


def fault_label(f: Fault) -> tuple[str, str]:
    """(kind, target) strings of a fault for tables: target ``"pd3"``, ``"led0"``, ``"all LEDs"``,
    ``"room"`` (ambient)."""
    if f.kind in PD_FAULT_KINDS:
        return f.kind, f"pd{f.target}"
    if f.kind in LED_FAULT_KINDS:
        return f.kind, "all LEDs" if f.target is None else f"led{f.target}"
    return f.kind, "room"


def ambient_floor_lx(xy, room_lw: tuple[float, float], region: str, depth_m: float) -> np.ndarray:
    """Relative ambient floor illuminance pattern at points ``xy`` (P, 2), m: 1 for ``uniform``,
    ``exp(-d/depth_m)`` with ``d`` the distance from the window wall otherwise (dimensionless)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    L, W = room_lw
    if region == "uniform":
        return np.ones(len(xy))
    d = {"x0": xy[:, 0], "x1": L - xy[:, 0], "y0": xy[:, 1], "y1": W - xy[:, 1]}[region]
    return np.exp(-np.clip(d, 0.0, None) / depth_m)


def ambient_pd_gain(sensing, region: str, depth_m: float) -> np.ndarray:
    """Power at each sensing PD per lx of (peak) ambient floor illuminance, (N,), W/lx.

    ``A_j / E0 = sum_k rho w_k / (pi eta) A_k A_s b_kj`` over the floor elements of the
    sensing model (``w_k`` the pattern of :func:`ambient_floor_lx`).
    """
    sc = sensing.scenario
    s = sc.sensing
    eta = sc.leds.intensity_per_watt_cd * 2.0 * math.pi / (sc.leds.m + 1.0)  # lm per optical W
    w = ambient_floor_lx(sensing.grid.xy, (sc.room.length_m, sc.room.width_m), region, depth_m)
    return (s.floor_reflectivity / (math.pi * eta)) * sensing.grid.area_m2 * s.area_m2 * (w @ sensing.b)


def _load_series(path: str, field: str):
    p = Path(path)
    if not p.is_file():
        raise InputError(field, path, "file not found")
    rows = []
    for n, line in enumerate(p.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = [c.strip() for c in line.split(",")]
        try:
            t, v = float(parts[0]), float(parts[1])
        except (ValueError, IndexError):
            if not rows and n == 1:
                continue  # header
            raise InputError(field, f"{path}:{n}", "rows must be 't_s,lx' numbers") from None
        if not (math.isfinite(t) and math.isfinite(v)) or v < 0:
            raise InputError(field, f"{path}:{n}", "t_s and lx must be finite and lx >= 0")
        if rows and t <= rows[-1][0]:
            raise InputError(field, f"{path}:{n}", "times must be strictly increasing")
        rows.append((t, v))
    if not rows:
        raise InputError(field, path, "no 't_s,lx' rows")
    a = np.asarray(rows)
    return a[:, 0], a[:, 1]


class FaultSet:
    """The scenario's faults compiled for one run.

    Parameters
    ----------
    faults : list of isci.scenario.Fault
    sensing : isci.sensing.SensingModel
        Supplies the floor factors for the ambient coupling, M and N.
    t_s : array_like (T,)
        Step times of the run, s (fault onsets must lie in ``[t_0, t_end]``).
    rng : numpy.random.Generator
        Extra-noise draws (``scenario.rng("faults")`` by default in ``simulate``).
    field : str
        Field name prefix for errors (``"faults"``).

    Notes
    -----
    Per-step use: :meth:`led_output` (commanded -> actual powers) and :meth:`pd_reading`
    (healthy noisy reading -> faulty reading); both are O(M + N) and stateful only for the
    "stuck at the value at onset" faults. The ambient terms are precomputed for all steps:
    :attr:`ambient_pd_w` (T, N) W and :meth:`ambient_lx_at` (lx at given positions).
    """

    def __init__(self, faults, sensing, t_s, rng: np.random.Generator | None = None, field: str = "faults"):
        self.faults = list(faults or [])
        self.t_s = np.asarray(t_s, float)
        self.M, self.N = sensing.M, sensing.N
        sc = sensing.scenario
        self.room = (sc.room.length_m, sc.room.width_m)
        self.rng = np.random.default_rng(0) if rng is None else rng
        T = len(self.t_s)
        t0 = float(self.t_s[0]) if T else 0.0
        t1 = float(self.t_s[-1]) if T else 0.0
        for k, f in enumerate(self.faults):
            if f.kind not in FAULT_KINDS:  # pragma: no cover - the scenario schema forbids it
                raise InputError(f"{field}[{k}].kind", f.kind, f"must be one of {FAULT_KINDS}")
            is_pd = f.kind in PD_FAULT_KINDS
            n = self.N if is_pd else self.M
            if f.target is not None and f.target >= n:
                raise InputError(f"{field}[{k}].target", f.target, f"no {'sensing PD' if is_pd else 'LED'} "
                                 f"with this index (0..{n - 1})")
            if f.kind not in AMBIENT_FAULT_KINDS and f.target is None and f.kind != "led_depreciation":
                raise InputError(f"{field}[{k}].target", None, f"kind {f.kind!r} needs a target index")
            if T and not (t0 <= f.start_s <= t1):
                raise InputError(f"{field}[{k}].start_s", f.start_s,
                                 f"must lie inside the trajectory [{t0:g}, {t1:g}] s")
        self._stuck_value: dict[int, float] = {}
        # ambient, precomputed (T, N) W and per-fault (pattern, level(t)) for the occupant
        self.ambient_pd_w = np.zeros((T, self.N))
        self._amb = []
        for k, f in enumerate(self.faults):
            if f.kind not in AMBIENT_FAULT_KINDS:
                continue
            if f.kind == "ambient_step":
                lvl = f.lx * ramp_level(self.t_s, f.start_s, 0.0)
            elif f.csv_path is not None:
                ts, lx = _load_series(f.csv_path, f"{field}[{k}].csv_path")
                lvl = np.interp(self.t_s, ts, lx) * (self.t_s >= f.start_s)
            else:
                lvl = (self.t_s >= f.start_s) * (f.from_lx + (f.lx - f.from_lx) * ramp_level(self.t_s, f.start_s,
                                                                                             f.ramp_s))
            g = ambient_pd_gain(sensing, f.region, f.depth_m)  # (N,) W/lx
            self.ambient_pd_w += lvl[:, None] * g[None, :]
            self._amb.append((f, lvl))
        self.led_faults = [(k, f) for k, f in enumerate(self.faults) if f.kind in LED_FAULT_KINDS]
        self.pd_faults = [(k, f) for k, f in enumerate(self.faults) if f.kind in PD_FAULT_KINDS]

    # ------------------------------------------------------------------ queries
    @property
    def empty(self) -> bool:
        return not self.faults

    def onset_s(self) -> float | None:
        """Earliest onset, s (None without faults)."""
        return min((f.start_s for f in self.faults), default=None)

    def ambient_lx_at(self, xy) -> np.ndarray:
        """Extra ambient illuminance at the positions of every step ``xy`` (T, 2), lx (NaN rows -> 0)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        out = np.zeros(len(xy))
        q = np.where(np.isfinite(xy), xy, 0.0)
        for f, lvl in self._amb:
            out += lvl * ambient_floor_lx(q, self.room, f.region, f.depth_m)
        return out

    # ------------------------------------------------------------------ per step
    def led_output(self, k: int, p_cmd) -> np.ndarray:
        """Actual optical output (M,) W of the LEDs at step ``k`` for commanded powers ``p_cmd`` (M,) W."""
        a = np.array(p_cmd, dtype=float)
        if not self.led_faults:
            return a
        t = self.t_s[k]
        for idx, f in self.led_faults:
            if t < f.start_s:
                continue
            tgt = slice(None) if f.target is None else f.target
            if f.kind == "led_dead":
                a[tgt] = 0.0
            elif f.kind == "led_stuck":
                if idx not in self._stuck_value:
                    self._stuck_value[idx] = float(a[tgt]) if f.power_w is None else float(f.power_w)
                a[tgt] = self._stuck_value[idx]
            else:  # depreciation
                u = float(ramp_level(t, f.start_s, f.ramp_s))
                a[tgt] = a[tgt] * (1.0 - (1.0 - f.output_pct / 100.0) * u)
        return a

    def pd_reading(self, k: int, rx_noisy, sigma) -> np.ndarray:
        """Faulty reading (N,) W from the healthy noisy reading ``rx_noisy`` (N,) W and the PDs' own
        noise std ``sigma`` (N,) W at step ``k``."""
        r = np.array(rx_noisy, dtype=float)
        if not self.pd_faults:
            return r
        t = self.t_s[k]
        for idx, f in self.pd_faults:
            if t < f.start_s:
                continue
            j = f.target
            if f.kind == "pd_dead":
                r[j] = 0.0
            elif f.kind == "pd_stuck":
                if idx not in self._stuck_value:
                    self._stuck_value[idx] = float(r[j]) if f.value_w is None else float(f.value_w)
                r[j] = self._stuck_value[idx]
            elif f.kind == "pd_gain":
                r[j] *= 1.0 + f.gain_pct / 100.0 * float(ramp_level(t, f.start_s, f.ramp_s))
            elif f.kind == "pd_offset":
                r[j] += f.offset_w * float(ramp_level(t, f.start_s, f.ramp_s))
            else:  # pd_noise
                on = f.burst_s <= 0 or ((t - f.start_s) % f.period_s) < f.burst_s
                if on:
                    r[j] += f.noise_factor * sigma[j] * self.rng.standard_normal()
        return r


_PARAM_TYPES = {name: fld.annotation for name, fld in Fault.model_fields.items()}


def parse_fault_arg(text: str, index: int = 0) -> Fault:
    """``KIND[:PARAMS]`` of ``isci faults --fault`` -> :class:`Fault`.

    PARAMS are comma-separated ``name=value`` pairs of the ``[[faults]]`` fields, a bare
    integer being the target: ``pd_gain:3,gain_pct=-20,start_s=5`` or ``led_dead:target=2``.
    """
    from pydantic import ValidationError

    field = f"--fault[{index}]"
    kind, _, rest = text.partition(":")
    kind = kind.strip()
    if kind not in FAULT_KINDS:
        raise InputError(field, text, f"unknown fault kind {kind!r}; kinds: {', '.join(FAULT_KINDS)}")
    d: dict = {"kind": kind}
    for part in filter(None, (p.strip() for p in rest.split(","))):
        name, eq, val = part.partition("=")
        if not eq:
            name, val = "target", part
        name = name.strip()
        if name not in _PARAM_TYPES:
            raise InputError(field, text, f"unknown parameter {name!r}")
        val = val.strip()
        if name in ("region", "csv_path", "kind"):
            d[name] = val
        else:
            try:
                num = float(val)
            except ValueError:
                raise InputError(f"{field}.{name}", val, "must be a number") from None
            d[name] = int(num) if name == "target" and num.is_integer() else num
    try:
        return Fault.model_validate(d)
    except ValidationError as err:
        e = err.errors()[0]
        loc = ".".join(str(p) for p in e["loc"])
        raise InputError(f"{field}.{loc}" if loc else field, e.get("input"), e["msg"]) from None
