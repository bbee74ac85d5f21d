"""Receiver noise and SNR (paper Eqs. SNR, shot, thermal; Komine & Nakagawa 2004).

    SNR = (R P_r)^2 / (sigma_shot^2 + sigma_thermal^2)
    sigma_shot^2    = 2 q R P_r B + 2 q I_B I_2 B
    sigma_thermal^2 = 8 pi k T_k / G_ol * C_pd A I_2 B^2
                      + 16 pi^2 k T_k Gamma / g_m * C_pd^2 A^2 I_3 B^3

``C_pd`` is a capacitance per unit area; following Komine (112 pF/cm^2 with A = 1 cm^2) the
product ``C_pd * A`` is the PD's total capacitance in farads, so A is taken in cm^2 when
C_pd is per cm^2. Here C_pd is stored in pF/cm^2 and A in m^2; :meth:`NoiseParams.capacitance_f`
forms the total capacitance ``C_pd[pF/cm^2] * 1e-12 * A[m^2] * 1e4`` in F.

The paper's "shot-limited" simplification drops the constant terms (background shot noise
and thermal noise), leaving ``SNR = R P_r / (2 q B)`` - linear in P_r.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

__all__ = [
    "Q_E",
    "K_B",
    "NoiseParams",
    "shot_variance",
    "thermal_variance",
    "constant_variance",
    "snr",
    "snr_db",
    "db_to_linear",
    "required_received_power",
    "chi2_sf",
    "chi2_isf",
]

Q_E = 1.602176634e-19  #: elementary charge, C (exact, SI 2019)
K_B = 1.380649e-23  #: Boltzmann constant, J/K (exact, SI 2019)

NoiseModel = Literal["full", "shot-limited"]


@dataclass(frozen=True)
class NoiseParams:
    """Constants of the receiver noise model (Komine & Nakagawa 2004, Table I).

    Attributes
    ----------
    responsivity_a_per_w : float
        PD responsivity R, A/W.
    area_m2 : float
        PD area A, m^2.
    bandwidth_hz : float
        Noise bandwidth B, Hz.
    background_current_a : float
        Background current I_B, A.
    i2, i3 : float
        Noise bandwidth factors I_2, I_3.
    temperature_k : float
        Absolute temperature T_k, K.
    open_loop_gain : float
        Open-loop voltage gain G_ol.
    capacitance_pf_per_cm2 : float
        Fixed capacitance per unit area C_pd, pF/cm^2.
    fet_noise_factor : float
        FET channel noise factor Gamma.
    fet_transconductance_s : float
        FET transconductance g_m, S.
    model : {"full", "shot-limited"}
        Which SNR expression :func:`snr` uses by default.
    """

    responsivity_a_per_w: float = 0.53
    area_m2: float = 1e-4
    bandwidth_hz: float = 100e6
    background_current_a: float = 5100e-6
    i2: float = 0.562
    i3: float = 0.0868
    temperature_k: float = 295.0
    open_loop_gain: float = 10.0
    capacitance_pf_per_cm2: float = 112.0
    fet_noise_factor: float = 1.5
    fet_transconductance_s: float = 0.030
    model: NoiseModel = "full"

    @property
    def capacitance_f(self) -> float:
        """Total PD capacitance ``C_pd * A``, F (A converted to cm^2)."""
        return self.capacitance_pf_per_cm2 * 1e-12 * self.area_m2 * 1e4

    def with_model(self, model: NoiseModel) -> "NoiseParams":
        return replace(self, model=model)

    @classmethod
    def from_scenario(cls, sc) -> "NoiseParams":
        """Communication-receiver noise of a :class:`isci.scenario.Scenario`."""
        n, r = sc.noise, sc.receiver
        return cls(
            responsivity_a_per_w=r.responsivity_a_per_w,
            area_m2=r.area_m2,
            bandwidth_hz=n.bandwidth_hz,
            background_current_a=n.background_current_a,
            i2=n.i2,
            i3=n.i3,
            temperature_k=n.temperature_k,
            open_loop_gain=n.open_loop_gain,
            capacitance_pf_per_cm2=n.pd_capacitance_pf_per_cm2,
            fet_noise_factor=n.fet_noise_factor,
            fet_transconductance_s=n.fet_transconductance_s,
            model=n.model,
        )

    @classmethod
    def sensing_from_scenario(cls, sc) -> "NoiseParams":
        """Sensing-PD noise: the same circuit constants, the sensing PD's area and
        responsivity, at ``sensing.sensing_bandwidth_hz``; always the full model (a
        sensing measurement has no "high-SNR" simplification)."""
        base = cls.from_scenario(sc)
        s = sc.sensing
        return replace(
            base,
            responsivity_a_per_w=s.responsivity_a_per_w,
            area_m2=s.area_m2,
            bandwidth_hz=s.sensing_bandwidth_hz,
            model="full",
        )


def shot_variance(pr_w, p: NoiseParams, include_background: bool = True):
    """Shot-noise variance ``2 q R P_r B + 2 q I_B I_2 B`` (paper Eq. shot), A^2.

    Parameters
    ----------
    pr_w : array_like
        Received optical power P_r, W.
    p : NoiseParams
    include_background : bool, default True
        Include the background-current term ``2 q I_B I_2 B``.
    """
    pr = np.asarray(pr_w, dtype=float)
    var = 2.0 * Q_E * p.responsivity_a_per_w * pr * p.bandwidth_hz
    if include_background:
        var = var + 2.0 * Q_E * p.background_current_a * p.i2 * p.bandwidth_hz
    return var


def thermal_variance(p: NoiseParams) -> float:
    """Thermal-noise variance: feedback-resistor plus FET channel noise (paper Eq. thermal), A^2."""
    B = p.bandwidth_hz
    c = p.capacitance_f
    feedback = 8.0 * np.pi * K_B * p.temperature_k / p.open_loop_gain * c * p.i2 * B**2
    fet = 16.0 * np.pi**2 * K_B * p.temperature_k * p.fet_noise_factor / p.fet_transconductance_s * c**2 * p.i3 * B**3
    return float(feedback + fet)


def constant_variance(p: NoiseParams, model: NoiseModel | None = None) -> float:
    """Signal-independent part of the noise variance, A^2: ``2 q I_B I_2 B + sigma_thermal^2``
    for the full model, 0 for the shot-limited simplification."""
    model = model or p.model
    if model == "shot-limited":
        return 0.0
    return float(2.0 * Q_E * p.background_current_a * p.i2 * p.bandwidth_hz + thermal_variance(p))


def snr(pr_w, p: NoiseParams, model: NoiseModel | None = None):
    """Electrical SNR (linear) of received optical power ``pr_w`` (W), paper Eq. SNR.

    ``model="shot-limited"`` gives the paper's simplification ``R P_r / (2 q B)``.
    Zero received power gives SNR 0.
    """
    model = model or p.model
    pr = np.asarray(pr_w, dtype=float)
    R, B = p.responsivity_a_per_w, p.bandwidth_hz
    if model == "shot-limited":
        return R * pr / (2.0 * Q_E * B)
    signal = (R * pr) ** 2
    noise = 2.0 * Q_E * R * pr * B + constant_variance(p, "full")
    return signal / noise


def snr_db(snr_linear):
    """``10 log10(SNR)``, dB (-inf for 0)."""
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(np.asarray(snr_linear, dtype=float))


def db_to_linear(x_db):
    """``10^(x/10)``."""
    return np.power(10.0, np.asarray(x_db, dtype=float) / 10.0)


def required_received_power(snr_linear, p: NoiseParams, model: NoiseModel | None = None):
    """Smallest received power whose SNR reaches ``snr_linear`` (inverse of :func:`snr`), W.

    SNR is increasing in P_r, so ``SNR(P_r) >= Lambda`` is equivalent to ``P_r >= P*``.
    Shot-limited: ``P* = 2 q B Lambda / R``. Full model: ``R^2 P^2 = Lambda (2 q R B P + c0)``
    has the positive root

        P* = [2 q R B Lambda + sqrt((2 q R B Lambda)^2 + 4 R^2 Lambda c0)] / (2 R^2),

    with c0 = :func:`constant_variance`. Hence an SNR constraint stays linear in the LED powers.
    """
    model = model or p.model
    lam = np.asarray(snr_linear, dtype=float)
    R, B = p.responsivity_a_per_w, p.bandwidth_hz
    b = 2.0 * Q_E * R * B * lam
    if model == "shot-limited":
        return b / R**2
    c0 = constant_variance(p, "full")
    return (b + np.sqrt(b * b + 4.0 * R**2 * lam * c0)) / (2.0 * R**2)


# ---------------------------------------------------------------------------- detection thresholds
def chi2_sf(x: float, df: int) -> float:
    """Survival function ``P(X > x)`` of a chi-square variable with integer ``df`` >= 1 degrees of freedom.

    Closed form (Abramowitz & Stegun 26.4.4-26.4.5): with ``y = x / 2``,
    even ``df = 2n``: ``e^-y sum_{i<n} y^i / i!``; odd ``df = 2n + 1``:
    ``erfc(sqrt y) + e^-y sum_{i<n} y^(i+1/2) / Gamma(i + 3/2)``. All terms are positive, so the
    sum is accurate to a few ulps.
    """
    import math

    k = int(df)
    if k != df or k < 1:
        raise ValueError("df must be a positive integer")
    if x <= 0.0:
        return 1.0
    y = 0.5 * x
    if k % 2 == 0:
        term, total = 1.0, 1.0
        for i in range(1, k // 2):
            term *= y / i
            total += term
        return math.exp(-y) * total
    total = math.erfc(math.sqrt(y))
    term = math.sqrt(y) / math.gamma(1.5)  # y^(1/2) / Gamma(3/2)
    acc = 0.0
    for i in range(k // 2):
        if i:
            term *= y / (i + 0.5)
        acc += term
    return total + math.exp(-y) * acc


def chi2_isf(df: int, alpha: float) -> float:
    """Inverse survival function: ``x`` with ``P(X > x) = alpha`` for chi-square ``df`` (integer).

    The presence-detection threshold ``chi2.isf(alpha, F)`` of the localiser (same argument
    order as :func:`scipy.special.chdtri`, which it replaces so that the closed loop does not
    import SciPy's special functions). Newton's method on ``ln P(X > x)`` from the
    Wilson-Hilferty start, to full double precision (agrees with ``chdtri`` to ~1e-14 relative).
    """
    import math

    k = int(df)
    a = float(alpha)
    if k != df or k < 1:
        raise ValueError("df must be a positive integer")
    if not 0.0 < a < 1.0:
        raise ValueError("alpha must lie in (0, 1)")
    # Wilson-Hilferty start: z = Phi^-1(1 - alpha) by a few Newton steps on erfc
    z = math.sqrt(-2.0 * math.log(min(a, 1.0 - a)))
    z = z if a < 0.5 else -z
    for _ in range(50):
        f = 0.5 * math.erfc(z / math.sqrt(2.0)) - a
        dz = f / (math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi))
        z += dz
        if abs(dz) <= 1e-15 * max(1.0, abs(z)):
            break
    c = 2.0 / (9.0 * k)
    x = max(k * (1.0 - c + z * math.sqrt(c)) ** 3, 1e-3)
    lg = math.lgamma(0.5 * k)
    upper = a < 0.5  # solve on the tail that is small: P(X > x) = alpha, or P(X <= x) = 1 - alpha
    la = math.log(a) if upper else math.log1p(-a)
    for _ in range(100):
        q = chi2_sf(x, k) if upper else _chi2_cdf(x, k)
        # d/dx ln Q = -pdf / Q (d/dx ln P = pdf / P),  pdf = x^(k/2-1) e^(-x/2) / (2^(k/2) Gamma(k/2))
        lpdf = (0.5 * k - 1.0) * math.log(x) - 0.5 * x - 0.5 * k * math.log(2.0) - lg
        step = (math.log(q) - la) * q / math.exp(lpdf) * (1.0 if upper else -1.0)
        x_new = x + step
        if x_new <= 0.0:
            x_new = 0.5 * x
        if abs(x_new - x) <= 4e-16 * x:
            return x_new
        x = x_new
    return x


def _chi2_cdf(x: float, df: int) -> float:
    """``P(X <= x)`` for chi-square ``df``: the lower regularized gamma series
    ``y^s e^-y sum_n y^n / Gamma(s + n + 1)``, ``s = df/2``, ``y = x/2`` (accurate where it is small)."""
    import math

    s, y = 0.5 * df, 0.5 * x
    if y <= 0.0:
        return 0.0
    term = math.exp(s * math.log(y) - y - math.lgamma(s + 1.0))
    total = term
    n = 1
    while term > 1e-17 * total and n < 10_000:
        term *= y / (s + n)
        total += term
        n += 1
    return min(total, 1.0)
