"""Geometric partition of the receiving plane (paper Sec. II-C).

- ``C = conv(S)``: convex hull of the LED projections (Andrew's monotone chain).
- ``S_MEC``: minimum enclosing circle of C (Welzl's algorithm, expected O(M)).
- ``I = S_MEC ∩ B``: the receiving plane, B the room's floor plan.
- ``W``: maximum inscribed circle of C, the activity area. The centre of the largest circle
  inside a convex polygon is its Chebyshev centre, the solution of the LP
  ``max r  s.t.  a_k . c + r |a_k| <= b_k`` over the polygon's edge half-planes.

All lengths in m; points are (x, y) on the receiving plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import GeometryError

__all__ = [
    "Circle",
    "Regions",
    "convex_hull",
    "polygon_area",
    "min_enclosing_circle",
    "max_inscribed_circle",
    "hull_halfplanes",
    "points_in_polygon",
    "circle_rect_area",
    "grid_points",
    "partition",
    "check_layout",
    "COINCIDENT_REL",
    "COLLINEAR_REL",
    "HULL_AREA_REL",
]


@dataclass(frozen=True)
class Circle:
    """A circle on the plane: ``center`` (2,) in m and ``radius`` in m."""

    center: np.ndarray
    radius: float

    def contains(self, xy, tol: float = 0.0):
        """Boolean mask of points (…, 2) inside or on the closed disc (``|p - c|^2 <= r^2``)."""
        p = np.asarray(xy, dtype=float)
        d2 = (p[..., 0] - self.center[0]) ** 2 + (p[..., 1] - self.center[1]) ** 2
        return d2 <= (self.radius + tol) ** 2

    @property
    def area(self) -> float:
        return float(np.pi * self.radius**2)

    def to_dict(self) -> dict:
        return {"center": [float(self.center[0]), float(self.center[1])], "radius_m": float(self.radius)}


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def convex_hull(points, scale: float | None = None) -> np.ndarray:
    """Vertices of the convex hull in counter-clockwise order, shape (H, 2).

    Andrew's monotone chain; collinear points on an edge are dropped. Raises
    :class:`GeometryError` when the points do not span a polygon (see :func:`check_layout`;
    ``scale`` is the length its tolerances are relative to).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    check_layout(pts, scale=scale)
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    P = [tuple(p) for p in pts[order]]
    lower: list[tuple[float, float]] = []
    for p in P:
        while len(lower) >= 2 and _cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(P):
        while len(upper) >= 2 and _cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], dtype=float)


def polygon_area(poly) -> float:
    """Signed area of a polygon (positive when counter-clockwise), m^2 (shoelace formula)."""
    p = np.asarray(poly, dtype=float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


#: LEDs closer than this fraction of the room's larger side count as coinciding
COINCIDENT_REL = 1e-4
#: all LEDs within this fraction of the room's larger side of one line count as collinear
COLLINEAR_REL = 1e-4
#: a convex hull smaller than this fraction of the room's larger side squared is negligible
HULL_AREA_REL = 1e-6


def _scale(pts: np.ndarray, scale: float | None) -> float:
    """Length that the tolerances are relative to: the room's larger side, else the LEDs' spread."""
    if scale is not None and np.isfinite(scale) and scale > 0:
        return float(scale)
    spread = float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0
    return spread if spread > 0 else 1.0


def check_layout(points, field: str = "leds.positions_m", scale: float | None = None) -> None:
    """Raise :class:`GeometryError` for layouts whose regions are undefined or degenerate.

    Rules, with ``s`` = ``scale`` (the room's larger side; default the LEDs' spread), all
    invariant under permutation and translation of the LEDs and under scaling of layout and
    room together:

    - at least 3 LEDs;
    - no two LEDs closer than ``COINCIDENT_REL * s`` (1e-4 s: 0.5 mm in a 5 m room);
    - not all LEDs within ``COLLINEAR_REL * s`` of one line (the line through the two LEDs
      farthest apart, found from the first LED's farthest one);
    - the convex hull's area (checked in :func:`partition`) at least ``HULL_AREA_REL * s^2``.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) < 3:
        raise GeometryError(field, len(pts), "at least 3 LEDs are needed to span a convex hull")
    if not np.isfinite(pts).all():
        raise GeometryError(field, "non-finite", "LED positions must be finite numbers")
    s = _scale(pts, scale)
    tol = COINCIDENT_REL * s
    # nearest pair: sort by x and compare each LED with the following ones within tol along x
    order = np.argsort(pts[:, 0], kind="stable")
    q = pts[order]
    for k in range(1, len(q)):
        dx = q[k:, 0] - q[:-k, 0]
        if not (dx < tol).any():
            break
        d = np.hypot(dx, q[k:, 1] - q[:-k, 1])
        hit = np.nonzero(d < tol)[0]
        if hit.size:
            a, b = sorted((int(order[hit[0]]), int(order[hit[0] + k])))
            raise GeometryError(field, [pts[a].tolist(), pts[b].tolist()],
                                f"LEDs {a} and {b} coincide: {float(d[hit[0]]):.3g} m apart, closer than "
                                f"{tol:.3g} m ({COINCIDENT_REL:g} of the room's larger side, {s:g} m)")
    a0 = pts[np.argmax(((pts - pts[0]) ** 2).sum(1))]
    b0 = pts[np.argmax(((pts - a0) ** 2).sum(1))]
    u = b0 - a0
    n = float(np.hypot(*u))
    if not n > tol:  # the spread itself is below the tolerance (or underflows): one point
        raise GeometryError(field, "all LEDs", f"LEDs coincide: all lie within {n:.3g} m of each other, "
                            f"not more than {tol:.3g} m ({COINCIDENT_REL:g} of the length scale, {s:g} m)")
    off = np.abs(u[0] * (pts[:, 1] - a0[1]) - u[1] * (pts[:, 0] - a0[0])) / n
    ctol = COLLINEAR_REL * s
    if off.max() < ctol:
        raise GeometryError(field, "all LEDs",
                            f"LEDs are collinear: all lie within {off.max():.3g} m of one line, less than "
                            f"{ctol:.3g} m ({COLLINEAR_REL:g} of the room's larger side); their convex hull has no area")


# ---------------------------------------------------------------------------- MEC
def _circle2(a, b) -> Circle:
    c = (a + b) / 2.0
    return Circle(c, float(np.hypot(*(a - c))))


def _circle3(a, b, c) -> Circle | None:
    ax, ay = a
    bx, by = b
    cx, cy = c
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    if d == 0:
        return None
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    center = np.array([ux, uy])
    r = max(float(np.hypot(*(p - center))) for p in (a, b, c))
    return Circle(center, r)


def _in(circle: Circle | None, p) -> bool:
    if circle is None:
        return False
    return float(np.hypot(*(p - circle.center))) <= circle.radius * (1.0 + 1e-12) + 1e-15


def min_enclosing_circle(points) -> Circle:
    """Minimum enclosing circle of a point set (Welzl, iterative move-to-front form).

    The points are visited in a fixed pseudo-random order (seed 0), so the result is
    deterministic. The MEC of the convex hull C equals the MEC of the LED projections.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        raise GeometryError("leds.positions_m", 0, "the minimum enclosing circle needs at least one point")
    P = pts[np.random.default_rng(0).permutation(len(pts))]
    c = Circle(P[0].copy(), 0.0)
    for i in range(1, len(P)):
        if _in(c, P[i]):
            continue
        c = Circle(P[i].copy(), 0.0)
        for j in range(i):
            if _in(c, P[j]):
                continue
            c = _circle2(P[i], P[j])
            for k in range(j):
                if _in(c, P[k]):
                    continue
                c3 = _circle3(P[i], P[j], P[k])
                c = c3 if c3 is not None else c
    return c


# ---------------------------------------------------------------------------- MIC
def hull_halfplanes(hull) -> tuple[np.ndarray, np.ndarray]:
    """Half-planes ``A x <= b`` of a counter-clockwise convex polygon with unit outward normals.

    Returns ``A`` (H, 2) and ``b`` (H,), so that the signed distance of x to edge k is
    ``b_k - A_k . x`` (positive inside).
    """
    h = np.asarray(hull, dtype=float)
    e = np.roll(h, -1, axis=0) - h
    n = np.column_stack([e[:, 1], -e[:, 0]])  # outward for CCW
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n, np.einsum("ij,ij->i", n, h)


_MIC_MAX_TRIPLES = 200_000  #: above this many edge triples the LP (HiGHS) is used instead


def max_inscribed_circle(hull) -> Circle:
    """Largest circle inside a convex polygon: its Chebyshev centre.

    The LP ``max r  s.t.  A_k . c + r <= b_k`` (unit normals A_k), ``r >= 0``, has three
    unknowns, so an optimal vertex is the circle tangent to three edge lines: every triple of
    edges is solved in closed form (a 3 x 3 system, vectorised) and the largest feasible
    radius is kept. That is exact (the vertex an LP solver returns is the same 3 x 3 solve)
    and needs no LP solver (no SciPy import); polygons with more than ``_MIC_MAX_TRIPLES``
    edge triples (over ~110 edges) use the LP (HiGHS).

    The radius is unique, the centre need not be: when two antiparallel edges bind (the
    polygon's width in that direction is 2r), every point of a segment between them is
    optimal — e.g. any rectangle that is not a square. The paper calls the MIC "uniquely
    determined"; to keep it so, the centre is then the midpoint of that segment (its ends are
    where the other edges, shifted inwards by r, cut the centre line), which also keeps
    mirror-symmetric layouts symmetric.
    """
    A, b = hull_halfplanes(hull)
    H = len(A)
    scale = max(1.0, float(np.ptp(np.asarray(hull), axis=0).max()))
    center = _chebyshev_vertex(A, b, scale) if H * (H - 1) * (H - 2) // 6 <= _MIC_MAX_TRIPLES else None
    if center is None:
        center = _chebyshev_lp(A, b)
    r = float(np.min(b - A @ center))
    tight = np.nonzero(b - A @ center - r <= 1e-9 * scale)[0]
    anti = [(i, j) for i in tight for j in tight if i < j and A[i] @ A[j] < -1 + 1e-9]
    if anti:
        i, j = anti[0]
        d = np.array([-A[i, 1], A[i, 0]])  # along the binding edges
        # centre line: points c + t d; edge k keeps it for A_k . (c + t d) <= b_k - r
        ad = A @ d
        room = b - r - A @ center
        other = np.abs(ad) > 1e-9
        if other.any():
            t = room[other] / ad[other]
            hi = t[ad[other] > 0]
            lo = t[ad[other] < 0]
            if hi.size and lo.size:
                center = center + 0.5 * (float(lo.max()) + float(hi.min())) * d
                r = float(np.min(b - A @ center))
    return Circle(center, max(r, 0.0))


def _chebyshev_vertex(A: np.ndarray, b: np.ndarray, scale: float) -> np.ndarray | None:
    """Centre of the largest circle tangent to three edge lines and inside every half-plane
    (the optimal LP vertex), or None when no triple is regular (the LP decides then)."""
    H = len(A)
    if H < 3:
        return None
    i, j, k = (x.ravel() for x in np.meshgrid(np.arange(H), np.arange(H), np.arange(H), indexing="ij"))
    sel = (i < j) & (j < k)
    i, j, k = i[sel], j[sel], k[sel]
    # rows (A_x, A_y, 1) . (c_x, c_y, r) = b of the three edges, solved by Cramer's rule
    ax = np.stack([A[i, 0], A[j, 0], A[k, 0]], axis=1)
    ay = np.stack([A[i, 1], A[j, 1], A[k, 1]], axis=1)
    bb = np.stack([b[i], b[j], b[k]], axis=1)
    one = np.ones_like(ax)

    def det(c0, c1, c2):
        return (c0[:, 0] * (c1[:, 1] * c2[:, 2] - c1[:, 2] * c2[:, 1])
                - c1[:, 0] * (c0[:, 1] * c2[:, 2] - c0[:, 2] * c2[:, 1])
                + c2[:, 0] * (c0[:, 1] * c1[:, 2] - c0[:, 2] * c1[:, 1]))

    D = det(ax, ay, one)
    ok = np.abs(D) > 1e-12
    if not ok.any():
        return None
    ax, ay, bb, one, D = ax[ok], ay[ok], bb[ok], one[ok], D[ok]
    sol = np.column_stack([det(bb, ay, one) / D, det(ax, bb, one) / D, det(ax, ay, bb) / D])  # (T, 3)
    slack = b[None, :] - sol[:, :2] @ A.T - sol[:, 2:3]  # (T, H) >= 0 when feasible
    feas = (slack.min(axis=1) >= -1e-9 * scale) & (sol[:, 2] >= 0)
    if not feas.any():
        return None
    best = np.flatnonzero(feas)[np.argmax(sol[feas, 2])]
    return sol[best, :2].copy()


def _chebyshev_lp(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Chebyshev centre by the LP (HiGHS through SciPy, imported only here)."""
    from scipy.optimize import linprog

    A_ub = np.column_stack([A, np.ones(len(A))])
    res = linprog(c=[0.0, 0.0, -1.0], A_ub=A_ub, b_ub=b, bounds=[(None, None), (None, None), (0, None)],
                  method="highs")
    if res.status != 0:  # pragma: no cover - a bounded, non-empty polygon always solves
        raise GeometryError("leds.positions_m", "hull", f"inscribed-circle LP failed: {res.message}")
    return res.x[:2]


def points_in_polygon(xy, poly) -> np.ndarray:
    """Mask of points inside or on a convex counter-clockwise polygon."""
    A, b = hull_halfplanes(poly)
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.all(p @ A.T <= b + 1e-12, axis=1)


# ---------------------------------------------------------------------------- areas, grids
def circle_rect_area(circle: Circle, x0: float, x1: float, y0: float, y1: float) -> float:
    """Area of the intersection of a disc and the rectangle ``[x0,x1] x [y0,y1]``, m^2.

    The vertical chord length inside the rectangle, ``min(y1, c_y + s) - max(y0, c_y - s)`` with
    ``s(x) = sqrt(r^2 - (x - c_x)^2)``, has one form between breakpoints (the disc's and the
    rectangle's x-ends, and where the circle crosses ``y = y0`` or ``y = y1``); each piece is
    integrated in closed form with ``int s dx = (u s + r^2 asin(u / r)) / 2``, ``u = x - c_x``
    (evaluated as ``atan2(u, s)`` with ``s = sqrt((r - u)(r + u))``, accurate to ~1e-15 relative
    also at the circle's ends, where the former adaptive quadrature was needed).
    """
    import math

    cx, cy = (float(v) for v in circle.center)
    r = float(circle.radius)
    a, b = max(x0, cx - r), min(x1, cx + r)
    if a >= b:
        return 0.0

    def s_of(x: float) -> float:
        u = x - cx
        return math.sqrt(max((r - u) * (r + u), 0.0))  # factored: accurate near u = +-r

    def prim(x: float) -> float:  # antiderivative of s(x); atan2 stays accurate where asin(u/r) is steep
        u = min(max(x - cx, -r), r)
        s = s_of(x)
        return 0.5 * (u * s + r * r * math.atan2(u, s))

    brk = [a, b]
    for y in (y0, y1):
        dy = y - cy
        if abs(dy) < r:
            w = math.sqrt(r * r - dy * dy)
            brk += [cx - w, cx + w]
    brk = sorted(x for x in set(brk) if a <= x <= b)
    total = 0.0
    for lo, hi in zip(brk[:-1], brk[1:]):
        if hi <= lo:
            continue
        sm = s_of(0.5 * (lo + hi))
        top_clip = y1 < cy + sm  # the chord's top is y1 (else the circle's upper half)
        bot_clip = y0 > cy - sm
        if min(y1, cy + sm) - max(y0, cy - sm) <= 0.0:
            continue  # the strip misses the rectangle on this piece
        integral_s = prim(hi) - prim(lo)
        width = hi - lo
        top = y1 * width if top_clip else cy * width + integral_s
        bot = y0 * width if bot_clip else cy * width - integral_s
        total += top - bot
    return float(total)


def grid_points(length_m: float, width_m: float, spacing_m: float):
    """Receiving-plane points at the centres of square-ish cells tiling the room.

    The number of cells per side is ``round(side / spacing)`` (at least 1) and the cells
    tile the side exactly, so the actual spacing may differ slightly from the request
    when the side is not a multiple of it (5 m at 0.05 m: 100 cells of exactly 0.05 m).

    Returns
    -------
    xs : ndarray (nx,), ys : ndarray (ny,)
        Cell-centre coordinates, m.
    xy : ndarray (ny * nx, 2)
        All points, row-major (y rows, x columns): ``xy.reshape(ny, nx, 2)``.
    """
    nx = max(1, int(round(length_m / spacing_m)))
    ny = max(1, int(round(width_m / spacing_m)))
    xs = (np.arange(nx) + 0.5) * (length_m / nx)
    ys = (np.arange(ny) + 0.5) * (width_m / ny)
    X, Y = np.meshgrid(xs, ys)
    return xs, ys, np.column_stack([X.ravel(), Y.ravel()])


@dataclass(frozen=True)
class Regions:
    """The partition of paper Sec. II-C for one layout and room.

    Attributes
    ----------
    hull : ndarray (H, 2)
        Convex hull C of the LED projections, counter-clockwise, m.
    mec : Circle
        Minimum enclosing circle S_MEC; the receiving plane is I = S_MEC ∩ room.
    mic : Circle
        Maximum inscribed circle of C; the activity area W.
    room : tuple (length_m, width_m)
    area_m2 : dict
        Exact areas of the reference plane (room), I and W, m^2.
    """

    hull: np.ndarray
    mec: Circle
    mic: Circle
    room: tuple[float, float]
    area_m2: dict

    def in_room(self, xy) -> np.ndarray:
        p = np.asarray(xy, dtype=float)
        L, W = self.room
        return (p[..., 0] >= 0) & (p[..., 0] <= L) & (p[..., 1] >= 0) & (p[..., 1] <= W)

    def in_receiving(self, xy) -> np.ndarray:
        """Points in I = MEC ∩ room."""
        return self.mec.contains(xy) & self.in_room(xy)

    def in_activity(self, xy) -> np.ndarray:
        """Points in W = MIC."""
        return self.mic.contains(xy)

    def masks(self, xy) -> dict[str, np.ndarray]:
        """``{"reference", "receiving", "activity"}`` boolean masks of points (…, 2)."""
        return {"reference": self.in_room(xy), "receiving": self.in_receiving(xy), "activity": self.in_activity(xy)}

    def to_dict(self) -> dict:
        return {
            "hull": self.hull.tolist(),
            "mec": self.mec.to_dict(),
            "mic": self.mic.to_dict(),
            "area_m2": {k: float(v) for k, v in self.area_m2.items()},
        }


def partition(led_xy, length_m: float, width_m: float) -> Regions:
    """Hull, MEC, receiving plane I and activity area W of an LED layout in a room."""
    scale = max(float(length_m), float(width_m))
    hull = convex_hull(led_xy, scale=scale)
    area = abs(polygon_area(hull))
    if area < HULL_AREA_REL * scale**2:
        raise GeometryError("leds.positions_m", f"hull area {area:.3g} m^2",
                            f"the LEDs' convex hull has negligible area: less than {HULL_AREA_REL:g} of the room's "
                            f"larger side squared ({HULL_AREA_REL * scale**2:.3g} m^2)")
    mec = min_enclosing_circle(hull)
    mic = max_inscribed_circle(hull)
    area = {
        "reference": float(length_m * width_m),
        "receiving": circle_rect_area(mec, 0.0, length_m, 0.0, width_m),
        "activity": mic.area,
    }
    return Regions(hull=hull, mec=mec, mic=mic, room=(float(length_m), float(width_m)), area_m2=area)
