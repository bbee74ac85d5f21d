"""Lambertian emitters and optical concentrators (paper Eq. 1-2).

References
----------
.. [1] T. Komine and M. Nakagawa, "Fundamental analysis for visible-light communication
   system using LED lights," IEEE Trans. Consum. Electron. 50(1), 2004.
.. [2] J. M. Kahn and J. R. Barry, "Wireless infrared communications," Proc. IEEE 85(2), 1997.
"""

from __future__ import annotations

import numpy as np

from ..scenario import ORDER_SNAP_ULPS

__all__ = ["lambertian_order", "semi_angle", "concentrator_gain", "snap_order_array"]


def lambertian_order(semi_angle_rad):
    """Lambertian order ``m = -ln 2 / ln cos(Phi_1/2)`` (paper, after Eq. 1).

    Parameters
    ----------
    semi_angle_rad : float or array_like
        Semi-angle at half power Phi_1/2, radians, in (0, pi/2).

    Returns
    -------
    float or ndarray
        Lambertian order m, dimensionless (m = 1 for 60 deg: orders within a few ulps of an
        integer are snapped to it, see :func:`isci.scenario.snap_order`).
    """
    phi = np.asarray(semi_angle_rad, dtype=float)
    if np.any((phi <= 0) | (phi >= np.pi / 2)):
        raise ValueError("semi-angle must lie in (0, pi/2) rad")
    m = -np.log(2.0) / np.log(np.cos(phi))
    return snap_order_array(m)


def snap_order_array(m):
    """Vectorised :func:`isci.scenario.snap_order`: orders within ``ORDER_SNAP_ULPS`` ulps of an
    integer >= 1 become that integer (60 deg gives exactly 1, not 1.0000000000000002)."""
    m = np.asarray(m, dtype=float)
    r = np.round(m)
    near = (r >= 1) & (np.abs(m - r) <= ORDER_SNAP_ULPS * np.spacing(np.maximum(r, 1.0)))
    out = np.where(near, r, m)
    return float(out) if out.ndim == 0 else out


def semi_angle(m):
    """Inverse of :func:`lambertian_order`: ``Phi_1/2 = arccos(2^(-1/m))`` in radians."""
    return np.arccos(np.power(2.0, -1.0 / np.asarray(m, dtype=float)))


def concentrator_gain(n, fov_rad):
    """Gain of an ideal non-imaging concentrator inside its field of view (paper Eq. 2).

    ``g = n^2 / sin^2(Psi_c)`` for incidence angles ``0 <= psi <= Psi_c`` (zero outside,
    applied by the callers).

    Parameters
    ----------
    n : float
        Refractive index of the concentrator, >= 1.
    fov_rad : float
        Field of view (semi-angle) Psi_c, radians, in (0, pi/2].

    Returns
    -------
    float
        Concentrator gain, dimensionless (2.25 for n = 1.5, Psi_c = 90 deg).
    """
    return float(n) ** 2 / np.sin(float(fov_rad)) ** 2
