"""The user's body: a standing cuboid of reflecting patches (Eqs. 5-7) and its shadows.

Geometry
--------
The person standing at floor position ``(x, y)`` is the axis-aligned box
``[x - w/2, x + w/2] x [y - d/2, y + d/2] x [0, h]`` (``user.width_m`` along x,
``user.depth_m`` along y, ``user.height_m``). Its top face and four side faces are split
into rectangular patches of side at most ``user.patch_m``; every patch carries its own
outward normal, area and the clothing reflectivity ``rho_u``. The bottom face touches the
floor and reflects nothing.

Shadows
-------
A floor path LED i -> element k -> PD j is blocked when the segment from the element centre
to the LED, or from the element centre to the PD, passes through the box. For a ceiling
point S (height ``z_S > h``) the set of blocked floor points is the central projection of
the box from S onto the floor, i.e. the convex hull of the footprint and of the top face
projected from S (a bounded convex polygon). How much of a floor element is "in the
shadow" is decided row by row: on the centre line of its element row the polygon is one
x-interval, and the element counts with the fraction of its x-extent inside that interval
(see :class:`isci.sensing.table.SensingModel`).

Row by row the polygon is one interval. It is computed in closed form: a floor point
``(x, y, 0)`` sees S through the box iff some ``t`` in ``[0, h / z_S]`` puts the point
``(1 - t) (x, y) + t S_xy`` inside the footprint rectangle. For a fixed row y the
y-condition alone gives the admissible ``t`` range ``[t_lo, t_hi]`` (independent of x), and
for each t the admissible x form an interval whose end points are monotone in t; the union
is the interval ``[s_x + (x0 - s_x) / (1 - t_a), s_x + (x1 - s_x) / (1 - t_b)]`` with
``t_a, t_b`` the appropriate end of ``[t_lo, t_hi]``. No element is ever tested against a
ray.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BodyPatches", "body_patches", "patch_sum_gain", "lattice_body_gain", "shadow_x_intervals",
           "shadow_x_core", "shadow_y_extent",
           "footprint_x_intervals"]


_PATCH_BLOCK = 1 << 17  #: elements (positions x ceiling points x patches) per sub-block of patch_sum_gain
#: columns per slab of the lattice column sums: (C, M + N, npz) temporaries of 128 x 16 x 34
#: float64 = 0.56 MB. 512-column slabs (2.2 MB temporaries) were 2x slower on the shared
#: machine (issue 13): every fresh multi-MB temporary costs page faults.
_COLUMN_SLAB = 128


class BodyPatches:
    """Patches of a cuboid body, relative to the footprint centre on the floor.

    Attributes
    ----------
    offset : ndarray (P, 3)
        Patch centres relative to ``(x, y, 0)``, m.
    normal : ndarray (P, 3)
        Unit outward normals (one of +-x, +-y, +z).
    area : ndarray (P,)
        Patch areas, m^2 (their sum is the area of the top and side faces).
    face : ndarray (P,) of str
        ``"top"``, ``"+x"``, ``"-x"``, ``"+y"``, ``"-y"``.
    """

    def __init__(self, width_m: float, depth_m: float, height_m: float, patch_m: float):
        w, d, h, s = float(width_m), float(depth_m), float(height_m), float(patch_m)
        if min(w, d, h, s) <= 0:
            raise ValueError("body sizes and patch size must be > 0")
        self.width_m, self.depth_m, self.height_m, self.patch_m = w, d, h, s

        def split(length):
            n = max(1, int(math.ceil(length / s - 1e-9)))
            return n, length / n, (np.arange(n) + 0.5) * (length / n)

        nx, px, cx = split(w)
        ny, py, cy = split(d)
        nz, pz, cz = split(h)
        cx = cx - w / 2
        cy = cy - d / 2
        self.counts = (nx, ny, nz)
        self.pitch = (px, py, pz)
        self.centres = (cx, cy, cz)  # x, y offsets from the footprint centre; z above the floor
        offs, norms, areas, faces = [], [], [], []
        # top face, normal +z
        gx, gy = np.meshgrid(cx, cy, indexing="ij")
        offs.append(np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, h)]))
        norms.append(np.tile([0.0, 0.0, 1.0], (gx.size, 1)))
        areas.append(np.full(gx.size, px * py))
        faces += ["top"] * gx.size
        # faces x = +-w/2 (normal +-x): patches over (y, z)
        gy, gz = np.meshgrid(cy, cz, indexing="ij")
        for sign, name in ((1.0, "+x"), (-1.0, "-x")):
            offs.append(np.column_stack([np.full(gy.size, sign * w / 2), gy.ravel(), gz.ravel()]))
            norms.append(np.tile([sign, 0.0, 0.0], (gy.size, 1)))
            areas.append(np.full(gy.size, py * pz))
            faces += [name] * gy.size
        # faces y = +-d/2 (normal +-y): patches over (x, z)
        gx, gz = np.meshgrid(cx, cz, indexing="ij")
        for sign, name in ((1.0, "+y"), (-1.0, "-y")):
            offs.append(np.column_stack([gx.ravel(), np.full(gx.size, sign * d / 2), gz.ravel()]))
            norms.append(np.tile([0.0, sign, 0.0], (gx.size, 1)))
            areas.append(np.full(gx.size, px * pz))
            faces += [name] * gx.size
        self.offset = np.vstack(offs)
        self.normal = np.vstack(norms)
        self.area = np.concatenate(areas)
        self.face = np.array(faces)

    @property
    def n(self) -> int:
        return len(self.area)

    def positions(self, xy) -> np.ndarray:
        """Patch centres for bodies at floor positions ``xy`` (B, 2): (B, P, 3), m."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        out = np.broadcast_to(self.offset, (len(xy),) + self.offset.shape).copy()
        out[..., :2] += xy[:, None, :]
        return out


def body_patches(sc) -> BodyPatches:
    """Patches of the scenario's user (``scenario.user``)."""
    u = sc.user
    return BodyPatches(u.width_m, u.depth_m, u.height_m, u.patch_m)


def patch_sum_gain(xy, patches: BodyPatches, led_xyz, pd_xyz, m, rho, pd_area_m2, fov_rad, g, filter_gain=1.0,
                   luminaire=None):
    """Body reflection gain summed over patches (Eq. 5 for each patch, the second sum of Eq. 7).

    ``G[b, i, j] = sum_p rho (m+1) A_s A_p / (2 pi^2) * a[b, p, i] * bb[b, p, j]`` with the
    factors of :func:`isci.sensing.nlos.emitter_factor` / ``receiver_factor`` for downward
    LEDs and PDs on the ceiling; a patch contributes to (i, j) only when it faces both
    (``n . (s - q) > 0``) and lies inside the PD's FOV.

    Parameters
    ----------
    xy : (B, 2) body positions, m.
    patches : BodyPatches
    led_xyz : (M, 3), pd_xyz : (N, 3) ceiling points facing down, m.
    m : Lambertian order; rho : body reflectivity; pd_area_m2 : A_s, m^2;
    fov_rad : Psi_s, rad; g : concentrator gain n^2/sin^2(Psi_s); filter_gain : T_s.
    luminaire : optional :class:`isci.physics.luminaire.Luminaire`; replaces ``cos^m(phi)`` by
        ``luminaire.pattern(u, m)`` (u: LED -> patch), i.e. ``a = pattern n.(S - q) / d^3``.

    Returns
    -------
    ndarray (B, M, N), dimensionless (W received per W emitted).

    Memory: temporaries of b x (M + N) x P float64 for sub-blocks of b positions with
    ``b (M + N) P <= _PATCH_BLOCK`` (e.g. 8 x 16 x 924 x 8 B = 0.9 MB per array). The patch axis (P, the long one) is innermost, and each
    face's normal is axis-aligned, so ``n . (S - q)`` is one component per face (no products
    with zero normal components).
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    led = np.asarray(led_xyz, float).reshape(-1, 3)
    pd = np.asarray(pd_xyz, float).reshape(-1, 3)
    if luminaire is None:
        cols = _side_columns(patches)
        if cols is not None:
            return _patch_sum_columns(xy, patches, cols, led, pd, m, rho, pd_area_m2, fov_rad, g, filter_gain)
    S = np.vstack([led, pd])  # (S, 3) ceiling points
    step = max(1, _PATCH_BLOCK // max(S.shape[0] * patches.n, 1))
    if len(xy) > step:  # sub-blocks of ~1 MB temporaries (cache-sized; large temporaries cost page faults)
        return np.concatenate([patch_sum_gain(xy[b:b + step], patches, led, pd, m, rho, pd_area_m2, fov_rad, g,
                                              filter_gain, luminaire) for b in range(0, len(xy), step)])
    M = len(led)
    off, nrm = patches.offset, patches.normal
    qx = xy[:, 0:1] + off[None, :, 0]  # (B, P)
    qy = xy[:, 1:2] + off[None, :, 1]
    vz = S[:, 2:3] - off[None, :, 2]  # (S, P): height of the ceiling point above the patch
    vx = S[None, :, 0:1] - qx[:, None, :]  # (B, S, P)
    vy = S[None, :, 1:2] - qy[:, None, :]
    d2 = vx * vx + vy * vy
    d2 += vz * vz
    dot = _face_dot(nrm, vx, vy, vz)  # n . (S - q) >= 0, (B, S, P)
    # a = cos^m(phi) cos(alpha) / d^2 = vz^m dot / d^(m+3); b = vz dot / d^4 * T_s g [FOV]
    f = dot * vz
    f /= d2 * d2  # m = 1 form for every row
    if luminaire is not None:
        u = np.stack([-vx[:, :M], -vy[:, :M], -np.broadcast_to(vz[:M], vx[:, :M].shape)], axis=-1)
        f[:, :M] = luminaire.pattern(u, m) * dot[:, :M] / (d2[:, :M] * np.sqrt(d2[:, :M]))
    elif m != 1.0:
        f[:, :M] *= np.power(vz[:M] / np.sqrt(d2[:, :M]), m - 1.0)
    cos2 = math.cos(fov_rad) ** 2
    vzp = vz[M:]
    fov_ok = (vzp > 0) & (vzp * vzp >= (cos2 - 1e-12) * d2[:, M:])
    fb = np.where(fov_ok, f[:, M:], 0.0)  # (B, N, P)
    fb *= filter_gain * g
    ca = rho * (m + 1.0) * pd_area_m2 / (2.0 * math.pi**2) * patches.area  # (P,)
    fa = f[:, :M] * ca  # (B, M, P)
    return np.matmul(fa, fb.transpose(0, 2, 1))


_COLUMN_BLOCK = 1 << 16  #: elements (positions x ceiling points x columns x patch rows) per sub-block


class _Patches:
    """A subset of patches (the attributes :func:`patch_sum_gain` reads)."""

    def __init__(self, offset, normal, area):
        self.offset, self.normal, self.area = offset, normal, area
        self.n = len(area)


def _side_columns(patches):
    """The patches with a horizontal axis-aligned normal grouped into vertical columns, or None.

    A column is the patches with the same (x, y) offset and normal; every column must have
    the same heights (in the same order once sorted) and one area. Returns ``(off (C, 2),
    nrm (C, 2), area (C,), z (Z,), rest)``: column offsets, normals, patch area, patch heights
    and the other patches (the top face) as a patch set, or None when the side patches do not
    form such columns."""
    off, nrm, area = patches.offset, patches.normal, patches.area
    side = (nrm[:, 2] == 0.0) & (np.abs(nrm[:, 0]) + np.abs(nrm[:, 1]) == 1.0) & (nrm[:, 0] * nrm[:, 1] == 0.0)
    si = np.flatnonzero(side)
    if si.size < 2:
        return None
    keys = np.column_stack([off[si, 0], off[si, 1], nrm[si, 0], nrm[si, 1]])
    uk, inv, cnt = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    if not np.all(cnt == cnt[0]) or cnt[0] < 2:
        return None
    idx = si[np.lexsort((off[si, 2], inv.reshape(-1)))].reshape(len(uk), cnt[0])  # (C, Z) by column, then height
    z = off[idx, 2]
    a = area[idx]
    if not (np.all(z == z[:1]) and np.all(a == a[:, :1])):
        return None
    rest = np.flatnonzero(~side)
    return uk[:, :2], uk[:, 2:], a[:, 0], z[0], _Patches(off[rest], nrm[rest], area[rest])


def _patch_sum_columns(xy, patches, cols, led, pd, m, rho, pd_area_m2, fov_rad, g, filter_gain):
    """:func:`patch_sum_gain` (Lambertian LEDs) with the side faces summed column by column.

    On a side face the normal is horizontal, so ``n . (S - q)`` and the horizontal distance
    ``rho^2`` are the same for every patch of a vertical column; per patch only
    ``vz / (rho^2 + vz^2)^2`` is left (and, for m != 1, ``(vz / d)^(m - 1)`` on the LED rows).
    The column's sum over its patches is one small product per (position, column),
    ``H[i, j] = sum_z a_i(z) b_j(z)``, scaled by ``n.(S_i - q) n.(S_j - q) A k0 T_s g`` afterwards
    (as the lattice's ``column_sums``). The top face (and any other patch) goes through the
    general path. The same sum as the patch-by-patch form up to floating-point re-association
    (issue 13: 2-3x fewer passes over the (positions, points, patches) temporaries).
    """
    col_off, col_nrm, col_area, z, rest = cols
    M = len(led)
    S = np.vstack([led, pd])
    nS, C, Z = len(S), len(col_off), len(z)
    k0 = rho * (m + 1.0) * pd_area_m2 / (2.0 * math.pi**2)
    tg = filter_gain * g
    lim = math.cos(fov_rad) ** 2 - 1e-12
    vz = S[:, 2:3] - z[None, :]  # (S, Z): height of the ceiling point above each patch row
    vz2 = vz * vz
    pd_ok = (vz[M:] > 0)[None, :, None, :]  # (1, N, 1, Z)
    powm = None if m == 1.0 else m - 1.0
    wA = col_area * k0  # (C,)
    out = np.empty((len(xy), M, len(pd)))
    step = max(1, _COLUMN_BLOCK // (nS * C * Z))
    for b0 in range(0, len(xy), step):
        xb = xy[b0:b0 + step]
        vx = S[None, :, 0:1] - (xb[:, 0:1] + col_off[None, :, 0])[:, None, :]  # (b, S, C)
        vy = S[None, :, 1:2] - (xb[:, 1:2] + col_off[None, :, 1])[:, None, :]
        rho2 = vx * vx + vy * vy
        dot = np.maximum(col_nrm[:, 0] * vx + col_nrm[:, 1] * vy, 0.0)  # n . (S - q), (b, S, C)
        d2 = rho2[..., None] + vz2[None, :, None, :]  # (b, S, C, Z)
        h = d2 * d2
        np.divide(vz[None, :, None, :], h, out=h)  # vz / d^4
        hA = h[:, :M]
        if powm is not None:
            hA = hA * np.power(vz[None, :M, None, :] / np.sqrt(d2[:, :M]), powm)
        hB = np.where(pd_ok & (vz2[None, M:, None, :] >= lim * d2[:, M:]), h[:, M:], 0.0)
        H = np.matmul(hA.transpose(0, 2, 1, 3), hB.transpose(0, 2, 3, 1))  # (b, C, M, N)
        H *= (dot[:, :M] * wA).transpose(0, 2, 1)[..., :, None]
        H *= (dot[:, M:] * tg).transpose(0, 2, 1)[..., None, :]
        out[b0:b0 + len(xb)] = H.sum(axis=1)
    if rest.n:  # the top face: no side patches, so patch_sum_gain takes the patch-by-patch path
        out += patch_sum_gain(xy, rest, led, pd, m, rho, pd_area_m2, fov_rad, g, filter_gain)
    return out


def _face_dot(normal, vx, vy, vz):
    """``max(n . v, 0)`` for axis-aligned unit normals ``normal`` (P, 3) and vectors with the
    patch axis last: ``vx``, ``vy`` (..., P), ``vz`` broadcastable to them. One component per
    patch instead of a three-term dot product."""
    out = np.empty(np.broadcast_shapes(vx.shape, vz.shape))
    done = np.zeros(len(normal), bool)
    for k, comp in enumerate((vx, vy, vz)):
        for sign in (1.0, -1.0):
            sel = normal[:, k] == sign
            if sel.any():
                idx = np.flatnonzero(sel)
                a, b = idx[0], idx[-1] + 1
                if b - a == idx.size:  # a contiguous run (the faces are stored face by face)
                    c = np.broadcast_to(comp, out.shape)[..., a:b]
                    out[..., a:b] = c if sign > 0 else -c
                else:
                    c = np.broadcast_to(comp, out.shape)[..., idx]
                    out[..., idx] = c if sign > 0 else -c
                done |= sel
    if not done.all():  # a normal that is not axis-aligned: the general dot product
        rest = np.flatnonzero(~done)
        n = normal[rest]
        out[..., rest] = (n[:, 0] * np.broadcast_to(vx, out.shape)[..., rest]
                          + n[:, 1] * np.broadcast_to(vy, out.shape)[..., rest]
                          + n[:, 2] * np.broadcast_to(vz, out.shape)[..., rest])
    np.maximum(out, 0.0, out=out)
    return out


def _commensurate(side, pitch):
    r = side / pitch
    ri = int(round(r))
    return ri if ri >= 1 and abs(r - ri) < 1e-9 * max(1.0, r) else None


_MAX_SUBDIV = 8  #: largest k of a common lattice of pitch ``patch pitch / k``


def _lattice_ratio(side, pitch):
    """``(r, k)`` with ``side = r q`` and ``pitch = k q`` for a common pitch ``q`` (k <= 8), or None.

    k = 1 is the commensurate case (the element side a multiple of the patch pitch); e.g. a
    0.025 m element with 0.05 m patches gives (1, 2): lattice pitch 0.025 m, each candidate's
    patches every second lattice point.
    """
    for k in range(1, _MAX_SUBDIV + 1):
        r = _commensurate(side * k, pitch)
        if r is not None:
            return r, k
    return None


def _cumsum0(X, out):
    """``np.cumsum(X, axis=0, out=out)`` as a loop of whole-slice additions: ``out[0] = X[0]``,
    ``out[t] = out[t - 1] + X[t]``, the same additions in the same order (identical to the last
    bit; ``out`` may be ``X``). NumPy's accumulate walks the leading axis innermost, with a
    stride of the whole slice: on the (108, 104, 8, 8) top-face sums it took 9.9 ms against
    0.3 ms for this loop (issue 13). For another axis pass ``np.moveaxis`` views."""
    if len(X) == 0:
        return out
    if out is not X:
        out[0] = X[0]
    for t in range(1, len(X)):
        np.add(out[t - 1], X[t], out=out[t])
    return out


def _strided_prefix(F, k, axis):
    """Prefix sums of ``F`` along ``axis`` within each residue class modulo ``k``, with ``k``
    leading zeros: ``C[t + k] = F[t] + C[t]``, so the sum of ``F[t0], F[t0 + k], ..., F[t1]`` is
    ``C[t1 + k] - C[t0]`` (k = 1: the ordinary prefix sum with one leading zero)."""
    F = np.moveaxis(F, axis, 0)
    n = F.shape[0]
    n_pad = -(-n // k) * k
    C = np.zeros((n_pad + k,) + F.shape[1:])
    C[k:k + n] = F
    body = C[k:].reshape((n_pad // k, k) + F.shape[1:])
    _cumsum0(body, body)
    return np.moveaxis(C, 0, axis)


def lattice_body_gain(grid, patches: BodyPatches, led_xyz, pd_xyz, m, rho, pd_area_m2, fov_rad, n,
                      filter_gain=1.0, luminaire=None):
    """Body-patch gain at every candidate (floor-element centre) via lattice sums, (K, M, N).

    Equivalent to :func:`patch_sum_gain` at ``grid.xy`` when the element side and the patch
    pitch have a common lattice pitch ``q`` (side = r q, pitch = k q with k <= 8) along x and y:
    the defaults (0.05 or 0.10 m elements, 0.05 m patches, k = 1) and e.g. 0.025 m elements
    (k = 2: each candidate's patches lie on every second lattice point, summed by per-residue
    prefix sums, :func:`_strided_prefix`); returns ``None`` otherwise (the caller falls back to
    the direct sum).

    Every patch of every candidate then lies on one of five lattices (one per face), e.g. the
    +x faces of all candidates are the points ``(x_k + w/2, y0 + c_y0 + a p_y, z_b)``. The
    factors a (LED -> patch) and b (patch -> PD) are computed once per lattice point (top
    face: :func:`isci.sensing.nlos.emitter_factor` / ``receiver_factor``; side faces: per
    vertical column, see ``column_sums``), the products are summed over the vertical patch
    columns by batched matrix products, and the horizontal patch rows of each candidate are a
    window of a prefix sum.

    Memory at 0.05 m elements (paper room, nx = 100, 105 lattice columns, 34 patch rows):
    column slabs of 4,096 x 34 x 16 float64 = 18 MB temporaries; the column sums per side
    face are 100 x 105 x 8 x 8 float64 = 5.4 MB; the top-face prefix sums 108 x 105 x 64
    float64 = 5.8 MB.

    With a ``luminaire`` the LED factor uses its intensity (``luminaire.pattern``, see
    :func:`patch_sum_gain`); the column slabs then also hold the LED -> patch vectors,
    4,096 x 34 x 8 x 3 float64 = 27 MB.
    """
    from .nlos import emitter_factor, receiver_factor

    s = grid.side_m
    ratx = _lattice_ratio(s, patches.pitch[0])
    raty = _lattice_ratio(s, patches.pitch[1])
    if ratx is None or raty is None:
        return None
    (rx, kx), (ry, ky) = ratx, raty
    led = np.asarray(led_xyz, float).reshape(-1, 3)
    pd = np.asarray(pd_xyz, float).reshape(-1, 3)
    M, N = len(led), len(pd)
    (npx, npy, _), (px, py, pz), (cx, cy, cz) = patches.counts, patches.pitch, patches.centres
    w, d, h = patches.width_m, patches.depth_m, patches.height_m
    nx, ny = grid.nx, grid.ny
    # lattices of pitch q = p / k: candidate ix's patch a sits at lattice index ix r + a k
    Xl = grid.x0 + cx[0] + (px / kx) * np.arange((nx - 1) * rx + (npx - 1) * kx + 1)  # top / +-y faces
    Yl = grid.y0 + cy[0] + (py / ky) * np.arange((ny - 1) * ry + (npy - 1) * ky + 1)  # top / +-x faces
    k0 = rho * (m + 1.0) * pd_area_m2 / (2.0 * math.pi**2)
    ix = np.arange(nx)
    iy = np.arange(ny)

    def factors(q, normal):
        return (emitter_factor(led, q, normal, m, luminaire=luminaire),
                receiver_factor(q, normal, pd, fov_rad, n, filter_gain))

    S = np.vstack([led, pd])
    cos2 = math.cos(fov_rad) ** 2
    tg = filter_gain * (n**2 / math.sin(fov_rad) ** 2)  # T_s g (Eq. 2), as concentrator_gain

    def column_sums(cols_xy, normal):
        """``sum_z a_i(q) b_j(q)`` over the vertical patch column at each (x, y): (C, M, N).

        On a side face the normal is horizontal, so ``n . (S - q)`` and the horizontal distance
        are the same for every patch of a column; only ``z_S - z`` changes:
        ``a = (z_S - z)^m n.(S - q) / d^(m+3)``, ``b = (z_S - z) n.(S - q) T_s g / d^4`` inside the FOV.
        Slabs of ``_COLUMN_SLAB`` (128) columns keep the (C, M + N, npz) temporaries (0.56 MB) in
        cache (larger slabs are several times slower: fresh pages for every temporary); the patch
        rows (z, the axis summed over) are innermost, so the batched product contracts
        contiguous rows. ``n . (S - q)`` is the same for the whole column and is applied to the
        (M, N) sums, not to every patch.
        """
        out = np.empty((len(cols_xy), M, N))
        vz = S[:, 2:3] - cz[None, :]  # (S, Z)
        vz2 = vz * vz
        lim = (cos2 - 1e-12)
        for c0 in range(0, len(cols_xy), _COLUMN_SLAB):
            q = cols_xy[c0:c0 + _COLUMN_SLAB]
            rx_ = S[None, :, 0] - q[:, 0:1]  # (C, S)
            ry_ = S[None, :, 1] - q[:, 1:2]
            rho2 = rx_ * rx_ + ry_ * ry_
            dot = np.maximum(normal[0] * rx_ + normal[1] * ry_, 0.0)  # (C, S)
            d2 = rho2[:, :, None] + vz2[None]  # (C, S, Z)
            f = vz / (d2 * d2)  # vz / d^4, without the column's n . (S - q)
            fa = f[:, :M]
            if luminaire is not None:
                shp = d2[:, :M].shape  # (C, M, Z)
                u = np.stack([np.broadcast_to(-rx_[:, :M, None], shp), np.broadcast_to(-ry_[:, :M, None], shp),
                              np.broadcast_to(-vz[None, :M], shp)], axis=-1)
                fa = luminaire.pattern(u, m) / (d2[:, :M] * np.sqrt(d2[:, :M]))
            elif m != 1.0:
                fa = fa * np.power(vz[None, :M] / np.sqrt(d2[:, :M]), m - 1.0)
            fb = np.where(vz2[None, M:] >= lim * d2[:, M:], f[:, M:], 0.0)  # (C, N, Z)
            G = np.matmul(fa, fb.transpose(0, 2, 1))  # (C, M, N)
            G *= dot[:, :M, None] * (dot[:, None, M:] * tg)
            out[c0:c0 + len(q)] = G
        return out

    out = np.zeros((ny, nx, M, N))
    # top face: lattice (Xl, Yl) at z = h, 2-D window npx x npy with strides rx, ry
    gx, gy = np.meshgrid(Xl, Yl, indexing="ij")
    q = np.stack([gx, gy, np.full(gx.shape, h)], axis=-1)
    a, b = factors(q, (0.0, 0.0, 1.0))
    x0i, y0i = ix * rx, iy * ry
    X0, Y0 = np.meshgrid(x0i, y0i)  # (ny, nx)
    xe, ye = (npx - 1) * kx + kx, (npy - 1) * ky + ky  # window end offsets in the padded prefix sums
    if kx == 1 and ky == 1:
        P = np.zeros((a.shape[0] + 1, a.shape[1] + 1, M, N))
        F = P[1:, 1:]
        np.multiply(a[..., :, None], b[..., None, :], out=F)  # (nXl, nYl, M, N), in place
        _cumsum0(F, F)
        Ft = np.moveaxis(F, 1, 0)
        _cumsum0(Ft, Ft)
    else:  # strided windows: prefix sums per residue class (a 0.025 m element with 0.05 m patches)
        P = _strided_prefix(_strided_prefix(a[..., :, None] * b[..., None, :], kx, 0), ky, 1)
    top = P[X0 + xe, Y0 + ye] - P[X0, Y0 + ye] - P[X0 + xe, Y0] + P[X0, Y0]
    out += top * (px * py)
    # +-x faces: x = x_k +- w/2, lattice Yl, column of npz patches; window npy along y
    for sign in (1.0, -1.0):
        gx, gy = np.meshgrid(grid.xs + sign * w / 2, Yl, indexing="ij")
        G = column_sums(np.column_stack([gx.ravel(), gy.ravel()]), (sign, 0.0)).reshape(nx, len(Yl), M, N)
        if ky == 1:
            cs = np.zeros((len(Yl) + 1, nx, M, N))
            _cumsum0(G.transpose(1, 0, 2, 3), cs[1:])
        else:
            cs = _strided_prefix(G.transpose(1, 0, 2, 3), ky, 0)
        out += (cs[y0i + ye] - cs[y0i]) * (py * pz)  # (ny, nx, M, N)
    # +-y faces: y = y_k +- d/2, lattice Xl; window npx along x
    for sign in (1.0, -1.0):
        gx, gy = np.meshgrid(Xl, grid.ys + sign * d / 2, indexing="ij")
        G = column_sums(np.column_stack([gx.ravel(), gy.ravel()]), (0.0, sign)).reshape(len(Xl), ny, M, N)
        if kx == 1:
            cs = np.zeros((len(Xl) + 1, ny, M, N))
            _cumsum0(G, cs[1:])
        else:
            cs = _strided_prefix(G, kx, 0)
        win = cs[x0i + xe] - cs[x0i]  # (nx, ny, M, N)
        out += win.transpose(1, 0, 2, 3) * (px * pz)
    return (k0 * out).reshape(nx * ny, M, N)


def shadow_x_core(ax0, ax1, ay0, ay1, sx, sy, tau, y):
    """Elementwise (broadcasting) core of :func:`shadow_x_intervals`.

    Footprint ``[ax0, ax1] x [ay0, ay1]``, ceiling point ``(sx, sy)`` with ``tau = h / z_S``,
    floor row ``y``. Returns ``(xl, xr)``; ``xl = +inf, xr = -inf`` where the row is not
    shadowed.
    """
    u = sy - y
    u = np.where(u == 0.0, 1e-300, u)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        inv_u = 1.0 / u  # +-inf for a row (numerically) through S's floor point: fine below
        ta = (ay0 - y) * inv_u
        tb = (ay1 - y) * inv_u
    t_lo = np.maximum(np.minimum(ta, tb), 0.0)
    t_hi = np.minimum(np.maximum(ta, tb), tau)
    empty = t_lo > t_hi
    t_lo = np.where(empty, 0.0, t_lo)
    t_hi = np.where(empty, 0.0, t_hi)
    # right end: sx + (ax1 - sx)/(1 - t), increasing in t iff ax1 > sx (left end likewise)
    r1 = ax1 - sx
    l0 = ax0 - sx
    xr = sx + r1 / (1.0 - np.where(r1 > 0, t_hi, t_lo))
    xl = sx + l0 / (1.0 - np.where(l0 > 0, t_lo, t_hi))
    return np.where(empty, np.inf, xl), np.where(empty, -np.inf, xr)


def shadow_x_intervals(xy, src_xyz, width_m, depth_m, height_m, row_y):
    """Closed x-interval of each floor row inside the shadow of the body from each ceiling point.

    Parameters
    ----------
    xy : (B, 2) body positions, m.
    src_xyz : (S, 3) ceiling points (LEDs or PDs), m, all higher than the body.
    width_m, depth_m, height_m : body sizes, m.
    row_y : (R,) y of the floor rows, m.

    Returns
    -------
    xl, xr : ndarray (B, S, R)
        Interval ends, m; ``xl > xr`` (empty) for rows the shadow does not reach.
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    S = np.asarray(src_xyz, float).reshape(-1, 3)
    y = np.asarray(row_y, float)[None, None, :]
    sx, sy = S[None, :, 0:1], S[None, :, 1:2]  # (1, S, 1)
    tau = (height_m / S[:, 2])[None, :, None]
    ax0 = (xy[:, 0] - width_m / 2)[:, None, None]
    ax1 = (xy[:, 0] + width_m / 2)[:, None, None]
    ay0 = (xy[:, 1] - depth_m / 2)[:, None, None]
    ay1 = (xy[:, 1] + depth_m / 2)[:, None, None]
    return shadow_x_core(ax0, ax1, ay0, ay1, sx, sy, tau, y)


def shadow_y_extent(xy, src_xyz, depth_m, height_m):
    """y-range ``[ymin, ymax]`` of the shadow polygons, (B, S) each, m.

    The top face projects from S by the homothety of ratio ``z_S / (z_S - h)`` about S's
    floor point; the shadow spans the footprint and the projected top face.
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    S = np.asarray(src_xyz, float).reshape(-1, 3)
    lam = S[:, 2] / (S[:, 2] - height_m)
    sy = S[:, 1]
    ay0 = (xy[:, 1] - depth_m / 2)[:, None]
    ay1 = (xy[:, 1] + depth_m / 2)[:, None]
    by0 = sy + lam * (ay0 - sy)
    by1 = sy + lam * (ay1 - sy)
    return np.minimum(ay0, by0), np.maximum(ay1, by1)


def footprint_x_intervals(xy, width_m, depth_m, row_y):
    """x-interval of each floor row under the body's footprint: (B, 1, R) arrays (empty: xl > xr)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    y = np.asarray(row_y, float)[None, :]
    inside = (y >= (xy[:, 1:2] - depth_m / 2)) & (y <= (xy[:, 1:2] + depth_m / 2))
    xl = np.where(inside, xy[:, 0:1] - width_m / 2, np.inf)
    xr = np.where(inside, xy[:, 0:1] + width_m / 2, -np.inf)
    return xl[:, None, :], xr[:, None, :]
