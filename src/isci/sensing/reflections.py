"""Sensing with room reflections (issue 12, item 4; docs/reflections.md "Sensing").

With ``reflections.model != "none"`` the sensing PDs receive, besides the paper's first-order
floor light (Eq. 4, :mod:`isci.sensing.nlos`), everything else the room reflects: light off the
walls and ceiling and every later bounce. The person changes that light too. This module adds
to the empty-room PD gain and to the change tensor D (K, M, N) [W/W]:

Empty room (all bounces of ``reflections.bounces``): ``sum_k R_jk (B_ki - B^(1)_ki [k on the
floor])`` with B the radiosity of the fine grid (``reflections.patch_m``) and R_jk the sensing
PD's FOV-limited factor (W at PD j per W/m^2 of radiosity at patch k, A_s T_s g included);
the floor's first bounce is Eq. 4 and stays where it is.

The body (terms of second order: one body reflection and at least one surface reflection, or
one surface path the body hides), on a coarse grid of ``reflections.sensing_patch_m`` patches
and with the body lumped into ``lumps`` (top face + each side face cut in ~0.4 m strips):

* T1  surfaces -> body -> PD:  lump u irradiated by the room, ``E_u = sum_k B_k A_k G_uk``
  (``G_uk = cos theta_u cos beta_k / (pi d^2)``), reflected to PD j as in Eq. 5:
  ``rho_u A_u A_s / pi E_u b_uj`` (b: :func:`isci.sensing.nlos.receiver_factor`).
* T2  LED -> body -> surfaces (-> every further bounce) -> PD: the lump's exitance
  ``rho_u E_dir,u`` adds irradiance ``rho_u E_dir,u A_u G_uk`` on patch k; PD j responds with
  ``Y_jk``, the all-bounce adjoint ``Y = R (I - rho F)^(-1) rho`` (computed with F^T = A F A^-1).
* T3  the body hides floor patches from PD j (same segment-box shadow as Eq. 7): their
  radiosity beyond the first bounce, ``-sum_k R_jk (B_k - B^(1)_k)``, is lost.
* T4  the body shadows floor patches from LED i: their direct light no longer feeds the
  further bounces, ``-sum_k E0_ki (Y_jk - rho_k R_jk)`` (the direct floor -> PD part is Eq. 7's).

* T5  surfaces -> body -> surfaces (-> further bounces) -> PD: the room light the body
  intercepts, re-emitted, ``rho_u A_u E_u G_uk Y_jk``.
* T6  the body blocks surface-to-surface exchange: lump u intercepts ``B_k A_k A_u G_uk`` from
  patch k, which would have landed on the patch its ray continues to (``_hit``): that
  irradiance and all its further bounces are lost (``-Y / A`` at the hit patch).
* T7  the body blocks LED -> wall/ceiling light the same way (LED -> floor is T4 and Eq. 7).

T1..T4 are the second-order terms the issue asks for; T5..T7 complete the model to first
order in the body and all orders in the room (a convex body never sees itself, so there is
no body -> body path). Measured against an independent brute-force radiosity with the body
inside (tests/_body_reference.py): the strict second order even has the wrong sign of the
reflected part; T1..T7 agree to the reference's own discretisation (docs/reflections.md).
Neglected: paths meeting the body twice (body -> room -> body), walls hidden from a PD (its
60 deg FOV looks at the floor), the double removal of a path both shadowed and hidden.
The smooth lump fields (E_u, GY_u and T6) are computed on a lattice of body positions of
spacing ``sensing_patch_m`` and interpolated bilinearly (error ~3 %, tested); T1-T4 and T7's
geometry are exact per position.

Memory per block of 16 positions: 16 x U x P x N float64 for T6 (16 x 17 x 1,760 x 8 = 31 MB at 0.25 m).
"""

from __future__ import annotations

import math

import numpy as np

from ..physics.radiosity import RoomLight, emission_intensity, receiver_factors_quadrature
from .body import shadow_x_intervals
from .nlos import receiver_factor

__all__ = ["BodyReflections", "body_lumps", "floor_shadow_mask"]

_DOWN = np.array([0.0, 0.0, -1.0])


def body_lumps(width_m, depth_m, height_m, strip_m=0.4):
    """Lumped body patches: the top face and each side face cut into ceil(h / strip) strips.

    Returns offsets (U, 3) from the footprint centre (z above the floor), normals (U, 3), areas (U,).
    """
    w, d, h = float(width_m), float(depth_m), float(height_m)
    nz = max(1, int(math.ceil(h / strip_m - 1e-9)))
    zc = (np.arange(nz) + 0.5) * h / nz
    off, nor, area = [[0.0, 0.0, h]], [[0.0, 0.0, 1.0]], [w * d]
    for nrm, c, side in (((1, 0, 0), (w / 2, 0), d), ((-1, 0, 0), (-w / 2, 0), d),
                         ((0, 1, 0), (0, d / 2), w), ((0, -1, 0), (0, -d / 2), w)):
        for z in zc:
            off.append([c[0], c[1], z])
            nor.append(list(nrm))
            area.append(side * h / nz)
    return np.array(off), np.array(nor, float), np.array(area)


def floor_shadow_mask(xy, src_xyz, floor_xy, width_m, depth_m, height_m):
    """Floor points whose segment to a ceiling point passes through the body box, (B, S, Kf) bool.

    Segment ``q + t (S - q)``, t in [0, h / z_S] inside the box's height; slab test in x and y.
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    S = np.asarray(src_xyz, float).reshape(-1, 3)
    q = np.asarray(floor_xy, float).reshape(-1, 2)
    tmax = height_m / S[:, 2]  # (S,)
    lo = np.zeros((len(xy), len(S), len(q)))
    hi = np.broadcast_to(tmax[None, :, None], lo.shape).copy()
    for ax, half in ((0, width_m / 2), (1, depth_m / 2)):
        a = q[None, None, :, ax]
        dv = S[None, :, None, ax] - a  # (1, S, Kf)
        b0 = xy[:, None, None, ax] - half
        b1 = xy[:, None, None, ax] + half
        with np.errstate(divide="ignore", invalid="ignore"):
            t0 = (b0 - a) / dv
            t1 = (b1 - a) / dv
        tl = np.where(dv != 0, np.minimum(t0, t1), np.where((a >= b0) & (a <= b1), -np.inf, np.inf))
        th = np.where(dv != 0, np.maximum(t0, t1), np.where((a >= b0) & (a <= b1), np.inf, -np.inf))
        lo = np.maximum(lo, tl)
        hi = np.minimum(hi, th)
    return lo <= hi


class BodyReflections:
    """Reflection terms of the sensing model of a :class:`~isci.sensing.table.SensingModel`.

    Attributes
    ----------
    empty_extra : (M, N) empty-room PD gain beyond the first-order floor light, W/W (fine grid)
    """

    def __init__(self, model, system, block: int = 64):
        sc = system.scenario
        rf, s, u = sc.reflections, sc.sensing, sc.user
        self.model = model
        self.block = int(block)
        fov = math.radians(s.fov_deg)
        self.fov = fov
        g = s.refractive_index**2 / math.sin(fov) ** 2
        self.kr = s.area_m2 * s.filter_gain * g
        pd = model.pd_xyz
        lum = getattr(system, "luminaire", None)
        # empty room on the fine grid (the System's), floor first bounce excluded (that is Eq. 4)
        fine = system.room_light
        Sf = fine.surfaces
        X = fine.B.copy()
        fl = Sf.face("floor")
        X[fl.offset:fl.offset + fl.n] -= (Sf.rho[:, None] * fine.E0)[fl.offset:fl.offset + fl.n]
        self.empty_extra = fine.pd_gain(pd, s.area_m2, fov, s.refractive_index, s.filter_gain, _DOWN, X).T  # (M, N)
        # coarse grid for the body's terms
        rl = RoomLight(sc, model.led_xyz, lum, patch_m=rf.sensing_patch_m, keep_orders=1)
        self.rl = rl
        S = rl.surfaces
        self.S = S
        B1 = rl.result.orders[0]
        self.B = rl.B  # (P, M)
        self.Bhigh = rl.B - B1
        self.E0 = rl.E0
        self.R = self.kr * receiver_factors_quadrature(S, pd, _DOWN, fov, rf.pd_order)  # (N, P) W per W/m^2
        self.Y = self._adjoint(rl, self.R)  # (N, P)
        self.Yp = self.Y - self.R * S.rho[None, :]
        self.YoA = self.Y / S.areas[None, :]  # response to a flux (W) landing on patch k
        self.offsets, self.normals, self.areas = body_lumps(u.width_m, u.depth_m, u.height_m)
        self.rho_u = u.reflectivity
        self.lum = lum
        fl = S.face("floor")
        self.floor_sl = slice(fl.offset, fl.offset + fl.n)
        # shadow coverage of a floor patch: exact along x (interval overlap), sampled on `sub` rows in y
        self.sub = int(max(1, math.ceil(S.patch_m / 0.05 - 1e-9)))
        uu = (np.arange(self.sub) + 0.5) / self.sub
        e0, e1 = fl.edges  # floor axes (x, y)
        self.floor_x_edges = e0
        self.floor_sub_y = (e1[:-1, None] + np.diff(e1)[:, None] * uu).ravel()  # (n1 sub,)
        self.floor_shape = fl.shape

    @staticmethod
    def _adjoint(rl, R):
        """``Y = R (I - rho F)^-1 rho`` (N, P) by the Neumann series of ``F^T = A F A^-1``,
        truncated like the scenario's bounces (K bounces: K - 1 further terms)."""
        S, T = rl.surfaces, rl.transport
        A, rho = S.areas[:, None], S.rho[:, None]
        v = R.T.copy()  # (P, N)
        acc = v.copy()
        extra = 10_000 if rl.bounces is None else rl.bounces - 1
        for _ in range(extra):
            v = A * T.apply(rho * v / A)
            acc += v
            if np.abs(v).sum() <= 1e-12 * np.abs(acc).sum():
                break
        return (rho * acc).T

    def _hit(self, c, v):
        """Index of the room patch where rays from points c along directions v (..., 3) leave
        the box (the light a lump intercepts would have landed there). Vectorised: the exit
        axis is the smallest positive distance to a wall plane; the patch index follows from
        the uniform grid of each axis."""
        S = self.S
        D = S.dims
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(v > 0, D - c, -c) / v  # distance (in units of |v|) to each axis' exit plane
        t = np.where(v != 0, t, np.inf)
        ax = np.argmin(t, axis=-1)
        tt = np.take_along_axis(t, ax[..., None], -1)
        p = c + tt * v
        hi = np.take_along_axis(v, ax[..., None], -1)[..., 0] > 0
        n = np.asarray(S.counts)
        h = D / n
        I = np.clip((p / h).astype(np.intp), 0, n - 1)  # (..., 3) cell index along every axis
        ix, iy, iz = I[..., 0], I[..., 1], I[..., 2]
        ia0 = np.where(ax == 0, iy, ix)  # first in-plane axis: y for x-walls, else x
        ia1 = np.where(ax == 2, iy, iz)  # second: y for floor/ceiling, else z
        n1 = np.where(ax == 2, n[1], n[2])
        code = 2 * ax + hi  # FACE order: floor(2,0) ceiling(2,1) x0 x1 y0 y1
        offs = np.empty(6, np.intp)
        for f in S.faces:
            offs[2 * f.axis + int(f.plane_m > 0)] = f.offset
        return offs[code] + ia0 * n1 + ia1

    def _fields(self, xy):
        """Fields of the lumps at body positions (B, 2), exact P-sized sums:

        * ``E_u`` (B, U, M): irradiance of lump u from the room, W/m^2 per W;
        * ``GY_u`` (B, U, N): PD response to a unit exitance of lump u (all further bounces);
        * ``X`` (B, M, N): the blocked surface-to-surface exchange (T6): every lump intercepts
          ``B_k A_k A_u G_uk`` from patch k, which would have landed on the patch its ray reaches.
        """
        c = np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)[:, None, :] + self.offsets[None]  # (B, U, 3)
        nrm = self.normals
        Sq, Sn, SA = self.S.centres, self.S.normals, self.S.areas
        v = Sq[None, None, :, :] - c[:, :, None, :]  # (B, U, P, 3) lump -> patch
        d2 = np.einsum("bupk,bupk->bup", v, v)
        d = np.sqrt(d2)
        cth = np.einsum("bupk,uk->bup", v, nrm) / d
        cbe = -np.einsum("bupk,pk->bup", v, Sn) / d
        G = np.where((cth > 0) & (cbe > 0), cth * cbe / (math.pi * d2), 0.0)  # (B, U, P)
        del d2, d, cth, cbe
        hit = self._hit(np.broadcast_to(c[:, :, None, :], v.shape), -v)  # continuation beyond the lump
        del v
        B, U, P = G.shape
        W = (G * self.areas[None, :, None]).reshape(B, U * P)
        AB = np.tile(SA[:, None] * self.B, (U, 1))  # (U P, M)
        Yh = self.YoA.T[hit.reshape(B, U * P)]  # (B, U P, N)
        X = -np.matmul((W[:, :, None] * AB[None]).transpose(0, 2, 1), Yh)  # (B, M, N)
        return G @ (SA[:, None] * self.B), G @ self.Y.T, X

    def _lattice(self):
        """The fields on a lattice of body positions (spacing ``sensing_patch_m``, covering the
        room), for bilinear interpolation: E_u and GY_u vary slowly with the position."""
        if getattr(self, "_lat", None) is None:
            r = self.model.scenario.room
            h = self.S.patch_m
            xs = np.linspace(0.0, r.length_m, max(2, int(math.ceil(r.length_m / h)) + 1))
            ys = np.linspace(0.0, r.width_m, max(2, int(math.ceil(r.width_m / h)) + 1))
            gx, gy = np.meshgrid(xs, ys, indexing="ij")
            pts = np.column_stack([gx.ravel(), gy.ravel()])
            E, GY, X = [], [], []
            for k0 in range(0, len(pts), 16):
                e, g, x = self._fields(pts[k0:k0 + 16])
                E.append(e)
                GY.append(g)
                X.append(x)
            U = len(self.areas)
            self._lat = (xs, ys, np.concatenate(E).reshape(len(xs), len(ys), U, -1),
                         np.concatenate(GY).reshape(len(xs), len(ys), U, -1),
                         np.concatenate(X).reshape(len(xs), len(ys), self.model.M, self.model.N))
        return self._lat

    def _interp(self, xy):
        xs, ys, E, GY, X = self._lattice()
        fx = np.clip((xy[:, 0] - xs[0]) / (xs[1] - xs[0]), 0, len(xs) - 1 - 1e-12)
        fy = np.clip((xy[:, 1] - ys[0]) / (ys[1] - ys[0]), 0, len(ys) - 1 - 1e-12)
        ix, iy = fx.astype(int), fy.astype(int)
        tx, ty = (fx - ix)[:, None, None], (fy - iy)[:, None, None]

        def bil(A):
            return ((1 - tx) * (1 - ty) * A[ix, iy] + tx * (1 - ty) * A[ix + 1, iy]
                    + (1 - tx) * ty * A[ix, iy + 1] + tx * ty * A[ix + 1, iy + 1])

        return bil(E), bil(GY), bil(X)

    def terms(self, xy, exact: bool = False) -> dict:
        """The terms T1..T5 at positions (B, 2), each (B, M, N) W/W. The room fields of
        T1/T2 are interpolated from the lattice unless ``exact``."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        sc = self.model.scenario
        u, s = sc.user, sc.sensing
        nrm = self.normals
        c = np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)[:, None, :] + self.offsets[None]  # (B, U, 3)
        if exact:
            parts = [self._fields(xy[k0:k0 + 16]) for k0 in range(0, len(xy), 16)]
            E_u, GY, T6 = (np.concatenate([p_[i] for p_ in parts]) for i in range(3))
        else:
            E_u, GY, T6 = self._interp(xy)
        # T1: surfaces -> lump -> PD
        b = receiver_factor(c.reshape(-1, 3), np.repeat(nrm[None], len(xy), 0).reshape(-1, 3),
                            self.model.pd_xyz, self.fov, s.refractive_index, s.filter_gain).reshape(len(xy), -1,
                                                                                                   self.model.N)
        k1 = self.rho_u * self.areas * s.area_m2 / math.pi
        T1 = np.einsum("bum,bun,u->bmn", E_u, b, k1)
        # T2: LED -> lump -> surfaces -> PD (all bounces)
        vl = c[:, :, None, :] - self.model.led_xyz[None, None]  # (B, U, M, 3) LED -> lump
        dl2 = np.einsum("bumk,bumk->bum", vl, vl)
        ca = -np.einsum("bumk,uk->bum", vl, nrm) / np.sqrt(dl2)
        I = emission_intensity(self.model.led_xyz, c, self.model.m, self.lum)  # (B, U, M)
        E_dir = np.where(ca > 0, I * np.clip(ca, 0, None) / dl2, 0.0)
        T2 = np.einsum("bum,bun,u->bmn", E_dir, GY, self.rho_u * self.areas)
        # T5: surfaces -> lump -> surfaces -> PD (re-emission of the room light the body intercepts)
        T5 = np.einsum("bum,bun,u->bmn", E_u, GY, self.rho_u * self.areas)
        # T7: LED light a lump intercepts that would have reached a wall or the ceiling (the floor is T4)
        hit = self._hit(np.broadcast_to(c[:, :, None, :], vl.shape), vl)  # (B, U, M)
        fl = self.S.face("floor")
        on_floor = (hit >= fl.offset) & (hit < fl.offset + fl.n)
        flux = np.where(on_floor, 0.0, E_dir * self.areas[None, :, None])  # (B, U, M) W per W
        T7 = -np.einsum("bum,bumn->bmn", flux, self.YoA.T[hit])
        # T3 / T4: floor patches in the body's shadow
        shp = self._coverage(xy, self.model.pd_xyz)  # (B, N, Kf) shadowed fraction of each floor patch
        shl = self._coverage(xy, self.model.led_xyz)  # (B, M, Kf)
        fs = self.floor_sl
        T3 = -np.einsum("bnk,nk,km->bmn", shp, self.R[:, fs], self.Bhigh[fs])
        T4 = -np.einsum("bmk,km,nk->bmn", shl, self.E0[fs], self.Yp[:, fs])
        return {"T1": T1, "T2": T2, "T3": T3, "T4": T4, "T5": T5, "T6": T6, "T7": T7}

    def _coverage(self, xy, src):
        """Shadowed fraction of every coarse floor patch, (B, S, Kf): on each of ``sub`` rows
        per patch the shadow is one x-interval (:func:`isci.sensing.body.shadow_x_intervals`,
        the closed form of Eq. 7's shadow), overlapped exactly with the patch's x-extent."""
        u = self.model.scenario.user
        xl, xr = shadow_x_intervals(xy, src, u.width_m, u.depth_m, u.height_m, self.floor_sub_y)  # (B, S, R)
        e = self.floor_x_edges
        lo = np.maximum(xl[..., None], e[:-1])
        hi = np.minimum(xr[..., None], e[1:])
        frac = np.clip(hi - lo, 0.0, None) / np.diff(e)  # (B, S, R, n0)
        B, Sn = frac.shape[:2]
        n0, n1, q = len(e) - 1, len(self.floor_sub_y) // self.sub, self.sub
        frac = frac.reshape(B, Sn, n1, q, n0).mean(axis=3)  # (B, S, n1, n0)
        return frac.transpose(0, 1, 3, 2).reshape(B, Sn, n0 * n1)  # patch index i0 * n1 + i1 (x major)

    def change(self, xy) -> np.ndarray:
        """Sum of the reflection terms T1..T5, (B, M, N) W/W, in blocks of ``block`` positions."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        out = np.empty((len(xy), self.model.M, self.model.N))
        for k0 in range(0, len(xy), self.block):
            t = self.terms(xy[k0:k0 + self.block])
            out[k0:k0 + len(t["T1"])] = sum(t.values())
        return out
