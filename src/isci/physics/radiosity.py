"""Steady-state multi-bounce light transport in a box room (radiosity), radiometric.

The six room surfaces (floor, ceiling, walls x0, x1, y0, y1) are ideal diffuse (Lambertian)
reflectors of reflectivity rho, cut into rectangular patches on one uniform grid per world
axis (``n_a = ceil(D_a / patch_m)`` cells of pitch ``D_a / n_a`` along axis a, so faces that
share an axis share its grid). Per optical watt emitted by LED i:

    E0_k   = (1/A_k) int_k I_i(q - s_i) cos(alpha) / d^2 dA            [W/m^2 per W]
    B^(1)  = rho E0,      B^(n+1) = rho F B^(n),      B = sum_n B^(n)     [W/m^2 per W]

i.e. ``(I - rho F) B = rho E0`` (Kahn & Barry 1997, Sec. IV; Barry et al. 1993), with the
patch-to-patch form factor ``F_jk`` = fraction of the flux leaving j that reaches k, so that
``sum_k F_jk B_k`` is the irradiance on j. A patch of radiosity (exitance) B is a Lambertian
source of radiance ``B / pi``. The receiver-side quantity is the irradiance of a point with a
given normal, ``E_r = sum_k B_k F_{r->k}`` (``F_{r->k}`` the differential-area-to-patch form
factor, i.e. the projected solid angle / pi); a PD of area A, filter T_s and concentrator
g(psi) receives ``A T_s g E_r`` (full FOV), the illuminance is ``eta E_r`` (spectrally flat
reflectors: photometric = eta x radiometric, eta in lm/W).

Form factors are exact (no quadrature):
* parallel rectangles (opposite faces) and perpendicular rectangles (adjacent faces), by the
  corner-sum formulas of Ehlert & Smith (1993), catalogued by Howell (A Catalog of Radiation
  Heat Transfer Configuration Factors, factors C-11 / C-14 generalised);
* point (differential area) to a parallel or perpendicular rectangle (Howell B-3, B-2) by
  the same corner superposition, with wall rectangles clipped to the half-space in front of
  the receiver;
so the rows of F of a closed box sum to 1 (to rounding, ~1e-12) and ``A_j F_jk = A_k F_kj``
holds by construction. A point receiver with a FOV below 90 deg uses Gauss-Legendre
quadrature on each patch instead (``receiver_factors_quadrature``).

Structure: between two faces the form factor depends on the patch offset along every shared
axis only (Toeplitz), so ``F B`` is a set of FFT convolutions along the shared axes and small
dense products across the others; F (11,000^2 at 0.1 m) is never formed. Memory per
application: the face arrays (P, C) and their transforms, a few MB.

References
----------
.. [1] J. R. Barry, J. M. Kahn, W. J. Krause, E. A. Lee, D. G. Messerschmitt, "Simulation of
   multipath impulse response for indoor wireless optical channels," IEEE JSAC 11(3), 1993.
.. [2] J. M. Kahn and J. R. Barry, "Wireless infrared communications," Proc. IEEE 85(2), 1997.
.. [3] J. R. Ehlert and T. F. Smith, "View factors for perpendicular and parallel rectangular
   plates," J. Thermophysics Heat Transfer 7(1), 173-175, 1993.
.. [4] J. R. Howell, A Catalog of Radiation Heat Transfer Configuration Factors (3rd ed.),
   factors B-2, B-3, C-11, C-14.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "FACE_NAMES",
    "Face",
    "RoomSurfaces",
    "Transport",
    "RadiosityResult",
    "emission_intensity",
    "emission_irradiance",
    "solve_radiosity",
    "receiver_irradiance",
    "receiver_factors",
    "receiver_factors_quadrature",
    "g_parallel",
    "g_perpendicular",
    "ff_parallel",
    "ff_perpendicular",
    "point_parallel",
    "point_perpendicular",
]

#: faces of the box; walls named by their plane (x0 is x = 0, ...), like ``trajectory.door_wall``
FACE_NAMES = ("floor", "ceiling", "x0", "x1", "y0", "y1")
_FACE_GEOM = {  # name -> (normal axis, plane at the low (0) or high (1) end)
    "floor": (2, 0), "ceiling": (2, 1), "x0": (0, 0), "x1": (0, 1), "y0": (1, 0), "y1": (1, 1),
}
_TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------------------- corner functions
def _xlogx(w, r2):
    """``w * ln(r2)`` with the limit 0 where r2 = 0 (w vanishes there too)."""
    safe = np.where(r2 > 0, r2, 1.0)
    return np.where(r2 > 0, w * np.log(safe), 0.0)


def g_parallel(x, y, z):
    """Corner function of two parallel rectangles a distance z apart (Ehlert & Smith 1993), m^4.

    ``A_1 F_12 = 1/(2 pi) sum_{ijkl} (-1)^(i+j+k+l) G(x_i - xi_k, y_j - eta_l, z)`` with

        G = x sqrt(y^2+z^2) atan(x / sqrt(y^2+z^2)) + y sqrt(x^2+z^2) atan(y / sqrt(x^2+z^2))
            - z^2/2 ln(x^2 + y^2 + z^2).
    """
    x, y, z = np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)
    s1 = np.sqrt(y * y + z * z)
    s2 = np.sqrt(x * x + z * z)
    return x * s1 * np.arctan2(x, s1) + y * s2 * np.arctan2(y, s2) - 0.5 * _xlogx(z * z, x * x + y * y + z * z)


def g_perpendicular(x, y, eta):
    """Corner function of two perpendicular rectangles sharing the x direction, m^4.

    Rectangle 1 in the plane z = 0 at distances y >= 0 from the common line, rectangle 2 in
    the plane y = 0 at heights eta >= 0 (Ehlert & Smith 1993; derived again in
    docs/reflections.md): ``A_1 F_12 = 1/(2 pi) sum (-1)^(i+j+k+l) G(x_i - xi_k, y_j, eta_l)``,

        G = x rho atan(x / rho) + (x^2 - rho^2)/4 ln(x^2 + rho^2),   rho^2 = y^2 + eta^2.
    """
    x, y, e = np.asarray(x, float), np.asarray(y, float), np.asarray(eta, float)
    rho2 = y * y + e * e
    rho = np.sqrt(rho2)
    t = x * rho * np.arctan2(x, np.where(rho > 0, rho, 1.0))
    t = np.where(rho > 0, t, 0.0)
    return t + 0.25 * _xlogx(x * x - rho2, x * x + rho2)


def ff_parallel(x1, x2, y1, y2, xi1, xi2, eta1, eta2, z):
    """``A_1 F_12`` (m^2) of the rectangles [x1,x2]x[y1,y2] and [xi1,xi2]x[eta1,eta2] in parallel
    planes a distance z apart (direct 16-term sum; for tests and small problems)."""
    s = 0.0
    for i, xa in enumerate((x1, x2)):
        for j, ya in enumerate((y1, y2)):
            for k, xb in enumerate((xi1, xi2)):
                for l, yb in enumerate((eta1, eta2)):
                    s = s + (-1) ** (i + j + k + l) * g_parallel(np.subtract(xa, xb), np.subtract(ya, yb), z)
    return s / _TWO_PI


def ff_perpendicular(x1, x2, y1, y2, xi1, xi2, eta1, eta2):
    """``A_1 F_12`` (m^2): rectangle 1 = [x1,x2] x [y1,y2] in the plane z = 0 (y >= 0), rectangle
    2 = [xi1,xi2] x [eta1,eta2] in the plane y = 0 (z = eta >= 0); direct 16-term sum."""
    s = 0.0
    for i, xa in enumerate((x1, x2)):
        for j, ya in enumerate((y1, y2)):
            for k, xb in enumerate((xi1, xi2)):
                for l, eb in enumerate((eta1, eta2)):
                    s = s + (-1) ** (i + j + k + l) * g_perpendicular(np.subtract(xa, xb), ya, eb)
    return s / _TWO_PI


def point_parallel(a, b, c):
    """Form factor from a point to the rectangle [0,a] x [0,b] in a parallel plane at distance
    c > 0, the corner at the foot of the normal (Howell B-3); odd in a and in b, so signed
    corner sums give any rectangle:

        f = 1/(2 pi) [ a/sqrt(a^2+c^2) atan(b/sqrt(a^2+c^2)) + b/sqrt(b^2+c^2) atan(a/sqrt(b^2+c^2)) ].
    """
    a, b, c = np.asarray(a, float), np.asarray(b, float), np.asarray(c, float)
    sa = np.sqrt(a * a + c * c)
    sb = np.sqrt(b * b + c * c)
    return (a / sa * np.arctan(b / sa) + b / sb * np.arctan(a / sb)) / _TWO_PI


def point_perpendicular(a, b, c):
    """Form factor from a point (normal n) to the rectangle [0,a] x [0,b] in a plane
    perpendicular to it, at distance c > 0, spanning heights 0..b >= 0 in front of the point's
    plane and 0..a along the line through the foot point (Howell B-2, by Lambert's contour
    integral); odd in a:

        f = 1/(2 pi) [ atan(a/c) - c/sqrt(b^2+c^2) atan(a/sqrt(b^2+c^2)) ].
    """
    a, b, c = np.asarray(a, float), np.asarray(b, float), np.asarray(c, float)
    s = np.sqrt(b * b + c * c)
    return (np.arctan(a / c) - c / s * np.arctan(a / s)) / _TWO_PI


# ---------------------------------------------------------------------------- geometry
@dataclass
class Face:
    """One room surface: a rectangle in the plane ``x[axis] = plane_m`` split into n0 x n1 patches
    along its in-plane axes ``axes = (a0, a1)`` (ascending), row-major (``index = i0 * n1 + i1``)."""

    name: str
    axis: int
    plane_m: float
    inward: float  # +1: the inward normal points along +axis
    axes: tuple[int, int]
    edges: tuple[np.ndarray, np.ndarray]
    rho: float
    offset: int = 0  # first global patch index

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self.edges[0]) - 1, len(self.edges[1]) - 1)

    @property
    def n(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def patch_area_m2(self) -> float:
        return float((self.edges[0][1] - self.edges[0][0]) * (self.edges[1][1] - self.edges[1][0]))

    @property
    def normal(self) -> np.ndarray:
        v = np.zeros(3)
        v[self.axis] = self.inward
        return v

    def centres(self) -> np.ndarray:
        """Patch centres (n, 3), m."""
        c0 = 0.5 * (self.edges[0][1:] + self.edges[0][:-1])
        c1 = 0.5 * (self.edges[1][1:] + self.edges[1][:-1])
        g0, g1 = np.meshgrid(c0, c1, indexing="ij")
        out = np.empty((g0.size, 3))
        out[:, self.axis] = self.plane_m
        out[:, self.axes[0]] = g0.ravel()
        out[:, self.axes[1]] = g1.ravel()
        return out


class RoomSurfaces:
    """The six faces of the room ``[0, L] x [0, W] x [0, H]`` as patches of about ``patch_m``.

    Parameters
    ----------
    dims_m : (3,) room length (x), width (y), height (z), m.
    rho : dict face name -> reflectivity in [0, 1] (all six names of :data:`FACE_NAMES`).
    patch_m : float
        Largest patch side, m; the grid along axis a has ``ceil(D_a / patch_m)`` cells.

    Attributes
    ----------
    faces : list of Face
    n : int
        Number of patches P (paper room, 0.1 m: 2 x 2500 + 4 x 1500 = 11,000).
    centres (P, 3), normals (P, 3), areas (P,), rho (P,)
    """

    def __init__(self, dims_m, rho: dict, patch_m: float):
        self.dims = np.asarray(dims_m, float).reshape(3)
        if not np.all(self.dims > 0) or not patch_m > 0:
            raise ValueError("room dimensions and patch size must be > 0")
        self.patch_m = float(patch_m)
        self.counts = tuple(max(1, int(math.ceil(d / patch_m - 1e-9))) for d in self.dims)
        self.grid_edges = tuple(np.linspace(0.0, d, n + 1) for d, n in zip(self.dims, self.counts))
        self.faces: list[Face] = []
        off = 0
        for name in FACE_NAMES:
            ax, hi = _FACE_GEOM[name]
            axes = tuple(a for a in range(3) if a != ax)
            f = Face(name, ax, float(self.dims[ax]) if hi else 0.0, -1.0 if hi else 1.0, axes,
                     (self.grid_edges[axes[0]], self.grid_edges[axes[1]]), float(rho[name]), off)
            off += f.n
            self.faces.append(f)
        self.n = off
        self.centres = np.vstack([f.centres() for f in self.faces])
        self.normals = np.vstack([np.broadcast_to(f.normal, (f.n, 3)) for f in self.faces])
        self.areas = np.concatenate([np.full(f.n, f.patch_area_m2) for f in self.faces])
        self.rho = np.concatenate([np.full(f.n, f.rho) for f in self.faces])

    def face(self, name: str) -> Face:
        return self.faces[FACE_NAMES.index(name)]

    def split(self, X):
        """Per-face views ``(n0, n1, C)`` of a patch array X (P, C)."""
        return [X[f.offset:f.offset + f.n].reshape(f.shape + X.shape[1:]) for f in self.faces]


# ---------------------------------------------------------------------------- form-factor kernels
def _d2(G, axis):
    """Second difference ``2 G[d] - G[d+1] - G[d-1]`` along an axis of corner offsets -n..n."""
    G = np.moveaxis(G, axis, 0)
    out = 2.0 * G[1:-1] - G[2:] - G[:-2]
    return np.moveaxis(out, 0, axis)


def _d1(G, axis):
    """``G[m] - G[m+1]`` along a corner axis 0..n (gives n values)."""
    G = np.moveaxis(G, axis, 0)
    return np.moveaxis(G[:-1] - G[1:], 0, axis)


class Transport:
    """The operator ``X -> F X`` (irradiance on every patch from radiosities X) of a room.

    Built from exact Toeplitz kernels per pair of faces: a parallel pair is a 2-D convolution
    (both in-plane axes shared), a perpendicular pair a 1-D convolution along the shared axis
    and a dense (n_y x n_eta) product across. ``apply`` runs them by real FFTs of length 2 n
    along each axis.

    Memory: kernels in the frequency domain, sum over pairs of (n_s + 1) n_y n_eta complex128
    (paper room 0.1 m: ~2 MB each) plus the 2-D kernels (2 n0 x (n1 + 1)).
    """

    def __init__(self, surfaces: RoomSurfaces):
        self.s = surfaces
        S = surfaces
        self.nfft = tuple(2 * n for n in S.counts)
        h = [e[1] - e[0] for e in S.grid_edges]
        self._par = []  # (f_idx, g_idx, Kf2d) with f, g opposite faces
        self._perp = []  # (f_idx, g_idx, s_axis, Kf (nf, n_y, n_eta) for f <- g)
        self._par_sp, self._perp_sp = [], []  # the same kernels in space (for dense())
        faces = S.faces
        for fi, f in enumerate(faces):
            for gi, g in enumerate(faces):
                if gi == fi:
                    continue
                if f.axis == g.axis:
                    if gi < fi:
                        continue
                    a0, a1 = f.axes
                    n0, n1 = S.counts[a0], S.counts[a1]
                    p = np.arange(-n0, n0 + 1) * h[a0]
                    q = np.arange(-n1, n1 + 1) * h[a1]
                    G = g_parallel(p[:, None], q[None, :], S.dims[f.axis])
                    AF = _d2(_d2(G, 0), 1) / _TWO_PI  # (2 n0 - 1, 2 n1 - 1), index = offset + n - 1
                    Kf = np.fft.rfft2(AF, s=(self.nfft[a0], self.nfft[a1]))
                    self._par.append((fi, gi, Kf))
                    self._par_sp.append((fi, gi, AF))
                else:
                    if gi < fi:
                        continue
                    s_ax = 3 - f.axis - g.axis
                    ns = S.counts[s_ax]
                    # f spans (s, g.axis); distances from g's plane along g.axis
                    ny, ne = S.counts[g.axis], S.counts[f.axis]
                    ty = np.arange(ny + 1) * h[g.axis]
                    te = np.arange(ne + 1) * h[f.axis]
                    p = np.arange(-ns, ns + 1) * h[s_ax]
                    G = g_perpendicular(p[:, None, None], ty[None, :, None], te[None, None, :])
                    AF = _d1(_d1(_d2(G, 0), 1), 2) / _TWO_PI  # (2 ns - 1, ny, ne): distance order
                    # natural order along each face's other axis: reversed when the other plane is high
                    if _FACE_GEOM[g.name][1] == 1:
                        AF = AF[:, ::-1, :]
                    if _FACE_GEOM[f.name][1] == 1:
                        AF = AF[:, :, ::-1]
                    AF = np.ascontiguousarray(AF)
                    self._perp_sp.append((fi, gi, s_ax, AF))
                    nf = self.nfft[s_ax]
                    K_fg = np.fft.rfft(AF, n=nf, axis=0)  # f <- g: out_f[a, y] = sum K[a - c, y, e] B_g[c, e]
                    K_gf = np.fft.rfft(AF[::-1], n=nf, axis=0).transpose(0, 2, 1)  # g <- f (reversed offset)
                    self._perp.append((fi, gi, s_ax, K_fg, f.patch_area_m2))
                    self._perp.append((gi, fi, s_ax, K_gf, g.patch_area_m2))

    def apply(self, X):
        """Irradiance ``F X`` on every patch, (P, C), for radiosities X (P, C) (W/m^2 per unit)."""
        S = self.s
        X = np.asarray(X, float)
        if X.ndim == 1:
            return self.apply(X[:, None])[:, 0]
        C = X.shape[1]
        parts = S.split(X)
        out = [np.zeros(f.shape + (C,)) for f in S.faces]
        # parallel pairs (symmetric kernel: both directions)
        for fi, gi, Kf in self._par:
            f = S.faces[fi]
            a0, a1 = f.axes
            n0, n1 = f.shape
            sh = (self.nfft[a0], self.nfft[a1])
            for dst, src in ((fi, gi), (gi, fi)):
                Y = np.fft.irfft2(Kf[:, :, None] * np.fft.rfft2(parts[src], s=sh, axes=(0, 1)), s=sh, axes=(0, 1))
                out[dst] += Y[n0 - 1:2 * n0 - 1, n1 - 1:2 * n1 - 1] / f.patch_area_m2
        # perpendicular pairs, grouped by (destination face, shared axis): one inverse FFT each
        acc: dict = {}
        spec: dict = {}
        for fi, gi, s_ax, K, area in self._perp:
            g = S.faces[gi]
            key = (gi, s_ax)
            if key not in spec:
                pos = g.axes.index(s_ax)
                Bg = np.moveaxis(parts[gi], pos, 0)  # (n_s, n_other, C)
                spec[key] = np.fft.rfft(Bg, n=self.nfft[s_ax], axis=0)
            Y = np.matmul(K, spec[key]) / area  # (nf, n_other_f, C)
            k2 = (fi, s_ax)
            acc[k2] = acc[k2] + Y if k2 in acc else Y
        for (fi, s_ax), Yf in acc.items():
            f = S.faces[fi]
            ns = S.counts[s_ax]
            y = np.fft.irfft(Yf, n=self.nfft[s_ax], axis=0)[ns - 1:2 * ns - 1]
            pos = f.axes.index(s_ax)
            out[fi] += np.moveaxis(y, 0, pos)
        return np.concatenate([o.reshape(-1, C) for o in out], axis=0)

    def dense(self) -> np.ndarray:
        """The full matrix F (P, P), ``F[j, k]`` = fraction of the flux leaving j that reaches k,
        gathered from the same Toeplitz kernels (small grids only: P^2 float64; refuses
        P > 8000, i.e. 0.5 GB)."""
        S = self.s
        P = S.n
        if P > 8000:
            raise ValueError(f"dense F of {P} patches would need {P * P * 8 / 1e9:.1f} GB")
        F = np.zeros((P, P))
        for fi, gi, AF in self._par_sp:
            f, g = S.faces[fi], S.faces[gi]
            n0, n1 = f.shape
            ia = np.arange(n0)[:, None] - np.arange(n0)[None, :] + n0 - 1
            ib = np.arange(n1)[:, None] - np.arange(n1)[None, :] + n1 - 1
            blk = AF[ia[:, None, :, None], ib[None, :, None, :]].reshape(f.n, g.n)
            F[f.offset:f.offset + f.n, g.offset:g.offset + g.n] = blk / f.patch_area_m2
            F[g.offset:g.offset + g.n, f.offset:f.offset + f.n] = blk.T / g.patch_area_m2
        for fi, gi, s_ax, AF in self._perp_sp:
            f, g = S.faces[fi], S.faces[gi]
            ns, ny, ne = S.counts[s_ax], AF.shape[1], AF.shape[2]
            ia = np.arange(ns)[:, None] - np.arange(ns)[None, :] + ns - 1  # (a, c)
            blk = AF[ia[:, None, :, None], np.arange(ny)[None, :, None, None], np.arange(ne)[None, None, None, :]]
            # (a, y, c, e) -> f's (axes0, axes1) x g's (axes0, axes1)
            if f.axes.index(s_ax) == 1:
                blk = blk.transpose(1, 0, 2, 3)
            if g.axes.index(s_ax) == 1:
                blk = blk.transpose(0, 1, 3, 2)
            blk = blk.reshape(f.n, g.n)
            F[f.offset:f.offset + f.n, g.offset:g.offset + g.n] = blk / f.patch_area_m2
            F[g.offset:g.offset + g.n, f.offset:f.offset + f.n] = blk.T / g.patch_area_m2
        return F

    def dense_by_apply(self) -> np.ndarray:
        """F by applying the FFT operator to the identity (a check of :meth:`dense`; slow)."""
        return self.apply(np.eye(self.s.n))


# ---------------------------------------------------------------------------- emission
def emission_intensity(led_xyz, pts, m, luminaire=None):
    """Radiant intensity per optical watt towards points, W/sr per W, shape (..., M).

    ``(m+1)/(2 pi) cos^m(phi)`` for a downward Lambertian LED of order m (paper Eq. 1), or
    ``luminaire.intensity_toward(q - s)`` (isci.physics.luminaire, normalised to 1 W).
    """
    s = np.asarray(led_xyz, float).reshape(-1, 3)
    q = np.asarray(pts, float)
    v = q[..., None, :] - s  # (..., M, 3) LED -> point
    if luminaire is not None:
        return luminaire.intensity_toward(v)
    d = np.sqrt(np.einsum("...k,...k->...", v, v))
    cphi = -v[..., 2] / d
    return np.where(cphi > 0, (m + 1.0) / _TWO_PI * np.power(np.clip(cphi, 0.0, None), m), 0.0)


def _gauss(n):
    x, w = np.polynomial.legendre.leggauss(int(n))
    return 0.5 * (x + 1.0), 0.5 * w  # on [0, 1], weights sum to 1


def _face_nodes(f: Face, order: int):
    """Gauss-Legendre nodes of every patch of a face: points (n, q^2, 3) and weights (q^2,)."""
    u, w = _gauss(order)
    e0, e1 = f.edges
    x0 = e0[:-1, None] + (e0[1:] - e0[:-1])[:, None] * u  # (n0, q)
    x1 = e1[:-1, None] + (e1[1:] - e1[:-1])[:, None] * u
    n0, n1 = f.shape
    q = len(u)
    pts = np.empty((n0, n1, q, q, 3))
    pts[..., f.axis] = f.plane_m
    pts[..., f.axes[0]] = x0[:, None, :, None]
    pts[..., f.axes[1]] = x1[None, :, None, :]
    return pts.reshape(n0 * n1, q * q, 3), (w[:, None] * w[None, :]).ravel()


def emission_irradiance(surfaces: RoomSurfaces, led_xyz, m, luminaire=None, order: int = 4):
    """Mean direct irradiance of every patch per optical watt of each LED, (P, M), W/m^2 per W.

    ``E0_k = mean over the patch of I(q - s) cos(alpha) / d^2`` by ``order x order``
    Gauss-Legendre quadrature (patches touching an LED are not special-cased: the LEDs sit on
    the ceiling, which they do not illuminate). The flux reaching the surfaces,
    ``sum_k A_k E0_k``, equals the emitted watt to the quadrature error (1e-6 at order 4 in
    the paper room, measured in tests/test_radiosity.py).
    """
    s = np.asarray(led_xyz, float).reshape(-1, 3)
    out = []
    for f in surfaces.faces:
        pts, w = _face_nodes(f, order)  # (n, Q, 3)
        v = pts[:, :, None, :] - s  # (n, Q, M, 3)
        d2 = np.einsum("nqmk,nqmk->nqm", v, v)
        cos_a = -(v[..., f.axis] * f.inward) / np.sqrt(d2)  # the patch faces the LED when n . (s - q) > 0
        I = emission_intensity(s, pts, m, luminaire)  # (n, Q, M)
        e = np.where(cos_a > 0, I * np.clip(cos_a, 0.0, None) / d2, 0.0)
        out.append(np.einsum("nqm,q->nm", e, w))
    return np.vstack(out)


# ---------------------------------------------------------------------------- solve
@dataclass
class RadiosityResult:
    """Radiosities per bounce order, W/m^2 per W emitted (columns = LEDs or any sources).

    orders : list of (P, C): ``orders[n-1] = B^(n)`` for n = 1 .. len(orders)
    total : (P, C) sum over all computed orders (all bounces when ``converged``)
    converged : bool, tail_estimate : relative size of the neglected tail (0 for a fixed K)
    """

    orders: list = field(default_factory=list)
    total: np.ndarray | None = None
    converged: bool = False
    iterations: int = 0
    tail_estimate: float = 0.0


def solve_radiosity(transport: Transport, E0, bounces: int | None = None, tol: float = 1e-10,
                    max_bounces: int = 10_000, keep_orders: int = 0) -> RadiosityResult:
    """Solve ``B = rho (E0 + F B)`` by its Neumann series (one bounce per term).

    Parameters
    ----------
    transport : Transport
    E0 : (P, C) direct irradiance, W/m^2 per W.
    bounces : int or None
        K >= 1: exactly bounces 1..K; None: all bounces, stopped when the estimated tail
        ``|B^(n)| r / (1 - r)`` (r the last ratio of successive orders, 1-norm) falls below
        ``tol |B|``. The series converges for rho < 1 (spectral radius of rho F <= max rho).
    keep_orders : int
        Keep ``B^(n)`` for n <= keep_orders (or all, for a fixed K) in ``orders``.
    """
    rho = transport.s.rho[:, None]
    E0 = np.asarray(E0, float)
    cur = rho * E0
    total = cur.copy()
    res = RadiosityResult()
    keep = bounces if bounces is not None else keep_orders
    if keep >= 1:
        res.orders.append(cur.copy())
    n = 1
    prev_norm = float(np.abs(cur).sum())
    limit = bounces if bounces is not None else max_bounces
    while n < limit:
        if prev_norm == 0.0:
            res.converged = True
            break
        cur = rho * transport.apply(cur)
        n += 1
        total += cur
        if n <= keep:
            res.orders.append(cur.copy())
        norm = float(np.abs(cur).sum())
        if bounces is None:
            r = norm / prev_norm if prev_norm > 0 else 0.0
            tail = norm * r / (1.0 - r) if r < 1 else math.inf
            tot = float(np.abs(total).sum())
            if tail <= tol * tot:
                res.converged = True
                res.tail_estimate = tail / tot if tot > 0 else 0.0
                break
        prev_norm = norm
    if bounces is not None:
        res.converged = True
    res.total = total
    res.iterations = n
    return res


# ---------------------------------------------------------------------------- receivers
def _unique_index(vals, decimals=12):
    u, inv = np.unique(np.round(vals, decimals), return_inverse=True)
    return u, inv.reshape(np.shape(vals))


def _unique_offsets(edges, coord, decimals=12):
    """Unique values of ``edges[None, :] - coord[:, None]`` and their index (L, n), computed on
    the unique receiver coordinates first (a grid has few)."""
    uc, inv = np.unique(coord, return_inverse=True)
    u, ism = _unique_index(edges[None, :] - uc[:, None], decimals)
    return u, ism[inv.reshape(-1)]


def _corner_weights(Bf):
    """Corner weights of a piecewise-constant field (n0, n1, C) -> (n0+1, n1+1, C):
    ``W[A, B] = sum_{i,j in {0,1}} (-1)^(i+j) X[A-i, B-j]`` (zero outside)."""
    n0, n1 = Bf.shape[:2]
    P = np.zeros((n0 + 2, n1 + 2) + Bf.shape[2:])
    P[1:-1, 1:-1] = Bf
    return P[1:, 1:] - P[:-1, 1:] - P[1:, :-1] + P[:-1, :-1]


def _front(f: Face, rx, up: bool):
    """Which receivers face (part of) face f: the plane of a floor/ceiling must be in front."""
    if f.axis == 2:
        dz = f.plane_m - rx[:, 2]
        return (dz > 0) if up else (dz < 0)
    return np.abs(rx[:, f.axis] - f.plane_m) > 0


def receiver_irradiance(surfaces: RoomSurfaces, X, rx_xyz, up: bool = True, block: int = 512):
    """Irradiance ``sum_k X_k F_{r->k}`` at points facing straight up (or down), (L, C).

    Exact (point-to-rectangle form factors, Howell B-2/B-3), full hemisphere (illuminance, or
    a PD with a 90 deg FOV). Floor/ceiling: corner sums of :func:`point_parallel`; walls:
    :func:`point_perpendicular` with every wall rectangle clipped to the half-space in front of
    the receiver plane. Per face the corner function is evaluated once on the unique corner
    offsets (a regular receiver grid commensurate with the patch grid has few) and gathered
    in blocks of ``block`` receivers.

    Parameters
    ----------
    X : (P, C) radiosities (W/m^2 per unit); rx_xyz : (L, 3) points strictly inside the room, m.

    Returns
    -------
    (L, C) irradiance, W/m^2 per unit of X. Memory: block x (n0+1) x (n1+1) float64 per gather.
    """
    rx = np.asarray(rx_xyz, float).reshape(-1, 3)
    X = np.asarray(X, float)
    L, C = len(rx), X.shape[1]
    out = np.zeros((L, C))
    sgn = 1.0 if up else -1.0
    for f, Xf in zip(surfaces.faces, surfaces.split(X)):
        if not np.any(Xf):
            continue
        W = _corner_weights(Xf)  # (nA, nB, C)
        e0, e1 = f.edges
        ok = _front(f, rx, up)
        idx = np.nonzero(ok)[0]
        if idx.size == 0:
            continue
        r = rx[idx]
        if f.axis == 2:
            c = np.abs(f.plane_m - r[:, 2])
            ua, ia = _unique_offsets(e0, r[:, f.axes[0]])
            ub, ib = _unique_offsets(e1, r[:, f.axes[1]])
            uc, ic = _unique_index(c)
            if ua.size * ub.size * uc.size <= 4 * len(r) * W.shape[0] * W.shape[1]:
                T = point_parallel(ua[:, None, None], ub[None, :, None], uc[None, None, :])
                get = lambda s: T[ia[s][:, :, None], ib[s][:, None, :], ic[s][:, None, None]]  # noqa: E731
            else:
                get = lambda s: point_parallel(ua[ia[s]][:, :, None], ub[ib[s]][:, None, :],  # noqa: E731
                                               uc[ic[s]][:, None, None])
        else:
            # wall: along-wall axis s (horizontal), vertical axis 2
            s_ax = f.axes[0] if f.axes[0] != 2 else f.axes[1]
            es, ez = (e0, e1) if f.axes[0] == s_ax else (e1, e0)
            if f.axes[0] != s_ax:
                W = W.transpose(1, 0, 2)
            c = np.abs(r[:, f.axis] - f.plane_m)
            ua, ia = _unique_offsets(es, r[:, s_ax])
            ub, ib = _unique_offsets(ez, r[:, 2])
            ub = np.clip(sgn * ub, 0.0, None)  # heights in front of the receiver plane (repeats allowed)
            uc, ic = _unique_index(c)
            if ua.size * ub.size * uc.size <= 4 * len(r) * W.shape[0] * W.shape[1]:
                T = point_perpendicular(ua[:, None, None], ub[None, :, None], uc[None, None, :])
                get = lambda s: T[ia[s][:, :, None], ib[s][:, None, :], ic[s][:, None, None]]  # noqa: E731
            else:
                get = lambda s: point_perpendicular(ua[ia[s]][:, :, None], ub[ib[s]][:, None, :],  # noqa: E731
                                                    uc[ic[s]][:, None, None])
            W = sgn * W  # heights measured downwards for a down-facing receiver reverse the z limits
            nA, nB = W.shape[:2]
            if np.all(ib == ib[:1]) and ua.size * uc.size * nA * C <= 3e7 and \
                    ua.size * ub.size * uc.size <= 4 * len(r) * nA * nB:
                # one receiver height: contract the heights first, Q[a, c, A] = sum_B T[a, B, c] W[A, B]
                Tz = T[:, ib[0], :].transpose(0, 2, 1).reshape(-1, nB)  # (ua uc, nB)
                Q = (Tz @ W.transpose(1, 0, 2).reshape(nB, -1)).reshape(ua.size, uc.size, nA, C)
                rows = (ia * uc.size + ic[:, None]) * nA + np.arange(nA)[None, :]  # (L, nA)
                Qf = Q.reshape(-1, C)
                for k0 in range(0, len(r), 4 * block):
                    sl = slice(k0, k0 + 4 * block)
                    out[idx[sl]] += np.take(Qf, rows[sl], axis=0).sum(axis=1)
                continue
        Wm = W.reshape(-1, C)
        for k0 in range(0, len(r), block):
            sl = slice(k0, k0 + block)
            Tb = get(sl)
            out[idx[sl]] += Tb.reshape(len(Tb), -1) @ Wm
    return out


def receiver_factors(surfaces: RoomSurfaces, rx_xyz, up: bool = True) -> np.ndarray:
    """Exact point-to-patch form factors ``F_{r->k}`` (L, P) for up/down-facing points (full
    hemisphere): the per-patch corner sums behind :func:`receiver_irradiance`. Dense: for a
    few receivers (impulse responses), L x P float64."""
    rx = np.asarray(rx_xyz, float).reshape(-1, 3)
    out = np.zeros((len(rx), surfaces.n))
    sgn = 1.0 if up else -1.0
    for f in surfaces.faces:
        e0, e1 = f.edges
        ok = _front(f, rx, up)
        r = rx[ok]
        if not len(r):
            continue
        if f.axis == 2:
            c = np.abs(f.plane_m - r[:, 2])[:, None, None]
            T = point_parallel((e0[None, :] - r[:, [f.axes[0]]])[:, :, None],
                               (e1[None, :] - r[:, [f.axes[1]]])[:, None, :], c)
        else:
            s_ax = f.axes[0] if f.axes[0] != 2 else f.axes[1]
            c = np.abs(r[:, f.axis] - f.plane_m)[:, None, None]
            es = (e0 if f.axes[0] == s_ax else e1)[None, :] - r[:, [s_ax]]
            ez = np.clip(sgn * ((e1 if f.axes[0] == s_ax else e0)[None, :] - r[:, [2]]), 0.0, None)
            T = sgn * point_perpendicular(es[:, :, None], ez[:, None, :], c)
            if f.axes[0] != s_ax:
                T = T.transpose(0, 2, 1)
        Fk = T[:, 1:, 1:] - T[:, :-1, 1:] - T[:, 1:, :-1] + T[:, :-1, :-1]
        out[np.ix_(ok, np.arange(f.offset, f.offset + f.n))] = Fk.reshape(len(r), -1)
    return out


def receiver_factors_quadrature(surfaces: RoomSurfaces, rx_xyz, rx_normal, fov_rad, order: int = 6) -> np.ndarray:
    """Point-to-patch factors restricted to a FOV, ``(1/pi) int_k cos(beta) cos(psi) / d^2
    [psi <= Psi] dA`` (L, P), by ``order x order`` Gauss-Legendre points per patch.

    For a receiver whose FOV is below 90 deg (the sensing PDs; Eq. 4's FOV rule applied inside
    each patch). Error: the FOV edge cuts patches (a step inside the quadrature); measured
    against the exact factors at 90 deg and by doubling the order in the tests.
    Memory: L x P x order^2 float64 per face block.
    """
    rx = np.asarray(rx_xyz, float).reshape(-1, 3)
    nr = np.asarray(rx_normal, float)
    cosfov = math.cos(fov_rad) - 1e-12
    out = np.zeros((len(rx), surfaces.n))
    for f in surfaces.faces:
        pts, w = _face_nodes(f, order)  # (n, Q, 3)
        A = f.patch_area_m2
        for l, r in enumerate(rx):
            v = pts - r  # (n, Q, 3) receiver -> surface point
            d2 = np.einsum("nqk,nqk->nq", v, v)
            d = np.sqrt(d2)
            cpsi = (v @ nr) / d
            cbeta = -(v[..., f.axis] * f.inward) / d
            ok = (cpsi >= cosfov) & (cbeta > 0) & (cpsi > 0)
            k = np.where(ok, cpsi * cbeta / (math.pi * d2), 0.0)
            out[l, f.offset:f.offset + f.n] = (k @ w) * A
    return out


# ---------------------------------------------------------------------------- a scenario's room
def bounces_of(model: str, bounces: int | None) -> int | None:
    """Bounce count of ``reflections.model``: "first" -> 1, "all" -> ``bounces`` (None: all);
    "none" -> 0."""
    if model == "none":
        return 0
    if model == "first":
        return 1
    return bounces


class RoomLight:
    """Multi-bounce light of one scenario's room for its LEDs (steady state, per optical watt).

    Parameters
    ----------
    scenario : isci.scenario.Scenario
        Room size, ``surfaces`` (reflectivities), ``reflections`` (model, bounces, patch_m,
        tolerance, emission_order, pd_order) and the LEDs' Lambertian order.
    led_xyz : (M, 3) LED positions, m.
    luminaire : isci.physics.luminaire.Luminaire or None (None: Lambertian of order m, facing down).
    bounces : int or None, optional
        Override of the scenario's bounce count (0 is not allowed here).
    keep_orders : int
        Keep the radiosity of the first ``keep_orders`` bounce orders (``isci channel``).

    Attributes
    ----------
    surfaces : RoomSurfaces; transport : Transport
    E0 : (P, M) direct irradiance of every patch, W/m^2 per W
    result : RadiosityResult, ``result.total`` (P, M) radiosity B of all computed bounces, W/m^2 per W
    """

    def __init__(self, scenario, led_xyz, luminaire=None, bounces: int | None | str = "scenario",
                 keep_orders: int = 0, patch_m: float | None = None):
        sc = scenario
        rf = sc.reflections
        r = sc.room
        self.scenario = sc
        self.led_xyz = np.asarray(led_xyz, float).reshape(-1, 3)
        self.m = float(sc.leds.m)
        self.luminaire = luminaire
        if bounces == "scenario":  # "first": 1; "all" (or "none": a caller that wants reflections anyway): K or all
            bounces = 1 if rf.model == "first" else rf.bounces
        self.bounces = bounces
        self.surfaces = RoomSurfaces((r.length_m, r.width_m, r.height_m), sc.surface_reflectivities(),
                                     patch_m or rf.patch_m)
        self.transport = Transport(self.surfaces)
        self.E0 = emission_irradiance(self.surfaces, self.led_xyz, self.m, luminaire, rf.emission_order)
        self.result = solve_radiosity(self.transport, self.E0, self.bounces, rf.tolerance, keep_orders=keep_orders)

    @property
    def B(self) -> np.ndarray:
        """Radiosity of every patch, all computed bounces, (P, M), W/m^2 per W."""
        return self.result.total

    def irradiance(self, rx_xyz, rx_normal=(0.0, 0.0, 1.0), fov_rad: float = math.pi / 2, X=None) -> np.ndarray:
        """Reflected irradiance at points (L, M), W/m^2 per W emitted: exact for a full
        hemisphere facing up/down, Gauss-Legendre (``reflections.pd_order``) inside a FOV < 90 deg
        or for another normal. ``X`` replaces the radiosity (default ``B``)."""
        X = self.B if X is None else X
        nr = np.asarray(rx_normal, float)
        vertical = abs(abs(nr[2]) - 1.0) < 1e-12
        if fov_rad >= math.pi / 2 - 1e-12 and vertical:
            return receiver_irradiance(self.surfaces, X, rx_xyz, up=nr[2] > 0)
        R = receiver_factors_quadrature(self.surfaces, rx_xyz, nr, fov_rad, self.scenario.reflections.pd_order)
        return R @ X

    def pd_gain(self, rx_xyz, area_m2, fov_rad, n, filter_gain=1.0, rx_normal=(0.0, 0.0, 1.0), X=None):
        """Reflected DC gain (L, M) of PDs (area A, FOV Psi, concentrator index n, filter T_s):
        ``A T_s g E_r`` with ``g = n^2 / sin^2 Psi`` inside the FOV (paper Eq. 2), dimensionless."""
        g = float(n) ** 2 / math.sin(float(fov_rad)) ** 2
        return area_m2 * filter_gain * g * self.irradiance(rx_xyz, rx_normal, fov_rad, X)

    def absorbed_flux(self) -> np.ndarray:
        """Flux absorbed by every patch (P, M), W per W: ``(1 - rho) A (E0 + F B)``."""
        S = self.surfaces
        return ((1.0 - S.rho) * S.areas)[:, None] * (self.E0 + self.transport.apply(self.B))
