"""Online localisation (Eqs. 9-10), presence detection and sub-grid refinement.

Loss (Eq. 9): ``L_k = sum_j (DeltaP_actual_j - DeltaP_pred_j(x_k))^2`` is the squared
Euclidean distance between the measured feature vector and row k of the table, so the
exact argmin (Eq. 10) is a nearest-neighbour query: a k-d tree
(:class:`scipy.spatial.cKDTree`) over the K fingerprints, built once per power vector and
only when needed: for small tables (``K F <= _DIRECT_TABLE``, e.g. the paper's 2,500 x 8) and
one nearest neighbour the squared distances are evaluated directly (``sum_f (t_kf - q_f)^2`` in
the tree's scaled units, first minimum on ties), which is exact as well and keeps SciPy's
spatial module out of the closed loop.

Presence detection: in an empty room each measured feature is ``|e_j|`` with
``e_j ~ N(0, sigma0_j^2)`` independent (sigma0 from :meth:`SensingModel.null_sigma`:
one sample plus the reference error), so ``T = sum_j (DeltaP_j / sigma0_j)^2`` is
chi-square with F degrees of freedom. "Person present" iff ``T > chi2.isf(alpha, F)``,
giving false-alarm probability alpha = ``sensing.false_alarm_rate`` per sample.

Refinement (beyond the paper), ``sensing.refine``:

* ``"quadratic"``: least-squares fit of ``L(u, v) = a + b u + c v + d u^2 + e u v + f v^2``
  to the losses of the 3 x 3 candidates around the best one (u, v in element units),
  moved to the fitted minimum when the fit is convex, clipped to +-0.5 element (the
  Voronoi cell of the best candidate); per-axis parabolas when the 2-D fit is not convex;
  no change at the edge of the grid.
* ``"weighted"``: mean of the best ``n_best`` candidates weighted by ``1 / L_k``
  (a measurement equal to a fingerprint returns that candidate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..physics.noise import chi2_isf as chdtri  # chi-square ISF (same arguments as scipy.special.chdtri)

__all__ = ["LocateResult", "Localizer", "localization_study", "N_BEST_WEIGHTED", "MIN_DETECTABLE_FRACTION",
           "presence_detectability", "require_no_user_detectable"]

N_BEST_WEIGHTED = 4
_QUAD_CLIP = 0.5
_DIRECT_TABLE = 1 << 16  #: tables of at most this many entries (K F) answer 1-NN queries directly
_DIRECT_BLOCK = 1 << 18  #: entries (queries x K) per block of the direct evaluation
#: OpenBLAS runs a GEMM on several threads when m n k >= 65536 x 4; on a loaded machine a
#: threaded (104 x 8) @ (8 x 2,500) product took 4.6 ms instead of 0.19 ms on one thread. The
#: screening products of the direct 1-NN are split into sub-blocks below this size.
_GEMM_SERIAL = 1 << 18

# least-squares fit of a 2-D quadratic on the 3 x 3 stencil, (6, 9)
_U, _V = np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0])  # rows v (y), columns u (x)
_U, _V = _U.ravel(), _V.ravel()
_QUAD_PINV = np.linalg.pinv(np.column_stack([np.ones(9), _U, _V, _U**2, _U * _V, _V**2]))


@dataclass
class LocateResult:
    """Result of :meth:`Localizer.locate` for B measurements (batch) or one measurement.

    For a batch (measurements of shape (B, F)) every field has a leading batch axis; for one
    measurement (shape (F,)) the fields are scalars and ``xy`` has shape (2,).

    Attributes
    ----------
    detected : (B,) bool, or bool
        Presence decision.
    xy : (B, 2) float, or (2,) float
        Estimated position, m; NaN where not detected.
    index : (B,) int, or int
        Best candidate k*, -1 where not detected.
    loss : (B,) float, or float
        Loss L_{k*} of Eq. 9, W^2; NaN where not detected.
    """

    detected: np.ndarray | bool
    xy: np.ndarray
    index: np.ndarray | int
    loss: np.ndarray | float


class Localizer:
    """Fingerprint localiser for the table of a :class:`SensingModel` at one power vector.

    Parameters
    ----------
    model : SensingModel
    powers_w : (M,) LED powers, W.
    refine : {"none", "quadratic", "weighted"}
    """

    def __init__(self, model, powers_w, refine: str = "none"):
        if refine not in ("none", "quadratic", "weighted"):
            from ..errors import InputError

            raise InputError("sensing.refine", refine, "must be 'none', 'quadratic' or 'weighted'")
        self.model = model
        self.powers_w = np.array(powers_w, float)
        self.refine = refine
        self.table = model.predicted(self.powers_w)  # (K, F), W
        self.candidates_xy = model.candidates_xy
        self.sigma0 = model.null_sigma(self.powers_w)  # (F,), W
        self.inv_sigma0 = 1.0 / self.sigma0
        self.n_features = self.table.shape[1]
        self.false_alarm_rate = model.scenario.sensing.false_alarm_rate
        self.threshold = float(chdtri(self.n_features, self.false_alarm_rate))
        # the tree works in units of the median noise std (a uniform scale: same argmin)
        self.unit = float(np.median(self.sigma0))
        self._scaled = self.table / self.unit
        self._tree = None
        self._t2 = None  # |t_k|^2 of the scaled fingerprints (direct 1-NN)
        g = model.grid
        self.nx, self.ny, self.side = g.nx, g.ny, g.side_m
        self.room = (model.scenario.room.length_m, model.scenario.room.width_m)

    @property
    def tree(self):
        """k-d tree over the scaled fingerprints (:class:`scipy.spatial.cKDTree`, built on first use)."""
        if self._tree is None:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self._scaled)
        return self._tree

    def _query(self, q, k: int = 1):
        """(distance, index) of the ``k`` nearest scaled fingerprints of scaled queries ``q`` (B, F)."""
        if k != 1 or self._scaled.size > _DIRECT_TABLE or not np.isfinite(q).all():
            return self.tree.query(q, k=k, workers=1 if len(q) < 64 else -1)
        # screen by the expansion |t|^2 - 2 t.q + |q|^2 (one product), then the exact squared
        # differences on the rows within its round-off of the minimum (normally one): every exact
        # minimiser is among them, so the result is the exact argmin (first on ties)
        T = self._scaled
        if self._t2 is None:
            self._t2 = np.einsum("kf,kf->k", T, T)
            self._t2max = float(self._t2.max()) if self._t2.size else 0.0
        t2 = self._t2
        q = np.atleast_2d(q)
        if len(q) == 1:  # the controller's case: one query, few NumPy calls
            q0 = q[0]
            q2 = float(q0 @ q0)
            s1 = t2 - 2.0 * (T @ q0)
            s1 += q2
            cand = np.flatnonzero(s1 <= s1.min() + (1e-12 * (self._t2max + q2) + 1e-300))
            diff = T[cand] - q0
            ex = diff[:, 0] * diff[:, 0]
            for f in range(1, diff.shape[1]):
                ex = ex + diff[:, f] * diff[:, f]
            j = int(np.argmin(ex))
            return np.sqrt(ex[j:j + 1]), cand[j:j + 1]
        idx = np.empty(len(q), np.intp)
        d2 = np.empty(len(q))
        step = max(1, _DIRECT_BLOCK // max(len(T), 1))
        t2max = self._t2max
        for b0 in range(0, len(q), step):
            qb = q[b0:b0 + step]
            q2 = np.einsum("bf,bf->b", qb, qb)
            s = np.empty((len(qb), len(T)))
            sub = max(1, (_GEMM_SERIAL - 1) // max(T.size, 1))  # rows per single-threaded GEMM
            qm2 = -2.0 * qb  # (-2 q) . t == -2 (q . t) exactly (a power-of-two scale)
            for r0 in range(0, len(qb), sub):
                np.matmul(qm2[r0:r0 + sub], T.T, out=s[r0:r0 + sub])
            s += t2[None, :]
            s += q2[:, None]  # (b, K): |t|^2 - 2 t.q + |q|^2
            tol = 1e-12 * (t2max + q2) + 1e-300  # >> the expansion's round-off (~1e-16 of the scale)
            kmin = s.argmin(axis=1)
            rr = np.arange(len(qb))
            near = s <= (s[rr, kmin] + tol)[:, None]
            one = np.count_nonzero(near, axis=1) == 1  # normally every query: its screened minimum only
            rm = np.flatnonzero(~one)
            rb, kb = np.nonzero(near[rm])  # the others: every candidate near the minimum, in index order
            rb = np.concatenate([rr[one], rm[rb]])
            kb = np.concatenate([kmin[one], kb])
            diff = T[kb] - qb[rb]
            ex = diff[:, 0] * diff[:, 0]
            for f in range(1, diff.shape[1]):  # accumulated feature by feature, as the k-d tree does
                ex = ex + diff[:, f] * diff[:, f]
            # per query: the first candidate with the smallest exact value
            order = np.lexsort((kb, ex, rb))
            first_of_row = np.r_[True, rb[order][1:] != rb[order][:-1]]
            sel = order[first_of_row]
            idx[b0 + rb[sel]] = kb[sel]
            d2[b0 + rb[sel]] = ex[sel]
        return np.sqrt(d2), idx

    # ------------------------------------------------------------------ pieces
    def statistic(self, meas) -> np.ndarray:
        """Detection statistic ``sum_j (DeltaP_j / sigma0_j)^2`` (B,)."""
        z = np.atleast_2d(meas) * self.inv_sigma0
        return np.einsum("bf,bf->b", z, z)

    def nearest(self, meas, k: int = 1):
        """Exact argmin(s) of Eq. 9 by the k-d tree: (loss (B,[k]) W^2, index (B,[k]))."""
        q = np.atleast_2d(meas) / self.unit
        dist, idx = self._query(q, k)
        return (dist * self.unit) ** 2, idx

    def brute_force(self, meas):
        """Reference argmin of Eq. 9 by explicit NumPy evaluation of all K losses, (loss, index)."""
        m = np.atleast_2d(meas)
        # L = |t|^2 - 2 t.m + |m|^2, in blocks of 256 measurements: (256, K) float64 (20 MB at K = 10^4)
        t2 = np.einsum("kf,kf->k", self.table, self.table)
        out_i = np.empty(len(m), np.intp)
        out_l = np.empty(len(m))
        for b0 in range(0, len(m), 256):
            mb = m[b0:b0 + 256]
            L = t2[None, :] - 2.0 * (mb @ self.table.T) + np.einsum("bf,bf->b", mb, mb)[:, None]
            i = np.argmin(L, axis=1)
            out_i[b0:b0 + len(mb)] = i
            out_l[b0:b0 + len(mb)] = np.sum((self.table[i] - mb) ** 2, axis=1)
        return out_l, out_i

    # ------------------------------------------------------------------ refinement
    def _refine_quadratic(self, meas, idx):
        xy = self.candidates_xy[idx].copy()
        iy, ix = np.divmod(idx, self.nx)
        inner = (ix > 0) & (ix < self.nx - 1) & (iy > 0) & (iy < self.ny - 1)
        if not inner.any():
            return xy
        sel = np.nonzero(inner)[0]
        nb = (iy[sel, None] + _V[None, :].astype(int)) * self.nx + ix[sel, None] + _U[None, :].astype(int)
        L = np.sum((self.table[nb] - meas[sel, None, :]) ** 2, axis=2)  # (S, 9)
        L = L / np.maximum(L.max(axis=1, keepdims=True), 1e-300)  # scale-free
        a, b, c, d, e, f = (L @ _QUAD_PINV.T).T
        det = 4.0 * d * f - e * e
        convex = (d > 0) & (det > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            du2 = np.where(convex, (-2.0 * f * b + e * c) / det, 0.0)
            dv2 = np.where(convex, (-2.0 * d * c + e * b) / det, 0.0)
            # per-axis parabolas through the centre row/column where the 2-D fit is not convex
            Lc = L[:, 4]
            cu = L[:, 3] - 2 * Lc + L[:, 5]
            cv = L[:, 1] - 2 * Lc + L[:, 7]
            du1 = np.where(cu > 0, 0.5 * (L[:, 3] - L[:, 5]) / cu, 0.0)
            dv1 = np.where(cv > 0, 0.5 * (L[:, 1] - L[:, 7]) / cv, 0.0)
        du = np.clip(np.where(convex, du2, du1), -_QUAD_CLIP, _QUAD_CLIP)
        dv = np.clip(np.where(convex, dv2, dv1), -_QUAD_CLIP, _QUAD_CLIP)
        exact = Lc == 0.0  # measurement equals a fingerprint: keep the candidate
        xy[sel, 0] += np.where(exact, 0.0, du) * self.side
        xy[sel, 1] += np.where(exact, 0.0, dv) * self.side
        return xy

    def _refine_weighted(self, meas):
        loss, idx = self.nearest(meas, k=min(N_BEST_WEIGHTED, len(self.table)))
        exact = loss[:, 0] == 0.0
        w = 1.0 / np.where(exact[:, None], 1.0, loss)
        w = np.where(exact[:, None] & (np.arange(loss.shape[1]) > 0), 0.0, w)
        w /= w.sum(axis=1, keepdims=True)
        return np.einsum("bk,bkd->bd", w, self.candidates_xy[idx])

    # ------------------------------------------------------------------ API
    def locate(self, meas) -> LocateResult:
        """Presence decision and position estimate for measurements (F,) or (B, F), W.

        A batch (B, F) gives arrays with a leading batch axis (also for B = 1); one
        measurement (F,) gives scalars (``detected`` bool, ``index`` int, ``loss`` float) and
        ``xy`` of shape (2,).
        """
        m = np.asarray(meas, dtype=float)
        single = m.ndim == 1
        if single:
            m = m[None, :]
        if m.ndim != 2 or m.shape[1] != self.n_features:
            raise ValueError(f"measurement must have {self.n_features} features, got shape {np.shape(meas)}")
        z = m * self.inv_sigma0
        detected = np.einsum("bf,bf->b", z, z) > self.threshold
        dist, idx = self._query(m * (1.0 / self.unit), 1)
        loss = (dist * self.unit) ** 2
        if self.refine == "none":
            xy = np.take(self.candidates_xy, idx, axis=0)
        else:
            xy = self._refine_quadratic(m, idx) if self.refine == "quadratic" else self._refine_weighted(m)
            xy = np.clip(xy, 0.0, self.room)
        if not detected.all():
            xy = np.where(detected[:, None], xy, np.nan)
            idx = np.where(detected, idx, -1)
            loss = np.where(detected, loss, np.nan)
        if single:
            return LocateResult(detected=bool(detected[0]), xy=np.asarray(xy[0], dtype=float), index=int(idx[0]),
                                loss=float(loss[0]))
        return LocateResult(detected=detected, xy=xy, index=idx, loss=loss)


# ---------------------------------------------------------------------------- no-user sensing check (issue 9)
#: A scenario is refused when, with every LED at ``leds.p_min_w`` (the no-user mode), a person is
#: detectable at fewer than this fraction of the floor positions inside the receiving plane I (choice).
MIN_DETECTABLE_FRACTION = 0.5


def _noncentrality(model, level_w: float) -> tuple[np.ndarray, float]:
    """Noise-free detection statistic of a person at every candidate with every LED at ``level_w``.

    ``lambda_k = sum_j (DeltaP_pred_kj / sigma0_j)^2`` (the non-centrality of the chi-square
    statistic of :meth:`Localizer.statistic`), shape (K,), and the threshold ``chi2.isf(alpha, F)``.
    """
    p = np.full(model.M, float(level_w))
    z = model.predicted(p) / model.null_sigma(p)
    F = z.shape[1]
    return np.einsum("kf,kf->k", z, z), float(chdtri(F, model.scenario.sensing.false_alarm_rate))


def presence_detectability(model, level_w: float | None = None) -> dict:
    """How well presence is detectable with every LED at one level (default ``leds.p_min_w``).

    A person standing at candidate k is *detectable* when the noise-free detection statistic
    ``lambda_k = sum_j (DeltaP_pred_kj / sigma0_j)^2`` exceeds the detection threshold
    ``chi2.isf(alpha, F)`` (then the detection probability exceeds about 1/2; Eqs. 8-10 with the
    noise floor ``sigma0`` of :meth:`SensingModel.null_sigma`: shot noise of the empty-room power
    plus thermal noise). With the LEDs off only thermal noise is left and ``lambda_k = 0``: the
    sensing PDs are dark and nobody is ever detected.

    Returns
    -------
    dict
        ``level_w`` (W), ``threshold`` (-), ``detectable_fraction_receiving`` and
        ``detectable_fraction_room`` (fractions of the candidate floor positions inside I /
        in the room; a system without ``regions`` counts the whole room as I), ``median_statistic_receiving`` (-), ``level_needed_w`` (smallest level at
        which the fraction in I reaches :data:`MIN_DETECTABLE_FRACTION`, by bisection, None if
        ``p_max_w`` does not reach it) and ``level_all_w`` (every position of I detectable).
    """
    led = model.scenario.leds
    level = float(led.p_min_w if level_w is None else level_w)
    reg = getattr(model.system, "regions", None)  # a bare system (scenario + positions only): the whole room
    c = model.candidates_xy
    if reg is not None:
        inI = np.hypot(c[:, 0] - reg.mec.center[0], c[:, 1] - reg.mec.center[1]) <= reg.mec.radius
    else:
        inI = np.ones(len(c), bool)
    if not inI.any():
        inI = np.ones(len(c), bool)
    lam, thr = _noncentrality(model, level)

    def frac(t):
        lt, _ = _noncentrality(model, t)
        return float(np.mean(lt[inI] > thr)), float(np.min(lt[inI]))

    def smallest(ok):  # lambda_k(t) = t^2 S / (a t + b) is increasing in t: bisect on log t
        hi = float(led.p_max_w)
        if hi <= 0 or not ok(hi):
            return None
        lo = hi * 1e-9
        for _ in range(60):
            mid = np.sqrt(lo * hi)
            lo, hi = (lo, mid) if ok(mid) else (mid, hi)
        return hi

    f_I = float(np.mean(lam[inI] > thr))
    need = all_ = None
    if f_I < MIN_DETECTABLE_FRACTION or float(np.min(lam[inI])) <= thr:
        need = smallest(lambda t: frac(t)[0] >= MIN_DETECTABLE_FRACTION)
        all_ = smallest(lambda t: frac(t)[1] > thr)
    return {"level_w": level, "threshold": thr, "detectable_fraction_receiving": f_I,
            "detectable_fraction_room": float(np.mean(lam > thr)),
            "median_statistic_receiving": float(np.median(lam[inI])),
            "level_needed_w": level if need is None and f_I >= MIN_DETECTABLE_FRACTION else need,
            "level_all_w": level if all_ is None and float(np.min(lam[inI])) > thr else all_}


def require_no_user_detectable(model) -> dict:
    """Refuse a scenario whose no-user mode (every LED at ``leds.p_min_w``) leaves the sensors dark.

    The adaptive system leaves the no-user mode only when it detects a person, and it measures
    under the no-user powers while the room is empty; if presence is detectable at fewer than
    :data:`MIN_DETECTABLE_FRACTION` of the floor positions of I there
    (:func:`presence_detectability`), nobody is ever detected and every "saving" is the saving
    of keeping the lights at ``p_min``. That is a property of the scenario file, so it is an
    :class:`isci.errors.InputError` on ``leds.p_min_w`` (CLI exit 2) naming the level that works.

    Returns
    -------
    dict
        :func:`presence_detectability` at ``p_min_w`` when the check passes.
    """
    d = presence_detectability(model)
    if d["detectable_fraction_receiving"] >= MIN_DETECTABLE_FRACTION:
        return d
    from ..errors import InputError

    pct = 100 * d["detectable_fraction_receiving"]
    if d["level_needed_w"] is None:
        fix = (f"even every LED at p_max_w = {model.scenario.leds.p_max_w:g} W does not make a person detectable "
               "there (check sensing.area_m2, sensing.fov_deg, sensing.floor_reflectivity, user.*)")
    else:
        fix = f"raise it to at least {d['level_needed_w']:.3g} W"
        if d["level_all_w"] is not None:
            fix += f" ({d['level_all_w']:.3g} W makes presence detectable everywhere in I)"
    raise InputError("leds.p_min_w", model.scenario.leds.p_min_w,
                     f"the no-user mode (every LED at p_min_w) leaves the sensing PDs dark: a person is detectable at "
                     f"{pct:.0f} % of the floor positions in the receiving plane I (at least "
                     f"{100 * MIN_DETECTABLE_FRACTION:.0f} % needed, noise-free statistic above the "
                     f"false-alarm threshold); {fix}")
