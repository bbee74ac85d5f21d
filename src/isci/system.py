"""A scenario bound to its physics: grid, LOS matrices, regions and noise.

:class:`System` is the orchestrating layer between a validated :class:`~isci.scenario.Scenario`
and the pure functions of :mod:`isci.physics.channel`, :mod:`isci.physics.photometry`, :mod:`isci.physics.noise`,
:mod:`isci.geometry` and :mod:`isci.metrics`. It holds the (L, M) matrices once, so that any
power vector gives a received-power, illuminance or SNR map by one matrix product.

Memory: two float64 (L, M) matrices, e.g. 2 x 250,000 x 8 x 8 B = 32 MB at 0.01 m. When the
gain is proportional to the illuminance (Lambertian LEDs without photometry file and without
reflections, receiver FOV not limiting: ``H = kappa E`` exactly, see
:attr:`System.received_w_per_lx`) only the illuminance matrix is computed and stored, and
``gain`` is materialised (``kappa * illum_per_w``) on first access; ``received_power`` and the
optimisation layer use ``kappa`` directly, so ``isci evaluate`` on a 50 x 50 m floor with 400
LEDs at 0.1 m holds one 800 MB matrix instead of two.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np

from . import geometry, resources
from .errors import GeometryError
from .physics.channel import lambertian_factor, lambertian_factor_grid, los_constant, los_gain, matvec_cached
from .physics.luminaire import efficacy_lm_per_w, luminaire_from_scenario
from .metrics import region_metrics
from .physics.noise import NoiseParams, db_to_linear, required_received_power, snr, snr_db
from .physics.photometry import illuminance_per_watt
from .physics.radiosity import RoomLight
from .scenario import Scenario

__all__ = ["System", "shot_limited_snr_of_illuminance"]


def shot_limited_snr_of_illuminance(sc: Scenario, illuminance_lx: float) -> float:
    """Shot-limited SNR (linear) of a receiver on the plane whose illuminance is ``E``.

    With every LED facing down and the receiver facing up inside its FOV, the LOS gain
    (Eq. 1) and the illuminance per watt (Eq. 3) share the factor ``cos^m(phi) cos(psi) / d^2``:

        h_L / e = (m+1) A T_s g / (2 pi I(0)/P)  =: kappa   [W per (lx W)]

    so ``P_r = kappa E`` and ``SNR = R kappa E / (2 q B)`` (paper Sec. III simplification).
    With the paper defaults (A = 1 cm^2, n = 1.5, Psi = 90 deg, eta = 114.7 lm/W, R = 0.53 A/W,
    B = 100 MHz), 1500 lx gives kappa = A n^2 / eta = 1.962e-6 W/lx and SNR = 4.867e7 = 76.87 dB.
    """
    r, led = sc.receiver, sc.leds
    g = r.refractive_index**2 / math.sin(math.radians(r.fov_deg)) ** 2
    kappa = (led.m + 1.0) * r.area_m2 * r.filter_gain * g / (2.0 * math.pi * led.intensity_per_watt_cd)
    p = NoiseParams.from_scenario(sc)
    return float(snr(kappa * illuminance_lx, p, model="shot-limited"))


class System:
    """Everything the controller and the studies need about one scenario.

    Attributes
    ----------
    scenario : Scenario
    led_xyz : ndarray (M, 3)
        LED positions on the ceiling, m.
    pd_xyz : ndarray (N, 3)
        Sensing-PD positions on the ceiling, m.
    xs, ys : ndarray (nx,), (ny,)
        Grid coordinates of the receiving plane, m.
    xy : ndarray (L, 2)
        Grid points, row-major (``xy.reshape(ny, nx, 2)``), m.
    grid_shape : (ny, nx)
    rx_xyz : ndarray (L, 3)
        Grid points at the receiving-plane height, m.
    gain : ndarray (L, M)
        LOS channel gain (Eq. 1-2), dimensionless (a property; see ``received_w_per_lx``).
    received_w_per_lx : float or None
        ``kappa`` with ``gain = kappa * illum_per_w`` exactly (Lambertian, no reflections, FOV
        not limiting), W per lx; None otherwise.
    illum_per_w : ndarray (L, M)
        Illuminance per optical watt (Eq. 3), lx/W.
    regions : geometry.Regions
        Hull, MEC, MIC and areas.
    masks : dict of (L,) bool
        ``reference`` (room), ``receiving`` (I), ``activity`` (W).
    noise : NoiseParams
        Communication receiver noise; ``noise.model`` selects the SNR model.
    snr_threshold_db, snr_threshold_lin : float
        Enhanced-mode SNR threshold Lambda_th.
    """

    def __init__(self, scenario: Scenario):
        sc = scenario
        self.scenario = sc
        room = sc.room
        z_c = room.height_m
        self.led_xy = sc.led_xy()
        self.led_xyz = np.column_stack([self.led_xy, np.full(len(self.led_xy), z_c)])
        pd = sc.pd_xy()
        self.pd_xyz = np.column_stack([pd, np.full(len(pd), z_c)])
        self.regions = geometry.partition(self.led_xy, room.length_m, room.width_m)
        resources.check_grid(sc, len(self.led_xy))  # refuse before allocating (L, M) matrices
        self.xs, self.ys, self.xy = geometry.grid_points(room.length_m, room.width_m, sc.receiver.grid_spacing_m)
        self.grid_shape = (len(self.ys), len(self.xs))
        self.rx_xyz = np.column_stack([self.xy, np.full(len(self.xy), room.receiver_z_m)])
        r = sc.receiver
        m = sc.leds.m
        #: luminaire photometry (issue 12): None = the untilted Lambertian of order m (formulas unchanged)
        self.luminaire = luminaire_from_scenario(sc)
        self.eta_lm_per_w = efficacy_lm_per_w(sc)
        self._gain_los = None
        self._los_matrices()
        self.masks = self.regions.masks(self.xy)
        self._check_regions_sampled()
        self.noise = NoiseParams.from_scenario(sc)
        if sc.modes.snr_threshold_db is not None:
            self.snr_threshold_db = float(sc.modes.snr_threshold_db)
        else:
            self.snr_threshold_db = float(snr_db(shot_limited_snr_of_illuminance(sc, sc.modes.snr_threshold_equiv_lx)))
        self.snr_threshold_lin = float(db_to_linear(self.snr_threshold_db))
        self._add_reflections()

    def _los_matrices(self) -> None:
        """The LOS gain (Eq. 1-2) and illuminance per watt (Eq. 3) on the grid, geometry computed once.

        Lambertian LEDs (no photometry file): one pass of
        :func:`isci.physics.channel.lambertian_factor` ``F = cos^m(phi) cos(psi) / d^2`` gives
        ``illum_per_w = I(0)/P F``; when the FOV does not cut (``cos Psi_c - 1e-12 <= 0``, e.g. the
        paper's 90 deg) ``gain = (m+1) A T_s g / (2 pi) F = kappa illum_per_w`` with
        ``kappa = received_w_per_lx`` and the gain is not stored until asked for; otherwise the
        gain is a second pass with the FOV mask. With a luminaire both are computed as before.
        """
        sc = self.scenario
        r = sc.receiver
        m = sc.leds.m
        fov = math.radians(r.fov_deg)
        #: W received per lx (the gain per illuminance, ``H = kappa E``), or None when not proportional
        self.received_w_per_lx = None
        self._gain = None
        if self.luminaire is not None:
            self._gain = los_gain(self.led_xyz, self.rx_xyz, m, r.area_m2, fov, r.refractive_index, r.filter_gain,
                                  luminaire=self.luminaire)
            self.illum_per_w = self.illuminance_per_watt_at(self.rx_xyz)
            return
        i0 = float(sc.leds.intensity_per_watt_cd)
        c_los = los_constant(m, r.area_m2, fov, r.refractive_index, r.filter_gain)
        e = lambertian_factor_grid(self.led_xyz, self.xs, self.ys, sc.room.receiver_z_m, m)
        if math.cos(fov) - 1e-12 > 0:  # the FOV cuts: the gain has its own mask
            self._gain = lambertian_factor(self.led_xyz, self.rx_xyz, m, cos_fov=math.cos(fov))
            self._gain *= c_los
        elif i0 > 0:
            self.received_w_per_lx = c_los / i0
        else:
            self._gain = e * c_los
        e *= i0
        self.illum_per_w = e

    @property
    def gain(self) -> np.ndarray:
        """LOS (+ reflected) channel gain (L, M), W/W; materialised on first access when it is
        ``received_w_per_lx * illum_per_w``."""
        if self._gain is None:
            self._gain = self.illum_per_w * self.received_w_per_lx
        return self._gain

    @gain.setter
    def gain(self, value) -> None:
        self._gain = value

    def gain_rows(self, rows) -> np.ndarray:
        """``gain[rows]`` (rows: a boolean mask or indices) without forming the full gain matrix
        when it is ``received_w_per_lx * illum_per_w`` (the same values, entry by entry)."""
        if self._gain is None:
            out = self.illum_per_w[rows]
            out *= self.received_w_per_lx
            return out
        return self._gain[rows]

    @property
    def gain_los(self) -> np.ndarray:
        """The LOS part of :attr:`gain` (equal to it without reflections), W/W."""
        return self.gain if self._gain_los is None else self._gain_los

    def _add_reflections(self) -> None:
        """Reflections (issue 12, docs/reflections.md): with ``reflections.model != "none"`` the
        gain and illuminance matrices include the light reflected by the room surfaces
        (:class:`isci.physics.radiosity.RoomLight`); the LOS parts stay in ``gain_los`` and
        ``illum_per_w_los``. ``room_light`` is None without reflections (matrices unchanged)."""
        self.illum_per_w_los = self.illum_per_w
        self.room_light = None
        sc = self.scenario
        if sc.reflections.model == "none":
            return
        self._gain_los = self.gain
        self.received_w_per_lx = None
        r = sc.receiver
        rl = self.room_light = RoomLight(sc, self.led_xyz, self.luminaire)
        irr = rl.irradiance(self.rx_xyz)  # (L, M) W/m^2 per W, full hemisphere facing up
        self.illum_per_w_refl = self.eta_lm_per_w * irr  # lx/W (gray surfaces)
        fov = math.radians(r.fov_deg)
        irr_fov = irr if r.fov_deg >= 90.0 else rl.irradiance(self.rx_xyz, fov_rad=fov)
        g = r.refractive_index**2 / math.sin(fov) ** 2
        self.gain_refl = r.area_m2 * r.filter_gain * g * irr_fov  # W/W
        self.gain = self.gain_los + self.gain_refl
        self.illum_per_w = self.illum_per_w_los + self.illum_per_w_refl

    def illuminance_per_watt_at(self, rx_xyz) -> np.ndarray:
        """Horizontal illuminance per optical watt at points ``rx_xyz`` (P, 3), (P, M) lx/W (Eq. 3,
        or the scenario's luminaire photometry)."""
        sc = self.scenario
        e = illuminance_per_watt(self.led_xyz, rx_xyz, sc.leds.m, sc.leds.intensity_per_watt_cd,
                                 luminaire=self.luminaire, eta_lm_per_w=self.eta_lm_per_w)
        rl = getattr(self, "room_light", None)  # issue 12: + the reflected light (exact, per point)
        if rl is not None:
            e = e + self.eta_lm_per_w * rl.irradiance(np.asarray(rx_xyz, float).reshape(-1, 3))
        return e

    def _check_regions_sampled(self) -> None:
        """The activity area W must hold at least one grid point, else every statement about
        W (the enhanced mode's constraints, its statistics) would be vacuous."""
        n_w = int(np.count_nonzero(self.masks["activity"]))
        if n_w == 0:
            mic = self.regions.mic
            s = self.scenario.receiver.grid_spacing_m
            raise GeometryError("receiver.grid_spacing_m", s,
                                f"the activity area W (MIC radius {mic.radius:.3g} m at ({mic.center[0]:.3f}, "
                                f"{mic.center[1]:.3f}) m) holds no point of the {self.grid_shape[1]} x "
                                f"{self.grid_shape[0]} grid: use a finer grid (spacing below the MIC diameter) "
                                "or spread the LEDs so that their hull has a larger inscribed circle")

    def check_resources(self, sensing: bool = True, trajectory: bool = True) -> None:
        """Refuse now (one-line :class:`InputError`) what later stages could not allocate.

        The grid is checked when the System is built; this adds the fingerprint table
        (``sensing.floor_element_m``, ``user.patch_m``) and the trajectory
        (``trajectory.dt_s`` and the durations), so a command can fail before it creates any
        output (:mod:`isci.resources`).
        """
        if sensing:
            resources.check_table(self.scenario, self.n_leds, len(self.pd_xyz))
        if trajectory:
            resources.check_trajectory(self.scenario)

    # ------------------------------------------------------------------ sizes
    @property
    def n_leds(self) -> int:
        return len(self.led_xyz)

    @property
    def n_points(self) -> int:
        return len(self.xy)

    @cached_property
    def required_received_power_w(self) -> float:
        """Received power at which the SNR reaches Lambda_th under the scenario's noise model, W."""
        return float(required_received_power(self.snr_threshold_lin, self.noise))

    # ------------------------------------------------------------------ maps
    def baseline_powers(self) -> np.ndarray:
        """Every LED at ``leds.p_fixed_w`` (the non-adaptive system), W."""
        return np.full(self.n_leds, self.scenario.leds.p_fixed_w)

    def _p(self, powers_w) -> np.ndarray:
        p = np.asarray(powers_w, dtype=float).reshape(-1)
        if p.shape != (self.n_leds,):
            raise ValueError(f"power vector must have {self.n_leds} entries, got {p.shape}")
        return p

    def received_power(self, powers_w) -> np.ndarray:
        """Received optical power at every grid point ``P_r = H p``, W, shape (L,)."""
        p = self._p(powers_w)
        if self._gain is None:  # H = kappa E: one product with the stored matrix
            return self.received_w_per_lx * matvec_cached(self.illum_per_w, p)
        return matvec_cached(self._gain, p).copy()

    def illuminance(self, powers_w) -> np.ndarray:
        """Illuminance at every grid point, lx, shape (L,) (the products with the (L, M) matrix
        are memoised for the last few power vectors: :func:`isci.physics.channel.matvec_cached`)."""
        return matvec_cached(self.illum_per_w, self._p(powers_w)).copy()

    def snr(self, powers_w, model=None) -> np.ndarray:
        """Linear SNR at every grid point under the scenario's noise model (or ``model``)."""
        return snr(self.received_power(powers_w), self.noise, model)

    def region_metrics(self, powers_w) -> dict:
        """REGION statistics (see :func:`isci.metrics.region_stats`) for the three regions."""
        p = self._p(powers_w)
        if self._gain is None:  # H = kappa E: one product serves both maps (the same values as below)
            e = matvec_cached(self.illum_per_w, p)
            return region_metrics(snr(self.received_w_per_lx * e, self.noise), e, self.masks)
        return region_metrics(self.snr(p), self.illuminance(p), self.masks)

    # ------------------------------------------------------------------ JSON sections
    def geometry_dict(self) -> dict:
        """The JSON "geometry" section: hull, MEC, MIC and exact region areas."""
        return self.regions.to_dict()

    def baseline_dict(self) -> dict:
        """The JSON "baseline" section: every LED at p_fixed_w."""
        p = self.baseline_powers()
        return {"powers_w": p.tolist(), "total_power_w": float(p.sum()), "regions": self.region_metrics(p)}

    def resolved_scenario(self) -> dict:
        """The JSON "scenario" section: every field as resolved, LED/PD positions explicit,
        derived quantities and a map of units (``units``: dotted field -> unit)."""
        sc = self.scenario
        d = sc.to_dict()
        d["leds"]["positions_m"] = self.led_xy.tolist()
        d["sensing"]["pd_positions_m"] = self.pd_xyz[:, :2].tolist()
        d["derived"] = {
            "lambertian_order": sc.leds.m,
            "intensity_cd_per_w": sc.leds.intensity_per_watt_cd,
            "receiver_z_m": sc.room.receiver_z_m,
            "h_m": sc.room.h_m,
            "grid_nx": self.grid_shape[1],
            "grid_ny": self.grid_shape[0],
            "grid_dx_m": sc.room.length_m / self.grid_shape[1],
            "grid_dy_m": sc.room.width_m / self.grid_shape[0],
            "snr_threshold_db": self.snr_threshold_db,
            "required_received_power_w": self.required_received_power_w,
        }
        units = sc.units()
        units.update({
            "derived.lambertian_order": "-", "derived.intensity_cd_per_w": "cd/W", "derived.receiver_z_m": "m",
            "derived.h_m": "m", "derived.grid_nx": "-", "derived.grid_ny": "-", "derived.grid_dx_m": "m",
            "derived.grid_dy_m": "m", "derived.snr_threshold_db": "dB", "derived.required_received_power_w": "W",
        })
        if self.room_light is not None:  # issue 12: the reflectivities as resolved, and the solve
            rl = self.room_light
            d["derived"]["surface_reflectivities"] = sc.surface_reflectivities()
            d["derived"]["reflection_patches"] = int(rl.surfaces.n)
            d["derived"]["reflection_bounces"] = int(rl.result.iterations)
            units.update({f"derived.surface_reflectivities.{k}": "-" for k in sc.surface_reflectivities()})
            units.update({"derived.reflection_patches": "-", "derived.reflection_bounces": "-"})
        d["units"] = units
        return d

    def evaluate_dict(self) -> dict:
        """The foundation sections of ``isci evaluate``: scenario, geometry, baseline."""
        return {"scenario": self.resolved_scenario(), "geometry": self.geometry_dict(), "baseline": self.baseline_dict()}
