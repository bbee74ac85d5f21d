"""First-order NLOS channel: LED -> reflecting surface element -> sensing PD (paper Eq. 4-5).

For an emitter i (Lambertian order m, at ``s_i`` with unit normal ``n_s``), a diffusely
reflecting (order-1 Lambertian) surface element k of area ``A_k``, reflectivity ``rho_k``,
centre ``q_k`` and outward normal ``n_k``, and a receiver j (area ``A_s``, FOV ``Psi_s``,
concentrator gain g, filter gain T_s, at ``r_j`` with normal ``n_r``), Eq. 4 of the paper
(after Komine & Nakagawa 2004 / Lee et al.) is

    h_ikj = rho_k (m+1) A_s A_k / (2 pi^2 d_ik^2 d_kj^2)
            * cos^m(phi_ik) cos(alpha_ki) cos(beta_kj) cos(psi_jk) T_s g(psi_jk)

with phi_ik the irradiance angle at the LED, alpha_ki the incidence angle at the element,
beta_kj the irradiance angle from the element and psi_jk the incidence angle at the PD;
zero when ``psi_jk > Psi_s`` or when any of the four cosines is <= 0 (a surface facing
away). Eq. 5 is the same expression for a patch of the user's body.

The gain is dimensionless: received power [W] per emitted optical power [W].

The expression is separable into an emitter -> element factor and an element -> receiver
factor,

    h_ikj = c_k * a_ik * b_kj,
    c_k   = rho_k (m+1) A_s A_k / (2 pi^2),
    a_ik  = cos^m(phi_ik) cos(alpha_ki) / d_ik^2,                    [1/m^2]
    b_kj  = cos(beta_kj) cos(psi_jk) T_s g(psi_jk) / d_kj^2,          [1/m^2]

which is what the fingerprint table exploits: an (M, K) and a (K, N) matrix instead of an
(M, K, N) tensor.
"""

from __future__ import annotations

import math

import numpy as np

from ..physics.lambertian import concentrator_gain

__all__ = [
    "FloorGrid",
    "floor_grid",
    "emitter_factor",
    "receiver_factor",
    "reflection_gain",
    "floor_factors",
    "floor_gain",
]

_DOWN = np.array([0.0, 0.0, -1.0])
_UP = np.array([0.0, 0.0, 1.0])


class FloorGrid:
    """Square floor elements of side ``side_m`` tiling ``[0, L] x [0, W]`` (centres on a grid).

    ``nx = floor(L / side)``, ``ny = floor(W / side)`` elements (up to a 1e-9 tolerance); when
    a side is not a multiple of the element size the grid is centred, leaving a margin of
    less than one element that holds no element. Element ``k = iy * nx + ix`` (row-major,
    rows along x) has centre ``(x0 + ix side, y0 + iy side)`` and area ``side^2``.
    """

    def __init__(self, length_m: float, width_m: float, side_m: float):
        if not side_m > 0:
            raise ValueError("floor element side must be > 0")
        self.side_m = float(side_m)
        self.nx = max(1, int(math.floor(length_m / side_m + 1e-9)))
        self.ny = max(1, int(math.floor(width_m / side_m + 1e-9)))
        self.x0 = 0.5 * (length_m - self.nx * side_m) + 0.5 * side_m
        self.y0 = 0.5 * (width_m - self.ny * side_m) + 0.5 * side_m
        self.xs = self.x0 + side_m * np.arange(self.nx)
        self.ys = self.y0 + side_m * np.arange(self.ny)
        gx, gy = np.meshgrid(self.xs, self.ys)
        self.xy = np.column_stack([gx.ravel(), gy.ravel()])  # (K, 2)
        self.area_m2 = self.side_m**2

    @property
    def n(self) -> int:
        return self.nx * self.ny

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx): ``values.reshape(shape)`` gives rows of constant y."""
        return (self.ny, self.nx)


def floor_grid(length_m: float, width_m: float, side_m: float) -> FloorGrid:
    """Convenience constructor of :class:`FloorGrid`."""
    return FloorGrid(length_m, width_m, side_m)


def _rel(pts, q, nq):
    """Components of ``pts - q`` (..., P) and ``n_q . (pts - q)`` for points (P, 3), surfaces q (..., 3)."""
    vx = pts[:, 0] - q[..., 0:1]
    vy = pts[:, 1] - q[..., 1:2]
    vz = pts[:, 2] - q[..., 2:3]
    dot = nq[..., 0:1] * vx + nq[..., 1:2] * vy + nq[..., 2:3] * vz
    return vx, vy, vz, dot


def emitter_factor(src_xyz, patch_xyz, patch_normal, m, src_normal=_DOWN, luminaire=None):
    """Emitter -> surface factor ``a = cos^m(phi) cos(alpha) / d^2`` of Eq. 4, 1/m^2.

    Parameters
    ----------
    src_xyz : array_like (M, 3)
        Emitter positions, m.
    patch_xyz : array_like (..., 3)
        Surface-element centres, m.
    patch_normal : array_like (..., 3) or (3,)
        Unit outward normals of the elements.
    m : float
        Lambertian order of the emitters.
    src_normal : array_like (3,)
        Emitter normal (default facing down).
    luminaire : isci.physics.luminaire.Luminaire, optional
        Intensity distribution of the emitters: ``cos^m(phi)`` is replaced by
        ``luminaire.pattern(u, m) = 2 pi I(u) / (m + 1)`` (u: LED -> element), so that the
        constant ``(m+1)/(2 pi^2)`` of Eq. 4 still applies; ``src_normal`` is then unused.

    Returns
    -------
    ndarray (..., M)
        Zero where either cosine is <= 0 (element behind the LED or facing away).
    """
    s = np.asarray(src_xyz, float).reshape(-1, 3)
    q = np.asarray(patch_xyz, float)
    nq = np.asarray(patch_normal, float)
    ns = np.asarray(src_normal, float)
    vx, vy, vz, dot = _rel(s, q, nq)  # v: element -> LED
    d2 = vx * vx + vy * vy + vz * vz
    d = np.sqrt(d2)
    cos_phi = -(ns[0] * vx + ns[1] * vy + ns[2] * vz) / d
    cos_alpha = dot / d
    if luminaire is not None:
        pat = luminaire.pattern(np.stack([-vx, -vy, -vz], axis=-1), m)
        return np.where(cos_alpha > 0, pat * cos_alpha / d2, 0.0)
    ok = (cos_phi > 0) & (cos_alpha > 0)
    cphi_m = cos_phi if m == 1.0 else np.power(np.maximum(cos_phi, 0.0), m)
    return np.where(ok, cphi_m * cos_alpha / d2, 0.0)


def receiver_factor(patch_xyz, patch_normal, rx_xyz, fov_rad, n, filter_gain=1.0, rx_normal=_DOWN):
    """Surface -> receiver factor ``b = cos(beta) cos(psi) T_s g(psi) / d^2`` of Eq. 4, 1/m^2.

    ``g = n^2 / sin^2(Psi_s)`` inside the FOV (Eq. 2, :func:`isci.physics.lambertian.concentrator_gain`),
    zero for ``psi > Psi_s`` or when either cosine is <= 0.

    Returns
    -------
    ndarray (..., N)
    """
    r = np.asarray(rx_xyz, float).reshape(-1, 3)
    q = np.asarray(patch_xyz, float)
    nq = np.asarray(patch_normal, float)
    nr = np.asarray(rx_normal, float)
    vx, vy, vz, dot = _rel(r, q, nq)  # v: element -> PD
    d2 = vx * vx + vy * vy + vz * vz
    d = np.sqrt(d2)
    cos_beta = dot / d
    cos_psi = -(nr[0] * vx + nr[1] * vy + nr[2] * vz) / d
    g = concentrator_gain(n, fov_rad)
    ok = (cos_beta > 0) & (cos_psi > 0) & (cos_psi >= math.cos(fov_rad) - 1e-12)
    return np.where(ok, cos_beta * cos_psi * (filter_gain * g) / d2, 0.0)


def reflection_gain(src_xyz, patch_xyz, patch_normal, patch_area_m2, rho, rx_xyz, m, rx_area_m2,
                    fov_rad, n, filter_gain=1.0, src_normal=_DOWN, rx_normal=_DOWN):
    """Full first-order reflection gain of Eq. 4 (floor) / Eq. 5 (body patch), dimensionless.

    Parameters
    ----------
    src_xyz : (M, 3) LED positions, m.
    patch_xyz : (K, 3) element centres, m; ``patch_normal`` (K, 3) or (3,) unit normals.
    patch_area_m2 : float or (K,) element areas A_k, m^2.
    rho : float or (K,) reflectivities.
    rx_xyz : (N, 3) PD positions, m.
    m : Lambertian order; ``rx_area_m2`` A_s, m^2; ``fov_rad`` Psi_s, rad; ``n`` refractive index.

    Returns
    -------
    ndarray (M, K, N)
        h[i, k, j]; received power at PD j is ``sum_ik p_i h[i, k, j]`` (W for p in W).
    """
    q = np.asarray(patch_xyz, float).reshape(-1, 3)
    a = emitter_factor(src_xyz, q, patch_normal, m, src_normal)  # (K, M)
    b = receiver_factor(q, patch_normal, rx_xyz, fov_rad, n, filter_gain, rx_normal)  # (K, N)
    c = np.asarray(rho, float) * (m + 1.0) * rx_area_m2 * np.asarray(patch_area_m2, float) / (2.0 * math.pi**2)
    c = np.broadcast_to(c, (q.shape[0],))
    return np.einsum("k,km,kn->mkn", c, a, b)


def floor_factors(led_xyz, pd_xyz, elem_xy, m, fov_rad, n, filter_gain=1.0, luminaire=None):
    """Separable factors of the floor gain (Eq. 4) for up-facing elements at z = 0.

    LEDs and PDs face down (ceiling). For an element at horizontal distance rho from a
    ceiling point at height z: ``cos(phi) = cos(alpha) = z / d`` so
    ``a = z^(m+1) / d^(m+3)``, and ``b = T_s g z^2 / d^4`` inside the FOV.

    Returns
    -------
    a : ndarray (M, K), 1/m^2
    b : ndarray (K, N), 1/m^2
        ``h[i, k, j] = c * a[i, k] * b[k, j]`` with ``c = rho (m+1) A_s A_k / (2 pi^2)``.
        With a ``luminaire`` (see :func:`emitter_factor`) ``a`` uses its intensity instead of
        ``cos^m(phi)``.
    """
    led = np.asarray(led_xyz, float).reshape(-1, 3)
    pd = np.asarray(pd_xyz, float).reshape(-1, 3)
    xy = np.asarray(elem_xy, float).reshape(-1, 2)
    q = np.column_stack([xy, np.zeros(len(xy))])
    a = emitter_factor(led, q, _UP, m, luminaire=luminaire).T  # (M, K)
    b = receiver_factor(q, _UP, pd, fov_rad, n, filter_gain)  # (K, N)
    return a, b


def floor_gain(led_xyz, pd_xyz, elem_xy, elem_area_m2, rho, m, pd_area_m2, fov_rad, n, filter_gain=1.0):
    """Empty-room floor gain tensor h[i, k, j] of Eq. 4, dimensionless, shape (M, K, N).

    Memory: M K N float64, e.g. 8 x 10,000 x 8 x 8 B = 5 MB at 0.05 m elements.
    """
    a, b = floor_factors(led_xyz, pd_xyz, elem_xy, m, fov_rad, n, filter_gain)
    c = rho * (m + 1.0) * pd_area_m2 * elem_area_m2 / (2.0 * math.pi**2)
    return c * a[:, :, None] * b[None, :, :]
