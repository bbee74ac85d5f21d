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
import json
import math
import os
import tomllib
import warnings
import typing
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import (BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator,
                      model_validator)

from .errors import InputError
from .inputs import check_input_file, read_track_csv

__all__ = [
    "Scenario",
    "load_scenario",
    "default_scenario",
    "scenario_from_dict",
    "DEFAULT_SCENARIO_NAME",
    "apply_overrides",
    "parse_assignment",
    "resolve_base",
    "check_input_file",
    "PartialScenarioWarning",
]

DEFAULT_SCENARIO_NAME = "paper.toml"


# ---- physical ranges shared by several fields (issue 9; docs/scenario.md states each rule)
MAX_ROOM_M = 1000.0            # an indoor space: at most 1 km per side (the memory guard bounds the grid)
MAX_LEDS = 1000                # luminaires (and sensing PDs) per scenario
MAX_SEED = 2**64 - 1           # seeds are unsigned 64-bit integers
MAX_LAMBERTIAN_ORDER = 5000.0  # m of a semi-angle of about 1 deg (semi_angle_deg >= 1)
ORDER_SNAP_ULPS = 4  #: a computed Lambertian order within this many ulps of an integer is that integer


def snap_order(m: float) -> float:
    """The Lambertian order ``m`` snapped to the nearest integer when within ``ORDER_SNAP_ULPS`` ulps.

    ``-ln 2 / ln cos(60 deg)`` evaluates to 1.0000000000000002 in binary floating point
    (``cos(pi/3)`` is not exactly 1/2), although the exact value is 1; snapping it restores the
    ``m == 1`` fast paths (``cos^1`` without a power) and changes every result by < 1e-15
    relative. Orders further than a few ulps from an integer are returned unchanged.
    """
    r = round(m)
    return float(r) if r >= 1 and abs(m - r) <= ORDER_SNAP_ULPS * math.ulp(r) else float(m)
MAX_LED_POWER_W = 1e4          # optical power of one luminaire, W
MAX_EFFICACY_LM_PER_W = 683.0  # luminous efficacy of radiation cannot exceed 683 lm/W (555 nm)
MAX_RESPONSIVITY = 10.0        # A/W; a PIN diode stays below ~1 A/W, an APD's gain included
MAX_LUX = 1e6                  # illuminance bounds, lx (direct sunlight is ~1e5 lx)
MIN_SNR_DB, MAX_SNR_DB = -100.0, 200.0  # SNR threshold range, dB
MIN_DT_S = 1e-3                # simulation time step, s
MAX_DURATION_S = 1e6           # any duration of the trajectory (11.6 days), s
MIN_SPEED_M_S, MAX_SPEED_M_S = 0.01, 10.0  # walking speeds, m/s
TINY = 1e-30                   # nonzero magnitudes below this are rejected in every float field

#: top-level ``base`` values: start from the embedded paper scenario, or from the built-in defaults
BASES = ("paper", "none")


def _f(default: Any, unit: str, doc: str, **constraints: Any) -> Any:
    """A pydantic ``Field`` with its unit recorded in the JSON schema."""
    return Field(default, description=doc, json_schema_extra={"unit": unit}, **constraints)


class _Strict(BaseModel):
    # Validation rules that apply to every section, present and future (issue 9):
    # strict types (no bool or string where a number is meant, no float where an int is meant;
    # an int literal is accepted for a float field) and finite numbers only. Scenario dicts are
    # validated as the JSON document they serialise to (scenario_from_dict), so a TOML array is
    # accepted for a tuple field.
    # The sections' own validators are built on first use (defer_build): a scenario is validated
    # by Scenario's validator, which holds every section's schema; building each section's
    # validator at import as well cost ~8 ms of CPU per CLI run (interleaved, loaded machine; issue 13).
    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False, strict=True,
                              allow_inf_nan=False, defer_build=True)

    @field_validator("*", mode="after")
    @classmethod
    def _not_vanishingly_small(cls, v: Any, info: ValidationInfo) -> Any:
        """No physical quantity of a scenario lies between 0 and 1e-30 in magnitude (such values,
        e.g. 1e-131 lx, are typing accidents that solvers reject); 0 itself is allowed where
        the field's range allows it. Lengths and positions (unit m) are exempt: there a
        vanishing value just means 0, and the geometry rules and resource guards apply."""
        f = cls.model_fields.get(info.field_name or "")
        if f is not None and (f.json_schema_extra or {}).get("unit") == "m":  # type: ignore[union-attr]
            return v
        vals = v if isinstance(v, (list, tuple)) else [v]
        flat = [x for p in vals for x in (p if isinstance(p, (list, tuple)) else [p])]
        for x in flat:
            if isinstance(x, float) and x != 0.0 and abs(x) < TINY:
                raise ValueError(f"must be 0 or at least {TINY:g} in magnitude")
        return v


class Room(_Strict):
    """Rectangular room: floor ``[0, length_m] x [0, width_m]``, ceiling at ``height_m``.

    The receiving (desk) plane is given either by its height above the floor or by its
    distance ``h`` below the ceiling (paper Sec. IV: h = 2.15 m, i.e. desk at 0.85 m).
    """

    length_m: float = _f(5.0, "m", "room extent along x (paper Sec. IV)", gt=0, le=MAX_ROOM_M)
    width_m: float = _f(5.0, "m", "room extent along y (paper Sec. IV)", gt=0, le=MAX_ROOM_M)
    height_m: float = _f(3.0, "m", "floor-to-ceiling height (paper Sec. IV)", gt=0, le=100)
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
    positions_m: list[tuple[float, float]] | None = _f(None, "m", "explicit ceiling (x, y) positions",
                                                       max_length=MAX_LEDS)
    count: int | None = _f(8, "-", "number of LEDs for layout='random' (paper: M = 8)", ge=1,
                            le=MAX_LEDS)
    seed: int = _f(0, "-", "seed of the random layout", ge=0, le=MAX_SEED)
    wall_margin_m: float = _f(0.0, "m", "random layout keeps LEDs this far from every wall", ge=0)
    semi_angle_deg: float | None = _f(
        None, "deg", "semi-angle at half power Phi_1/2 (paper: 60 deg -> m = 1)", ge=1, lt=90
    )
    lambertian_order: float | None = _f(None, "-", "Lambertian order m; alternative to semi_angle_deg", gt=0,
                                            le=MAX_LAMBERTIAN_ORDER)
    p_min_w: float = _f(10.0, "W", "minimum optical power per LED (paper Sec. IV-B)", ge=0, le=MAX_LED_POWER_W)
    p_max_w: float = _f(80.0, "W", "maximum optical power per LED (paper Sec. IV-B)", gt=0, le=MAX_LED_POWER_W)
    p_fixed_w: float = _f(
        45.2, "W", "'normal' power of the non-adaptive baseline (paper: 361.60 W / 8)", ge=0, le=MAX_LED_POWER_W
    )
    eta_lm_per_w: float | None = _f(
        None,
        "lm/W",
        "luminous efficacy: flux per optical watt (choice: 114.7 lm/W from Komine 2004's 36.5 cd/W, m = 1)",
        gt=0,
        le=MAX_EFFICACY_LM_PER_W,
    )
    intensity_cd_per_w: float | None = _f(
        None, "cd/W", "centre luminous intensity per optical watt; alternative to eta_lm_per_w", gt=0,
        le=MAX_EFFICACY_LM_PER_W * (MAX_LAMBERTIAN_ORDER + 1) / (2 * math.pi)
    )
    # ---- luminaire photometry (issue 12)
    photometry_file: str | None = _f(
        None, "-", "IES LM-63-2002 (.ies) or EULUMDAT (.ldt) intensity distribution; relative to the scenario "
        "file's folder; None: Lambertian of order m (docs/photometry.md)"
    )
    tilt_deg: float = _f(0.0, "deg", "tilt of every luminaire's photometric axis away from the nadir", ge=0, le=90)
    tilt_azimuth_deg: float = _f(
        0.0, "deg", "world azimuth (from +x, counter-clockwise seen from above) the axis tilts towards", ge=-360, le=360
    )
    rotation_deg: float = _f(
        0.0, "deg", "spin of the luminaire's C0 plane about the vertical, before the tilt", ge=-360, le=360
    )

    @property
    def m(self) -> float:
        """Lambertian order m = -ln 2 / ln cos(Phi_1/2) (paper, after Eq. 1)."""
        if self.lambertian_order is not None:
            return float(self.lambertian_order)
        phi = math.radians(self.semi_angle_deg if self.semi_angle_deg is not None else 60.0)
        return snap_order(-math.log(2.0) / math.log(math.cos(phi)))

    @property
    def intensity_per_watt_cd(self) -> float:
        """Centre luminous intensity per optical watt, I(0)/P = (m+1)/(2 pi) eta, cd/W (Eq. 3)."""
        if self.intensity_cd_per_w is not None:
            return float(self.intensity_cd_per_w)
        eta = self.eta_lm_per_w if self.eta_lm_per_w is not None else 114.7
        return (self.m + 1.0) / (2.0 * math.pi) * eta


class Receiver(_Strict):
    """Communication photodiodes on the receiving plane, facing up (paper Eq. 1-2)."""

    area_m2: float = _f(1e-4, "m^2", "detector area A_c (Komine 2004: 1 cm^2)", gt=0, le=1)
    fov_deg: float = _f(90.0, "deg", "field of view Psi_c (paper simplification: 90 deg)", ge=1, le=90)
    refractive_index: float = _f(1.5, "-", "concentrator refractive index n (Komine 2004)", ge=1, le=5)
    filter_gain: float = _f(1.0, "-", "optical filter gain T_s (paper: 1)", gt=0, le=1)
    responsivity_a_per_w: float = _f(0.53, "A/W", "PD responsivity R (Komine 2004)", gt=0, le=MAX_RESPONSIVITY)
    grid_spacing_m: float = _f(0.05, "m", "spacing of the receiving-plane points (cell centres)", gt=0)


class Noise(_Strict):
    """Receiver noise, Komine & Nakagawa 2004 (paper Eqs. SNR, shot, thermal)."""

    model: Literal["full", "shot-limited"] = _f(
        "shot-limited", "-", "'full' shot+thermal or the paper's 'shot-limited' simplification"
    )
    bandwidth_hz: float = _f(100e6, "Hz", "noise bandwidth B (Komine 2004: 100 Mb/s)", gt=0, le=1e12)
    background_current_a: float = _f(5100e-6, "A", "background current I_B (Komine 2004)", ge=0, le=1)
    i2: float = _f(0.562, "-", "noise bandwidth factor I_2 (Komine 2004)", gt=0, le=10)
    i3: float = _f(0.0868, "-", "noise bandwidth factor I_3 (Komine 2004)", gt=0, le=10)
    temperature_k: float = _f(295.0, "K", "absolute temperature T_k (Komine 2004)", gt=0, le=1000)
    open_loop_gain: float = _f(10.0, "-", "open-loop voltage gain G_ol (Komine 2004)", gt=0, le=1e9)
    pd_capacitance_pf_per_cm2: float = _f(
        112.0, "pF/cm^2", "fixed PD capacitance per unit area C_pd (Komine 2004)", ge=0, le=1e9
    )
    fet_noise_factor: float = _f(1.5, "-", "FET channel noise factor Gamma (Komine 2004)", gt=0, le=100)
    fet_transconductance_s: float = _f(0.030, "S", "FET transconductance g_m (Komine 2004: 30 mS)", gt=0, le=1e3)


class Sensing(_Strict):
    """Ceiling sensing photodiodes and the floor model of the NLOS channel (paper Sec. II-B)."""

    pd_layout: Literal["per-led", "explicit"] = _f("per-led", "-", "one PD per LED at an offset, or explicit")
    pd_offset_m: tuple[float, float] = _f(
        (0.1, 0.0), "m", "offset of each PD from its LED for pd_layout='per-led' (choice: 0.1 m)"
    )
    pd_positions_m: list[tuple[float, float]] | None = _f(None, "m", "explicit ceiling (x, y) PD positions",
                                                          max_length=MAX_LEDS)
    area_m2: float = _f(1e-4, "m^2", "sensing PD area A_s (choice: 1 cm^2)", gt=0, le=1)
    fov_deg: float = _f(60.0, "deg", "sensing PD field of view Psi_s (choice: 60 deg)", ge=1, le=90)
    refractive_index: float = _f(1.5, "-", "sensing concentrator refractive index", ge=1, le=5)
    filter_gain: float = _f(1.0, "-", "sensing optical filter gain", gt=0, le=1)
    responsivity_a_per_w: float = _f(0.53, "A/W", "sensing PD responsivity", gt=0, le=MAX_RESPONSIVITY)
    floor_element_m: float = _f(0.10, "m", "side of the square floor elements (= candidate grid)", gt=0)
    floor_reflectivity: float = _f(0.54, "-", "floor reflectivity rho_k (choice: pinewood, owcsimpy)", ge=0, le=1)
    occlusion: Literal["shadow", "footprint"] = _f(
        "shadow", "-", "floor paths removed by the body: its 'footprint' only, or also its 'shadow'"
    )
    sensing_bandwidth_hz: float = _f(1e3, "Hz", "bandwidth of the sensing measurement", gt=0, le=1e12)
    relative_noise: float = _f(0.0, "-", "extra relative noise (std / signal) for model-mismatch studies", ge=0, le=100)
    features: Literal["aggregate", "per-led"] = _f(
        "aggregate", "-", "'aggregate': N features (paper); 'per-led': M x N with per-LED pilots"
    )
    refine: Literal["none", "quadratic", "weighted"] = _f(
        "none", "-", "sub-grid refinement of the estimate ('none' is the paper's argmin)"
    )
    false_alarm_rate: float = _f(1e-3, "-", "presence detector false-alarm probability per sample", gt=0, lt=1)
    reference_samples: int = _f(
        1000, "-", "samples averaged for the empty-room reference P(t0)", ge=1, le=10**12
    )
    max_occupants: int = _f(
        4, "-", "largest number of occupants the multi-occupant estimator considers (issue 11)", ge=1, le=16
    )


class User(_Strict):
    """The person: a standing cuboid of reflecting patches (paper Eqs. 5-7; owcsimpy sizes)."""

    width_m: float = _f(0.40, "m", "body extent along x", gt=0, le=MAX_ROOM_M)
    depth_m: float = _f(0.25, "m", "body extent along y", gt=0, le=MAX_ROOM_M)
    height_m: float = _f(1.70, "m", "body height", gt=0, le=100)
    reflectivity: float = _f(0.61, "-", "clothing reflectivity rho_u (owcsimpy shirt)", ge=0, le=1)
    patch_m: float = _f(0.05, "m", "largest side of a body patch", gt=0, le=100)


class Modes(_Strict):
    """Bounds of the lighting modes (paper Sec. III and IV-B)."""

    e_min_u: float = _f(300.0, "lx", "uniformity-mode minimum illuminance (ISO office range)", ge=0, le=MAX_LUX)
    e_max_u: float = _f(1500.0, "lx", "uniformity-mode maximum illuminance", gt=0, le=MAX_LUX)
    e_min_e: float = _f(800.0, "lx", "enhanced-mode minimum illuminance (500 lx above)", ge=0, le=MAX_LUX)
    e_max_e: float = _f(2000.0, "lx", "enhanced-mode maximum illuminance", gt=0, le=MAX_LUX)
    snr_threshold_db: float | None = _f(
        None,
        "dB",
        "enhanced-mode SNR threshold Lambda_th; default: the SNR equivalent to snr_threshold_equiv_lx "
        "in the shot-limited model",
        ge=MIN_SNR_DB,
        le=MAX_SNR_DB,
    )
    snr_threshold_equiv_lx: float = _f(
        1500.0, "lx", "illuminance whose shot-limited SNR is the default threshold (choice)", gt=0, le=MAX_LUX
    )
    uniformity_objective: Literal["snr_db_variance", "linear_snr_variance"] = _f(
        "snr_db_variance", "-",
        "uniformity-mode objective: variance of the SNR in dB over I (the reported metric; SCP from the "
        "QP, never worse) or the paper's QP on the linear SNR (issue 9, docs/optimisation.md)",
    )


class Trajectory(_Strict):
    """User trajectory of the closed-loop simulation (paper Sec. IV-C)."""

    kind: Literal["representative", "rwp", "csv"] = _f("representative", "-", "trajectory generator")
    dt_s: float = _f(0.1, "s", "time step", ge=MIN_DT_S, le=MAX_DURATION_S)
    walk_speed_m_s: float = _f(0.5, "m/s", "walking speed of the representative trajectory", ge=MIN_SPEED_M_S,
                              le=MAX_SPEED_M_S)
    door_wall: Literal["x0", "x1", "y0", "y1"] = _f("y0", "-", "wall with the door (x0 is x = 0, ...)")
    door_offset_m: float = _f(2.5, "m", "door position along its wall", ge=0, le=MAX_ROOM_M)
    empty_before_s: float = _f(2.0, "s", "empty room before the person enters", ge=0, le=MAX_DURATION_S)
    wander_s: float = _f(20.0, "s", "random walk in the non-activity area of I before the dwell", ge=0,
                        le=MAX_DURATION_S)
    dwell_s: float = _f(30.0, "s", "stationary focused work inside W", ge=0, le=MAX_DURATION_S)
    wander_back_s: float = _f(15.0, "s", "random walk in the non-activity area after the dwell", ge=0,
                             le=MAX_DURATION_S)
    empty_after_s: float = _f(2.0, "s", "empty room after the person leaves", ge=0, le=MAX_DURATION_S)
    region_clearance_m: float = _f(
        0.2, "m", "representative walk: least distance of the wander from the MIC and the MEC edge (choice)", ge=0,
        le=MAX_ROOM_M
    )
    speed_min_m_s: float = _f(0.3, "m/s", "random waypoint minimum speed (EURASIP JWCN 2018)", ge=MIN_SPEED_M_S,
                               le=MAX_SPEED_M_S)
    speed_max_m_s: float = _f(0.7, "m/s", "random waypoint maximum speed", ge=MIN_SPEED_M_S, le=MAX_SPEED_M_S)
    pause_min_s: float = _f(2.0, "s", "random waypoint minimum pause", ge=0, le=MAX_DURATION_S)
    pause_max_s: float = _f(10.0, "s", "random waypoint maximum pause", ge=0, le=MAX_DURATION_S)
    duration_s: float = _f(300.0, "s", "random waypoint total duration", gt=0, le=MAX_DURATION_S)
    visits: int = _f(2, "-", "random waypoint: entries through the door", ge=1, le=10_000)
    absence_s: float = _f(10.0, "s", "random waypoint: time outside between visits", ge=0, le=MAX_DURATION_S)
    csv_path: str | None = _f(None, "-", "t,x,y file for kind='csv' (empty x,y: nobody in the room)")


# ---- [surfaces] / [reflections] (issue 12)
class Surfaces(_Strict):
    """Reflectivities of the room surfaces, each an ideal diffuse (Lambertian) reflector.

    Defaults: ceiling 0.8 and walls 0.6 (typical office finishes: white ceiling 0.7-0.9,
    light walls 0.5-0.8; CIBSE Code for Lighting / EN 12464-1 recommended ranges); floor =
    ``sensing.floor_reflectivity`` (0.54, the paper scenario's sensing floor) so that the
    illumination and the sensing models see the same floor. Per-wall values override ``walls``.
    """

    floor: float | None = _f(None, "-", "floor reflectivity; None: sensing.floor_reflectivity (0.54)", ge=0, le=1)
    ceiling: float = _f(0.8, "-", "ceiling reflectivity (white ceiling, 0.7-0.9)", ge=0, le=1)
    walls: float = _f(0.6, "-", "reflectivity of every wall (light walls, 0.5-0.8)", ge=0, le=1)
    x0: float | None = _f(None, "-", "wall x = 0 (overrides walls)", ge=0, le=1)
    x1: float | None = _f(None, "-", "wall x = length_m (overrides walls)", ge=0, le=1)
    y0: float | None = _f(None, "-", "wall y = 0 (overrides walls)", ge=0, le=1)
    y1: float | None = _f(None, "-", "wall y = width_m (overrides walls)", ge=0, le=1)


class Reflections(_Strict):
    """Multi-bounce light from the room surfaces (radiosity; docs/reflections.md).

    ``model = "none"``: line of sight only (the paper); ``"first"``: one bounce off every
    surface; ``"all"``: every bounce (``bounces = K`` truncates at K).
    """

    model: Literal["none", "first", "all"] = _f("none", "-", "'none' LOS only, 'first' one bounce, 'all' bounces")
    bounces: int | None = _f(None, "-", "with model='all': number of bounces K; None: all (to tolerance)", ge=1, le=10000)
    patch_m: float = _f(0.1, "m", "largest side of a surface patch", gt=0, le=10)
    tolerance: float = _f(1e-10, "-", "model='all': relative size of the neglected tail", gt=0, le=1e-3)
    emission_order: int = _f(6, "-", "Gauss-Legendre points per patch side for the LED -> patch flux", ge=1, le=16)
    pd_order: int = _f(6, "-", "Gauss-Legendre points per patch side for FOV-limited receivers", ge=1, le=16)
    time_patch_m: float = _f(0.25, "m", "patch side of the time-resolved channel (isci channel)", gt=0, le=10)
    time_bin_s: float = _f(0.5e-9, "s", "bin width of the impulse response", gt=0, le=1e-7)
    channel_bounces: int = _f(3, "-", "bounces in the impulse response of isci channel", ge=1, le=10)
    map_spacing_m: float = _f(0.5, "m", "spacing of the delay-spread map of isci channel", gt=0, le=10)
    sensing_patch_m: float = _f(0.25, "m", "patch side of the body's second-order reflection terms (sensing)",
                                gt=0, le=10)


# ---- [occupants] (issue 11)
class Occupants(_Strict):
    """Several occupants: walkers, sitting posture, tracker, multi-occupant control and metrics."""

    walkers: int = _f(3, "-", "number of walkers of the generated multi-occupant trajectory", ge=1, le=16)
    kind: Literal["rwp", "csv"] = _f("rwp", "-", "'rwp' random-waypoint walkers or a 'csv' of t,id,x,y rows")
    csv_path: str | None = _f(None, "-", "t,id,x,y[,posture] file for kind='csv' (one row per person present)")
    seeds: list[int] | None = _f(None, "-", "per-walker seeds (default: streams 'walker<k>' of the scenario seed)")
    duration_s: float = _f(600.0, "s", "length of the multi-occupant trajectory", gt=0, le=86400)
    dt_s: float = _f(0.5, "s", "time step of the multi-occupant simulation", gt=0, le=60)
    enter_window_s: float = _f(60.0, "s", "walkers enter through the door at uniform times in [0, this]", ge=0)
    stay_min_s: float = _f(240.0, "s", "least time a walker stays before leaving through the door", ge=0)
    speed_m_s: float = _f(0.6, "m/s", "walking speed", gt=0, le=3)
    pause_max_s: float = _f(10.0, "s", "largest pause at a waypoint (uniform in [0, this])", ge=0, le=3600)
    sit_probability: float = _f(0.5, "-", "probability that a waypoint is a desk where the walker sits", ge=0, le=1)
    sit_min_s: float = _f(30.0, "s", "least sitting dwell at a desk", ge=0, le=86400)
    sit_max_s: float = _f(120.0, "s", "largest sitting dwell at a desk", ge=0, le=86400)
    desks_m: list[tuple[float, float]] | None = _f(
        None, "m", "desk positions (x, y) where walkers sit (default: 4 desks around the activity area)")
    sit_width_m: float = _f(0.45, "m", "seated body extent along x (lower and wider than standing)", gt=0, le=2)
    sit_depth_m: float = _f(0.60, "m", "seated body extent along y (knees, chair)", gt=0, le=2)
    sit_height_m: float = _f(1.30, "m", "seated body height (head above the floor)", gt=0, le=2.5)
    control: Literal["union", "personal"] = _f(
        "union", "-", "multi-occupant mode: 'union' of the paper's region constraints or 'personal' zones")
    region_margin_m: float = _f(
        0.15, "m", "union mode: an estimate this close to a region edge calls for both regions' bounds", ge=0, le=2)
    zone_radius_m: float = _f(0.5, "m", "personal zone: radius of the task disc around each occupant", gt=0, le=5)
    zone_band_m: float = _f(0.5, "m", "personal zone: width of the surround band (EN 12464-1: >= 0.5 m)", ge=0,
                            le=5)
    zone_task_lx: float = _f(500.0, "lx", "personal zone: task illuminance (EN 12464-1 office)", gt=0, le=5000)
    zone_surround_lx: float = _f(300.0, "lx", "personal zone: surround level, one EN 12464-1 step below the task",
                                 ge=0, le=5000)
    zone_background_lx: float = _f(100.0, "lx", "personal zone: background (EN 12464-1: 1/3 of the surround)",
                                   ge=0, le=5000)
    zone_max_lx: float = _f(1500.0, "lx", "personal zone: upper illuminance bound in the task disc", gt=0,
                            le=10000)
    zone_vlc: bool = _f(False, "-", "personal zone: occupants use VLC (the SNR threshold holds in the task disc)")
    gate_m: float = _f(1.0, "m", "tracker: largest distance of an estimate from a track's prediction", gt=0, le=10)
    confirm_hits: int = _f(2, "-", "tracker: consecutive hits that confirm a new track", ge=1, le=100)
    delete_misses: int = _f(3, "-", "tracker: consecutive misses that delete a track", ge=1, le=1000)
    gospa_c_m: float = _f(1.0, "m", "GOSPA cut-off distance c", gt=0, le=100)
    gospa_p: float = _f(2.0, "-", "GOSPA order p (alpha = 2)", ge=1, le=10)

    @model_validator(mode="after")
    def _occupant_checks(self) -> "Occupants":
        if self.sit_min_s > self.sit_max_s:
            raise InputError("occupants.sit_min_s", self.sit_min_s, f"must be <= occupants.sit_max_s = {self.sit_max_s}")
        if not self.zone_background_lx <= self.zone_surround_lx <= self.zone_task_lx:
            raise InputError("occupants.zone_surround_lx", self.zone_surround_lx,
                             "must satisfy zone_background_lx <= zone_surround_lx <= zone_task_lx")
        if self.zone_task_lx > self.zone_max_lx:
            raise InputError("occupants.zone_task_lx", self.zone_task_lx, f"must be <= zone_max_lx = {self.zone_max_lx}")
        if self.seeds is not None:
            if len(self.seeds) != self.walkers:
                raise InputError("occupants.seeds", self.seeds, f"must list one seed per walker ({self.walkers})")
            if any(s < 0 for s in self.seeds):
                raise InputError("occupants.seeds", self.seeds, "seeds must be >= 0")
        if self.kind == "csv" and not self.csv_path:
            raise InputError("occupants.csv_path", self.csv_path, "kind='csv' needs a csv_path")
        return self



# ---- [office] (issue 13)
class Office(_Strict):
    """An open-plan floor for the working-day study (``isci day``, docs/building.md).

    Luminaires and sensing PDs are the ``[leds]`` / ``[sensing]`` of the scenario (a ceiling
    grid in ``examples/office.toml``); this section adds what a floor has beyond a room:
    desks (rectangles on the floor, ``[x0, y0, x1, y1]`` in m, one person each), a meeting
    area, a door, the occupancy schedule and the parameters of the four strategies compared.
    Every distribution parameter is a *choice* unless its doc names a source.
    """

    desks_m: list[tuple[float, float, float, float]] = _f(
        [], "m", "desk rectangles [x0, y0, x1, y1] on the floor (one occupant each)")
    meeting_area_m: tuple[float, float, float, float] = _f(
        (0.0, 0.0, 1.0, 1.0), "m", "meeting-area rectangle [x0, y0, x1, y1]; attendees sit inside it")
    door_m: tuple[float, float] = _f((0.0, 0.0), "m", "door position (x, y), on a wall")
    occupants: int = _f(30, "-", "people in the schedule (at most one per desk)", ge=0, le=10000)
    duration_s: float = _f(36000.0, "s", "length of the simulated working day (10 h)", gt=0, le=86400)
    step_s: float = _f(1.0, "s", "time step of the schedule and the controllers", gt=0, le=60)
    walk_speed_m_s: float = _f(1.2, "m/s", "walking speed (choice: typical indoor pedestrian speed)",
                               gt=0, le=3)
    arrival_mean_s: float = _f(3600.0, "s", "mean arrival time after the day starts (choice)", ge=0, le=86400)
    arrival_sd_s: float = _f(1800.0, "s", "std of the arrival time, normal (choice)", ge=0, le=86400)
    stay_mean_s: float = _f(30600.0, "s", "mean time from arrival to departure, normal (choice: 8.5 h)",
                            gt=0, le=86400)
    stay_sd_s: float = _f(1800.0, "s", "std of the stay, normal (choice)", ge=0, le=86400)
    lunch_mean_s: float = _f(16200.0, "s", "mean lunch start after the day starts, normal (choice: 4.5 h)",
                             ge=0, le=86400)
    lunch_sd_s: float = _f(1200.0, "s", "std of the lunch start (choice)", ge=0, le=86400)
    lunch_min_s: float = _f(1800.0, "s", "shortest lunch, uniform (choice)", ge=0, le=86400)
    lunch_max_s: float = _f(3600.0, "s", "longest lunch, uniform (choice)", ge=0, le=86400)
    lunch_away_prob: float = _f(0.8, "-", "probability of lunch off the floor (else at the desk; choice)",
                                ge=0, le=1)
    break_rate_per_h: float = _f(1.0, "1/h", "short breaks off the floor, Poisson rate (choice)", ge=0, le=60)
    break_mean_s: float = _f(300.0, "s", "mean break length, exponential (choice)", gt=0, le=86400)
    meetings: int = _f(6, "-", "meetings in the day, start uniform in the stay window (choice)", ge=0, le=1000)
    meeting_min_people: int = _f(4, "-", "fewest attendees of a meeting (choice)", ge=1, le=1000)
    meeting_max_people: int = _f(8, "-", "most attendees of a meeting (choice)", ge=1, le=1000)
    meeting_s: float = _f(3600.0, "s", "meeting length (choice)", gt=0, le=86400)
    task_lx: float = _f(500.0, "lx", "task level (EN 12464-1 offices: 500 lx)", gt=0, le=1e5)
    surround_lx: float = _f(300.0, "lx", "immediate surround, one EN 12464-1 step lower (500 -> 300 lx)",
                            ge=0, le=1e5)
    background_lx: float = _f(100.0, "lx", "background, >= 1/3 of the surround (EN 12464-1)", ge=0, le=1e5)
    task_radius_m: float = _f(0.9, "m", "personal task disc around an occupant (choice: covers a 1.6 x 0.8 m desk)",
                              gt=0, le=10)
    surround_width_m: float = _f(0.5, "m", "immediate-surround band (EN 12464-1: at least 0.5 m)", ge=0, le=10)
    background_width_m: float = _f(3.0, "m", "background band (EN 12464-1: at least 3 m)", ge=0, le=30)
    design_wall_band_m: float = _f(0.5, "m", "wall band left out of the design area (EN 12464-1 practice)",
                                   ge=0, le=10)
    zone_nx: int = _f(3, "-", "luminaires per occupancy zone along x (zones of 4-8 are common)", ge=1, le=100)
    zone_ny: int = _f(2, "-", "luminaires per occupancy zone along y", ge=1, le=100)
    hold_s: float = _f(900.0, "s", "vacancy hold of the zone detectors (15 min, standards.md)", ge=0, le=86400)
    resolve_move_m: float = _f(0.5, "m", "re-solve the personal zones when someone moved this far (choice)",
                               gt=0, le=10)
    circulation_lx: float = _f(100.0, "lx", "personal zones: level around a person walking (choice: a corridor level)",
                               ge=0, le=1e5)
    still_speed_m_s: float = _f(0.2, "m/s", "personal zones: slower than this between two steps is not walking (choice)",
                                gt=0, le=10)
    move_cost: float = _f(0.5, "W/W", "personal-zone LP: cost per watt changed since the last solve (choice)",
                          ge=0, le=100)
    cut_rel: float = _f(0.001, "-", "drop a luminaire's contribution below this fraction of the point's largest",
                        ge=0, lt=1)
    view_radius_m: float = _f(6.0, "m", "luminaires an occupant sees: within this horizontal distance (choice)",
                              gt=0, le=1000)
    visible_step_frac: float = _f(0.1, "-", "a power step >= this fraction of p_max_w is a visible switch (choice)",
                                  gt=0, le=1)
    # sensing of the occupants (issue 13, must-hold 1; docs/building.md "Sensing that scales")
    sensing: Literal["oracle", "estimated"] = _f(
        "oracle", "-", "occupancy input of the light-sensing strategies: the schedule's true positions ('oracle') "
        "or the positions the tiled fingerprint tables estimate from simulated PD changes ('estimated')")
    cell_m: float = _f(2.0, "m", "sensing-table cell side (choice: the luminaire pitch, so cells repeat)",
                       gt=0, le=100)
    table_halo_m: float = _f(3.0, "m", "floor kept around a cell for its removed floor paths (measured: 1.5 % "
                             "change error against 7 m)", ge=0, le=100)
    led_reach_m: float = _f(8.0, "m", "luminaires within this distance of a cell enter its table (measured: "
                            "4 % change error against 12 m)", gt=0, le=1000)
    pd_reach_m: float = _f(3.0, "m", "PDs within this distance of a cell are its features (choice)", gt=0, le=1000)
    sensing_model_rel: float = _f(0.05, "-", "estimator: each PD's noise std widened by this fraction of its measured "
                                  "change, the tables' model error (measured: 4 % reach + 1.5 % halo)", ge=0, le=1)
    sensing_recheck_steps: int = _f(30, "-", "estimator: a cell whose residual stays above threshold unchanged is "
                                    "searched again once this many steps passed without a search of it (a "
                                    "persistent misfit is retried; 0: at every step)", ge=0, le=100000)
    # the tracks between the estimator and the controller (issue 13, must-hold 1; docs/building.md)
    track_gate_m: float = _f(2.0, "m", "tracker: an estimate within this distance of a track's prediction may "
                             "continue it (walking 1.2 m/s at 1 s plus the estimate's jitter)", gt=0, le=100)
    track_confirm_steps: int = _f(3, "-", "tracker: consecutive hits that confirm a new track (a birth the "
                                  "controller sees; shorter-lived phantoms never reach it)", ge=1, le=1000)
    track_delete_steps: int = _f(5, "-", "tracker: consecutive misses that end a confirmed track (it coasts "
                                 "meanwhile)", ge=1, le=1000)
    track_deadband_m: float = _f(0.3, "m", "the position the controller sees follows its track only once the track "
                                 "is farther than this from it (jitter within it moves no light)", ge=0, le=10)
    track_persist_steps: int = _f(2, "-", "... and only after the track has been beyond the deadband for this "
                                  "many consecutive steps (a one-step outlier moves no light)", ge=1, le=1000)

    @model_validator(mode="after")
    def _office_checks(self) -> "Office":
        for name in ("desks_m",):
            for k, d in enumerate(getattr(self, name)):
                if not all(math.isfinite(v) for v in d) or not (d[0] < d[2] and d[1] < d[3]):
                    raise InputError(f"office.{name}[{k}]", d, "must be finite [x0, y0, x1, y1] with x0 < x1, y0 < y1")
        a = self.meeting_area_m
        if not all(math.isfinite(v) for v in a) or not (a[0] < a[2] and a[1] < a[3]):
            raise InputError("office.meeting_area_m", a, "must be finite [x0, y0, x1, y1] with x0 < x1, y0 < y1")
        if not all(math.isfinite(v) for v in self.door_m):
            raise InputError("office.door_m", self.door_m, "must be finite")
        if self.occupants > len(self.desks_m):
            raise InputError("office.occupants", self.occupants,
                             f"more people than desks: at most {len(self.desks_m)} (one desk each)")
        if self.lunch_min_s > self.lunch_max_s:
            raise InputError("office.lunch_min_s", self.lunch_min_s, f"must be <= office.lunch_max_s = {self.lunch_max_s}")
        if self.meeting_min_people > self.meeting_max_people:
            raise InputError("office.meeting_min_people", self.meeting_min_people,
                             f"must be <= office.meeting_max_people = {self.meeting_max_people}")
        if self.step_s > self.duration_s:
            raise InputError("office.step_s", self.step_s, f"must be <= office.duration_s = {self.duration_s}")
        if self.surround_lx > self.task_lx:
            raise InputError("office.surround_lx", self.surround_lx, f"must be <= office.task_lx = {self.task_lx}")
        if self.background_lx > self.surround_lx:
            raise InputError("office.background_lx", self.background_lx,
                             f"must be <= office.surround_lx = {self.surround_lx}")
        return self

    def check_in_room(self, length_m: float, width_m: float) -> None:
        """Raise :class:`InputError` unless desks, meeting area and door lie on the floor."""
        def inside(x: float, y: float) -> bool:
            return 0 <= x <= length_m and 0 <= y <= width_m

        for k, d in enumerate(self.desks_m):
            if not (inside(d[0], d[1]) and inside(d[2], d[3])):
                raise InputError(f"office.desks_m[{k}]", d, f"desk must lie inside the room [0, {length_m}] x [0, {width_m}] m")
        a = self.meeting_area_m
        if not (inside(a[0], a[1]) and inside(a[2], a[3])):
            raise InputError("office.meeting_area_m", a, f"must lie inside the room [0, {length_m}] x [0, {width_m}] m")
        x, y = self.door_m
        on_wall = inside(x, y) and min(x, length_m - x, y, width_m - y) <= 1e-9
        if not on_wall:
            raise InputError("office.door_m", self.door_m, f"the door must lie on a wall of [0, {length_m}] x [0, {width_m}] m")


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
    led_gain_tracking: bool = _f(
        True, "-", "track the LEDs' output factors while a moving person is detected (slow LED depreciation or "
        "thermal drift while occupied, which the common-mode projection hides; docs/robustness.md)")
    common_mode: Literal["none", "uniform", "planar"] = _f(
        "planar", "-", "common-mode light changes rejected per step: none, uniform (1), planar (3 patterns)")
    health: bool = _f(True, "-", "per-PD health monitoring and exclusion of faulty PDs")
    health_window_s: float = _f(1.0, "s", "window of the readings' statistics of the health monitor", gt=0,
                                le=3600)
    health_threshold: float = _f(8.0, "-", "health tests' threshold in noise standard deviations", gt=0, le=1e3)
    led_monitor: bool = _f(True, "-", "detect LEDs that do not follow their command and re-solve the modes")


class Scenario(_Strict):
    """One complete ISCI scenario. Build with :func:`load_scenario` or :func:`default_scenario`."""

    model_config = ConfigDict(defer_build=False)  # built at import: every command validates one

    name: str = _f("scenario", "-", "short name")
    description: str = _f("", "-", "free text")
    seed: int = _f(0, "-", "root seed of noise and trajectories (see Scenario.rng)", ge=0, le=MAX_SEED)
    room: Room = Field(default_factory=Room)
    leds: LEDs = Field(default_factory=LEDs)
    receiver: Receiver = Field(default_factory=Receiver)
    noise: Noise = Field(default_factory=Noise)
    sensing: Sensing = Field(default_factory=Sensing)
    user: User = Field(default_factory=User)
    modes: Modes = Field(default_factory=Modes)
    trajectory: Trajectory = Field(default_factory=Trajectory)
    surfaces: Surfaces = Field(default_factory=Surfaces)
    reflections: Reflections = Field(default_factory=Reflections)
    occupants: Occupants = Field(default_factory=Occupants)
    office: Office | None = Field(None, description="open-plan floor of the working-day study (issue 13)")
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
        # ---- issue 9: the body fits in the room, the intensity is physical, the track file exists
        u, short = self.user, min(r.length_m, r.width_m)
        if max(u.width_m, u.depth_m) >= short:
            big = "user.width_m" if u.width_m >= u.depth_m else "user.depth_m"
            raise InputError(big, max(u.width_m, u.depth_m),
                             f"the body must fit in the room: width and depth below the shorter room side ({short} m)")
        if led.intensity_cd_per_w is not None:
            top = (led.m + 1.0) / (2.0 * math.pi) * MAX_EFFICACY_LM_PER_W
            if led.intensity_cd_per_w > top:
                raise InputError("leds.intensity_cd_per_w", led.intensity_cd_per_w,
                                 f"must be <= (m+1)/(2 pi) x 683 lm/W = {top:.6g} cd/W "
                                 "(no light source exceeds 683 lm per optical watt)")
        if t.kind == "csv":
            _check_track(t.csv_path, r.length_m, r.width_m)
        # ---- [leds] photometry (issue 12)
        if led.photometry_file is not None:
            if led.semi_angle_deg is not None or led.lambertian_order is not None:
                which = "leds.semi_angle_deg" if led.semi_angle_deg is not None else "leds.lambertian_order"
                raise InputError(which, led.semi_angle_deg if led.semi_angle_deg is not None else led.lambertian_order,
                                 "give a photometry_file or a Lambertian semi-angle/order, not both")
            if led.intensity_cd_per_w is not None:
                raise InputError("leds.intensity_cd_per_w", led.intensity_cd_per_w,
                                 "with a photometry_file give the efficacy eta_lm_per_w instead")
            if not Path(led.photometry_file).is_file():
                raise InputError("leds.photometry_file", led.photometry_file, "photometry file not found")
        # ---- [surfaces] / [reflections] (issue 12)
        rf = self.reflections
        if rf.bounces is not None and rf.model != "all":
            raise InputError("reflections.bounces", rf.bounces, "only with model='all' ('first' is one bounce)")
        short = min(r.length_m, r.width_m, r.height_m)
        for fname in ("patch_m", "time_patch_m", "map_spacing_m", "sensing_patch_m"):
            v = getattr(rf, fname)
            if v > short:
                raise InputError(f"reflections.{fname}", v, f"must not exceed the shortest room side ({short} m)")
        if rf.model == "all" and rf.bounces is None and min(self.surface_reflectivities().values()) >= 1:
            raise InputError("surfaces.walls", self.surfaces.walls,
                             "with every reflectivity 1 no light is ever absorbed: give reflections.bounces or a value < 1")
        self._occupant_cross_checks()
        if self.office is not None:  # issue 13
            self.office.check_in_room(r.length_m, r.width_m)
        self._fault_checks()
        return self

    def surface_reflectivities(self) -> dict[str, float]:
        """Reflectivity of each room face (floor, ceiling, x0, x1, y0, y1) as resolved (issue 12)."""
        s = self.surfaces
        out = {"floor": self.sensing.floor_reflectivity if s.floor is None else s.floor, "ceiling": s.ceiling}
        for w in ("x0", "x1", "y0", "y1"):
            v = getattr(s, w)
            out[w] = s.walls if v is None else v
        return {k: float(v) for k, v in out.items()}

    def _occupant_cross_checks(self) -> None:
        """[occupants] against the room (issue 11): walkers and desks must fit."""
        o, r, u = self.occupants, self.room, self.user
        if o.sit_height_m >= r.height_m:
            raise InputError("occupants.sit_height_m", o.sit_height_m, f"must be below the ceiling ({r.height_m} m)")
        # bodies need their footprint (with a 0.5 m aisle each) on the floor: a generous packing bound
        need = max(self.sensing.max_occupants, o.walkers) * (max(u.width_m, o.sit_width_m) + 0.5) * (
            max(u.depth_m, o.sit_depth_m) + 0.5)
        if need > r.length_m * r.width_m:
            raise InputError("occupants.walkers", o.walkers,
                             f"{max(self.sensing.max_occupants, o.walkers)} people (footprint + 0.5 m aisle each, "
                             f"{need:.1f} m^2) do not fit in the room ({r.length_m * r.width_m:.1f} m^2)")
        margin = 0.5 * max(u.width_m, u.depth_m, o.sit_width_m, o.sit_depth_m)
        if 2 * margin >= min(r.length_m, r.width_m):
            raise InputError("occupants.sit_width_m", o.sit_width_m, "a body does not fit between the walls")
        if o.desks_m is not None:
            for k, (x, y) in enumerate(o.desks_m):
                if not (math.isfinite(x) and math.isfinite(y)) or not (
                        margin <= x <= r.length_m - margin and margin <= y <= r.width_m - margin):
                    raise InputError(f"occupants.desks_m[{k}]", (x, y),
                                     f"a desk must leave a seated body inside the room (>= {margin} m from a wall)")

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
        """A new validated scenario with dotted-name overrides (``{"sensing.floor_element_m": 0.2}``).

        Rules as for :func:`load_scenario`'s ``overrides``: every name must be a field of the
        schema, ``None`` removes a field (back to its default), and setting one of two
        alternative fields (``leds.semi_angle_deg`` / ``leds.lambertian_order``, ...) drops the
        other unless it is set too.
        """
        return scenario_from_dict(apply_overrides(self.to_dict(), overrides))

    def units(self) -> dict[str, str]:
        """Map of every dotted field name to its unit.

        Optional sections (``office``) are listed by their fields like any other; the fields of
        a list of tables (``[[faults]]``) are named ``faults[].<field>``.
        """
        out: dict[str, str] = {}
        for sec_name, sec_field in type(self).model_fields.items():
            sec_cls, prefix = _annotation_model(sec_field.annotation), sec_name
            if sec_cls is None:
                extra = sec_field.json_schema_extra or {}
                out[sec_name] = extra.get("unit", "-")  # type: ignore[union-attr]
                continue
            if typing.get_origin(sec_field.annotation) is list:
                prefix = f"{sec_name}[]"
            for fname, f in sec_cls.model_fields.items():
                extra = f.json_schema_extra or {}
                out[f"{prefix}.{fname}"] = extra.get("unit", "-")  # type: ignore[union-attr]
        return out


def _annotation_model(annotation) -> type[BaseModel] | None:
    """The section model behind ``Model``, ``Model | None`` or ``list[Model]``, else None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    models = [a for a in typing.get_args(annotation) if isinstance(a, type) and issubclass(a, BaseModel)]
    return models[0] if len(models) == 1 else None


_TRACK_CACHE: dict = {}


def _check_track(path: str, length_m: float, width_m: float) -> None:
    """Read the track file once per (file version, room): every line obeys the rules of
    :func:`isci.inputs.read_track_csv`, so a bad track fails when the scenario is loaded."""
    p = check_input_file("trajectory.csv_path", path)
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns, length_m, width_m)
    if key in _TRACK_CACHE:
        return
    read_track_csv(p, _RoomBox(length_m, width_m))
    if len(_TRACK_CACHE) > 64:
        _TRACK_CACHE.clear()
    _TRACK_CACHE[key] = True


class _RoomBox:
    def __init__(self, length_m: float, width_m: float):
        self.length_m, self.width_m = length_m, width_m


def _drop_none(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _drop_none(v) for k, v in d.items() if v is not None}
    if isinstance(d, list):
        return [_drop_none(v) for v in d]
    return d


_PYDANTIC_RULES = {
    "extra_forbidden": "unknown key",
    "missing": "is required",
    "float_type": "must be a number (not a string, a boolean or an array)",
    "int_type": "must be an integer (not a float, a string or a boolean)",
    "finite_number": "must be a finite number",
    "string_type": "must be a string",
    "list_type": "must be an array",
    "tuple_type": "must be an array",
    "model_type": "must be a table (a [section])",
    "model_attributes_type": "must be a table (a [section])",
}


def _is_pair_field(parts) -> bool:
    """Does this location lie inside an (x, y) pair field (``leds.positions_m[k]``, ``pd_offset_m``)?"""
    names = [p for p in parts if isinstance(p, str)]
    return bool(names) and names[-1] in _PAIR_FIELDS


_PAIR_FIELDS = {"positions_m", "pd_positions_m", "pd_offset_m"}


def _translate(err: ValidationError) -> InputError:
    e = err.errors()[0]
    parts = list(e["loc"])
    t = e["type"]
    pair = (t in ("too_long", "too_short", "missing") and _is_pair_field(parts)
            and (isinstance(parts[-1], int) or parts[-1] == "pd_offset_m"))
    if pair and t == "missing":
        parts = parts[:-1]
    loc = ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in parts).replace(".[", "[")
    if pair:
        rule = "must be an (x, y) pair of numbers"
    elif t in ("too_long", "too_short"):
        ctx = e.get("ctx") or {}
        n = ctx.get("max_length") if t == "too_long" else ctx.get("min_length")
        rule = f"must have at {'most' if t == 'too_long' else 'least'} {n} items"
    else:
        rule = _PYDANTIC_RULES.get(t, e["msg"].replace("Input should be", "must be"))
        if t == "value_error" and rule.startswith("Value error, "):
            rule = rule[len("Value error, "):]
    value = e.get("input")
    if isinstance(value, dict):
        value = "{...}"
    elif isinstance(value, (list, tuple)) and len(value) > 4:
        value = "[...]"
    elif isinstance(value, str) and len(value) > 80:
        value = value[:77] + "..."
    return InputError(loc or "scenario", value, rule)


def _json_default(x: Any) -> Any:
    """JSON form of values a Python caller may pass (NumPy scalars/arrays, paths, dates)."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, (tuple, set)):
        return list(x)
    return str(x)  # dates, paths, ...: strings (rejected where a number is meant)


def scenario_from_dict(data: dict) -> Scenario:
    """Validate a nested dict (as parsed from TOML) into a :class:`Scenario`.

    The dict is validated as the JSON document it serialises to, in pydantic's strict mode:
    numbers must be numbers (an integer is accepted for a float field, a float is not for an
    integer field, booleans and strings never), every float finite, arrays accepted for (x, y)
    pairs. A top-level ``base`` (``"paper"`` / ``"none"``) is resolved first (:func:`resolve_base`).
    """
    if not isinstance(data, dict):
        raise InputError("scenario", type(data).__name__, "must be a table of sections")
    data = resolve_base(data)
    try:
        text = json.dumps(data, default=_json_default, allow_nan=True)
    except (TypeError, ValueError) as err:  # pragma: no cover - circular structures
        raise InputError("scenario", "{...}", f"not serialisable: {err}") from None
    try:
        return Scenario.model_validate_json(text)
    except ValidationError as err:
        raise _translate(err) from None


# ------------------------------------------------------------------ base scenario and overrides
#: pairs of alternative fields: a layer (file over base, or an override) that sets one of them
#: removes the other from the layer below, unless it sets both (then the "not both" rule fires)
ALTERNATIVES = {
    "room": [("receiver_height_m", "h_below_ceiling_m")],
    "leds": [("semi_angle_deg", "lambertian_order"), ("eta_lm_per_w", "intensity_cd_per_w")],
}


def _layer(lower: dict, upper: dict, path: str = "") -> dict:
    """``upper`` over ``lower``: sections merged key by key, every other value replaced whole."""
    out = copy.deepcopy(lower)
    for key, value in upper.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            sec = out[key]
            for a, b in ALTERNATIVES.get(key, []) if not path else []:
                if a in value and b not in value:
                    sec.pop(b, None)
                if b in value and a not in value:
                    sec.pop(a, None)
            if not path and key == "leds" and "photometry_file" in value:  # a photometry file replaces
                for k in ("semi_angle_deg", "lambertian_order", "intensity_cd_per_w"):  # the Lambertian model
                    if k not in value:
                        sec.pop(k, None)
            if not path and key == "leds" and value.get("layout") == "random" and "positions_m" not in value:
                sec.pop("positions_m", None)
            if not path and key == "sensing" and value.get("pd_layout") == "per-led" and "pd_positions_m" not in value:
                sec.pop("pd_positions_m", None)
            out[key] = _layer(sec, value, f"{path}{key}.")
        else:
            out[key] = copy.deepcopy(value)
    return out


def paper_dict() -> dict:
    """The embedded paper scenario as parsed TOML (a fresh copy)."""
    return tomllib.loads(default_scenario_text())


def resolve_base(data: dict) -> dict:
    """Resolve the top-level ``base`` of a scenario dict (the result has no ``base`` key).

    ``base = "paper"``: the file is layered over the embedded paper scenario (sections merged
    key by key; a file that sets one of two alternative fields, e.g. ``leds.lambertian_order``,
    drops the paper's ``semi_angle_deg``; ``leds.layout = "random"`` drops the paper's explicit
    positions). ``base = "none"`` or no ``base``: the built-in defaults fill what the file
    leaves out. See docs/scenario.md.
    """
    if "base" not in data:
        return data
    data = dict(data)
    base = data.pop("base")
    if not isinstance(base, str) or base not in BASES:
        raise InputError("base", base, "must be 'paper' (start from the embedded paper scenario) or 'none'")
    return _layer(paper_dict(), data) if base == "paper" else data


def _section_model(name: str):
    f = Scenario.model_fields.get(name)
    ann = f.annotation if f is not None else None
    if ann is not None and not isinstance(ann, type):  # an optional section, e.g. ``Office | None``
        args = [a for a in getattr(ann, "__args__", ()) if a is not type(None)]
        ann = args[0] if len(args) == 1 else None
    return ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None


def apply_overrides(data: dict, overrides: dict[str, Any] | None) -> dict:
    """A copy of the scenario dict ``data`` with dotted-name overrides applied (not validated).

    Every name must be a field of the schema (``"room.length_m"``, ``"seed"``); an unknown
    one raises :class:`InputError` naming it. ``None`` removes the field (its default
    applies). Alternative fields follow the rule of :func:`resolve_base`.
    """
    data = copy.deepcopy(data)
    if not overrides:
        return data
    if not isinstance(overrides, dict):
        raise InputError("overrides", overrides, "must be a mapping of dotted field names to values")
    layer: dict = {}
    removed: list[tuple[str, ...]] = []
    for dotted, value in overrides.items():
        parts = str(dotted).split(".") if isinstance(dotted, str) else [""]
        if any(not p for p in parts) or len(parts) > 2:
            raise InputError(str(dotted), value, "unknown scenario field (expected section.field or a top-level field)")
        if len(parts) == 1:
            name = parts[0]
            if name == "base":
                raise InputError("base", value, "set base in the scenario file, not as an override")
            if name not in Scenario.model_fields or _section_model(name) is not None:
                known = ", ".join(k for k in Scenario.model_fields if _section_model(k) is None)
                raise InputError(name, value, f"unknown scenario field (top-level fields: {known}; "
                                              "section fields are dotted, e.g. room.length_m)")
        else:
            sec, name = parts
            model = _section_model(sec)
            if model is None:
                known = ", ".join(k for k in Scenario.model_fields if _section_model(k) is not None)
                raise InputError(dotted, value, f"unknown scenario section {sec!r} (sections: {known})")
            if name not in model.model_fields:
                raise InputError(dotted, value, f"unknown scenario field: [{sec}] has no {name!r}")
        if value is None:
            removed.append(tuple(parts))
            continue
        node = layer
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    for parts in removed:
        node = data
        for p in parts[:-1]:
            node = node.get(p, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict):
            node.pop(parts[-1], None)
    return _layer(data, layer)


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse one ``NAME=VALUE`` (``--set`` on the command line) into ``(name, value)``.

    VALUE is read as a TOML value (``0.2``, ``8``, ``true``, ``"weighted"``, ``[[1, 2], [3, 4]]``);
    text that is not a TOML value is taken as a string (``refine=weighted``). The name is
    checked against the schema when the override is applied.
    """
    if not isinstance(text, str) or "=" not in text:
        raise InputError("--set", text, "expected NAME=VALUE with a dotted scenario field, e.g. sensing.refine=weighted")
    name, _, raw = text.partition("=")
    name, raw = name.strip(), raw.strip()
    if not name:
        raise InputError("--set", text, "NAME is empty (expected e.g. room.length_m=6)")
    if raw == "":
        raise InputError(name, raw, "VALUE is empty (expected a TOML value such as 0.2, 8, true or \"text\")")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return name, value


# ------------------------------------------------------------------ files
#: largest scenario file read, bytes (a scenario is a few kB; a larger file is not one)
MAX_SCENARIO_BYTES = 16 * 2**20


def read_text_file(field: str, path: str | os.PathLike, max_bytes: int = MAX_SCENARIO_BYTES) -> str:
    """Text of a UTF-8 file (a leading BOM is dropped), after :func:`check_input_file`."""
    p = check_input_file(field, path)
    size = p.stat().st_size
    if size > max_bytes:
        raise InputError(field, str(path), f"is {size} bytes; a scenario file is at most {max_bytes} bytes")
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise InputError(field, str(path), f"cannot be read ({err.strerror or err})") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputError(field, str(path), f"not a UTF-8 text file (byte {err.start})") from None


class PartialScenarioWarning(UserWarning):
    """A scenario file without ``base`` that leaves out sections of the paper scenario."""


def scenario_dict_from_file(path: str | os.PathLike) -> dict:
    """Parsed TOML of a scenario file (``base`` not yet resolved); one-line errors."""
    text = read_text_file("scenario", path)
    if "\x00" in text:
        raise InputError("scenario", str(path), "not a text file (contains NUL bytes)")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError("scenario", str(path), f"malformed TOML: {' '.join(str(err).split())}") from None


def load_scenario(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Scenario:
    """Load and validate a scenario file; ``None`` gives the embedded paper scenario.

    Parameters
    ----------
    path : str or Path, optional
        TOML scenario file (UTF-8, a BOM is accepted). A top-level ``base = "paper"`` layers
        the file over the embedded paper scenario; without ``base`` (or ``base = "none"``)
        the built-in defaults fill what the file leaves out (docs/scenario.md).
    overrides : dict, optional
        Dotted field names to values (``{"sensing.refine": "weighted"}``), applied after the
        base/file merge (:func:`apply_overrides`; ``isci --set``). The result is validated
        once; an unknown name raises :class:`InputError` naming it.

    Warns
    -----
    PartialScenarioWarning
        (after successful validation) when the file has no ``base`` and leaves out sections
        of the paper scenario: they take the built-in defaults, not the paper's values.
    """
    if path is None:
        data = paper_dict()
        missing: list[str] = []
    else:
        data = scenario_dict_from_file(path)
        _resolve_relative(data, Path(path).parent)  # file paths inside the file are relative to it
        paper = paper_dict()
        missing = [] if "base" in data else [k for k, v in paper.items() if isinstance(v, dict) and k not in data]
        data = resolve_base(data)
    sc = scenario_from_dict(apply_overrides(data, overrides))
    if missing:
        warnings.warn(PartialScenarioWarning(
            f"{path}: no 'base' and no [{'], ['.join(missing)}]: built-in defaults used there (not the paper "
            "scenario); add base = \"paper\" to start from the paper scenario or base = \"none\" to keep the defaults"),
            stacklevel=2)
    return sc


def _resolve_relative(data: dict, folder: Path) -> None:
    """Make file paths in the scenario absolute against the scenario file's folder (issue 12)."""
    leds = data.get("leds")
    if isinstance(leds, dict) and isinstance(leds.get("photometry_file"), str):
        f = Path(leds["photometry_file"]).expanduser()
        if not f.is_absolute():
            leds["photometry_file"] = str((folder / f).resolve())


def default_scenario_text() -> str:
    """TOML text of the embedded paper scenario.

    Read beside this module (the package data of a regular, editable or wheel install):
    ``importlib.resources`` would cost ~8 ms of imports on every CLI run (issue 13)."""
    return (Path(__file__).parent / "data" / DEFAULT_SCENARIO_NAME).read_text(encoding="utf-8")


def default_scenario() -> Scenario:
    """The embedded paper scenario (``isci/data/paper.toml``)."""
    return scenario_from_dict(paper_dict())
