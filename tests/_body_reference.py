"""A brute-force reference of the sensing signature with reflections (issue 12, item 4).

Coarse room patches and the body's lumps in ONE radiosity system with explicit visibility
(every centre-to-centre segment tested against the body box), solved order by order with and
without the body. ``delta_by_order`` gives the PD power change carried by each bounce order
(the body counts as a reflector), so the error of truncating at order K is measured directly.
Point-to-point kernels (``A_j cos cos / (pi d^2)``): crude in absolute terms, but the same
with and without the body. Written separately from isci.sensing.reflections.
"""

from __future__ import annotations

import math

import numpy as np


def _blocked(p, q, lo, hi):
    """Segments p -> q (..., 3) passing through the box [lo, hi] (t in [0, 1))."""
    d = q - p
    t0 = np.zeros(p.shape[:-1])
    t1 = np.full(p.shape[:-1], 1.0 - 1e-9)
    for a in range(3):
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[a] - p[..., a]) / d[..., a]
            tb = (hi[a] - p[..., a]) / d[..., a]
        inside = (p[..., a] >= lo[a]) & (p[..., a] <= hi[a])
        tl = np.where(d[..., a] != 0, np.minimum(ta, tb), np.where(inside, -np.inf, np.inf))
        th = np.where(d[..., a] != 0, np.maximum(ta, tb), np.where(inside, np.inf, -np.inf))
        t0, t1 = np.maximum(t0, tl), np.minimum(t1, th)
    return t0 <= t1


def delta_by_order(room_c, room_n, room_a, room_rho, body_c, body_n, body_a, body_rho, box_lo, box_hi,
                   led, w, m, pd, pd_gain, fov, orders=30):
    """PD power (N,) per bounce order 1..orders, without and with the body: (2, orders, N)."""
    out = []
    for with_body in (False, True):
        if with_body:
            c = np.vstack([room_c, body_c]); n = np.vstack([room_n, body_n])
            a = np.concatenate([room_a, body_a]); rho = np.concatenate([room_rho, np.full(len(body_c), body_rho)])
            isb = np.concatenate([np.zeros(len(room_c), bool), np.ones(len(body_c), bool)])
        else:
            c, n, a, rho, isb = room_c, room_n, room_a, room_rho, np.zeros(len(room_c), bool)
        v = c[None, :, :] - c[:, None, :]  # i -> j
        d2 = (v * v).sum(-1)
        np.fill_diagonal(d2, 1.0)
        d = np.sqrt(d2)
        ci = np.einsum("ijk,ik->ij", v, n) / d
        cj = -np.einsum("ijk,jk->ij", v, n) / d
        F = np.where((ci > 1e-12) & (cj > 1e-12), ci * cj * a[None, :] / (math.pi * d2), 0.0)  # i -> j fraction
        np.fill_diagonal(F, 0.0)
        if with_body:
            rr = ~isb[:, None] & ~isb[None, :]
            blk = _blocked(np.broadcast_to(c[:, None], v.shape), np.broadcast_to(c[None, :], v.shape), box_lo, box_hi)
            F = np.where(rr & blk, 0.0, F)
        # LED -> patch irradiance
        vl = c[None, :, :] - led[:, None, :]
        dl2 = (vl * vl).sum(-1)
        dl = np.sqrt(dl2)
        cphi = -vl[..., 2] / dl
        ca = -np.einsum("mpk,pk->mp", vl, n) / dl
        E0 = np.where((cphi > 0) & (ca > 0), (m + 1) / (2 * math.pi) * cphi**m * ca / dl2, 0.0)
        if with_body:
            blk = _blocked(np.broadcast_to(led[:, None], vl.shape), np.broadcast_to(c[None], vl.shape), box_lo, box_hi)
            E0 = np.where(~isb[None, :] & blk, 0.0, E0)
        E0 = w @ E0  # (P,)
        # patch -> PD
        vp = pd[None, :, :] - c[:, None, :]
        dp2 = (vp * vp).sum(-1)
        dp = np.sqrt(dp2)
        cb = np.einsum("pnk,pk->pn", vp, n) / dp
        cp = vp[..., 2] / dp  # PD faces down
        G = np.where((cb > 0) & (cp >= math.cos(fov)), pd_gain * a[:, None] * cb * cp / (math.pi * dp2), 0.0)
        if with_body:
            blk = _blocked(np.broadcast_to(c[:, None], vp.shape), np.broadcast_to(pd[None], vp.shape), box_lo, box_hi)
            G = np.where(~isb[:, None] & blk, 0.0, G)
        B = rho * E0
        res = []
        for _ in range(orders):
            res.append(B @ G)
            B = rho * (F.T @ B)
        out.append(res)
    return np.array(out)
