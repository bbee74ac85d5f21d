"""Several occupants: the exact joint forward model and the multi-occupant estimator.

Joint forward model (first-order NLOS, paper Eqs. 4-8 generalised to n bodies)
-----------------------------------------------------------------------------
Bodies ``b = 1..n`` are axis-aligned cuboids (standing: ``user.*``; sitting:
``occupants.sit_*``, lower and wider) with footprints centred on ``x_b``. The signed
change of the received power per emitted watt at PD j from LED i is

    D_ij(X) = sum_b sum_{u in U_b} h_iuj v_iu v_uj  -  sum_k h_ikj cov_ijk(X)

* the first sum is Eq. 5 over every patch u of every body, where ``v_iu`` (``v_uj``) is 1
  when the segment from the patch centre to LED i (PD j) does not pass through another
  body (bodies block each other's reflection paths; a patch inside another body is hidden);
* the second sum is the floor gain (Eq. 4) of the paths removed by *any* body: ``cov_ijk``
  is the fraction of element k's x-extent, on its row's centre line, inside the union of
  the shadows of all bodies seen from LED i and from PD j (the single-body rule of
  :mod:`isci.sensing.table`, with a union of 2n intervals per row instead of 2). A floor
  element that one body shadows from the LED and another from the PD is removed once.

The sum of single-body changes ``sum_b D(x_b)`` double-counts floor elements in two
shadows and ignores mutual blocking. :func:`sum_vs_joint` measures the difference.

Estimator (``MultiLocalizer``)
------------------------------
Measured features ``m`` (B, F) are the paper's ``|.|`` of the signed change (aggregate: F =
N; per-LED pilots: F = M N). For a set of candidates S the prediction is
``|sum_{k in S} s_k|`` with ``s_k`` the signed feature row of the table at candidate k (the
sum model), and the loss ``L(S) = |m - |sum_S s_k||^2``.

1. n = 0: the presence test of :class:`isci.sensing.localize.Localizer`,
   ``T_0 = sum_f (m_f / sigma0_f)^2 > chi2.isf(alpha, F)`` (float64, as the single path).
2. greedy successive cancellation: add the coarse candidate (every ``stride``-th element,
   ~0.2 m) that most lowers L with the occupants found so far held fixed; screened by a
   linear model of L (two matrix products), the best 16 scored exactly.
3. joint refinement: coordinate descent, each occupant in turn over the (2w+1)^2 fine
   candidates around it with the others fixed, until nothing moves; each occupant
   re-searched over the coarse grid once; if still unexplained, every pair moved jointly
   over a ~0.4 m grid (linearised pair losses, the best 8 scored exactly).
4. forward-backward: when the search goes on to n + 1 (T_n failed), each occupant of the
   (n+1)-fit is dropped in turn and the rest refined; a dropped fit with a lower loss than
   the greedy n-fit replaces it (the greedy n-fit had stopped in a local minimum, and the
   (n+1)-th occupant was absorbing what a better n-fit explains), and is accepted as n
   when its T_n passes.
5. model order: accept n when ``T_n = sum_f min((m_f - p_f)^2 / (sigma0_f^2 + r^2 p_f^2),
   chi2.isf(alpha, 1)) <= chi2.isf(alpha, F)`` (the presence statistic with the relative
   model mismatch r, calibrated on simulated exact-model fixes by :func:`mismatch_of`,
   added to each feature's variance), or when one more occupant does not lower the loss
   below ``KAPPA L_n``; at most ``sensing.max_occupants``.

The search uses float32 copies of the fingerprints. Fixes are processed in blocks of 64
(issue 11, third round: was 32; half the per-block Python overhead). Each fix's search is
its own but for the float32 rounding of the running sums, which a move in another fix of the
block re-forms; the counts and candidates were identical with 32 and 64 on the 1,000-placement
sets of Section 7 (seeds 1, 2; 2 and 3 people; both feature modes) and the benchmark's set. Memory: the screen of a block over the coarse
candidates is 64 x K_c float32 (K_c ~ 560 at 0.05 m: 0.14 MB); the refinement windows
64 x 25 x F float32 (0.4 MB per-LED); the exact scores 64 x 16 x F; the pair screen
64 x V x V float32 (V ~ 144: 5.3 MB) per pair, for the fixes that reach it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ..errors import InputError
from ..physics.noise import chi2_isf  # chi-square ISF without SciPy's special functions (as localize)
from .body import BodyPatches, shadow_x_core
from .measure import noisy_change, signed_change

#: OpenBLAS threads a GEMM when m n k >= 65536 x 4 and a GEMV when m n >= 2304 x 4; on a
#: loaded machine its threaded products made the multi-occupant fixes ~8x slower (180 instead
#: of 1,500 fixes/s beside two busy processes), and on an idle 2-core machine one thread is
#: still ~1.3x faster at these sizes. The screening products are split so each runs serially.
_GEMM_SERIAL = 1 << 18
_GEMV_SERIAL = 9216


def _serial_matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b.T`` for a (A, F) and b (K, F), in column blocks that OpenBLAS runs on one thread."""
    A, F = a.shape
    K = b.shape[0]
    limit = _GEMV_SERIAL if A == 1 else _GEMM_SERIAL
    step = max(1, (limit - 1) // max(A * F if A > 1 else F, 1))
    if step >= K:
        return a @ b.T
    out = np.empty((A, K))
    for k0 in range(0, K, step):
        out[:, k0:k0 + step] = a @ b[k0:k0 + step].T
    return out


#: an added occupant must lower the loss below KAPPA times the loss without it
KAPPA = 0.6
#: quantile of the calibration fixes whose residual the mismatch r explains
MISMATCH_QUANTILE = 0.8

__all__ = ["BodySpec", "body_specs", "JointModel", "MultiLocalizer", "MultiResult", "sum_vs_joint",
           "segments_hit_boxes", "sample_separated", "gospa", "multi_localization_study", "mismatch_of"]


# ---------------------------------------------------------------------------- bodies
@dataclass(frozen=True)
class BodySpec:
    """Cuboid sizes of one posture, m."""

    width_m: float
    depth_m: float
    height_m: float


def body_specs(sc) -> dict[str, BodySpec]:
    """``{"standing": user sizes, "sitting": occupants.sit_* sizes}`` of a scenario."""
    u, o = sc.user, sc.occupants
    return {"standing": BodySpec(u.width_m, u.depth_m, u.height_m),
            "sitting": BodySpec(o.sit_width_m, o.sit_depth_m, o.sit_height_m)}


def segments_hit_boxes(p0, p1, boxes) -> np.ndarray:
    """Whether segments ``p0 -> p1`` pass through axis-aligned boxes (slab test).

    Parameters
    ----------
    p0 : (..., 3), p1 : (..., 3) segment ends, m (broadcast together).
    boxes : (n, 6) ``x0, x1, y0, y1, z0, z1``, m.

    Returns
    -------
    (..., n) bool: the segment meets the box interior over a positive length.
    """
    p0 = np.asarray(p0, float)[..., None, :]
    d = np.asarray(p1, float)[..., None, :] - p0
    bx = np.asarray(boxes, float)
    lo = bx[:, 0::2]
    hi = bx[:, 1::2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (lo - p0) * inv
        t2 = (hi - p0) * inv
    tmin = np.where(np.isnan(t1), -np.inf, np.minimum(t1, t2))
    tmax = np.where(np.isnan(t1), np.inf, np.maximum(t1, t2))
    # a zero direction component: inside the slab -> (-inf, inf), outside -> empty
    par = d == 0
    inside = (p0 > lo) & (p0 < hi)
    tmin = np.where(par, np.where(inside, -np.inf, np.inf), tmin)
    tmax = np.where(par, np.where(inside, np.inf, -np.inf), tmax)
    a = np.maximum(tmin.max(axis=-1), 0.0)
    b = np.minimum(tmax.min(axis=-1), 1.0)
    return b > a + 1e-12


class JointModel:
    """Exact joint forward model of several bodies on a :class:`isci.sensing.SensingModel`.

    Parameters
    ----------
    model : SensingModel
        Supplies the floor grid, its prefix sums, the LED/PD positions, noise and features.
    """

    def __init__(self, model):
        self.model = model
        sc = model.scenario
        self.specs = body_specs(sc)
        u = sc.user
        self._patches = {name: BodyPatches(s.width_m, s.depth_m, s.height_m, u.patch_m)
                         for name, s in self.specs.items()}

    # -------------------------------------------------------------- geometry
    def _boxes(self, xy, postures):
        out = np.empty((len(xy), 6))
        for b, (p, name) in enumerate(zip(xy, postures)):
            s = self.specs[name]
            out[b] = (p[0] - s.width_m / 2, p[0] + s.width_m / 2, p[1] - s.depth_m / 2, p[1] + s.depth_m / 2,
                      0.0, s.height_m)
        return out

    @staticmethod
    def _postures(n, postures):
        if postures is None:
            return ["standing"] * n
        postures = list(postures)
        if len(postures) != n:
            raise ValueError("one posture per body")
        return postures

    # -------------------------------------------------------------- body patches with mutual blocking
    def body_gain(self, xy, postures=None) -> np.ndarray:
        """Patch gain (Eq. 5) of all bodies with mutual blocking, (M, N), W per W."""
        m = self.model
        sc = m.scenario
        s, u = sc.sensing, sc.user
        xy = np.asarray(xy, float).reshape(-1, 2)
        postures = self._postures(len(xy), postures)
        boxes = self._boxes(xy, postures)
        S = np.vstack([m.led_xyz, m.pd_xyz])  # (S, 3)
        M = m.M
        cos2 = math.cos(m.fov_rad) ** 2
        out = np.zeros((M, m.N))
        for b in range(len(xy)):
            pt = self._patches[postures[b]]
            q = pt.positions(xy[b])[0]  # (P, 3)
            v = S[None, :, :] - q[:, None, :]  # (P, S, 3)
            d2 = np.einsum("psk,psk->ps", v, v)
            dot = np.maximum(np.einsum("pk,psk->ps", pt.normal, v), 0.0)
            vz = v[..., 2]
            f = dot * vz / (d2 * d2)
            if m.m != 1.0:
                f[:, :M] *= np.power(vz[:, :M] / np.sqrt(d2[:, :M]), m.m - 1.0)
            fov_ok = (vz[:, M:] > 0) & (vz[:, M:] ** 2 >= (cos2 - 1e-12) * d2[:, M:])
            fb = np.where(fov_ok, f[:, M:], 0.0) * (s.filter_gain * m.g)
            ca = u.reflectivity * (m.m + 1.0) * s.area_m2 / (2.0 * math.pi**2) * pt.area
            fa = f[:, :M] * ca[:, None]
            others = np.delete(boxes, b, axis=0)
            if len(others):
                hit = segments_hit_boxes(q[:, None, :], S[None, :, :], others).any(axis=-1)  # (P, S)
                fa = np.where(hit[:, :M], 0.0, fa)
                fb = np.where(hit[:, M:], 0.0, fb)
            out += fa.T @ fb
        return out

    # -------------------------------------------------------------- floor removed by the union of shadows
    def _intervals(self, xy, postures, src):
        """Fractional column intervals (n, S, R) of every body's shadow (or footprint) per row."""
        m = self.model
        g = m.grid
        n = len(xy)
        ul = np.empty((n, len(src), g.ny))
        ur = np.empty_like(ul)
        for b in range(n):
            sp = self.specs[postures[b]]
            x, y = xy[b]
            if m.occlusion == "footprint":
                inside = np.abs(g.ys - y) <= sp.depth_m / 2
                xl = np.where(inside, x - sp.width_m / 2, np.inf)[None, :].repeat(len(src), 0)
                xr = np.where(inside, x + sp.width_m / 2, -np.inf)[None, :].repeat(len(src), 0)
            else:
                xl, xr = shadow_x_core(x - sp.width_m / 2, x + sp.width_m / 2, y - sp.depth_m / 2,
                                       y + sp.depth_m / 2, src[:, 0:1], src[:, 1:2],
                                       (sp.height_m / src[:, 2])[:, None], g.ys[None, :])
            ul[b], ur[b] = m._ucols(xl, xr)
        return ul, ur

    def removed_gain(self, xy, postures=None) -> np.ndarray:
        """Floor gain removed by the union of all bodies' shadows, (M, N), W per W (>= 0).

        Per (LED i, PD j, row): the union of the 2n intervals (n LED-i shadows, n PD-j
        shadows) is the disjoint union of the pieces ``[max(ul_k, R_k), max(ur_k, R_k)]``
        of the intervals sorted by ``ul``, ``R_k`` the largest right end before k; each
        piece's weight is a difference of the interpolated row prefix sums.
        Memory: M N R 2n float64 (8 x 8 x 100 x 8 x 8 B = 0.4 MB for 4 bodies at 0.05 m).
        """
        m = self.model
        g = m.grid
        ny, nx = g.shape
        M, N = m.M, m.N
        xy = np.asarray(xy, float).reshape(-1, 2)
        postures = self._postures(len(xy), postures)
        ulL, urL = self._intervals(xy, postures, m.led_xyz)  # (n, M, R)
        ulP, urP = self._intervals(xy, postures, m.pd_xyz)  # (n, N, R)
        n = len(xy)
        shape = (M, N, ny, n)
        ul = np.concatenate([np.broadcast_to(ulL.transpose(1, 2, 0)[:, None], shape),
                             np.broadcast_to(ulP.transpose(1, 2, 0)[None], shape)], axis=-1)
        ur = np.concatenate([np.broadcast_to(urL.transpose(1, 2, 0)[:, None], shape),
                             np.broadcast_to(urP.transpose(1, 2, 0)[None], shape)], axis=-1)
        order = np.argsort(ul, axis=-1, kind="stable")
        ul = np.take_along_axis(ul, order, -1)
        ur = np.take_along_axis(ur, order, -1)
        prev = np.concatenate([np.full(shape[:-1] + (1,), 0.0), np.maximum.accumulate(ur, axis=-1)[..., :-1]],
                              axis=-1)
        a = np.maximum(ul, prev)
        b = np.maximum(ur, prev)
        base = ((np.arange(M)[:, None, None] * N + np.arange(N)[None, :, None]) * ny
                + np.arange(ny)[None, None, :]) * (nx + 1)
        base = np.broadcast_to(base[..., None], a.shape)
        vals = m._F(m._W_pair, base, b) - m._F(m._W_pair, base, a)
        return vals.sum(axis=(2, 3))

    def change_tensor(self, xy, postures=None) -> np.ndarray:
        """Exact joint signed change D(X) = body gains (mutual blocking) - union-removed floor, (M, N).

        One standing body: :meth:`SensingModel.change_tensor` itself (the single-user numbers).
        No body: zeros.
        """
        xy = np.asarray(xy, float).reshape(-1, 2)
        postures = self._postures(len(xy), postures)
        if len(xy) == 0:
            return np.zeros((self.model.M, self.model.N))
        if len(xy) == 1 and postures[0] == "standing":
            return self.model.change_tensor(xy)[0]
        return self.body_gain(xy, postures) - self.removed_gain(xy, postures)

    def sum_tensor(self, xy, postures=None) -> np.ndarray:
        """Sum of the single-body changes ``sum_b D(x_b)`` (the estimator's model), (M, N)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        postures = self._postures(len(xy), postures)
        out = np.zeros((self.model.M, self.model.N))
        for p, name in zip(xy, postures):
            out += self.change_tensor(p[None, :], [name])
        return out

    def measure(self, xy, powers_w, rng, postures=None) -> np.ndarray:
        """One noisy measurement (F,) W of the bodies at ``xy`` (n, 2) (n = 0: empty room).

        Same noise as :func:`isci.sensing.measure.measure_batch` (receiver shot + thermal
        at the received power, reference error, relative noise, then ``|.|``).
        """
        D = self.change_tensor(xy, postures)[None]
        return noisy_change(self.model, signed_change(self.model, D, powers_w), powers_w, rng)[0]


def sum_vs_joint(joint: JointModel, xy, powers_w, postures=None) -> dict:
    """How far the sum of single-body changes is from the exact joint model, at powers p.

    Returns ``{"rel_l2": |f_sum - f_joint| / |f_joint|, "max_abs_w": max feature difference W}``
    over the noise-free features.
    """
    m = joint.model
    fj = m.features_of(joint.change_tensor(xy, postures)[None], powers_w)[0]
    fs = m.features_of(joint.sum_tensor(xy, postures)[None], powers_w)[0]
    den = float(np.linalg.norm(fj))
    return {"rel_l2": float(np.linalg.norm(fs - fj) / den) if den > 0 else 0.0,
            "max_abs_w": float(np.max(np.abs(fs - fj)))}


# ---------------------------------------------------------------------------- estimator
@dataclass
class MultiResult:
    """Result of :meth:`MultiLocalizer.locate` for B measurements.

    Attributes
    ----------
    count : (B,) int
        Estimated number of occupants.
    xy : (B, max_occupants, 2) float
        Positions, m; NaN beyond ``count``.
    index : (B, max_occupants) int
        Candidate indices, -1 beyond ``count``.
    statistic : (B, max_occupants + 1) float
        Model-order statistic ``T_n`` for n = 0..max_occupants (NaN where not evaluated).
    """

    count: np.ndarray
    xy: np.ndarray
    index: np.ndarray
    statistic: np.ndarray
    sitting: np.ndarray | None = None

    def positions(self, b: int) -> np.ndarray:
        """(count_b, 2) estimated positions of fix b, m."""
        return self.xy[b, : int(self.count[b])]


class MultiLocalizer:
    """Count and locate several occupants at one power vector (see module docstring).

    Parameters
    ----------
    model : SensingModel
    powers_w : (M,) LED powers, W.
    max_occupants : int, optional
        Largest count considered (default ``sensing.max_occupants``).
    mismatch : float, optional
        Relative model-mismatch std ``r`` (default: :meth:`calibrate`, cached on the model).
    window : int
        Half-width w of the refinement window, elements.
    coarse_m : float
        Pitch of the greedy search's sub-grid, m (rounded to a multiple of the element).

    Attributes ``backward`` (default True: the forward-backward step of :meth:`locate`),
    ``pair_fallback`` (True) and ``kappa`` (``KAPPA``) switch or set parts of the search
    for studies.
    """

    def __init__(self, model, powers_w, max_occupants: int | None = None, mismatch: float | None = None,
                 window: int = 2, coarse_m: float = 0.2, sitting: bool = False):
        sc = model.scenario
        n_max = sc.sensing.max_occupants if max_occupants is None else max_occupants
        if isinstance(n_max, bool) or not isinstance(n_max, (int, np.integer)) or n_max < 1:
            raise InputError("sensing.max_occupants", n_max, "must be an integer >= 1")
        self.model = model
        self.n_max = int(n_max)
        self.p = model._p(powers_w)
        tables = [model.D] + ([sitting_table(model)] if sitting else [])
        self.postures = ["standing", "sitting"][: len(tables)]
        self.K = model.K
        # float32: the losses compare fingerprints of ~1e-7..1e-5 W; 7 digits are plenty, and the
        # gathers of the refinement move half the bytes
        self.S = np.vstack([signed_change(model, Dt, self.p) for Dt in tables]).astype(np.float32)  # (P K, F) W
        self.sigma0 = model.null_sigma(self.p)
        self.var0 = self.sigma0**2
        self.F = self.S.shape[1]
        self.alpha = sc.sensing.false_alarm_rate
        self.threshold = float(chi2_isf(self.F, self.alpha))
        self.cap = float(chi2_isf(1, self.alpha))  # one feature adds at most its own 1-dof alpha quantile
        g = model.grid
        self.nx, self.ny = g.nx, g.ny
        self.window = int(window)
        st = max(1, int(round(coarse_m / g.side_m)))
        self.stride = st
        # bodies keep their half sizes from the walls: candidates closer than that are excluded
        u = sc.user
        cxy = model.candidates_xy
        L, W = sc.room.length_m, sc.room.width_m
        hw, hd = 0.5 * u.width_m - 1e-9, 0.5 * u.depth_m - 1e-9
        self.valid = ((cxy[:, 0] >= min(hw, L / 2)) & (cxy[:, 0] <= L - min(hw, L / 2))
                      & (cxy[:, 1] >= min(hd, W / 2)) & (cxy[:, 1] <= W - min(hd, W / 2)))
        if not self.valid.any():
            self.valid[:] = True
        nP = len(self.postures)
        cx = np.arange(st // 2, g.nx, st)
        cy = np.arange(st // 2, g.ny, st)
        coarse = (cy[:, None] * g.nx + cx[None, :]).ravel()
        coarse = coarse[self.valid[coarse]]
        self.coarse = np.concatenate([coarse + b * self.K for b in range(nP)])
        self.Sc = self.S[self.coarse]
        # very coarse grid (~0.4 m) for the joint pair search of the fallback
        st2 = 2 * st
        vx = np.arange(st2 // 2, g.nx, st2)
        vy = np.arange(st2 // 2, g.ny, st2)
        vc = (vy[:, None] * g.nx + vx[None, :]).ravel()
        vc = vc[self.valid[vc]]
        self.vcoarse = np.concatenate([vc + b * self.K for b in range(nP)])
        self.valid = np.tile(self.valid, nP)
        self._inf_invalid = np.where(self.valid, 0.0, np.inf)
        self.candidates_xy = np.tile(model.candidates_xy, (nP, 1))
        w = self.window
        du, dv = np.meshgrid(np.arange(-w, w + 1), np.arange(-w, w + 1))
        self._du, self._dv = du.ravel(), dv.ravel()
        key = (self.window, len(self.S))
        cache = model.__dict__.setdefault("_multi_nbr", {})
        if key not in cache:  # depends only on the grid: shared by the localisers of every power vector
            cache[key] = self._neighbours()  # P K x (2w+1)^2 indices: 20,000 x 25 x 8 B = 4 MB with sitting
        self._nbr = cache[key]
        # windows without a barred candidate: their losses need no penalty (and the centre's loss
        # is the batch einsum's own row, the same sum of products as the 1-D einsum)
        self._win_ok = self.valid[self._nbr].all(axis=1)
        if mismatch is None:
            mismatch = mismatch_of(model)
        self.r = float(mismatch)
        self.pair_fallback = True
        self._coarse_abs = None
        self._pair_base = None
        self.kappa = KAPPA
        self.backward = True

    # -------------------------------------------------------------- pieces
    def _stat(self, m, pred_signed):
        pa = np.abs(pred_signed)
        z2 = (m - pa) ** 2 / (self.var0 + (self.r * pa) ** 2)
        return np.sum(np.minimum(z2, self.cap), axis=-1)

    def _window(self, idx):
        """Fine candidates around each index (..., W2), clipped to the grid (a table lookup)."""
        return self._nbr[idx]

    def _neighbours(self):
        """(P K, W2) int32 table of the window of every candidate (within its posture block)."""
        k = np.arange(len(self.S))
        blk, loc = np.divmod(k, self.K)
        iy, ix = np.divmod(loc, self.nx)
        jx = np.clip(ix[:, None] + self._du, 0, self.nx - 1)
        jy = np.clip(iy[:, None] + self._dv, 0, self.ny - 1)
        return (jy * self.nx + jx + blk[:, None] * self.K).astype(np.intp)

    def _refine(self, m, idx, n, sweeps: int = 4):
        """Coordinate descent of the n occupants of each fix over the fine windows; idx (B, n)."""
        S = self.S
        B = len(m)
        if B == 1:  # one fix (the closed loop's case): the same arithmetic without the batch axis
            idx[0] = self._refine_one(m[0], idx[0], n, sweeps)
            return idx
        rows = np.arange(B)
        c = len(self._du) // 2
        tot = np.take(S, idx, axis=0).sum(axis=1)  # (B, F) running sum of the n occupants
        # occupant q's last evaluation moved no fix, and no fix moved since: the same evaluation
        # again (same idx, same running sums) moves nothing -- it is skipped
        stable = [False] * n
        for _ in range(sweeps):
            moved = False
            for q in range(n):
                if stable[q]:
                    continue
                P_other = tot - np.take(S, idx[:, q], axis=0)  # (B, F)
                win = np.take(self._nbr, idx[:, q], axis=0)  # (B, W2)
                d = np.take(S, win, axis=0)  # (B, W2, F); np.take: the gather of S[win], faster
                np.add(P_other[:, None, :], d, out=d)
                np.abs(d, out=d)
                d = m[:, None, :] - d  # in m's dtype (float64 from locate_from), as before
                L = np.einsum("bwf,bwf->bw", d, d)
                if not self._win_ok[idx[:, q]].all():  # a window reaches a barred candidate
                    L += np.take(self._inf_invalid, win)
                    L[:, c] = np.einsum("bf,bf->b", d[:, c], d[:, c])  # staying is always allowed
                best = win[rows, np.argmin(L, axis=1)]
                chg = best != idx[:, q]
                if chg.any():
                    moved = True
                    tot = P_other + np.take(S, best, axis=0)
                    idx[:, q] = best
                    stable = [False] * n
                else:
                    stable[q] = True
            if not moved:
                break
        return idx

    def _refine_one(self, m, idx, n, sweeps):
        """:meth:`_refine` of one fix: m (F,), idx (n,) -- a step of the closed loop refines one
        fix about ten times, where NumPy's per-call cost on the (W2, F) windows dominates.

        An occupant whose last evaluation kept it in place, with nobody moved since, would keep
        its place again (same window, same other occupants, same losses): it is not
        re-evaluated. The sweeps, moves and stopping rule are those of :meth:`_refine`.
        """
        S, nbr, inf, win_ok = self.S, self._nbr, self._inf_invalid, self._win_ok
        c = len(self._du) // 2
        tot = np.take(S, idx, axis=0).sum(axis=0)  # (F,) running sum of the n occupants
        stable = [False] * n  # kept its place at its last evaluation, nobody moved since
        for _ in range(sweeps):
            moved = False
            for q in range(n):
                if stable[q]:
                    continue
                P_other = tot - S[idx[q]]
                win = nbr[idx[q]]  # (W2,)
                d = np.take(S, win, axis=0)  # (W2, F)
                np.add(P_other, d, out=d)
                np.abs(d, out=d)
                d = m - d  # in m's dtype (float64 from locate_from), as before
                L = np.einsum("wf,wf->w", d, d)
                if not win_ok[idx[q]]:  # the window reaches a barred candidate
                    L += np.take(inf, win)
                    L[c] = np.einsum("f,f->", d[c], d[c])  # staying is always allowed
                best = win[np.argmin(L)]
                if best != idx[q]:
                    moved = True
                    tot = P_other + S[best]
                    idx[q] = best
                    stable = [False] * n
                else:
                    stable[q] = True
            if not moved:
                break
        return idx

    def _loss(self, m, idx):
        return np.sum((m - np.abs(self.S[idx].sum(axis=1))) ** 2, axis=1)

    def _search(self, m, idx, q):
        """Occupant q of each fix re-searched over the coarse candidates with the others fixed."""
        P = self.S[idx].sum(axis=1) - self.S[idx[:, q]]
        return self._best_coarse(m, P)

    def _best_coarse(self, m, P, top: int = 16):
        """Coarse candidate k minimising ``|m - |P + s_k||^2`` for each fix (A,).

        Screened by a linear model of the loss, then scored exactly on the ``top`` best.
        Where ``|P_f|`` exceeds the largest coarse ``|s_kf|`` the sign of the sum is that of
        P, ``|P + s| = |P| + sign(P) s``; elsewhere the screen uses ``|P| + |s|``. Both are
        linear in the table, so the screen is two (A, F) x (F, K_c) products:
        ``L ~ |r|^2 - 2 r.s~_k + |s_k|^2`` with ``r = m - |P|``.
        """
        Sc = self.Sc
        if self._coarse_abs is None:
            self._coarse_abs = (np.abs(Sc), np.einsum("kf,kf->k", Sc, Sc), np.abs(Sc).max(axis=0))
        Sa, n2, smax = self._coarse_abs
        r = m - np.abs(P)
        dom = np.abs(P) > smax[None, :]
        w1 = np.where(dom, r * np.sign(P), 0.0)
        w2 = np.where(dom, 0.0, r)
        score = n2[None, :] - 2.0 * (_serial_matmul(w1, Sc) + _serial_matmul(w2, Sa))  # (A, Kc)
        t = min(top, Sc.shape[0] - 1)
        kk = np.argpartition(score, t, axis=1)[:, :t]  # (A, t)
        d = m[:, None, :] - np.abs(P[:, None, :] + Sc[kk])
        L = np.einsum("atf,atf->at", d, d)
        return self.coarse[np.take_along_axis(kk, np.argmin(L, axis=1)[:, None], 1)[:, 0]]

    def _fit_order(self, m, prev, n):
        """Greedy add one occupant to ``prev`` (A, n-1), refine, re-search each once; pair fallback.

        Returns the (A, n) candidate indices and the order statistic T_n (A,).
        """
        A = len(m)
        idx = np.zeros((A, n), int)
        idx[:, : n - 1] = prev
        P = self.S[prev].sum(axis=1) if n > 1 else np.zeros((A, self.F))
        idx[:, n - 1] = self._best_coarse(m, P)
        idx = self._refine(m, idx, n)
        if n > 1:  # successive re-search: each occupant again over the coarse grid, the others fixed
            for q in range(n):
                cand = idx.copy()
                cand[:, q] = self._search(m, idx, q)
                cand = self._refine(m, cand, n)
                better = self._loss(m, cand) < self._loss(m, idx)
                idx[better] = cand[better]
        T = self._stat(m, self.S[idx].sum(axis=1))
        bad = np.flatnonzero(T > self.threshold)
        if n > 1 and bad.size and self.pair_fallback:
            idx[bad] = self._pair_moves(m[bad], idx[bad].copy(), n)
            T[bad] = self._stat(m[bad], self.S[idx[bad]].sum(axis=1))
        return idx, T

    def _drop_one(self, m, idx, n):
        """Backward step: the best (n-1)-fit obtained by dropping one occupant of ``idx`` (A, n) and refining.

        Returns the (A, n-1) indices and their losses (A,). Every occupant is dropped in turn
        (n refinements of n - 1 occupants).
        """
        best, Lbest = None, None
        for q in range(n):
            cand = self._refine(m, np.delete(idx, q, axis=1), n - 1, sweeps=2)
            Lc = self._loss(m, cand)
            if best is None:
                best, Lbest = cand, Lc
            else:
                b = Lc < Lbest
                best[b], Lbest[b] = cand[b], Lc[b]
        return best, Lbest

    def _pair_moves(self, m, idx, n, top: int = 8):
        """Fallback: move every pair of occupants jointly over the ~0.4 m grid.

        With the signs sigma of the current prediction the loss of a pair (a, b) is
        linearised, ``|sigma m - P - s_a - s_b|^2`` = ``|r|^2 - 2 r.s_a - 2 r.s_b + |s_a|^2 +
        |s_b|^2 + 2 s_a.s_b`` (P the other occupants' sum), i.e. one (A, V) product and the
        V x V Gram matrix for all V^2 pairs; the ``top`` best pairs are then scored with the
        exact ``|.|`` loss, refined, and kept when they lower the loss.
        """
        A = len(m)
        vc = self.vcoarse
        if self._pair_base is None:  # once per localiser: (V, V) = 144 x 144 at 0.4 m
            Sv = self.S[vc]  # (V, F)
            nv2 = np.einsum("vf,vf->v", Sv, Sv)
            base = nv2[:, None] + nv2[None, :] + 2.0 * (Sv @ Sv.T)
            np.fill_diagonal(base, np.inf)
            self._pair_base = (Sv, base)
        Sv, base = self._pair_base
        V = len(vc)
        rows = np.arange(A)
        for q1 in range(n):
            for q2 in range(q1 + 1, n):
                keep = [q for q in range(n) if q not in (q1, q2)]
                P = self.S[idx[:, keep]].sum(axis=1) if keep else np.zeros((A, self.F))
                sig = np.sign(P + self.S[idx[:, q1]] + self.S[idx[:, q2]])
                sig[sig == 0] = 1.0
                r = sig * m - P
                rs = _serial_matmul(r, Sv)  # (A, V)
                score = base[None] - 2.0 * (rs[:, :, None] + rs[:, None, :])  # (A, V, V)
                bb = np.argmin(score, axis=2)  # best partner b of every a
                sa = np.take_along_axis(score, bb[:, :, None], 2)[:, :, 0]  # (A, V)
                ia = np.argpartition(sa, min(top, V - 1), axis=1)[:, :top]  # (A, top) best a
                ib = np.take_along_axis(bb, ia, 1)
                pred = np.abs(P[:, None, :] + Sv[ia] + Sv[ib])  # (A, top, F)
                L = np.sum((m[:, None, :] - pred) ** 2, axis=2)
                j = np.argmin(L, axis=1)
                cand = idx.copy()
                cand[:, q1] = vc[ia[rows, j]]
                cand[:, q2] = vc[ib[rows, j]]
                cand = self._refine(m, cand, n)
                better = self._loss(m, cand) < self._loss(m, idx)
                idx[better] = cand[better]
        return idx

    def locate(self, meas, block: int = 64) -> MultiResult:
        """Count and positions for measurements (F,) or (B, F), W.

        Order rule per fix: n = 0 unless the presence test fires; then for n = 1, 2, ...: accept
        n when ``T_n <= chi2.isf(alpha, F)`` (explained within noise and mismatch), or when the
        fit with one more occupant does not lower the loss below ``kappa L_n`` (an added
        occupant must explain at least ``1 - kappa`` of the residual energy); at most
        ``max_occupants``. Forward-backward (``backward``): every (n+1)-fit is also pruned by
        one occupant (:meth:`_drop_one`); a pruned fit better than the greedy n-fit replaces
        it, and is accepted when its ``T_n`` passes.
        """
        m_all = np.atleast_2d(np.asarray(meas, float))
        if m_all.ndim != 2 or m_all.shape[1] != self.F:
            raise ValueError(f"measurement must have {self.F} features, got shape {np.shape(meas)}")
        T0_all = np.sum(m_all * m_all / self.var0, axis=1)  # presence test in float64, as the single path
        m_all = m_all.astype(np.float32)
        B = len(m_all)
        nm = self.n_max
        count = np.zeros(B, int)
        index = np.full((B, nm), -1)
        stat = np.full((B, nm + 1), np.nan)
        kappa = self.kappa
        for b0 in range(0, B, block):
            m = m_all[b0:b0 + block]
            nb = len(m)
            T0 = T0_all[b0:b0 + nb]
            stat[b0:b0 + nb, 0] = T0
            active = np.flatnonzero(T0 > self.threshold)  # undecided fixes
            fits = np.zeros((nb, nm), int)
            loss_prev = np.full(nb, np.inf)
            n_out = np.zeros(nb, int)
            for n in range(1, nm + 1):
                if active.size == 0:
                    break
                ma = m[active]
                sub, T = self._fit_order(ma, fits[active, : n - 1], n)
                stat[b0 + active, n] = T
                L = self._loss(ma, sub)
                if n > 1 and self.backward:  # a better (n-1)-fit inside the n-fit?  (forward-backward)
                    back, Lb = self._drop_one(ma, sub, n)
                    imp = Lb < loss_prev[active]
                    if imp.any():
                        ai = active[imp]
                        fits[ai, : n - 1] = back[imp]
                        loss_prev[ai] = Lb[imp]
                        Tb = self._stat(ma[imp], self.S[back[imp]].sum(axis=1))
                        stat[b0 + ai, n - 1] = Tb
                        expl = Tb <= self.threshold  # the better (n-1)-fit is explained: n - 1
                        n_out[ai[expl]] = n - 1
                        keep = np.ones(len(active), bool)
                        keep[np.flatnonzero(imp)[expl]] = False
                        active, sub, T, L = active[keep], sub[keep], T[keep], L[keep]
                        ma = m[active]
                if n > 1:  # did the n-th occupant help?  If not, keep n - 1
                    no_gain = L >= kappa * loss_prev[active]
                    n_out[active[no_gain]] = n - 1
                    keep = ~no_gain
                    active, sub, T, L = active[keep], sub[keep], T[keep], L[keep]
                fits[active, :n] = sub
                loss_prev[active] = L
                ok = T <= self.threshold
                n_out[active[ok]] = n
                active = active[~ok]
                if n == nm:
                    n_out[active] = nm
            count[b0:b0 + nb] = n_out
            for q in range(nm):
                sel = n_out > q
                index[b0:b0 + nb][sel, q] = fits[sel, q]
        xy = np.full((B, nm, 2), np.nan)
        has = index >= 0
        xy[has] = self.candidates_xy[index[has]]
        return MultiResult(count=count, xy=xy, index=index, statistic=stat,
                           sitting=np.where(has, index >= self.K, False))

    def locate_from(self, meas, prior_idx) -> MultiResult:
        """One measurement (F,) with a short history: start from the previous fix's candidates.

        ``prior_idx`` (n,) are the candidate indices of the previous estimate. The n occupants
        are refined from there (the order rule of :meth:`locate` with n - 1, n, n + 1 as the
        only orders considered); when none of them passes the chi-square test and the
        prior has no occupant left, or the refined fit is not explained, the cold
        :meth:`locate` runs instead.
        """
        m = np.asarray(meas, float).reshape(1, -1)
        prior = np.asarray(prior_idx, int).reshape(1, -1)
        n = prior.shape[1]
        nm = self.n_max
        T0 = float(np.sum(m * m / self.var0))
        if T0 <= self.threshold or n == 0 or n > nm:
            return self.locate(m)
        cur = self._refine(m, prior.copy(), n, sweeps=3)
        Ln = self._loss(m, cur)[0]
        Tn = self._stat(m, self.S[cur].sum(axis=1))[0]
        # n - 1: drop each occupant in turn
        best_drop, L_drop, T_drop = None, np.inf, np.inf
        if n > 1:  # the occupant whose removal costs least (unrefined screen), then refined
            tot = self.S[cur[0]].sum(axis=0)
            d = m - np.abs(tot[None, :] - self.S[cur[0]])  # (n, F)
            q = int(np.argmin(np.einsum("qf,qf->q", d, d)))
            best_drop = self._refine(m, np.delete(cur, q, axis=1), n - 1, sweeps=2)
            L_drop = self._loss(m, best_drop)[0]
            T_drop = self._stat(m, self.S[best_drop].sum(axis=1))[0]
        if n > 1 and (T_drop <= self.threshold or Ln >= self.kappa * L_drop):
            chosen = best_drop
        elif Tn <= self.threshold:
            chosen = cur
        elif n < nm:
            up, Tu = self._fit_order(m, cur, n + 1)
            Lu = self._loss(m, up)[0]
            if Lu < self.kappa * Ln and Tu[0] <= self.threshold:
                chosen = up
            elif Lu < self.kappa * Ln:
                return self.locate(m)
            else:
                chosen = cur
        else:
            chosen = cur
        k = chosen.shape[1]
        index = np.full((1, nm), -1)
        index[0, :k] = chosen[0]
        xy = np.full((1, nm, 2), np.nan)
        xy[0, :k] = self.candidates_xy[chosen[0]]
        stat = np.full((1, nm + 1), np.nan)
        stat[0, 0] = T0
        return MultiResult(count=np.array([k]), xy=xy, index=index, statistic=stat,
                           sitting=np.where(index >= 0, index >= self.K, False))


def sitting_table(model) -> np.ndarray:
    """Change tensor D (K, M, N) of one *seated* body at every candidate (cached on the model).

    Built by a :class:`SensingModel` of the same system with the user's sizes replaced by
    ``occupants.sit_*`` (same floor grid, patches, occlusion rule).
    """
    hit = getattr(model, "_sitting_D", None)
    if hit is None:
        from ..system import System
        from .table import SensingModel

        sc = model.scenario
        o = sc.occupants
        sc2 = sc.with_overrides({"user.width_m": o.sit_width_m, "user.depth_m": o.sit_depth_m,
                                 "user.height_m": o.sit_height_m})
        hit = SensingModel(System(sc2)).D
        model._sitting_D = hit
    return hit


def _rng_cal(model):
    return model.scenario.rng("occupants-calibration")


def mismatch_of(model, samples: int = 200, quantile: float = MISMATCH_QUANTILE) -> float:
    """Relative model mismatch ``r`` of the estimator on ``model`` (cached on the model).

    Simulates ``samples`` fixes of one standing occupant and ``samples // 2`` of two occupants
    >= 1 m apart with the *exact* joint model and receiver noise at the baseline powers, fits
    each with its true count (greedy + refinement, ``r = 0``), and solves per fix for the r at
    which ``T_n`` equals the chi-square threshold; returns the ``quantile`` (0.8) of those r.
    The chi-square test then accepts a correct fit in about that share of fixes; the others
    are decided by the nested-loss rule (``KAPPA``).
    """
    hit = getattr(model, "_multi_mismatch", None)
    if hit is not None:
        return hit
    rng = _rng_cal(model)
    system = model.system
    p = system.baseline_powers()
    loc = MultiLocalizer(model, p, max_occupants=2, mismatch=0.0)
    joint = JointModel(model)
    needs = []
    for n, cnt in ((1, samples), (2, samples // 2)):
        meas = np.empty((cnt, loc.F))
        for k in range(cnt):
            xy = sample_separated(system, n, 1.0, rng)
            meas[k] = joint.measure(xy, p, rng)
        # fit with the true order
        idx = np.zeros((cnt, 0), int)
        for q in range(1, n + 1):
            idx, _ = loc._fit_order(meas, idx, q)
        pa = np.abs(loc.S[idx].sum(axis=1))
        res2 = (meas - pa) ** 2
        lo, hi = np.zeros(cnt), np.full(cnt, 10.0)
        for _ in range(60):  # bisection: T(r) decreases with r
            mid = 0.5 * (lo + hi)
            T = np.sum(np.minimum(res2 / (loc.var0 + (mid[:, None] * pa) ** 2), loc.cap), axis=1)
            big = T > loc.threshold
            lo = np.where(big, mid, lo)
            hi = np.where(big, hi, mid)
        needs.append(hi)
    model._multi_mismatch_needs = needs
    r = float(np.quantile(np.concatenate(needs), quantile))
    model._multi_mismatch = r
    return r


# ---------------------------------------------------------------------------- placements and GOSPA
def sample_separated(system, n: int, min_sep_m: float, rng, margin_m: float | None = None,
                     tries: int = 10_000) -> np.ndarray:
    """``n`` uniform random positions (n, 2) m in the room, pairwise >= ``min_sep_m`` apart.

    Sequential rejection sampling; positions keep half the larger body side from the walls.
    Raises InputError when ``tries`` draws in a row fail (the people cannot fit).
    """
    sc = system.scenario
    m = 0.5 * max(sc.user.width_m, sc.user.depth_m) if margin_m is None else margin_m
    lo = np.array([m, m])
    hi = np.array([sc.room.length_m - m, sc.room.width_m - m])
    out = np.empty((0, 2))
    fails = 0
    while len(out) < n:
        q = lo + rng.random(2) * (hi - lo)
        if len(out) == 0 or np.min(np.hypot(*(out - q).T)) >= min_sep_m:
            out = np.vstack([out, q])
            fails = 0
        else:
            fails += 1
            if fails >= tries:
                raise InputError("--min-separation-m", min_sep_m,
                                 f"{n} people at least this far apart do not fit in the room")
    return out


def gospa(truth, est, c: float = 1.0, p: float = 2.0, alpha: float = 2.0):
    """GOSPA distance (Rahmathullah, Garcia-Fernandez, Svensson 2017), m.

    ``d = ( min_assign sum_matched min(d, c)^p + c^p / alpha (n_missed + n_false) )^(1/p)``
    for alpha = 2 (the assignment part uses the Hungarian algorithm). Returns
    ``(d, matched_errors (k,) m, n_missed, n_false)``; matched pairs farther than c count
    as one miss and one false target.
    """
    from scipy.optimize import linear_sum_assignment

    X = np.asarray(truth, float).reshape(-1, 2)
    Y = np.asarray(est, float).reshape(-1, 2)
    if len(X) == 0 or len(Y) == 0:
        return (c**p / alpha * (len(X) + len(Y))) ** (1.0 / p), np.zeros(0), len(X), len(Y)
    Dm = np.hypot(X[:, None, 0] - Y[None, :, 0], X[:, None, 1] - Y[None, :, 1])
    cost = np.minimum(Dm, c) ** p
    r, k = linear_sum_assignment(cost)
    d = Dm[r, k]
    good = d < c
    n_match = int(good.sum())
    total = float(np.sum(d[good] ** p)) + c**p / alpha * ((len(X) - n_match) + (len(Y) - n_match))
    return total ** (1.0 / p), d[good], len(X) - n_match, len(Y) - n_match


def multi_localization_study(system, occupants: int, positions: int = 1000, seed: int | None = None,
                             min_separation_m: float = 1.0, model=None, powers_w=None,
                             gospa_c_m: float = 1.0, gospa_p: float = 2.0) -> dict:
    """Place ``occupants`` standing people at ``positions`` random placements and count/locate them.

    Measurements use the exact joint model (:class:`JointModel`) at the baseline powers;
    estimates the :class:`MultiLocalizer`. Returns the JSON ``localization`` fields of
    :func:`isci.sensing.localization_study` plus ``occupants``, ``min_separation_m``,
    ``max_occupants``, ``count_accuracy_pct``, ``count_confusion`` {true: {estimated: share}},
    ``error_m`` over matched people, ``gospa_m`` {mean, p95, c_m, p, alpha}, ``mismatch``.
    """
    from .study import error_stats
    from .table import SensingModel

    if isinstance(positions, bool) or not isinstance(positions, (int, np.integer)) or positions < 1:
        raise InputError("positions", positions, "must be an integer >= 1")
    n_max = system.scenario.sensing.max_occupants
    if isinstance(occupants, bool) or not isinstance(occupants, (int, np.integer)) or not 1 <= occupants <= n_max:
        raise InputError("--occupants", occupants, f"must be an integer in [1, sensing.max_occupants = {n_max}]")
    if not (math.isfinite(min_separation_m) and min_separation_m >= 0):
        raise InputError("--min-separation-m", min_separation_m, "must be a finite number >= 0")
    model = model or SensingModel(system)
    rng = np.random.default_rng(seed) if seed is not None else system.scenario.rng("locate")
    p = system.baseline_powers() if powers_w is None else np.asarray(powers_w, float)
    if occupants == 1:
        return _single_as_multi(system, model, positions, rng, p, gospa_c_m, gospa_p)
    joint = JointModel(model)
    truths = [sample_separated(system, occupants, min_separation_m, rng) for _ in range(positions)]
    meas = np.stack([joint.measure(x, p, rng) for x in truths])
    loc = MultiLocalizer(model, p)
    res = loc.locate(meas)
    errs, gos = [], []
    for b, x in enumerate(truths):
        d, e, _, _ = gospa(x, res.positions(b), gospa_c_m, gospa_p)
        gos.append(d)
        errs.append(e)
    err = np.concatenate(errs) if errs else np.zeros(0)
    conf: dict = {}
    vals, cnts = np.unique(res.count, return_counts=True)
    conf[str(occupants)] = {str(int(v)): float(c / positions) for v, c in zip(vals, cnts)}
    g = np.asarray(gos)
    return {
        "positions": int(positions),
        "candidates": int(model.K),
        "floor_element_m": float(model.grid.side_m),
        "error_m": error_stats(err),
        "detected_pct": float(100.0 * np.mean(res.count > 0)),
        "occupants": int(occupants),
        "min_separation_m": float(min_separation_m),
        "max_occupants": int(loc.n_max),
        "count_accuracy_pct": float(100.0 * np.mean(res.count == occupants)),
        "count_confusion": conf,
        "gospa_m": {"mean": float(g.mean()), "p95": float(np.percentile(g, 95)), "c_m": float(gospa_c_m),
                    "p": float(gospa_p), "alpha": 2.0},
        "mismatch": float(loc.r),
        "estimator": "greedy successive cancellation + joint refinement + chi-square model order",
    }


def _single_as_multi(system, model, positions, rng, p, c, pp) -> dict:
    """One occupant: today's single-user study (same draws, same numbers) with the multi fields.

    The positions, measurements and estimates are those of
    :func:`isci.sensing.localization_study` (uniform positions, :class:`Localizer`); the count
    is 1 when presence is detected, else 0.
    """
    from .study import error_stats, sample_positions

    xy = sample_positions(system, int(positions), rng, False)
    meas = model.measure_batch(xy, p, rng)
    res = model.localizer(p).locate(meas)
    det = res.detected
    err = np.linalg.norm(res.xy[det] - xy[det], axis=1)
    g = np.array([gospa(xy[b], res.xy[b][None] if det[b] else np.zeros((0, 2)), c, pp)[0]
                  for b in range(len(xy))])
    matched = err[err < c]
    return {
        "positions": int(positions),
        "candidates": int(model.K),
        "floor_element_m": float(model.grid.side_m),
        "error_m": error_stats(err),
        "detected_pct": float(100.0 * det.mean()),
        "occupants": 1,
        "min_separation_m": 0.0,
        "max_occupants": 1,
        "count_accuracy_pct": float(100.0 * det.mean()),
        "count_confusion": {"1": {k: v for k, v in (("0", float(1.0 - det.mean())), ("1", float(det.mean())))
                                  if v > 0}},
        "matched_error_m": error_stats(matched),
        "gospa_m": {"mean": float(g.mean()), "p95": float(np.percentile(g, 95)), "c_m": float(c), "p": float(pp),
                    "alpha": 2.0},
        "mismatch": None,
        "estimator": "single-user Localizer (paper Eqs. 9-10)",
    }


def render_multi(loc: dict) -> str:
    """Text lines of the multi-occupant fields of a ``localization`` section."""
    g = loc["gospa_m"]
    conf = "; ".join(f"true {t}: " + ", ".join(f"{e} -> {100 * v:.1f} %" for e, v in sorted(row.items()))
                     for t, row in loc["count_confusion"].items())
    return (f"occupants {loc['occupants']} (min separation {loc['min_separation_m']:.2f} m, max "
            f"{loc['max_occupants']}): count correct {loc['count_accuracy_pct']:.2f} %; {conf}\n"
            f"GOSPA [m] (c = {g['c_m']} m, p = {g['p']}, alpha = {g['alpha']}): mean {g['mean']:.4f}, "
            f"p95 {g['p95']:.4f}")
