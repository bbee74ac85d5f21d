"""Exact fingerprint matching at any power vector, with PD masks and common-mode rejection.

The robust controller (issue 10) works on *signed* changes ``y = r - ref(p)`` (W) of the raw
readings r against the tracked empty-room reference (:mod:`isci.sensing.reference`). The
fingerprint of candidate k at actual LED outputs a is ``F_k(a) = sum_i a_i D[k, i, j]``
(paper Eq. 8 without the absolute value, i.e. linear in a): intermediate powers during a
fade are therefore handled exactly, with no nearest-mode approximation.

Whitening and common-mode rejection: with ``sigma0`` the empty-room noise std (N,) and a
basis ``C`` (N, r) of light changes that every PD sees alike (ambient light, LED output
drift: ``uniform`` = the PDs' view of a uniformly lit floor, ``planar`` adds the x and y
gradients of the floor illuminance), the loss is

    L_k = || P (y - F_k) / sigma0 ||^2,    P = I - Q Q^T,   Q = orth(C / sigma0)

over the PDs not excluded by the health monitor (the rows of excluded PDs are dropped and
P is rebuilt for the remaining ones; ``planar`` falls back to ``uniform`` with fewer than 8
kept PDs, so that an exclusion leaves the localiser 6 dimensions instead of 4). The argmin is a brute-force match over the K
candidates: one (K, n) x (n,) product per step (the whitened, projected table is cached per
(power vector, mask); a fade recomputes it, (K*N, M) x (M,) + (K, n) x (n, n), ~50 us at
K = 2,500). Presence: ``||P y / sigma0||^2 > chi2.isf(alpha, n - r)`` (chi-square with the
dimensions left after the projection).

Common-mode anchor (:meth:`RobustMatcher.match`, ``anchor``): the projection discards the
common mode of the person's signature too (> 99 % of it at no_user powers); the room's own
common-mode change is known while nobody is detected, so while occupied the chosen candidate
must also explain the rest of the common mode, unless the room's changed since (then the
projection alone decides until the room is seen empty again).
"""

from __future__ import annotations

from collections import OrderedDict
from typing import NamedTuple

import numpy as np

from ..physics.noise import chi2_isf as chdtri  # SciPy-free chi-square ISF (issue 13: imports)

__all__ = ["RobustMatcher", "MatchResult", "common_mode_basis"]


def common_mode_basis(sensing, kind: str) -> np.ndarray:
    """Common-mode patterns (N, r), W per unit floor irradiance pattern: ``none`` (r = 0),
    ``uniform`` (r = 1), ``planar`` (r = 3: uniform, x and y gradients about the room centre)."""
    if kind == "none":
        return np.zeros((sensing.N, 0))
    xy = sensing.grid.xy
    sc = sensing.scenario
    cols = [np.ones(len(xy))]
    if kind == "planar":
        cols += [xy[:, 0] - sc.room.length_m / 2, xy[:, 1] - sc.room.width_m / 2]
    return np.column_stack([sensing.b.T @ c for c in cols])


class Prepared(NamedTuple):
    """The matcher's table at one power vector and PD mask (:meth:`RobustMatcher._prepared`):
    ``F`` (K, N) W signed fingerprints, ``w`` (n,) 1/W whitening of the kept PDs, ``P`` (n, n)
    projector off the common-mode patterns, ``Tw`` (K, n) whitened projected fingerprints,
    ``t2`` (K,) their energies, ``thr`` presence threshold, ``dof`` = n - r, ``sig_all`` (N,) W
    noise std, ``r`` patterns used, ``Q``, ``Rq`` the QR factors of the whitened patterns,
    ``Rinv`` a one-slot cache of ``Rq^-1``, ``Phi`` (K, r) and ``phi2`` (K,) the fingerprints'
    whitened common-mode coordinates and energies."""

    F: np.ndarray
    w: np.ndarray
    P: np.ndarray
    Tw: np.ndarray
    t2: np.ndarray
    thr: float
    dof: int
    sig_all: np.ndarray
    r: int
    Q: np.ndarray
    Rq: np.ndarray
    Rinv: list
    Phi: np.ndarray
    phi2: np.ndarray


class MatchResult:
    """One match: ``detected`` bool, ``index`` (-1 if not detected), ``xy`` (2,) m (NaN),
    ``loss`` (whitened, dimensionless), ``stat`` (detection statistic), ``residual`` (N,) W
    (``y - F_k*`` on every PD, NaN on excluded PDs; ``y`` itself when nobody is detected)."""

    __slots__ = ("detected", "index", "xy", "loss", "stat", "residual", "signature", "sigma", "dof", "prepared",
                 "common", "chosen_loss")

    def __init__(self, detected, index, xy, loss, stat, residual, signature, sigma=None, dof=0, prepared=None,
                 common=None):
        self.detected, self.index, self.xy = detected, index, xy
        self.loss, self.stat, self.residual, self.signature = loss, stat, residual, signature
        self.sigma, self.dof = sigma, dof
        self.prepared = prepared  # the matcher's table at these outputs and mask (RobustMatcher._prepared)
        # (r,) whitened common-mode coordinates (Q^T (v w) in the basis of ``prepared``) of the
        # light change v that this match attributes to the room: the common mode of y minus the
        # matched fingerprint's (y's own when nobody is detected); the next step's anchor
        # (:attr:`anchor`, RobustMatcher.match)
        self.common = common
        self.chosen_loss = loss  # the chosen candidate's loss (larger than loss when the anchor chose)

    @property
    def anchor(self) -> tuple:
        """``(common, prepared, index)``: the anchor for the next :meth:`RobustMatcher.match`."""
        return (self.common, self.prepared, self.index)

    def common_coefficients(self) -> np.ndarray:
        """The room's common-mode light change as coefficients theta (r,) of the patterns
        ``C[:, :r]`` (W on the PDs: ``C[:, :r] theta``), independent of the powers and mask."""
        return RobustMatcher.coefficients(self.anchor)


class RobustMatcher:
    """Masked, whitened, common-mode-rejecting brute-force localiser of a SensingModel.

    Parameters
    ----------
    sensing : isci.sensing.SensingModel
    common_mode : {"none", "uniform", "planar"}
    ref_extra_var : float
        Variance of the tracked reference relative to one sample's (``dt / (2 tau)`` for an
        exponential average of time constant tau), added to the null variance.
    """

    def __init__(self, sensing, common_mode: str = "planar", ref_extra_var: float = 0.01):
        self.sensing = sensing
        self.K, self.M, self.N = sensing.K, sensing.M, sensing.N
        # (K*N, M) layout: row k*N + j holds D[k, :, j]; F(a) = (Dt @ a).reshape(K, N)
        self.Dt = np.ascontiguousarray(sensing.D.transpose(0, 2, 1).reshape(self.K * self.N, self.M))
        self.C = common_mode_basis(sensing, common_mode)
        self.common_mode = common_mode
        self.ref_extra_var = float(ref_extra_var)
        self.alpha = sensing.scenario.sensing.false_alarm_rate
        self.candidates_xy = sensing.candidates_xy
        self._cache: OrderedDict = OrderedDict()
        self._nb = None  # the lattice's difference stencil (stencil()), built on first use
        self._per_a = None  # (a bytes, sigma0(a), signatures(a)) of the last power vector prepared
        self._thr: dict = {}  # presence thresholds per degrees of freedom
        self._cm_noise: dict = {}  # noise allowance of the common-mode anchor per pattern count

    def stencil(self) -> tuple:
        """Finite-difference stencil of the candidate lattice: ``(hi, lo, inv)``, ``hi``/``lo``
        (K, 2) int the candidates on either side of k along x and y (k itself at an edge or a
        hole of the candidate set: a one-sided difference; both k: no difference along that
        axis) and ``inv`` (K, 2) 1/m their spacing (0 where there is none). Built once on first
        use, vectorised (K = 2,500: < 1 ms)."""
        if self._nb is None:
            xy = np.asarray(self.candidates_xy, float)
            K = len(xy)
            ar = np.arange(K)
            (ix, nx), (iy, ny) = [(inv.reshape(-1), len(u)) for u, inv in
                                  (np.unique(np.round(xy[:, d], 9), return_inverse=True) for d in range(2))]
            lattice = np.full((nx + 2, ny + 2), -1, np.intp)  # padded: neighbours off the lattice are -1
            lattice[ix + 1, iy + 1] = ar
            hi = np.column_stack([lattice[ix + 2, iy + 1], lattice[ix + 1, iy + 2]])
            lo = np.column_stack([lattice[ix, iy + 1], lattice[ix + 1, iy]])
            hi = np.where(hi < 0, ar[:, None], hi)
            lo = np.where(lo < 0, ar[:, None], lo)
            span = xy[hi, np.arange(2)] - xy[lo, np.arange(2)]  # (K, 2) m
            with np.errstate(divide="ignore"):
                inv = np.where(span > 0, 1.0 / np.where(span > 0, span, 1.0), 0.0)
            self._nb = (hi, lo, inv)
        return self._nb

    def position_jacobian(self, F, k) -> np.ndarray:
        """Finite-difference change of the fingerprints of candidates k (int or (S,) ints) per
        metre along x and y, (2, N) or (S, 2, N) W/m, from the table ``F`` (K, N) at the
        outputs in force: the central difference of the lattice neighbours (one-sided at an
        edge; zero along an axis with none)."""
        hi, lo, inv = self.stencil()
        return (F[hi[k]] - F[lo[k]]) * inv[k][..., None]

    def sigma0(self, a) -> np.ndarray:
        """Empty-room std (N,) W of ``y`` at actual outputs a: one sample + the tracked reference."""
        s = self.sensing.sample_sigma(self.sensing.empty_power(a))
        if s.shape[-1] != self.N:  # per-LED features are not used by the robust controller
            s = s[: self.N]
        return s * np.sqrt(1.0 + self.ref_extra_var)

    def signatures(self, a) -> np.ndarray:
        """Signed fingerprints F(a) (K, N) W at actual LED outputs a (M,) W."""
        return (self.Dt @ np.asarray(a, float)).reshape(self.K, self.N)

    def patterns_for(self, n_kept: int, r: int | None = None) -> int:
        """Number of common-mode patterns used with ``n_kept`` PDs: ``planar`` (3) needs at
        least :attr:`PLANAR_MIN_PDS` kept PDs (5 dimensions left), else it falls back to the
        uniform pattern (1), so that excluding a PD does not starve the localiser."""
        if r is not None:
            return min(r, self.C.shape[1], max(n_kept - 1, 0))
        r = self.C.shape[1]
        if r > 1 and n_kept < self.PLANAR_MIN_PDS:
            r = 1
        return min(r, max(n_kept - 1, 0))

    PLANAR_MIN_PDS = 8

    def _prepared(self, a, keep: np.ndarray, r_force: int | None = None):
        key = (np.asarray(a, float).tobytes(), keep.tobytes(), r_force)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        ab = key[0]
        if self._per_a is not None and self._per_a[0] == ab:  # the masks of one power vector share these
            sig_all, F = self._per_a[1], self._per_a[2]
        else:
            sig_all, F = self.sigma0(a), self.signatures(a)
            self._per_a = (ab, sig_all, F)
        sig = sig_all[keep]
        w = 1.0 / sig
        n = int(keep.sum())
        Cw = self.C[keep] * w[:, None]
        r = self.patterns_for(n, r_force)
        if r:
            Q, Rq = np.linalg.qr(Cw[:, :r])
            P = np.eye(n) - Q @ Q.T
        else:
            Q, Rq = np.zeros((n, 0)), np.zeros((0, 0))
            P = np.eye(n)
        Fw = (F if n == self.N else F[:, keep]) * w[None, :]  # (K, n) whitened
        Tw = Fw @ P  # (K, n) whitened, projected
        t2 = np.einsum("kn,kn->k", Tw, Tw)
        # common mode: whitened coordinates c = Q^T (v w) of a light change v = C[:, :r] theta
        # are c = Rq theta; Phi (K, r) the fingerprints' (the anchor test of match)
        Phi = Fw @ Q
        phi2 = np.einsum("kr,kr->k", Phi, Phi)  # (K,) the fingerprints' common-mode energy
        Rinv = [None]  # Rq^-1, computed on first use (_rinv: a change of basis of the anchor)
        dof = max(n - r, 1)
        thr = self._thr.get(dof)
        if thr is None:
            thr = self._thr[dof] = float(chdtri(dof, self.alpha))
        hit = Prepared(F, w, P, Tw, t2, thr, n - r, sig_all, r, Q, Rq, Rinv, Phi, phi2)
        self._cache[key] = hit
        if len(self._cache) > 12:
            self._cache.popitem(last=False)
        return hit

    def match(self, y, a, keep, anchor=None) -> MatchResult:
        """Presence and position from signed changes ``y`` (N,) W at actual outputs ``a`` (M,) W,
        using the PDs where ``keep`` (N,) bool is True.

        ``anchor``, optional: the room's common-mode light change relative to the reference,
        as last seen with nobody detected: :attr:`MatchResult.anchor` of the previous match, or
        ``(theta, None, -1)`` with theta (r,) coefficients of the patterns ``C[:, :r]`` (zeros:
        a commissioned or freshly learned reference); its last entry is the previous match's
        candidate (-1: nobody detected). Converted to the match's powers and mask (the light
        change on the PDs it stands for, ``C[:, :r'] theta``, projected on the match's basis).

        Why: the projection lets every candidate explain any common-mode change, which
        discards most of a person's signature (at no_user powers > 99 % of a fingerprint's
        whitened energy is common mode), and the table's mismatch left in the other 5
        dimensions can then be as large as the difference between candidates far apart: the
        shadow model decides row by row, so a person 1 cm off a table point can be > 100 noise
        std off on one PD, and a candidate outside I (at the wall, with an opposite-sign
        common mode) matched a person in W best (the fault study's seed-2 still person, never
        lit). With an anchor ``ca`` (whitened coordinates ``c = Q^T (v w)``), the person's
        common mode is ``d = Q^T y_w - ca``; when the best projected candidate k0 leaves more
        than ``CM_SHARE`` of its own common-mode energy ``|Phi_k0|^2`` unexplained (``E2_k =
        |d - Phi_k|^2``, plus two samples' noise), the candidate is chosen on ``L_k + E2_k /
        CM_TRUST`` among those that can beat k0 on it (``L_k < L_k0 + E2_k0 / CM_TRUST``,
        exact) and are no farther from the previous fix than k0 (a room change between two
        samples makes a stale anchor favour a jump; the projection keeps the person where they
        were: measured, a 2 lx step moved a still person 0.5 m and dropped the lights without
        this rule). If none of those explains d (to ``CM_SHARE``), the room's common mode has
        changed since the anchor (a lamp, a cloud): k0 stands and the anchor is dropped
        (``common`` None) until the room is seen empty again. The anchor is never re-derived
        from a fix (that carries the fix's own mismatch into the next ones). ``loss`` stays the
        best projected loss over all candidates (what the health tests judge);
        ``chosen_loss`` is the chosen candidate's; ``common`` the anchor to carry on (``y``'s
        own common mode when nobody is detected)."""
        keep = np.asarray(keep, bool)
        prep = self._prepared(a, keep)
        F, w, P, Tw, t2, thr, dof, sig, r, Q, Rq, _, Phi, phi2 = prep
        y = np.asarray(y, float)
        every = len(w) == self.N  # no PD excluded: no masks (the same values)
        yu = (y if every else y[keep]) * w
        yw = yu @ P
        stat = float(yw @ yw)
        if not stat > thr:  # nobody: the room's common mode is y's own (whitened coordinates)
            res = y.copy() if every else np.where(keep, y, np.nan)
            return MatchResult(False, -1, np.full(2, np.nan), np.nan, stat, res, None, sig, dof, prep, yu @ Q)
        # detected: the anchor (None if there is none: a detected person's common mode cannot be
        # told from the room's) is carried on
        L = Tw @ yw  # L = t2 - 2 Tw y (in place: the same bits)
        L *= -2.0
        L += t2
        k = k0 = int(L.argmin())
        common = None
        if anchor is not None and r:
            ca, aprep, kprev = anchor
            if aprep is not prep:  # another basis (powers, mask) or coefficients theta: the light
                # change on the PDs is v = C[:, :r'] theta, whatever the mask it was seen with
                theta = ca if aprep is None else self._rinv(aprep) @ ca
                v = self.C[:, : len(theta)] @ theta
                ca = ((v if every else v[keep]) * w) @ Q
            if ca is not None:
                # the anchor holds through an occupancy: the room's common mode is observed only
                # while nobody is detected; re-deriving it from a choice (y's common mode minus
                # the chosen fingerprint's) carries that choice's table mismatch into the next
                # (measured: a first fix 0.36 m off at no_user, 3.6 % common-mode misfit, locked a
                # still person in W at uniformity; a chain of anchored choices with PD0 excluded
                # followed a walk 0.4-0.6 m off for 4 s)
                common = ca
                d = yu @ Q - ca  # the common mode of y beyond the room's: the person's
                e = d - Phi[k0]
                noise = self._cm_noise.get(r)
                if noise is None:
                    noise = self._cm_noise[r] = 2.0 * float(chdtri(r, self.alpha))  # two samples' noise
                e2 = float(e @ e)
                if e2 > self.CM_SHARE * float(phi2[k0]) + noise:
                    # k0 leaves the person's common mode unexplained: the candidates that can beat
                    # it on L + E2 / CM_TRUST (E2 their common-mode misfit) have L < L0 + e2 /
                    # CM_TRUST; and none farther from the previous fix than k0
                    idx = np.flatnonzero(L < L[k0] + e2 / self.CM_TRUST)
                    if kprev >= 0:
                        xy = self.candidates_xy
                        idx = idx[((xy[idx] - xy[kprev]) ** 2).sum(1) <= ((xy[k0] - xy[kprev]) ** 2).sum()]
                    E = d - Phi[idx]
                    E2 = np.einsum("ij,ij->i", E, E)
                    if (E2 <= self.CM_SHARE * phi2[idx] + noise).any():
                        k = int(idx[np.argmin(L[idx] + E2 / self.CM_TRUST)])
                    else:  # nothing near explains it: the room's common mode changed since the
                        # anchor (a lamp, a cloud): the projected best stands, and the anchor is
                        # dropped until the room is seen empty again (re-deriving it from this
                        # fix would carry the fix's table mismatch: measured, a 200 lx step in a
                        # walk left 3 % more error for the rest of the walk)
                        common = None
        if every:
            res = y - F[k]
        else:
            res = np.full(self.N, np.nan)
            res[keep] = y[keep] - F[k, keep]
        m = MatchResult(True, k, self.candidates_xy[k], float(L[k0] + stat), stat, res, F[k], sig, dof, prep,
                        common)
        if k != k0:
            m.chosen_loss = float(L[k] + stat)
        return m

    @staticmethod
    def coefficients(anchor) -> np.ndarray:
        """Coefficients theta (r,) of an anchor ``(common, prepared)`` (see :meth:`match`)."""
        c, prep = anchor[0], anchor[1]
        return np.asarray(c, float).copy() if prep is None else RobustMatcher._rinv(prep) @ c

    @staticmethod
    def _rinv(prep) -> np.ndarray:
        """``Rq^-1`` (r, r) of a prepared table (cached in it)."""
        slot = prep.Rinv
        if slot[0] is None:
            slot[0] = np.linalg.inv(prep.Rq) if prep.r else prep.Rq
        return slot[0]

    #: a candidate's fingerprint explains the common mode of y beyond the anchor (the person's)
    #: when its misfit is below this share of its own whitened common-mode energy (nearest
    #: table point: median 0.2 %, p95 4.5 %, p99 15 % of the person's over random positions at
    #: the three modes' powers)
    CM_SHARE = 0.05
    #: weight 1 / CM_TRUST of the common-mode misfit against the projected loss when the
    #: projected best leaves the common mode unexplained (1 would be the plain likelihood of a
    #: perfect anchor, the unprojected match; random positions, noise: 10 gave the fewest gross
    #: errors, 100 tolerated a stale anchor better)
    CM_TRUST = 10.0

    def loo_losses(self, y, a, keep) -> np.ndarray:
        """Best loss with each kept PD left out in turn (N,) (inf for PDs already excluded);
        the health monitor's outlier test (run only when a residual is anomalous)."""
        keep = np.asarray(keep, bool)
        out = np.full(self.N, np.inf)
        r_full = self._prepared(a, keep).r  # the same patterns as the full match
        for j in np.flatnonzero(keep):
            kj = keep.copy()
            kj[j] = False
            if kj.sum() < 2:
                continue
            F, w, P, Tw, t2, thr, dof, *_ = self._prepared(a, kj, r_full)
            yw = (np.asarray(y, float)[kj] * w) @ P
            L = t2 - 2.0 * (Tw @ yw)
            out[j] = float(L.min() + yw @ yw) / max(dof, 1)
        return out
