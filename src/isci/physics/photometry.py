"""Illuminance from Lambertian luminaires (paper Eq. 3, after Komine & Nakagawa 2004).

    E_{l,i} = I_i(0) cos^m(phi) cos(psi) / d^2,    I_i(0) = (m+1)/(2 pi) * eta * P_i,

in lux for a horizontal, upward-facing surface. Everything here is per optical watt, so
an illuminance map for any power vector p is one matrix product ``E = e @ p``.
"""

from __future__ import annotations

import numpy as np

from .channel import _pair_vectors, geometry_cosines, lambertian_factor

__all__ = ["center_intensity_per_watt", "illuminance_per_watt"]


def center_intensity_per_watt(m, eta_lm_per_w):
    """Centre luminous intensity per optical watt, ``I(0)/P = (m+1) eta / (2 pi)``, cd/W (Eq. 3)."""
    return (np.asarray(m, dtype=float) + 1.0) * eta_lm_per_w / (2.0 * np.pi)


def illuminance_per_watt(tx_xyz, rx_xyz, m, intensity_cd_per_w, tx_normal=(0.0, 0.0, -1.0), rx_normal=(0.0, 0.0, 1.0),
                         luminaire=None, eta_lm_per_w=None):
    """Horizontal illuminance per watt of optical power, paper Eq. 3.

    Parameters
    ----------
    tx_xyz : array_like, shape (M, 3)
        Luminaire positions, m.
    rx_xyz : array_like, shape (L, 3)
        Points of the surface, m.
    m : float
        Lambertian order.
    intensity_cd_per_w : float
        Centre luminous intensity per optical watt I(0)/P, cd/W.
    luminaire : isci.physics.luminaire.Luminaire, optional
        Intensity distribution of the luminaires. When given, the luminous intensity per
        optical watt towards each point is ``eta I(u)`` (cd/W) with ``I(u)`` its radiant
        intensity per watt (1/sr) and ``eta = eta_lm_per_w`` (default
        ``intensity_cd_per_w 2 pi / (m + 1)``, the efficacy implied for an order-m Lambertian);
        ``E = eta I(u) cos(psi) / d^2``. None (default): Eq. 3 exactly as before.
    eta_lm_per_w : float, optional
        Luminous efficacy, lm per optical W (with ``luminaire`` only).

    Returns
    -------
    ndarray, shape (L, M)
        Illuminance per watt, lx/W. Zero where a surface faces away (no FOV limit:
        illuminance is what falls on the surface).
    """
    if luminaire is not None:
        d, cphi, cpsi = geometry_cosines(tx_xyz, rx_xyz, tx_normal, rx_normal)
        eta = eta_lm_per_w if eta_lm_per_w is not None else intensity_cd_per_w * 2.0 * np.pi / (m + 1.0)
        intensity = luminaire.intensity_toward(_pair_vectors(tx_xyz, rx_xyz))  # (L, M) 1/sr
        return np.where(cpsi > 0, eta * intensity * np.clip(cpsi, 0.0, None) / d**2, 0.0)
    e = lambertian_factor(tx_xyz, rx_xyz, m, tx_normal, rx_normal)  # blocked: no (L, M, 3) temporaries
    e *= float(intensity_cd_per_w)
    return e
