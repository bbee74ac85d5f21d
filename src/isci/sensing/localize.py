"""Online localisation (Eqs. 9-10), presence detection and sub-grid refinement.

Loss (Eq. 9): ``L_k = sum_j (DeltaP_actual_j - DeltaP_pred_j(x_k))^2`` is the squared
Euclidean distance between the measured feature vector and row k of the table, so the
exact argmin (Eq. 10) is a nearest-neighbour query: a k-d tree
(:class:`scipy.spatial.cKDTree`) over the K fingerprints, built once per power vector.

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
from scipy.spatial import cKDTree
from scipy.special import chdtri  # chi-square inverse survival function; avoids importing scipy.stats (~0.4 s)

__all__ = ["LocateResult", "Localizer", "localization_study", "N_BEST_WEIGHTED"]

N_BEST_WEIGHTED = 4
_QUAD_CLIP = 0.5

# least-squares fit of a 2-D quadratic on the 3 x 3 stencil, (6, 9)
_U, _V = np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0])  # rows v (y), columns u (x)
_U, _V = _U.ravel(), _V.ravel()
_QUAD_PINV = np.linalg.pinv(np.column_stack([np.ones(9), _U, _V, _U**2, _U * _V, _V**2]))


@dataclass
class LocateResult:
    """Result of :meth:`Localizer.locate` for B measurements.

    Attributes
    ----------
    detected : (B,) bool
        Presence decision.
    xy : (B, 2) float
        Estimated position, m; NaN where not detected.
    index : (B,) int
        Best candidate k*, -1 where not detected.
    loss : (B,) float
        Loss L_{k*} of Eq. 9, W^2; NaN where not detected.
    """

    detected: np.ndarray
    xy: np.ndarray
    index: np.ndarray
    loss: np.ndarray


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
        self.tree = cKDTree(self.table / self.unit)
        g = model.grid
        self.nx, self.ny, self.side = g.nx, g.ny, g.side_m
        self.room = (model.scenario.room.length_m, model.scenario.room.width_m)

    # ------------------------------------------------------------------ pieces
    def statistic(self, meas) -> np.ndarray:
        """Detection statistic ``sum_j (DeltaP_j / sigma0_j)^2`` (B,)."""
        z = np.atleast_2d(meas) * self.inv_sigma0
        return np.einsum("bf,bf->b", z, z)

    def nearest(self, meas, k: int = 1):
        """Exact argmin(s) of Eq. 9 by the k-d tree: (loss (B,[k]) W^2, index (B,[k]))."""
        q = np.atleast_2d(meas) / self.unit
        dist, idx = self.tree.query(q, k=k, workers=1 if len(q) < 64 else -1)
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

        Always returns arrays with a leading batch axis (B = 1 for one measurement).
        """
        m = np.asarray(meas, dtype=float)
        if m.ndim == 1:
            m = m[None, :]
        if m.ndim != 2 or m.shape[1] != self.n_features:
            raise ValueError(f"measurement must have {self.n_features} features, got shape {np.shape(meas)}")
        z = m * self.inv_sigma0
        detected = np.einsum("bf,bf->b", z, z) > self.threshold
        dist, idx = self.tree.query(m * (1.0 / self.unit), k=1, workers=1 if len(m) < 64 else -1)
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
        return LocateResult(detected=detected, xy=xy, index=idx, loss=loss)
