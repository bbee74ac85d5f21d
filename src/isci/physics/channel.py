"""Line-of-sight optical channel gain (paper Eq. 1-2, after Komine & Nakagawa 2004).

The DC gain between a Lambertian emitter i and a receiver l is

    H_{l,i} = (m+1) A T_s g / (2 pi d^2) * cos^m(phi) * cos(psi)   for 0 <= psi <= Psi_c,

and 0 otherwise, where phi is the irradiance angle at the emitter, psi the incidence angle
at the receiver and g = n^2 / sin^2(Psi_c) the concentrator gain. The received optical
power is ``P_r = H @ P_t`` (W).
"""

from __future__ import annotations

import os
import threading
import weakref

import numpy as np

from .lambertian import concentrator_gain

__all__ = ["geometry_cosines", "los_gain", "lambertian_factor", "lambertian_factor_grid", "los_constant",
           "matvec_cached"]

#: elements per block of :func:`lambertian_factor` (rows x emitters): ~1 MB float64 temporaries
_BLOCK_ELEMS = 1 << 17
#: matrices of at least this size are filled by two threads in :func:`lambertian_factor_grid`
_THREADED_BYTES = 256 * 2**20

#: entries of :func:`matvec_cached` (each one (L,) float64 vector: 2 MB at 250,000 points, 32 MB in all)
_MATVEC_ENTRIES = 16
_MATVEC: list = []  # [(weakref to A, p bytes, A @ p)], most recent first
_MATVEC_LOCK = threading.Lock()  # the list is shared by threads (serve, the table's prefetch)

_DOWN = (0.0, 0.0, -1.0)
_UP = (0.0, 0.0, 1.0)


def geometry_cosines(tx_xyz, rx_xyz, tx_normal=_DOWN, rx_normal=_UP):
    """Distances and the two cosines of every receiver-emitter pair.

    Parameters
    ----------
    tx_xyz : array_like, shape (M, 3)
        Emitter positions, m.
    rx_xyz : array_like, shape (L, 3)
        Receiver positions, m.
    tx_normal, rx_normal : array_like, shape (3,)
        Unit normals of the emitters (default: facing down) and receivers (default: up).

    Returns
    -------
    d : ndarray, shape (L, M)
        Distance, m.
    cos_phi : ndarray, shape (L, M)
        Cosine of the irradiance angle at the emitter (negative: receiver behind it).
    cos_psi : ndarray, shape (L, M)
        Cosine of the incidence angle at the receiver (negative: emitter behind it).
    """
    tx = np.asarray(tx_xyz, dtype=float).reshape(-1, 3)
    rx = np.asarray(rx_xyz, dtype=float).reshape(-1, 3)
    nt = np.asarray(tx_normal, dtype=float)
    nr = np.asarray(rx_normal, dtype=float)
    v = rx[:, None, :] - tx[None, :, :]  # (L, M, 3), emitter -> receiver
    d = np.sqrt(np.einsum("lmk,lmk->lm", v, v))
    if np.any(d == 0):
        raise ValueError("a receiver coincides with an emitter (d = 0)")
    cos_phi = (v @ nt) / d
    cos_psi = -(v @ nr) / d
    return d, cos_phi, cos_psi


def _pair_vectors(tx_xyz, rx_xyz):
    """Vectors from every emitter to every receiver, (L, M, 3), m."""
    tx = np.asarray(tx_xyz, dtype=float).reshape(-1, 3)
    rx = np.asarray(rx_xyz, dtype=float).reshape(-1, 3)
    return rx[:, None, :] - tx[None, :, :]


def lambertian_factor(tx_xyz, rx_xyz, m, tx_normal=_DOWN, rx_normal=_UP, cos_fov=None, dtype=np.float64):
    """``cos^m(phi) cos(psi) / d^2`` of every receiver-emitter pair, 1/m^2 (the geometric factor
    shared by Eq. 1 and Eq. 3).

    Zero where either cosine is <= 0 and, with ``cos_fov``, where ``cos(psi) < cos_fov - 1e-12``
    (outside the receiver's FOV; the tolerance keeps psi = Psi_c = 90 deg inside). Computed in
    blocks of receiver rows from the coordinate components, so besides the (L, M) result the
    temporaries are a few blocks of ``_BLOCK_ELEMS`` float64 (about 1 MB each): no (L, M, 3)
    pair-vector array and no (L, M) distance or cosine matrices.

    Parameters
    ----------
    tx_xyz : (M, 3) emitter positions, m; rx_xyz : (L, 3) receiver positions, m.
    m : float
        Lambertian order (``m == 1``: no power is evaluated).
    tx_normal, rx_normal : (3,) unit normals (default: emitters facing down, receivers up).
    cos_fov : float, optional
        Cosine of the receiver FOV Psi_c; None: no FOV limit (illuminance).
    dtype : numpy dtype
        Of the result (the arithmetic is float64 throughout).

    Returns
    -------
    ndarray (L, M)
    """
    tx = np.asarray(tx_xyz, dtype=float).reshape(-1, 3)
    rx = np.asarray(rx_xyz, dtype=float).reshape(-1, 3)
    nt = np.asarray(tx_normal, dtype=float)
    nr = np.asarray(rx_normal, dtype=float)
    L, M = len(rx), len(tx)
    out = np.empty((L, M), dtype=dtype)
    m = float(m)
    step = max(1, _BLOCK_ELEMS // max(M, 1))
    vertical = bool(np.array_equal(nt, _DOWN) and np.array_equal(nr, _UP))
    lim = None if cos_fov is None else float(cos_fov) - 1e-12
    for a in range(0, L, step):
        r = rx[a:a + step]
        vx = r[:, 0:1] - tx[None, :, 0]  # (B, M), emitter -> receiver
        vy = r[:, 1:2] - tx[None, :, 1]
        vz = r[:, 2:3] - tx[None, :, 2]
        d2 = vx * vx + vy * vy + vz * vz
        if not np.all(d2 > 0):
            raise ValueError("a receiver coincides with an emitter (d = 0)")
        d = np.sqrt(d2)
        if vertical:  # v . n_t = -vz = -(v . n_r)
            cphi = -vz / d
            cpsi = cphi
        else:
            cphi = (vx * nt[0] + vy * nt[1] + vz * nt[2]) / d
            cpsi = -(vx * nr[0] + vy * nr[1] + vz * nr[2]) / d
        ok = (cphi > 0) & (cpsi > 0)
        if lim is not None:
            ok &= cpsi >= lim
        cphi_m = cphi if m == 1.0 else np.power(np.clip(cphi, 0.0, None), m)
        f = cphi_m * cpsi
        f /= d2
        out[a:a + step] = np.where(ok, f, 0.0)
    return out


def lambertian_factor_grid(tx_xyz, xs, ys, rx_z, m, dtype=np.float64):
    """:func:`lambertian_factor` for downward emitters over an upward tensor-product grid.

    Receivers at ``(xs[ix], ys[iy], rx_z)`` in row-major order (point ``iy * nx + ix``, as
    :func:`isci.geometry.grid_points`), emitters facing down, receivers facing up, no FOV
    limit. Then ``cos(phi) = cos(psi) = dz / d`` with ``dz = z_tx - rx_z`` and
    ``F = dz^(m+1) / d^(m+3)`` (zero for ``dz <= 0``), and ``d^2 = (x - x_i)^2 + (y - y_i)^2 + dz^2``
    is a sum of an (nx, M) and an (ny, M) table: one addition per entry instead of the pair
    vectors, the square root and the two cosines (about 3x fewer passes). Blocks of grid rows
    keep the temporaries near ``_BLOCK_ELEMS``.

    Returns
    -------
    ndarray (ny * nx, M), 1/m^2
    """
    tx = np.asarray(tx_xyz, dtype=float).reshape(-1, 3)
    xs = np.asarray(xs, dtype=float)
    ys = np.asarray(ys, dtype=float)
    nx, ny, M = len(xs), len(ys), len(tx)
    m = float(m)
    dz = tx[:, 2] - float(rx_z)  # (M,)
    above = dz > 0
    dzc = np.where(above, dz, 0.0)
    dx2 = (xs[:, None] - tx[None, :, 0]) ** 2  # (nx, M)
    dy2 = (ys[:, None] - tx[None, :, 1]) ** 2 + dz * dz  # (ny, M)
    if not np.all(dx2[:, None, :].min(axis=0) + dy2.min(axis=0) > 0):
        raise ValueError("a receiver coincides with an emitter (d = 0)")
    num = dzc ** (m + 1.0)  # (M,)
    out = np.empty((ny * nx, M), dtype=dtype)
    step = max(1, _BLOCK_ELEMS // max(nx * M, 1))
    view = out.reshape(ny, nx, M)

    def rows(a0: int, a1: int) -> None:
        for a in range(a0, a1, step):
            b = min(a + step, a1)
            d2 = dy2[a:b, None, :] + dx2[None, :, :]  # (b - a, nx, M)
            if m == 1.0:
                d2 *= d2
                np.divide(num, d2, out=view[a:b])
            else:
                np.power(d2, -0.5 * (m + 3.0), out=d2)
                np.multiply(num, d2, out=view[a:b])

    if out.nbytes >= _THREADED_BYTES and ny >= 2 * step and (os.cpu_count() or 1) >= 2:
        # issue 13: two threads over the two halves of the grid rows (NumPy releases the GIL in the
        # ufunc loops; the first touch of the fresh pages is shared too); every entry is computed
        # by the same operations, so the matrix is bit-identical to the one-thread loop
        half = (ny // 2 // step) * step
        t = threading.Thread(target=rows, args=(half, ny))
        t.start()
        try:
            rows(0, half)
        finally:
            t.join()
    else:
        rows(0, ny)
    return out


def los_gain(tx_xyz, rx_xyz, m, area_m2, fov_rad, n, filter_gain=1.0, tx_normal=_DOWN, rx_normal=_UP,
             luminaire=None):
    """LOS DC channel gain matrix, paper Eq. 1 with the concentrator of Eq. 2.

    Parameters
    ----------
    tx_xyz : array_like, shape (M, 3)
        LED positions, m.
    rx_xyz : array_like, shape (L, 3)
        Receiver (PD) positions, m.
    m : float
        Lambertian order of the LEDs, dimensionless.
    area_m2 : float
        Detector area A_c, m^2.
    fov_rad : float
        Receiver field of view Psi_c, radians, in (0, pi/2].
    n : float
        Concentrator refractive index.
    filter_gain : float, default 1
        Optical filter gain T_s.
    tx_normal, rx_normal : array_like, shape (3,)
        Unit normals (default: LEDs facing down, receivers facing up).
    luminaire : isci.physics.luminaire.Luminaire, optional
        Intensity distribution of the LEDs (all alike). When given, ``(m+1)/(2 pi) cos^m(phi)``
        is replaced by its radiant intensity per optical watt ``I(u)`` (1/sr) towards each
        receiver, ``H = I(u) A T_s g cos(psi) / d^2``, and ``m`` / ``tx_normal`` are unused;
        when None (default) the Lambertian formula above is evaluated
        (:func:`lambertian_factor`, blocked: no (L, M, 3) temporaries).

    Returns
    -------
    ndarray, shape (L, M)
        Dimensionless gain H; received optical power is ``H @ p`` (W) for powers p (W).
        Zero where the incidence angle exceeds Psi_c or a surface faces away.
    """
    g = concentrator_gain(n, fov_rad)
    if luminaire is not None:
        d, cphi, cpsi = geometry_cosines(tx_xyz, rx_xyz, tx_normal, rx_normal)
        inside = (cpsi >= np.cos(fov_rad) - 1e-12) & (cpsi > 0)
        intensity = luminaire.intensity_toward(_pair_vectors(tx_xyz, rx_xyz))  # (L, M) 1/sr
        h = area_m2 * filter_gain * g / d**2 * intensity * cpsi
        return np.where(inside, h, 0.0)
    # psi <= Psi_c  <=>  cos(psi) >= cos(Psi_c); the tolerance keeps psi = Psi_c = 90 deg inside.
    f = lambertian_factor(tx_xyz, rx_xyz, m, tx_normal, rx_normal, cos_fov=np.cos(fov_rad))
    f *= los_constant(m, area_m2, fov_rad, n, filter_gain)
    return f


def los_constant(m, area_m2, fov_rad, n, filter_gain=1.0) -> float:
    """``(m+1) A T_s g / (2 pi)`` of Eq. 1 (g of Eq. 2): ``H = los_constant * lambertian_factor``, m^2."""
    return float((m + 1.0) * area_m2 * filter_gain * concentrator_gain(n, fov_rad) / (2.0 * np.pi))


def matvec_cached(A: np.ndarray, p) -> np.ndarray:
    """``A @ p`` for a per-watt matrix ``A`` (L, M) and powers ``p`` (M,) W, memoised (issue 13).

    A full product with an (L, M) channel or illuminance matrix reads all of it (800 MB on the
    50 x 50 m floor at 0.1 m, memory-bound); the optimisation and the report ask for the same
    few power vectors again and again (``p_min``, ``p_max``, the optimum: the checks, the
    diagnosis, the region statistics). The last ``_MATVEC_ENTRIES`` products are kept, keyed
    by the matrix's identity (a weak reference: a dead or different matrix never matches) and
    the exact bytes of ``p``, so a hit returns the very same values. The matrices are never
    modified after they are built (``System`` is immutable after construction). The result is
    shared: callers must not modify it in place.
    """
    p = np.ascontiguousarray(p, dtype=float)
    pb = p.tobytes()
    with _MATVEC_LOCK:
        for k, (ref, key, v) in enumerate(_MATVEC):
            if ref() is A and key == pb:
                if k:
                    _MATVEC.insert(0, _MATVEC.pop(k))
                return v
    v = A @ p  # outside the lock: two threads may both compute a product, never a wrong one
    v.flags.writeable = False
    with _MATVEC_LOCK:
        _MATVEC.insert(0, (weakref.ref(A), pb, v))
        del _MATVEC[_MATVEC_ENTRIES:]
    return v
