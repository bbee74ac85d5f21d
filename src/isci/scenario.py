"""Scenario files: the validated description of one room, its LEDs, receivers and controller.

A scenario is a TOML file (see ``data/paper.toml`` for the embedded paper scenario).
Loading validates every field; any problem raises :class:`isci.errors.InputError`
whose message is one line naming the dotted field, the value and the rule.

Units are SI and are part of every field name (``_m``, ``_w``, ``_deg``, ``_hz``,
``_lx``, ``_s``); illuminance is in lux and optical power in W. Angles in scenario
files are always degrees; the physics functions take radians.

Randomness: the LED layout is drawn from ``leds.seed``; every other random choice
(measurement noise, trajectories) is drawn from streams derived from the top-level
``seed`` by :meth:`Scenario.rng`.
"""

from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import InputError

__all__ = [
    "Scenario",
    "load_scenario",
    "default_scenario",
    "scenario_from_dict",
    "DEFAULT_SCENARIO_NAME",
]

DEFAULT_SCENARIO_NAME = "paper.toml"


def _f(default: Any, unit: str, doc: str, **constraints: Any) -> Any:
    """A pydantic ``Field`` with its unit recorded in the JSON schema."""
    return Field(default, description=doc, json_schema_extra={"unit": unit}, **constraints)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


class Room(_Strict):
    """Rectangular room: floor ``[0, length_m] x [0, width_m]``, ceiling at ``height_m``.

    The receiving (desk) plane is given either by its height above the floor or by its
    distance ``h`` below the ceiling (paper Sec. IV: h = 2.15 m, i.e. desk at 0.85 m).
    """

    length_m: float = _f(5.0, "m", "room extent along x (paper Sec. IV)", gt=0)
    width_m: float = _f(5.0, "m", "room extent along y (paper Sec. IV)", gt=0)
    height_m: float = _f(3.0, "m", "floor-to-ceiling height (paper Sec. IV)", gt=0)
    receiver_height_m: float | None = _f(
        None, "m", "receiving-plane height above the floor; default 0.85 m (paper/Komine 2004)", ge=0
    )
    h_below_ceiling_m: float | None = _f(
        None, "m", "receiving-plane distance below the ceiling (paper's h); alternative to receiver_height_m", gt=0
    )

    @property
    def receiver_z_m(self) -> float:
        """Height of the receiving plane above the floor, m."""
        if self.h_below_ceiling_m is not None:
            return self.height_m - self.h_below_ceiling_m
        if self.receiver_height_m is not None:
            return self.receiver_height_m
        return 0.85

    @property
    def h_m(self) -> float:
        """Vertical LED-to-receiving-plane distance h, m."""
        return self.height_m - self.receiver_z_m


class LEDs(_Strict):
    """Ceiling LEDs (luminaires), all facing straight down with identical optics."""

    layout: Literal["explicit", "random"] = _f("random", "-", "'explicit' positions or seeded 'random'")
    positions_m: list[tuple[float, float]] | None = _f(None, "m", "explicit ceiling (x, y) positions")
    count: int | None = _f(8, "-", "number of LEDs for layout='random' (paper: M = 8)", ge=1)
    seed: int = _f(0, "-", "seed of the random layout", ge=0)
    wall_margin_m: float = _f(0.0, "m", "random layout keeps LEDs this far from every wall", ge=0)
    semi_angle_deg: float | None = _f(
        None, "deg", "semi-angle at half power Phi_1/2 (paper: 60 deg -> m = 1)", gt=0, lt=90
    )
    lambertian_order: float | None = _f(None, "-", "Lambertian order m; alternative to semi_angle_deg", gt=0)
    p_min_w: float = _f(10.0, "W", "minimum optical power per LED (paper Sec. IV-B)", ge=0)
    p_max_w: float = _f(80.0, "W", "maximum optical power per LED (paper Sec. IV-B)", gt=0)
    p_fixed_w: float = _f(
        45.2, "W", "'normal' power of the non-adaptive baseline (paper: 361.60 W / 8)", ge=0
    )
    eta_lm_per_w: float | None = _f(
        None,
        "lm/W",
        "luminous efficacy: flux per optical watt (choice: 114.7 lm/W from Komine 2004's 36.5 cd/W, m = 1)",
        gt=0,
    )
    intensity_cd_per_w: float | None = _f(
        None, "cd/W", "centre luminous intensity per optical watt; alternative to eta_lm_per_w", gt=0
    )

    @property
    def m(self) -> float:
        """Lambertian order m = -ln 2 / ln cos(Phi_1/2) (paper, after Eq. 1)."""
        if self.lambertian_order is not None:
            return float(self.lambertian_order)
        phi = math.radians(self.semi_angle_deg if self.semi_angle_deg is not None else 60.0)
        return -math.log(2.0) / math.log(math.cos(phi))

    @property
    def intensity_per_watt_cd(self) -> float:
        """Centre luminous intensity per optical watt, I(0)/P = (m+1)/(2 pi) eta, cd/W (Eq. 3)."""
        if self.intensity_cd_per_w is not None:
            return float(self.intensity_cd_per_w)
        eta = self.eta_lm_per_w if self.eta_lm_per_w is not None else 114.7
        return (self.m + 1.0) / (2.0 * math.pi) * eta


class Receiver(_Strict):
    """Communication photodiodes on the receiving plane, facing up (paper Eq. 1-2)."""

    area_m2: float = _f(1e-4, "m^2", "detector area A_c (Komine 2004: 1 cm^2)", gt=0)
    fov_deg: float = _f(90.0, "deg", "field of view Psi_c (paper simplification: 90 deg)", gt=0, le=90)
    refractive_index: float = _f(1.5, "-", "concentrator refractive index n (Komine 2004)", ge=1)
    filter_gain: float = _f(1.0, "-", "optical filter gain T_s (paper: 1)", gt=0)
    responsivity_a_per_w: float = _f(0.53, "A/W", "PD responsivity R (Komine 2004)", gt=0)
    grid_spacing_m: float = _f(0.05, "m", "spacing of the receiving-plane points (cell centres)", gt=0)


class Noise(_Strict):
    """Receiver noise, Komine & Nakagawa 2004 (paper Eqs. SNR, shot, thermal)."""

    model: Literal["full", "shot-limited"] = _f(
        "shot-limited", "-", "'full' shot+thermal or the paper's 'shot-limited' simplification"
    )
    bandwidth_hz: float = _f(100e6, "Hz", "noise bandwidth B (Komine 2004: 100 Mb/s)", gt=0)
    background_current_a: float = _f(5100e-6, "A", "background current I_B (Komine 2004)", ge=0)
    i2: float = _f(0.562, "-", "noise bandwidth factor I_2 (Komine 2004)", gt=0)
    i3: float = _f(0.0868, "-", "noise bandwidth factor I_3 (Komine 2004)", gt=0)
    temperature_k: float = _f(295.0, "K", "absolute temperature T_k (Komine 2004)", gt=0)
    open_loop_gain: float = _f(10.0, "-", "open-loop voltage gain G_ol (Komine 2004)", gt=0)
    pd_capacitance_pf_per_cm2: float = _f(
        112.0, "pF/cm^2", "fixed PD capacitance per unit area C_pd (Komine 2004)", ge=0
    )
    fet_noise_factor: float = _f(1.5, "-", "FET channel noise factor Gamma (Komine 2004)", gt=0)
    fet_transconductance_s: float = _f(0.030, "S", "FET transconductance g_m (Komine 2004: 30 mS)", gt=0)


class Sensing(_Strict):
    """Ceiling sensing photodiodes and the floor model of the NLOS channel (paper Sec. II-B)."""

    pd_layout: Literal["per-led", "explicit"] = _f("per-led", "-", "one PD per LED at an offset, or explicit")
    pd_offset_m: tuple[float, float] = _f(
        (0.1, 0.0), "m", "offset of each PD from its LED for pd_layout='per-led' (choice: 0.1 m)"
    )
    pd_positions_m: list[tuple[float, float]] | None = _f(None, "m", "explicit ceiling (x, y) PD positions")
    area_m2: float = _f(1e-4, "m^2", "sensing PD area A_s (choice: 1 cm^2)", gt=0)
    fov_deg: float = _f(60.0, "deg", "sensing PD field of view Psi_s (choice: 60 deg)", gt=0, le=90)
    refractive_index: float = _f(1.5, "-", "sensing concentrator refractive index", ge=1)
    filter_gain: float = _f(1.0, "-", "sensing optical filter gain", gt=0)
    responsivity_a_per_w: float = _f(0.53, "A/W", "sensing PD responsivity", gt=0)
    floor_element_m: float = _f(0.10, "m", "side of the square floor elements (= candidate grid)", gt=0)
    floor_reflectivity: float = _f(0.54, "-", "floor reflectivity rho_k (choice: pinewood, owcsimpy)", ge=0, le=1)
    occlusion: Literal["shadow", "footprint"] = _f(
        "shadow", "-", "floor paths removed by the body: its 'footprint' only, or also its 'shadow'"
    )
    sensing_bandwidth_hz: float = _f(1e3, "Hz", "bandwidth of the sensing measurement", gt=0)
    relative_noise: float = _f(0.0, "-", "extra relative noise (std / signal) for model-mismatch studies", ge=0)
    features: Literal["aggregate", "per-led"] = _f(
        "aggregate", "-", "'aggregate': N features (paper); 'per-led': M x N with per-LED pilots"
    )
    refine: Literal["none", "quadratic", "weighted"] = _f(
        "none", "-", "sub-grid refinement of the estimate ('none' is the paper's argmin)"
    )
    false_alarm_rate: float = _f(1e-3, "-", "presence detector false-alarm probability per sample", gt=0, lt=1)
    reference_samples: int = _f(
        1000, "-", "samples averaged for the empty-room reference P(t0)", ge=1
    )


class User(_Strict):
    """The person: a standing cuboid of reflecting patches (paper Eqs. 5-7; owcsimpy sizes)."""

    width_m: float = _f(0.40, "m", "body extent along x", gt=0)
    depth_m: float = _f(0.25, "m", "body extent along y", gt=0)
    height_m: float = _f(1.70, "m", "body height", gt=0)
    reflectivity: float = _f(0.61, "-", "clothing reflectivity rho_u (owcsimpy shirt)", ge=0, le=1)
    patch_m: float = _f(0.05, "m", "largest side of a body patch", gt=0)


class Modes(_Strict):
    """Bounds of the lighting modes (paper Sec. III and IV-B)."""

    e_min_u: float = _f(300.0, "lx", "uniformity-mode minimum illuminance (ISO office range)", ge=0)
    e_max_u: float = _f(1500.0, "lx", "uniformity-mode maximum illuminance", gt=0)
    e_min_e: float = _f(800.0, "lx", "enhanced-mode minimum illuminance (500 lx above)", ge=0)
    e_max_e: float = _f(2000.0, "lx", "enhanced-mode maximum illuminance", gt=0)
    snr_threshold_db: float | None = _f(
        None,
        "dB",
        "enhanced-mode SNR threshold Lambda_th; default: the SNR equivalent to snr_threshold_equiv_lx "
        "in the shot-limited model",
    )
    snr_threshold_equiv_lx: float = _f(
        1500.0, "lx", "illuminance whose shot-limited SNR is the default threshold (choice)", gt=0
    )


class Trajectory(_Strict):
    """User trajectory of the closed-loop simulation (paper Sec. IV-C)."""

    kind: Literal["representative", "rwp", "csv"] = _f("representative", "-", "trajectory generator")
    dt_s: float = _f(0.1, "s", "time step", gt=0)
    walk_speed_m_s: float = _f(0.5, "m/s", "walking speed of the representative trajectory", gt=0)
    door_wall: Literal["x0", "x1", "y0", "y1"] = _f("y0", "-", "wall with the door (x0 is x = 0, ...)")
    door_offset_m: float = _f(2.5, "m", "door position along its wall", ge=0)
    empty_before_s: float = _f(2.0, "s", "empty room before the person enters", ge=0)
    wander_s: float = _f(20.0, "s", "random walk in the non-activity area of I before the dwell", ge=0)
    dwell_s: float = _f(30.0, "s", "stationary focused work inside W", ge=0)
    wander_back_s: float = _f(15.0, "s", "random walk in the non-activity area after the dwell", ge=0)
    empty_after_s: float = _f(2.0, "s", "empty room after the person leaves", ge=0)
    region_clearance_m: float = _f(
        0.2, "m", "representative walk: least distance of the wander from the MIC and the MEC edge (choice)", ge=0
    )
    speed_min_m_s: float = _f(0.3, "m/s", "random waypoint minimum speed (EURASIP JWCN 2018)", gt=0)
    speed_max_m_s: float = _f(0.7, "m/s", "random waypoint maximum speed", gt=0)
    pause_min_s: float = _f(2.0, "s", "random waypoint minimum pause", ge=0)
    pause_max_s: float = _f(10.0, "s", "random waypoint maximum pause", ge=0)
    duration_s: float = _f(300.0, "s", "random waypoint total duration", gt=0)
    visits: int = _f(2, "-", "random waypoint: entries through the door", ge=1)
    absence_s: float = _f(10.0, "s", "random waypoint: time outside between visits", ge=0)
    csv_path: str | None = _f(None, "-", "t,x,y file for kind='csv' (empty x,y: nobody in the room)")


# ---- [faults] (issue 10)
FAULT_KINDS = ("pd_dead", "pd_stuck", "pd_gain", "pd_offset", "pd_noise",
               "led_stuck", "led_dead", "led_depreciation", "ambient_ramp", "ambient_step")
PD_FAULT_KINDS = FAULT_KINDS[:5]
LED_FAULT_KINDS = FAULT_KINDS[5:8]
AMBIENT_FAULT_KINDS = FAULT_KINDS[8:]


class Fault(_Strict):
    """One fault or disturbance of the closed-loop simulation (docs/robustness.md).

    ``kind`` selects the model; ``target`` is the 0-based index of the sensing PD
    (``pd_*``) or LED (``led_*``; ``led_depreciation`` without a target applies to every
    LED); ambient kinds have no target. Every fault starts at ``start_s`` (trajectory
    time) and stays until the end of the run.
    """

    kind: Literal["pd_dead", "pd_stuck", "pd_gain", "pd_offset", "pd_noise",
                  "led_stuck", "led_dead", "led_depreciation", "ambient_ramp", "ambient_step"] = _f(
        "pd_dead", "-", "fault model (see docs/robustness.md)")
    target: int | None = _f(None, "-", "0-based PD or LED index (pd_* and led_* kinds)", ge=0, le=100_000)
    start_s: float = _f(0.0, "s", "onset, trajectory time", ge=0, le=1e7)
    ramp_s: float = _f(0.0, "s", "pd_gain/pd_offset/led_depreciation/ambient_ramp: 0 = a step, else a linear ramp "
                       "of this duration", ge=0, le=1e8)
    gain_pct: float = _f(20.0, "%", "pd_gain: final gain change (+20 = reads 20 % high)", ge=-100, le=1000)
    offset_w: float = _f(1e-6, "W", "pd_offset: final additive offset of the reading", ge=-1.0, le=1.0)
    value_w: float | None = _f(None, "W", "pd_stuck: the constant reading; default: the reading at onset",
                               ge=0, le=1.0)
    noise_factor: float = _f(10.0, "-", "pd_noise: extra noise std as a multiple of the PD's own std", gt=0,
                             le=1e6)
    burst_s: float = _f(0.0, "s", "pd_noise: burst length (0 = continuous extra noise)", ge=0, le=1e7)
    period_s: float = _f(10.0, "s", "pd_noise: burst period (with burst_s > 0)", gt=0, le=1e7)
    power_w: float | None = _f(None, "W", "led_stuck: constant optical output; default: the output at onset",
                               ge=0, le=1e4)
    output_pct: float = _f(70.0, "%", "led_depreciation: final output as a share of the command", ge=0, le=100)
    lx: float = _f(500.0, "lx", "ambient_ramp/ambient_step: final extra floor illuminance", ge=0, le=1e5)
    from_lx: float = _f(0.0, "lx", "ambient_ramp: extra illuminance at onset", ge=0, le=1e5)
    region: Literal["uniform", "x0", "x1", "y0", "y1"] = _f(
        "uniform", "-", "ambient: 'uniform', or a window in that wall (illuminance decays from it)")
    depth_m: float = _f(2.0, "m", "ambient window: decay length of the daylight from the wall", gt=0, le=1e3)
    csv_path: str | None = _f(None, "-", "ambient_ramp: 't_s,lx' time series (trajectory time; linear "
                              "interpolation, held at the ends) instead of from_lx/lx/ramp_s")


# ---- [control] (issue 10)
class Control(_Strict):
    """The controller's safeguards (docs/robustness.md). ``policy = "paper"`` is the paper's
    instantaneous controller (Sec. III); ``"safeguarded"`` adds every safeguard below."""

    policy: Literal["paper", "safeguarded"] = _f(
        "paper", "-", "'paper' (instantaneous, fixed reference; the reproduction) or 'safeguarded'")
    hold_s: float = _f(60.0, "s", "vacancy hold: lights go to no_user only after nobody was detected this long",
                       ge=0, le=86_400)
    hysteresis_m: float = _f(0.1, "m", "leave a region only once the estimate is this far outside its circle",
                             ge=0, le=10)
    hysteresis_s: float = _f(1.0, "s", "a change to a lower-power mode must persist this long", ge=0, le=3600)
    fade_up_s: float = _f(0.7, "s", "fade time of an increase (DALI fade time 1 = 0.7 s)", ge=0, le=90.5)
    fade_down_s: float = _f(2.8, "s", "fade time of a decrease (DALI fade time 4 = 2.8 s)", ge=0, le=90.5)
    tracker: Literal["alpha-beta", "none"] = _f("alpha-beta", "-", "temporal tracker between the fixes")
    tracker_alpha: float = _f(0.5, "-", "alpha-beta tracker position gain", gt=0, le=1)
    tracker_beta: float = _f(0.05, "-", "alpha-beta tracker velocity gain", ge=0, le=1)
    gate_m: float = _f(0.75, "m", "tracker gate: a fix farther than this from the prediction is an outlier",
                       gt=0, le=100)
    reacquire_steps: int = _f(4, "-", "consecutive mutually consistent outliers that re-initialise the track",
                              ge=1, le=1000)
    reference_tau_s: float = _f(1.0, "s", "time constant of the empty-room reference re-learned while vacant",
                                gt=0, le=1e6)
    common_mode: Literal["none", "uniform", "planar"] = _f(
        "planar", "-", "common-mode light changes rejected per step: none, uniform (1), planar (3 patterns)")
    health: bool = _f(True, "-", "per-PD health monitoring and exclusion of faulty PDs")
    health_window_s: float = _f(1.0, "s", "window of the readings' statistics of the health monitor", gt=0,
                                le=3600)
    health_threshold: float = _f(8.0, "-", "health tests' threshold in noise standard deviations", gt=0, le=1e3)
    led_monitor: bool = _f(True, "-", "detect LEDs that do not follow their command and re-solve the modes")


class Scenario(_Strict):
    """One complete ISCI scenario. Build with :func:`load_scenario` or :func:`default_scenario`."""

    name: str = _f("scenario", "-", "short name")
    description: str = _f("", "-", "free text")
    seed: int = _f(0, "-", "root seed of noise and trajectories (see Scenario.rng)", ge=0)
    room: Room = Field(default_factory=Room)
    leds: LEDs = Field(default_factory=LEDs)
    receiver: Receiver = Field(default_factory=Receiver)
    noise: Noise = Field(default_factory=Noise)
    sensing: Sensing = Field(default_factory=Sensing)
    user: User = Field(default_factory=User)
    modes: Modes = Field(default_factory=Modes)
    trajectory: Trajectory = Field(default_factory=Trajectory)
    faults: list[Fault] = Field(default_factory=list, description="faults and disturbances (issue 10)")
    control: Control = Field(default_factory=Control)

    # ------------------------------------------------------------------ validation
    @model_validator(mode="after")
    def _cross_checks(self) -> "Scenario":
        r, led, s, m, t = self.room, self.leds, self.sensing, self.modes, self.trajectory
        if r.receiver_height_m is not None and r.h_below_ceiling_m is not None:
            raise InputError("room.h_below_ceiling_m", r.h_below_ceiling_m,
                             "give receiver_height_m or h_below_ceiling_m, not both")
        if not 0 <= r.receiver_z_m < r.height_m:
            which = "room.h_below_ceiling_m" if r.h_below_ceiling_m is not None else "room.receiver_height_m"
            given = r.h_below_ceiling_m if r.h_below_ceiling_m is not None else r.receiver_z_m
            raise InputError(which, given,
                             f"the receiving plane must lie between the floor and the ceiling ({r.height_m} m)")
        if led.semi_angle_deg is not None and led.lambertian_order is not None:
            raise InputError("leds.lambertian_order", led.lambertian_order,
                             "give semi_angle_deg or lambertian_order, not both")
        if led.eta_lm_per_w is not None and led.intensity_cd_per_w is not None:
            raise InputError("leds.intensity_cd_per_w", led.intensity_cd_per_w,
                             "give eta_lm_per_w or intensity_cd_per_w, not both")
        if led.p_min_w > led.p_max_w:
            raise InputError("leds.p_min_w", led.p_min_w, f"must be <= leds.p_max_w = {led.p_max_w}")
        if not led.p_min_w <= led.p_fixed_w <= led.p_max_w:
            raise InputError("leds.p_fixed_w", led.p_fixed_w,
                             f"must lie in [p_min_w, p_max_w] = [{led.p_min_w}, {led.p_max_w}]")
        if led.layout == "explicit":
            if not led.positions_m:
                raise InputError("leds.positions_m", led.positions_m, "layout='explicit' needs at least one position")
            self._check_inside("leds.positions_m", led.positions_m)
        else:
            if led.positions_m is not None:
                raise InputError("leds.positions_m", "[...]", "only allowed with layout='explicit'")
            if led.count is None:
                raise InputError("leds.count", None, "layout='random' needs a count")
            if 2 * led.wall_margin_m >= min(r.length_m, r.width_m):
                raise InputError("leds.wall_margin_m", led.wall_margin_m,
                                 "must be less than half the shorter room side")
        if s.pd_layout == "explicit":
            if not s.pd_positions_m:
                raise InputError("sensing.pd_positions_m", s.pd_positions_m,
                                 "pd_layout='explicit' needs at least one position")
            self._check_inside("sensing.pd_positions_m", s.pd_positions_m)
        elif s.pd_positions_m is not None:
            raise InputError("sensing.pd_positions_m", "[...]", "only allowed with pd_layout='explicit'")
        else:
            self._check_inside("sensing.pd_offset_m", [tuple(p) for p in self.pd_xy()],
                               what="PD at LED + offset")
        if s.floor_element_m > min(r.length_m, r.width_m):
            raise InputError("sensing.floor_element_m", s.floor_element_m, "must not exceed the shorter room side")
        if self.user.height_m >= r.height_m:
            raise InputError("user.height_m", self.user.height_m, f"must be below the ceiling ({r.height_m} m)")
        if self.receiver.grid_spacing_m > min(r.length_m, r.width_m):
            raise InputError("receiver.grid_spacing_m", self.receiver.grid_spacing_m,
                             "must not exceed the shorter room side")
        if m.e_min_u > m.e_max_u:
            raise InputError("modes.e_min_u", m.e_min_u, f"must be <= modes.e_max_u = {m.e_max_u}")
        if m.e_min_e > m.e_max_e:
            raise InputError("modes.e_min_e", m.e_min_e, f"must be <= modes.e_max_e = {m.e_max_e}")
        if t.speed_min_m_s > t.speed_max_m_s:
            raise InputError("trajectory.speed_min_m_s", t.speed_min_m_s,
                             f"must be <= trajectory.speed_max_m_s = {t.speed_max_m_s}")
        if t.pause_min_s > t.pause_max_s:
            raise InputError("trajectory.pause_min_s", t.pause_min_s,
                             f"must be <= trajectory.pause_max_s = {t.pause_max_s}")
        side = r.length_m if t.door_wall in ("y0", "y1") else r.width_m
        if t.door_offset_m > side:
            raise InputError("trajectory.door_offset_m", t.door_offset_m, f"must lie on its wall, in [0, {side}] m")
        if t.kind == "csv" and not t.csv_path:
            raise InputError("trajectory.csv_path", t.csv_path, "kind='csv' needs a csv_path")
        self._fault_checks()
        return self

    def _fault_checks(self) -> None:
        """[faults] targets must exist (issue 10); start times are checked against the trajectory
        by :func:`isci.control.simulation.simulate`."""
        n_led = len(self.led_xy())
        n_pd = len(self.pd_xy())
        for k, fl in enumerate(self.faults):
            if fl.kind in AMBIENT_FAULT_KINDS:
                if fl.target is not None:
                    raise InputError(f"faults[{k}].target", fl.target, f"kind {fl.kind!r} takes no target")
            elif fl.target is None and fl.kind != "led_depreciation":
                raise InputError(f"faults[{k}].target", None, f"kind {fl.kind!r} needs a target index")
            if fl.csv_path is not None and fl.kind != "ambient_ramp":
                raise InputError(f"faults[{k}].csv_path", fl.csv_path, "only allowed with kind 'ambient_ramp'")
            if fl.target is None:
                continue
            n, what = (n_pd, "sensing PD") if fl.kind in PD_FAULT_KINDS else (n_led, "LED")
            if fl.target >= n:
                raise InputError(f"faults[{k}].target", fl.target, f"no {what} with this index (0..{n - 1})")

    def _check_inside(self, field: str, pts: list[tuple[float, float]], what: str = "position") -> None:
        L, W = self.room.length_m, self.room.width_m
        for k, p in enumerate(pts):
            x, y = p
            if not (math.isfinite(x) and math.isfinite(y)) or not (0 <= x <= L and 0 <= y <= W):
                raise InputError(f"{field}[{k}]", (x, y),
                                 f"{what} must lie inside the room [0, {L}] x [0, {W}] m")

    # ------------------------------------------------------------------ resolved quantities
    def led_xy(self) -> np.ndarray:
        """LED ceiling positions, shape (M, 2), m. Random layouts are drawn from ``leds.seed``."""
        led = self.leds
        if led.layout == "explicit":
            return np.asarray(led.positions_m, dtype=float).reshape(-1, 2)
        rng = np.random.default_rng(led.seed)
        lo = led.wall_margin_m
        hi = np.array([self.room.length_m, self.room.width_m]) - lo
        return lo + rng.random((int(led.count), 2)) * (hi - lo)

    def pd_xy(self) -> np.ndarray:
        """Sensing-PD ceiling positions, shape (N, 2), m."""
        s = self.sensing
        if s.pd_layout == "explicit":
            return np.asarray(s.pd_positions_m, dtype=float).reshape(-1, 2)
        return self.led_xy() + np.asarray(s.pd_offset_m, dtype=float)

    def rng(self, stream: str) -> np.random.Generator:
        """Independent generator for a named stream (``"noise"``, ``"trajectory"``, ...).

        Derived as ``SeedSequence([seed, crc32(stream)])`` so that streams do not
        overlap and adding a stream never changes another.
        """
        import zlib

        return np.random.default_rng(np.random.SeedSequence([self.seed, zlib.crc32(stream.encode())]))

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict:
        """Plain nested dict of the fields as written (None values dropped, TOML-ready)."""
        return _drop_none(self.model_dump(mode="json"))

    def to_toml(self, path: str | Path | None = None) -> str:
        """Serialise to TOML; also write ``path`` when given. Loading it gives an equal scenario."""
        import tomli_w

        text = tomli_w.dumps(self.to_dict())
        if path is not None:
            Path(path).write_text(text)
        return text

    def with_overrides(self, overrides: dict[str, Any]) -> "Scenario":
        """A new validated scenario with dotted-name overrides (``{"sensing.floor_element_m": 0.2}``)."""
        data = self.to_dict()
        for dotted, value in overrides.items():
            node = data
            parts = dotted.split(".")
            for p in parts[:-1]:
                if p not in node or not isinstance(node[p], dict):
                    if p not in type(self).model_fields and node is data:
                        raise InputError(dotted, value, "unknown scenario field")
                    node = node.setdefault(p, {})
                else:
                    node = node[p]
            node[parts[-1]] = value
        return scenario_from_dict(data)

    def units(self) -> dict[str, str]:
        """Map of every dotted field name to its unit."""
        out: dict[str, str] = {}
        for sec_name, sec_field in type(self).model_fields.items():
            sec_cls = sec_field.annotation
            if isinstance(sec_cls, type) and issubclass(sec_cls, BaseModel):
                for fname, f in sec_cls.model_fields.items():
                    extra = f.json_schema_extra or {}
                    out[f"{sec_name}.{fname}"] = extra.get("unit", "-")  # type: ignore[union-attr]
            else:
                extra = sec_field.json_schema_extra or {}
                out[sec_name] = extra.get("unit", "-")  # type: ignore[union-attr]
        return out


def _drop_none(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _drop_none(v) for k, v in d.items() if v is not None}
    if isinstance(d, list):
        return [_drop_none(v) for v in d]
    return d


_PYDANTIC_RULES = {
    "extra_forbidden": "unknown key",
    "missing": "is required",
}


def _translate(err: ValidationError) -> InputError:
    e = err.errors()[0]
    loc = ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in e["loc"]).replace(".[", "[")
    rule = _PYDANTIC_RULES.get(e["type"], e["msg"].replace("Input should be", "must be"))
    value = e.get("input")
    if isinstance(value, dict):
        value = "{...}"
    return InputError(loc or "scenario", value, rule)


def scenario_from_dict(data: dict) -> Scenario:
    """Validate a nested dict (as parsed from TOML) into a :class:`Scenario`."""
    try:
        return Scenario.model_validate(copy.deepcopy(data))
    except ValidationError as err:
        raise _translate(err) from None


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load and validate a scenario file; ``None`` gives the embedded paper scenario."""
    if path is None:
        return default_scenario()
    p = Path(path)
    if not p.is_file():
        raise InputError("scenario", str(path), "file not found")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as err:
        raise InputError("scenario", str(path), f"malformed TOML: {err}") from None
    except UnicodeDecodeError:
        raise InputError("scenario", str(path), "not a UTF-8 text file") from None
    return scenario_from_dict(data)


def default_scenario_text() -> str:
    """TOML text of the embedded paper scenario."""
    return resources.files("isci").joinpath("data", DEFAULT_SCENARIO_NAME).read_text()


def default_scenario() -> Scenario:
    """The embedded paper scenario (``isci/data/paper.toml``)."""
    return scenario_from_dict(tomllib.loads(default_scenario_text()))
