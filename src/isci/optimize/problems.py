"""The lighting-mode problems as matrices (paper Sec. III, Eqs. 11-22).

Everything the solvers see is built here from per-watt matrices, so the same code serves a
:class:`isci.system.System` and plain arrays (tests, other layouts):

* a constraint *family* over a set of points is a :class:`RowBlock`: ``lo <= A p <= hi`` with
  one scalar bound per side (``E_min <= E p <= E_max`` in lx, or ``P_r,req <= H p`` in W);
* a mode is a :class:`GridProblem`: blocks + power bounds + a linear cost (enhanced LP,
  Eq. 21) or a quadratic cost ``p^T Q p`` (uniformity QP, Eq. 18).

Sizes: with L points in a region and M LEDs a block references an (L, M) float64 matrix
(8,000 x 8 = 0.5 MB for the paper; 60,000 x 150 = 72 MB for the office benchmark). Nothing
here allocates an L x L matrix; :func:`variance_matrix` forms the M x M matrix Q in chunks.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field, replace

import numpy as np

from ..physics.channel import matvec_cached
from ..physics.noise import Q_E, NoiseParams

__all__ = [
    "RowBlock",
    "GridProblem",
    "variance_matrix",
    "variance_matrix_rows",
    "snr_per_watt",
    "uniformity_problem",
    "enhanced_problem",
    "FAMILY_ILLUM_LOWER",
    "FAMILY_ILLUM_UPPER",
    "FAMILY_SNR",
    "FAMILY_POWER",
]

FAMILY_ILLUM_LOWER = "illuminance_lower"
FAMILY_ILLUM_UPPER = "illuminance_upper"
FAMILY_SNR = "snr"
FAMILY_POWER = "power"

_CHUNK = 8192  # rows per chunk in variance_matrix: 8192 x M doubles at a time


_DOMINANT: list = []  # [(weakref to A, dominant column of every row of A)]


def _full_matvec(A: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``A @ p`` over all of A's rows, memoised for the last few ``p`` (:func:`matvec_cached`)."""
    return matvec_cached(A, p)


@dataclass
class RowBlock:
    """One constraint family over a set of points: ``lo <= A p <= hi`` row-wise.

    Attributes
    ----------
    name : str
        ``"illuminance"`` or ``"snr"``; with the side it names the family of
        :func:`RowBlock.family` (``illuminance_lower``, ``illuminance_upper``, ``snr``).
    A : ndarray, shape (L, M)
        Per-watt matrix: illuminance per LED watt (lx/W) or LOS gain (W/W).
    lo, hi : float or None
        Scalar bounds of every row (lx or W); ``None`` for a one-sided block.
    xy : ndarray, shape (L, 2)
        Coordinates of the points, m (for diagnosis).
    unit : str
        Unit of ``A p`` and of the bounds.
    """

    name: str
    A: np.ndarray
    lo: float | None
    hi: float | None
    xy: np.ndarray
    unit: str
    #: issue 13: the block's rows are ``factor * A[rows]`` (``rows`` an index array into A's rows,
    #: None: every row) -- a region of a large System matrix without an (L_region, M) copy, and the
    #: SNR rows ``H = kappa E`` as the illuminance matrix scaled. ``xy`` holds the block's own rows.
    rows: np.ndarray | None = None
    factor: float = 1.0

    @property
    def n(self) -> int:
        """Number of rows of the block."""
        return int(self.A.shape[0] if self.rows is None else len(self.rows))

    def matvec(self, p: np.ndarray) -> np.ndarray:
        """``factor A[rows] p``, shape (n,), in the block's unit.

        With ``rows``, ``A p`` over all of A's rows is kept for the last ``p`` (module cache keyed
        by the matrix's identity and p), so blocks sharing a matrix (the enhanced mode's
        illuminance and ``kappa E`` SNR rows) cost one product per power vector.
        """
        v = _full_matvec(self.A, p)
        if self.rows is not None:
            v = v[self.rows]
        if self.factor != 1.0:
            v = v * self.factor
        return v

    def take(self, idx, out: np.ndarray | None = None) -> np.ndarray:
        """Rows ``idx`` of the block (``factor A[rows[idx]]``), shape (len(idx), M); written into
        ``out`` (shape (len(idx), M)) when given (a reused chunk buffer)."""
        ii = np.asarray(idx if self.rows is None else self.rows[idx])
        if out is None:
            R = self.A[ii]
            return R * self.factor if self.factor != 1.0 else R
        if ii.size and (int(ii.min()) < 0 or int(ii.max()) >= self.A.shape[0]):
            raise IndexError(f"row indices must lie in [0, {self.A.shape[0]})")
        R = np.take(self.A, ii, axis=0, out=out, mode="clip")  # valid indices; "clip" writes out unbuffered
        if self.factor != 1.0:
            R *= self.factor
        return R

    def dominant(self, chunk: int = 1 << 14) -> np.ndarray:
        """Index of the column (LED) contributing most to each row, (n,) (``factor > 0``).

        With ``rows``, the dominant column of every row of A is computed once per matrix (in
        contiguous row chunks, no gathered copies) and kept, so blocks over different regions of
        the same System matrix (I and W) share one pass over it."""
        if self.rows is None:
            return np.argmax(self.A, axis=1) if self.A.shape[0] else np.zeros(0, dtype=int)
        if not (_DOMINANT and _DOMINANT[0][0]() is self.A):
            A = self.A
            out = np.empty(A.shape[0], dtype=np.intp)
            for a in range(0, A.shape[0], chunk):
                out[a:a + chunk] = np.argmax(A[a:a + chunk], axis=1)
            _DOMINANT[:] = [(weakref.ref(A), out)]
        return _DOMINANT[0][1][self.rows]

    def family(self, side: str) -> str:
        if self.name == "snr":
            return FAMILY_SNR
        return f"{self.name}_{'lower' if side == 'lo' else 'upper'}"

    def sides(self) -> list[str]:
        return [s for s, b in (("lo", self.lo), ("hi", self.hi)) if b is not None]

    def bound(self, side: str) -> float:
        return float(self.lo if side == "lo" else self.hi)

    def scale(self, side: str) -> float:
        """Normalisation of the side's rows: |bound| (1 for a zero bound)."""
        b = abs(self.bound(side))
        return b if b > 0 else 1.0


@dataclass
class GridProblem:
    """minimise ``c^T p + p^T Q p`` s.t. every block's rows and ``p_lo <= p <= p_hi``.

    ``Q`` (M, M) symmetric PSD or ``None`` (LP). The objective is the paper's: Eq. 21
    (``c = 1``) or Eq. 18 (``Q`` from :func:`variance_matrix`).
    """

    blocks: list[RowBlock]
    p_lo: np.ndarray
    p_hi: np.ndarray
    c: np.ndarray
    Q: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def M(self) -> int:
        return int(self.p_lo.shape[0])

    def objective(self, p: np.ndarray) -> float:
        val = float(self.c @ p)
        if self.Q is not None:
            val += float(p @ self.Q @ p)
        return val

    def relaxed(self, rel: float) -> "GridProblem":
        """The same problem with every row bound loosened by ``rel`` times its scale."""
        blocks = []
        for b in self.blocks:
            lo = None if b.lo is None else b.lo - rel * b.scale("lo")
            hi = None if b.hi is None else b.hi + rel * b.scale("hi")
            blocks.append(replace(b, lo=lo, hi=hi))
        return replace(self, blocks=blocks)


def variance_matrix(A: np.ndarray, chunk: int = _CHUNK) -> np.ndarray:
    """Q = A^T M A / L with M = I - 11^T/L (paper Eqs. 16-18), without forming M.

    ``p^T Q p`` is the population variance over the L rows of ``A p``. Since
    ``M A = A - 1 mu^T`` with ``mu`` the column means of A, ``Q = (A - 1 mu^T)^T (A - 1 mu^T) / L``;
    it is accumulated over row chunks, so the extra memory is ``chunk x M`` doubles.

    Parameters
    ----------
    A : ndarray, shape (L, M)
        Per-watt response of every point (here SNR per LED watt).

    Returns
    -------
    ndarray, shape (M, M)
        Symmetric positive semi-definite Q.
    """
    A = np.asarray(A, dtype=float)
    L, M = A.shape
    mu = A.mean(axis=0)
    Q = np.zeros((M, M))
    for s in range(0, L, chunk):
        D = A[s : s + chunk] - mu
        Q += D.T @ D
    Q /= L
    return 0.5 * (Q + Q.T)


def variance_matrix_rows(A: np.ndarray, rows: np.ndarray, factor: float = 1.0, chunk: int = _CHUNK) -> np.ndarray:
    """:func:`variance_matrix` of ``factor * A[rows]`` without copying the (len(rows), M) slice.

    Same chunks as ``variance_matrix(factor * A[rows])`` (the row chunks are gathered one at a
    time: ``chunk x M`` doubles of extra memory); the column means by one transposed product
    ``factor A^T 1_rows / L`` with the whole matrix (no gathered pass; the same sums in another
    order, issue 13).
    """
    rows = np.asarray(rows)
    L, M = len(rows), A.shape[1]
    if L and (int(rows.min()) < 0 or int(rows.max()) >= A.shape[0]):
        raise IndexError(f"rows must index the {A.shape[0]} rows of A")
    ones = np.zeros(A.shape[0])
    np.add.at(ones, rows, 1.0)
    mu = factor * (A.T @ ones) / L
    Q = np.zeros((M, M))
    buf = np.empty((min(chunk, L), M))  # one chunk buffer, reused (no fresh pages per chunk)
    for s in range(0, L, chunk):
        D = np.take(A, rows[s:s + chunk], axis=0, out=buf[:min(chunk, L - s)], mode="clip")  # valid rows: no buffering
        if factor != 1.0:
            D *= factor
        D -= mu
        Q += D.T @ D
    Q /= L
    return 0.5 * (Q + Q.T)


def snr_per_watt(gain: np.ndarray, noise: NoiseParams) -> np.ndarray:
    """Shot-limited linear SNR per LED watt, ``R H / (2 q B)`` (paper Sec. III simplification).

    ``(L, M)`` matrix ``A`` of the paper's Eq. 17: ``Lambda_l = a_l^T p`` with
    ``a_l = R h_l / (2 q B)`` (1/W). Used as the uniformity objective for either noise model
    (see docs/optimisation.md: with the full model it is the variance of the shot-limited
    SNR, i.e. of received power scaled by R / (2 q B)).
    """
    return np.asarray(gain, dtype=float) * (noise.responsivity_a_per_w / (2.0 * Q_E * noise.bandwidth_hz))


def _power_bounds(M: int, p_min: float, p_max: float) -> tuple[np.ndarray, np.ndarray]:
    return np.full(M, float(p_min)), np.full(M, float(p_max))


def uniformity_problem(E, A, e_min, e_max, p_min, p_max, xy=None) -> GridProblem:
    """Uniformity QP (paper Eqs. 18-20) on matrices.

    Parameters
    ----------
    E : ndarray, shape (L, M)
        Illuminance per LED watt at the points of the receiving plane I, lx/W.
    A : ndarray, shape (L, M)
        SNR (or any linear response) per LED watt at the same points; the objective is
        the variance of ``A p`` over the points, ``p^T Q p`` with ``Q = variance_matrix(A)``.
    e_min, e_max : float
        Illuminance bounds E_min_u, E_max_u, lx (Eq. 20a).
    p_min, p_max : float
        Power bounds, W (Eq. 20b).
    xy : ndarray, shape (L, 2), optional
        Point coordinates, m (diagnosis only).
    """
    E = np.asarray(E, dtype=float)
    L, M = E.shape
    xy = np.zeros((L, 2)) if xy is None else np.asarray(xy, dtype=float)
    p_lo, p_hi = _power_bounds(M, p_min, p_max)
    blocks = [RowBlock("illuminance", E, float(e_min), float(e_max), xy, "lx")]
    Q = variance_matrix(A) if np.shape(A)[0] else np.zeros((M, M))
    return GridProblem(blocks, p_lo, p_hi, np.zeros(M), Q, {"mode": "uniformity"})


def enhanced_problem(E, H, pr_min, e_min, e_max, p_min, p_max, xy=None) -> GridProblem:
    """Enhanced-mode LP (paper Eqs. 21-22) on matrices.

    Parameters
    ----------
    E : ndarray, shape (L, M)
        Illuminance per LED watt at the points of the activity area W, lx/W.
    H : ndarray, shape (L, M)
        LOS gain at the same points (W received per W emitted).
    pr_min : float
        Received power equivalent to the SNR threshold, W:
        ``isci.physics.noise.required_received_power(Lambda_th, noise)`` (Eq. 22c as ``H p >= pr_min``).
    e_min, e_max : float
        E_min_e, E_max_e, lx (Eq. 22b).
    p_min, p_max : float
        Power bounds, W (Eq. 22a).
    """
    E = np.asarray(E, dtype=float)
    L, M = E.shape
    xy = np.zeros((L, 2)) if xy is None else np.asarray(xy, dtype=float)
    p_lo, p_hi = _power_bounds(M, p_min, p_max)
    blocks = [
        RowBlock("illuminance", E, float(e_min), float(e_max), xy, "lx"),
        RowBlock("snr", np.asarray(H, dtype=float), float(pr_min), None, xy, "W"),
    ]
    return GridProblem(blocks, p_lo, p_hi, np.ones(M), None, {"mode": "enhanced"})

