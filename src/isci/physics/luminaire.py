"""Luminaire intensity distributions: Lambertian, IES LM-63-2002 and EULUMDAT (.ldt) files.

A :class:`Luminaire` is the radiant intensity per optical watt, ``I(u)`` in W/sr per W
(i.e. 1/sr), that an LED emits in the world direction ``u``. It is normalised so that

    integral over the sphere of I(u) dOmega = 1,

i.e. one optical watt of commanded power leaves the luminaire as one watt of flux, exactly
as for the generalised Lambertian emitter of paper Eq. 1, ``I(phi) = (m+1)/(2 pi) cos^m(phi)``
(Komine & Nakagawa 2004). The luminous intensity per optical watt is ``eta I(u)`` (cd/W) with
the scenario's luminous efficacy ``eta`` (lm/W), which for the Lambertian reproduces
``I(0)/P = (m+1) eta / (2 pi)`` of Eq. 3.

Photometric (C, gamma) frame (CIE / EN 13032-1 "Type C")
---------------------------------------------------------
``gamma`` is the angle from the luminaire's photometric axis (gamma = 0: straight out of the
luminaire, the nadir for an untilted ceiling luminaire); ``C`` is the azimuth about that axis.
For an untilted luminaire C = 0 points along world +x and C = 90 deg along world +y (C
increases counter-clockwise seen from above, looking down on the luminaire). So the local
unit vectors are ``e_C0 = +x``, ``e_C90 = +y``, ``e_axis = -z``. The orientation
(:meth:`Luminaire.oriented`) first spins the luminaire by ``rotation`` about the vertical,
then tilts its axis by ``tilt`` away from the nadir towards the world azimuth
``tilt_azimuth`` (measured from +x, counter-clockwise seen from above).

File normalisation
------------------
Both formats give a luminous intensity table ``I_file(C, gamma)``: absolute candela (IES
with lumens per lamp = -1, or any IES file times its multipliers) or candela per 1000 lm
(EULUMDAT). Multipliers, ballast factors, lamp flux and the IES TILT factor are uniform over
directions, so they cancel in the normalisation

    I(C, gamma) = I_file(C, gamma) / Phi_file,   Phi_file = integral I_file dOmega,

where ``Phi_file`` is the exact integral of the interpolant below. A Lambertian file
(``I_file = I0 cos gamma``) therefore gives ``cos(gamma) / pi``, today's m = 1 emitter.

Interpolation
-------------
Piecewise bilinear in ``(C, mu)`` with ``mu = cos(gamma)``: linear in C between adjacent C
planes (periodic over 360 deg) and linear in ``cos gamma`` between adjacent gamma angles.
Linear in ``cos gamma`` (not gamma) makes a Lambertian table exact between its samples and
makes the flux integral exact (each cell integrates to its area in (C, mu) times the mean of
its four corners). Outside the tabulated gamma range the intensity is 0. Symmetric files are
first expanded to the full C range: IES horizontal angles 0 (rotational), 0..90 (quadrants),
0..180 (about the C0-C180 plane), 90..270 (about the C90-C270 plane), 0..360 (none);
EULUMDAT Isym 1 (rotational), 2 (C0-C180 plane; planes C0..C180 stored), 3 (C90-C270 plane;
planes C90..C270 stored), 4 (both; C0..C90 stored), 0 (none; all Mc planes stored).

References
----------
.. [1] ANSI/IES LM-63-2002, "Standard file format for electronic transfer of photometric data".
.. [2] EULUMDAT (A. Stockmar, Light Consult, 1990); format description e.g. P. Bourke,
   "EULUMDAT file format specification".
.. [3] T. Komine and M. Nakagawa, IEEE Trans. Consum. Electron. 50(1), 2004 (Lambertian model).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["Luminaire", "lambertian", "read_ies", "read_ldt", "load_photometry", "parse_ies", "parse_ldt",
           "format_ies", "format_ldt", "luminaire_from_scenario", "efficacy_lm_per_w"]

#: world vectors of the untilted luminaire frame: columns e_C0, e_C90, e_axis
_BASE = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]).T


def _rotation(tilt_rad: float, tilt_azimuth_rad: float, rotation_rad: float) -> np.ndarray:
    """World rotation ``R = R_tilt R_z(rotation)`` (3x3).

    ``R_z`` spins about +z by ``rotation``; ``R_tilt`` turns the nadir (0, 0, -1) by ``tilt``
    towards the horizontal direction ``(cos a, sin a, 0)``, a = ``tilt_azimuth`` (Rodrigues'
    formula about the horizontal axis ``k = (sin a, -cos a, 0)``).
    """
    c, s = math.cos(rotation_rad), math.sin(rotation_rad)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    k = np.array([math.sin(tilt_azimuth_rad), -math.cos(tilt_azimuth_rad), 0.0])
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    rt = np.eye(3) + math.sin(tilt_rad) * kx + (1.0 - math.cos(tilt_rad)) * (kx @ kx)
    return rt @ rz


class Luminaire:
    """Radiant intensity per optical watt of one LED luminaire, W/sr per W (1/sr).

    Build with :func:`lambertian`, :func:`load_photometry` (or :func:`read_ies` /
    :func:`read_ldt`), then orient with :meth:`oriented`.

    Attributes
    ----------
    m : float or None
        Lambertian order for an analytic Lambertian, else None (tabulated).
    c_deg : ndarray (nc,) or None
        Expanded C angles, 0 ... 360 inclusive (the 360 column repeats C = 0), deg.
    gamma_deg : ndarray (ng,) or None
        Tabulated gamma angles, increasing, within [0, 180], deg.
    table : ndarray (nc, ng) or None
        Normalised intensity on the grid, 1/sr (integrates to 1 over the sphere).
    flux_file : float or None
        ``Phi_file``, the integral of the file's intensity table: lm for absolute candela,
        lm per 1000 lm of lamp flux (i.e. 1000 x LOR) for cd/klm tables.
    source : str
        Where it came from (file path or "lambertian(m)").
    frame : ndarray (3, 3)
        World components of ``e_C0, e_C90, e_axis`` (columns).
    """

    def __init__(self, *, m=None, c_deg=None, gamma_deg=None, table=None, flux_file=None,
                 source="", frame=None, tilt_factor=1.0):
        self.m = None if m is None else float(m)
        self.c_deg = None if c_deg is None else np.asarray(c_deg, float)
        self.gamma_deg = None if gamma_deg is None else np.asarray(gamma_deg, float)
        self.table = None if table is None else np.asarray(table, float)
        self.flux_file = flux_file
        self.source = source
        self.frame = _BASE.copy() if frame is None else np.asarray(frame, float)
        self.tilt_factor = float(tilt_factor)
        if self.table is not None:
            # interpolation tables: mu = cos(gamma) per gamma sample (decreasing)
            self._mu = np.cos(np.radians(self.gamma_deg))
            self._mu[self.gamma_deg == 90.0] = 0.0
            self._mu[self.gamma_deg == 180.0] = -1.0
            self._c_rad = np.radians(self.c_deg)
            # lookup helpers of _eval (bilinear in (C, mu)); table rows are C planes
            self._neg_mu = -self._mu
            self._inv_dmu = 1.0 / (self._mu[:-1] - self._mu[1:])
            dc = np.diff(self._c_rad)
            self._inv_dc = 1.0 / dc
            self._dc_uniform = bool(np.all(np.abs(dc - dc[0]) <= 1e-12 * dc[0]))
            self._flat = np.ascontiguousarray(self.table).ravel()
            #: every C plane alike: the azimuth is not needed
            self.rotational = bool(np.all(self.table == self.table[:1]))

    # ------------------------------------------------------------------ construction helpers
    @property
    def is_lambertian(self) -> bool:
        return self.m is not None

    @property
    def axis(self) -> np.ndarray:
        """World unit vector of the photometric axis (gamma = 0); (0, 0, -1) untilted."""
        return self.frame[:, 2].copy()

    def oriented(self, tilt_rad: float = 0.0, tilt_azimuth_rad: float = 0.0, rotation_rad: float = 0.0) -> "Luminaire":
        """A copy whose photometric frame is spun by ``rotation_rad`` about the vertical, then
        tilted by ``tilt_rad`` from the nadir towards the world azimuth ``tilt_azimuth_rad``."""
        frame = _rotation(tilt_rad, tilt_azimuth_rad, rotation_rad) @ _BASE
        return Luminaire(m=self.m, c_deg=self.c_deg, gamma_deg=self.gamma_deg, table=self.table,
                         flux_file=self.flux_file, source=self.source, frame=frame, tilt_factor=self.tilt_factor)

    # ------------------------------------------------------------------ evaluation
    def intensity_per_watt(self, gamma_rad, c_rad):
        """Radiant intensity per optical watt in the luminaire's own frame, 1/sr.

        Parameters
        ----------
        gamma_rad : array_like
            Angle from the photometric axis, rad, in [0, pi].
        c_rad : array_like
            Azimuth C about the axis, rad (any value; periodic).

        Returns
        -------
        ndarray (broadcast shape)
            ``(m+1)/(2 pi) cos^m(gamma)`` (0 for gamma >= pi/2) for a Lambertian; the bilinear
            (C, cos gamma) interpolant of the normalised table otherwise.
        """
        g = np.asarray(gamma_rad, float)
        c = np.asarray(c_rad, float)
        return self._eval(np.cos(g), c)

    def _eval(self, mu, c_rad):
        """Intensity (1/sr) at ``mu = cos(gamma)`` and azimuth ``c_rad`` (broadcasting)."""
        mu, c_rad = np.broadcast_arrays(np.asarray(mu, float), np.asarray(c_rad, float))
        if self.m is not None:
            m = self.m
            pos = np.clip(mu, 0.0, None)
            val = pos if m == 1.0 else np.power(pos, m)
            return np.where(mu > 0, (m + 1.0) / (2.0 * math.pi) * val, 0.0)
        shape = mu.shape
        mu = mu.ravel()
        gm = self._mu  # decreasing, >= 2 samples
        ng = len(gm)
        # interval j with gm[j] >= mu >= gm[j+1]; wj: weight of j + 1 (linear in mu)
        j = np.clip(np.searchsorted(self._neg_mu, -mu, side="right") - 1, 0, ng - 2)
        wj = (gm[j] - mu) * self._inv_dmu[j]
        inside = (mu <= gm[0]) & (mu >= gm[-1])
        T = self._flat
        if self.rotational:
            t0 = T.take(j)
            v = t0 + wj * (T.take(j + 1) - t0)
        else:
            cr = np.mod(c_rad.ravel(), 2.0 * math.pi)
            ct = self._c_rad
            if self._dc_uniform:
                i = np.minimum((cr * self._inv_dc[0]).astype(np.intp), len(ct) - 2)
            else:
                i = np.clip(np.searchsorted(ct, cr, side="right") - 1, 0, len(ct) - 2)
            wi = (cr - ct[i]) * self._inv_dc[i]
            base = i * ng + j
            t00 = T.take(base)
            t10 = T.take(base + ng)
            a = t00 + wj * (T.take(base + 1) - t00)
            b = t10 + wj * (T.take(base + ng + 1) - t10)
            v = a + wi * (b - a)
        v[~inside] = 0.0
        return v.reshape(shape)

    def local_coords(self, v):
        """``(mu, C)`` of world vectors v (..., 3) (need not be unit): cos(gamma) and C (rad)."""
        v = np.asarray(v, float)
        d = np.sqrt(np.einsum("...k,...k->...", v, v))
        loc = v @ self.frame  # (..., 3): components along e_C0, e_C90, e_axis
        mu = loc[..., 2] / d
        c = np.arctan2(loc[..., 1], loc[..., 0])
        return mu, c

    def intensity_toward(self, v):
        """Radiant intensity per optical watt towards world vectors ``v`` (..., 3), 1/sr.

        ``v`` points from the luminaire to the target and need not be a unit vector; the
        result has shape ``v.shape[:-1]``. This is the function the LOS, illuminance,
        floor / body and radiosity (first bounce) models call.
        """
        v = np.asarray(v, float)
        if self.m is not None and np.array_equal(self.frame, _BASE):
            d = np.sqrt(np.einsum("...k,...k->...", v, v))
            return self._eval(-v[..., 2] / d, 0.0)
        if self.m is None and self.rotational:
            d = np.sqrt(np.einsum("...k,...k->...", v, v))
            return self._eval((v @ self.frame[:, 2]) / d, 0.0)
        mu, c = self.local_coords(v)
        return self._eval(mu, c)

    def pattern(self, v, m: float):
        """``2 pi I(v) / (m + 1)``: the intensity relative to the centre intensity of an order-m
        Lambertian of equal flux; equals ``cos^m(phi)`` for ``lambertian(m)`` untilted.

        Lets the models written with ``cos^m(phi)`` and constants ``(m+1)/(2 pi)`` (Eqs. 1, 3-5)
        take any luminaire by substituting this for ``cos^m(phi)``.
        """
        return self.intensity_toward(v) * (2.0 * math.pi / (m + 1.0))

    def total_flux(self, n_gamma: int = 2001, n_c: int = 721) -> float:
        """Numerical integral of the normalised intensity over the sphere (check: 1), midpoint rule."""
        mu = 1.0 - (np.arange(n_gamma) + 0.5) * (2.0 / n_gamma)
        c = (np.arange(n_c) + 0.5) * (2.0 * math.pi / n_c)
        val = self._eval(mu[:, None], c[None, :])
        return float(val.sum() * (2.0 / n_gamma) * (2.0 * math.pi / n_c))

    def to_dict(self) -> dict:
        """JSON summary: kind, source, axis, and the grid sizes."""
        d = {"kind": "lambertian" if self.m is not None else "table", "source": self.source,
             "axis": self.axis.tolist()}
        if self.m is not None:
            d["lambertian_order"] = self.m
        else:
            d.update({"n_c_planes": int(len(self.c_deg) - 1), "n_gamma": int(len(self.gamma_deg)),
                      "gamma_max_deg": float(self.gamma_deg[-1]), "flux_file": self.flux_file})
        return d


def lambertian(m: float = 1.0) -> Luminaire:
    """Generalised Lambertian emitter of order m: ``I = (m+1)/(2 pi) cos^m(gamma)``, 1/sr (Eq. 1)."""
    if not (math.isfinite(m) and m > 0):
        raise ValueError("Lambertian order must be finite and > 0")
    return Luminaire(m=m, source=f"lambertian({m:g})")


# ---------------------------------------------------------------------------- tables
def _expand(c_deg, values, mirrors, fail):
    """Full-circle grid from the given C planes and their mirror images.

    ``mirrors`` are functions C -> C' (deg) that map a stored plane onto an equivalent one.
    Returns (C in [0, 360] with 360 repeating 0, table (nc, ng)).
    """
    planes = {}
    for c, row in zip(c_deg, values):
        planes.setdefault(round(float(c) % 360.0, 9), row)
    for f in mirrors:
        for c, row in zip(c_deg, values):
            planes.setdefault(round(float(f(c)) % 360.0, 9), row)
    if 0.0 not in planes:
        fail("the C planes (after symmetry expansion) must include C = 0")
    cs = sorted(planes)
    tab = np.array([planes[c] for c in cs] + [planes[0.0]], float)
    return np.array(cs + [360.0]), tab


def _flux(c_deg, gamma_deg, tab) -> float:
    """Exact integral over the sphere of the bilinear (C, cos gamma) interpolant, in table units x sr."""
    mu = np.cos(np.radians(gamma_deg))
    mu[np.asarray(gamma_deg) == 90.0] = 0.0
    mu[np.asarray(gamma_deg) == 180.0] = -1.0
    dc = np.diff(np.radians(c_deg))  # (nc-1,)
    dmu = -np.diff(mu)  # (ng-1,) > 0
    if len(dmu) == 0:
        return 0.0
    corner = 0.25 * (tab[:-1, :-1] + tab[1:, :-1] + tab[:-1, 1:] + tab[1:, 1:])
    return float(np.sum(corner * dc[:, None] * dmu[None, :]))


def _from_table(c_deg, gamma_deg, tab, source, fail, tilt_factor=1.0) -> Luminaire:
    tab = np.asarray(tab, float)
    if np.any(tab < 0):
        fail("luminous intensities must be >= 0")
    flux = _flux(c_deg, gamma_deg, tab)
    if not flux > 0:
        fail("the intensity table carries no flux (all zero)")
    return Luminaire(c_deg=c_deg, gamma_deg=gamma_deg, table=tab / flux, flux_file=flux, source=source,
                     tilt_factor=tilt_factor)


# ---------------------------------------------------------------------------- text tokens
class _Tokens:
    """Whitespace/comma separated numbers with the line each came from (1-based)."""

    def __init__(self, lines, start, path, field):
        self.items = []
        for n in range(start, len(lines)):
            for tok in lines[n].replace(",", " ").split():
                self.items.append((tok, n + 1))
        self.pos = 0
        self.path, self.field = path, field
        self.last_line = len(lines)

    def fail(self, line, rule):
        raise InputError(self.field, str(self.path), f"line {line}: {rule}")

    def number(self, what, integer=False):
        if self.pos >= len(self.items):
            self.fail(self.last_line, f"file ends before {what}")
        tok, line = self.items[self.pos]
        self.pos += 1
        try:
            v = float(tok)
        except ValueError:
            self.fail(line, f"{what} must be a number, got {tok!r}")
        if not math.isfinite(v):
            self.fail(line, f"{what} must be finite, got {tok!r}")
        if integer:
            if v != int(v):
                self.fail(line, f"{what} must be an integer, got {tok!r}")
            return int(v), line
        return v, line

    def numbers(self, k, what):
        vals, lines = [], []
        for i in range(k):
            v, ln = self.number(f"{what} [{i + 1} of {k}]")
            vals.append(v)
            lines.append(ln)
        return np.array(vals), lines


def _read_text(path, field):
    p = Path(path)
    if not p.is_file():
        raise InputError(field, str(path), "photometry file not found")
    raw = p.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")  # EULUMDAT files are ISO-8859-1 by convention
    return text.splitlines()


def _check_increasing(vals, lines, what, lo, hi, fail):
    """Every value in [lo, hi] and strictly increasing; ``fail(line, rule)`` otherwise."""
    for k, (v, ln) in enumerate(zip(vals, lines)):
        if not lo <= v <= hi:
            fail(ln, f"{what} {v:g} must lie in [{lo:g}, {hi:g}] deg")
        if k and not v > vals[k - 1]:
            fail(ln, f"{what} must increase strictly ({vals[k - 1]:g} then {v:g})")


# ---------------------------------------------------------------------------- IES LM-63
def parse_ies(lines, path="<ies>", field="photometry_file") -> Luminaire:
    """Luminaire from the lines of an IES LM-63 (1995/2002) file, Type C photometry.

    Accepted: the ``IESNA:LM-63-2002`` (or -1995 / -1991) first line (optional), keyword lines,
    ``TILT=NONE`` or ``TILT=INCLUDE`` (lamp-to-luminaire geometry, angle count, angles and
    multiplying factors, checked then recorded: a direction-independent factor that the
    normalisation to the commanded power cancels); ``TILT=<file>`` is refused. Photometric
    type must be 1 (C). Any malformation raises :class:`InputError` naming the line.
    """
    path = str(path)
    tilt_at = None
    for n, line in enumerate(lines):  # the first line and [KEYWORD] lines are free text
        if line.strip().upper().startswith("TILT"):
            tilt_at = n
            break
    if tilt_at is None:
        raise InputError(field, path, f"line {max(len(lines), 1)}: no TILT= line (not an IES LM-63 file)")
    tline = lines[tilt_at].strip()
    key, _, val = tline.partition("=")
    if key.strip().upper() != "TILT" or not val.strip():
        raise InputError(field, path, f"line {tilt_at + 1}: expected TILT=NONE or TILT=INCLUDE, got {tline[:40]!r}")
    val = val.strip().upper()
    tok = _Tokens(lines, tilt_at + 1, path, field)
    tilt_factor = 1.0
    if val == "INCLUDE":
        geom, ln = tok.number("lamp-to-luminaire geometry", integer=True)
        if geom not in (1, 2, 3):
            tok.fail(ln, f"lamp-to-luminaire geometry must be 1, 2 or 3, got {geom}")
        nt, ln = tok.number("number of tilt angles", integer=True)
        if nt < 1:
            tok.fail(ln, f"number of tilt angles must be >= 1, got {nt}")
        ang, al = tok.numbers(nt, "tilt angle")
        _check_increasing(ang, al, "tilt angle", 0.0, 90.0, tok.fail)
        fac, fl = tok.numbers(nt, "tilt multiplying factor")
        for v, ln in zip(fac, fl):
            if v < 0:
                tok.fail(ln, f"tilt multiplying factor must be >= 0, got {v:g}")
        tilt_factor = float(np.interp(0.0, ang, fac))
    elif val != "NONE":
        raise InputError(field, path, f"line {tilt_at + 1}: TILT={val[:30]} (an external tilt file) is not supported; "
                                      "use TILT=NONE or TILT=INCLUDE")
    n_lamps, ln = tok.number("number of lamps", integer=True)
    if n_lamps < 1:
        tok.fail(ln, f"number of lamps must be >= 1, got {n_lamps}")
    lumens, ln = tok.number("lumens per lamp")
    if not (lumens > 0 or lumens == -1):
        tok.fail(ln, f"lumens per lamp must be > 0 or -1 (absolute photometry), got {lumens:g}")
    mult, ln = tok.number("candela multiplier")
    if not mult > 0:
        tok.fail(ln, f"candela multiplier must be > 0, got {mult:g}")
    nv, ln_nv = tok.number("number of vertical angles", integer=True)
    if nv < 2:
        tok.fail(ln_nv, f"number of vertical angles must be >= 2, got {nv}")
    nh, ln_nh = tok.number("number of horizontal angles", integer=True)
    if nh < 1:
        tok.fail(ln_nh, f"number of horizontal angles must be >= 1, got {nh}")
    ptype, ln = tok.number("photometric type", integer=True)
    if ptype != 1:
        tok.fail(ln, f"photometric type must be 1 (Type C); types 2 (B) and 3 (A) are not supported, got {ptype}")
    units, ln = tok.number("units type", integer=True)
    if units not in (1, 2):
        tok.fail(ln, f"units type must be 1 (feet) or 2 (metres), got {units}")
    for what in ("luminaire width", "luminaire length", "luminaire height"):
        tok.number(what)
    ballast, ln = tok.number("ballast factor")
    if not ballast > 0:
        tok.fail(ln, f"ballast factor must be > 0, got {ballast:g}")
    tok.number("ballast-lamp photometric factor (future use)")
    tok.number("input watts")
    vang, vl = tok.numbers(nv, "vertical angle")
    _check_increasing(vang, vl, "vertical angle", 0.0, 180.0, tok.fail)
    if vang[0] not in (0.0, 90.0):
        tok.fail(vl[0], f"first vertical angle must be 0 or 90 deg for Type C, got {vang[0]:g}")
    if vang[-1] not in (90.0, 180.0):
        tok.fail(vl[-1], f"last vertical angle must be 90 or 180 deg for Type C, got {vang[-1]:g}")
    hang, hl = tok.numbers(nh, "horizontal angle")
    _check_increasing(hang, hl, "horizontal angle", 0.0, 360.0, tok.fail)
    first, last = hang[0], hang[-1]
    if nh == 1:
        if first != 0.0:
            tok.fail(hl[0], f"a single horizontal angle must be 0 (rotational symmetry), got {first:g}")
        mirrors = [lambda c: c + 180.0]
    elif first == 0.0 and last == 90.0:
        mirrors = [lambda c: 180.0 - c, lambda c: 180.0 + c, lambda c: 360.0 - c]
    elif first == 0.0 and last == 180.0:
        mirrors = [lambda c: 360.0 - c]
    elif first == 90.0 and last == 270.0:
        mirrors = [lambda c: 180.0 - c]
    elif first == 0.0 and 180.0 < last <= 360.0:
        mirrors = []
    else:
        tok.fail(hl[-1], f"horizontal angles must run 0, 0-90, 0-180, 90-270 or 0-360 deg for Type C, "
                         f"got {first:g}-{last:g}")
    cand = np.empty((nh, nv))
    for h in range(nh):
        row, rl = tok.numbers(nv, f"candela value of horizontal angle {hang[h]:g}")
        for v, ln in zip(row, rl):
            if v < 0:
                tok.fail(ln, f"candela values must be >= 0, got {v:g}")
        cand[h] = row
    if tok.pos < len(tok.items):
        extra, ln = tok.items[tok.pos]
        tok.fail(ln, f"unexpected data after the {nh} x {nv} candela values: {extra!r}")
    c_full, tab = _expand(hang, cand, mirrors, lambda r: tok.fail(hl[0], r))
    return _from_table(c_full, vang, tab * mult, path, lambda r: tok.fail(vl[0], r), tilt_factor=tilt_factor)


def read_ies(path, field="photometry_file") -> Luminaire:
    """Read an IES LM-63-2002 file (see :func:`parse_ies`)."""
    return parse_ies(_read_text(path, field), path, field)


# ---------------------------------------------------------------------------- EULUMDAT
def parse_ldt(lines, path="<ldt>", field="photometry_file") -> Luminaire:
    """Luminaire from the lines of a EULUMDAT (.ldt) file (one value per line, fixed order).

    Lines 1-25 header (2: Itype, 3: Isym 0-4, 4: Mc, 5: Dc, 6: Ng, 7: Dg, 24: conversion
    factor), 26: number n of lamp sets, then 6 n lamp lines, 10 direct ratios, Mc C angles,
    Ng gamma angles and the (Mc2 - Mc1 + 1) x Ng intensities in cd/klm (planes stored per
    Isym: 1 -> C0; 2 -> C0..C180; 3 -> C90..C270; 4 -> C0..C90; 0 -> all). Decimal commas
    are accepted. Any malformation raises :class:`InputError` naming the line.
    """
    path = str(path)

    def fail(n, rule):
        raise InputError(field, path, f"line {n}: {rule}")

    def get(n, what):
        if n > len(lines):
            fail(len(lines), f"file ends before line {n} ({what})")
        return lines[n - 1].strip()

    def num(n, what, integer=False):
        s = get(n, what).replace(",", ".")
        try:
            v = float(s)
        except ValueError:
            fail(n, f"{what} must be a number, got {s[:40]!r}")
        if not math.isfinite(v):
            fail(n, f"{what} must be finite, got {s!r}")
        if integer:
            if v != int(v):
                fail(n, f"{what} must be an integer, got {s!r}")
            return int(v)
        return v

    itype = num(2, "type indicator Itype", integer=True)
    if itype not in (0, 1, 2, 3):
        fail(2, f"type indicator Itype must be 0-3, got {itype}")
    isym = num(3, "symmetry indicator Isym", integer=True)
    if isym not in (0, 1, 2, 3, 4):
        fail(3, f"symmetry indicator Isym must be 0-4, got {isym}")
    mc = num(4, "number of C planes Mc", integer=True)
    if mc < 1:
        fail(4, f"number of C planes Mc must be >= 1, got {mc}")
    if isym in (2, 3) and mc % 2:
        fail(4, f"Mc must be even for Isym {isym}, got {mc}")
    if isym == 4 and mc % 4:
        fail(4, f"Mc must be a multiple of 4 for Isym 4, got {mc}")
    num(5, "distance between C planes Dc")
    ng = num(6, "number of gamma angles Ng", integer=True)
    if ng < 2:
        fail(6, f"number of gamma angles Ng must be >= 2, got {ng}")
    num(7, "distance between gamma angles Dg")
    for n, what in ((13, "luminaire length"), (14, "luminaire width"), (15, "luminaire height"),
                    (16, "luminous area length"), (17, "luminous area width"), (18, "luminous area height C0"),
                    (19, "luminous area height C90"), (20, "luminous area height C180"),
                    (21, "luminous area height C270"), (22, "downward flux fraction"), (23, "light output ratio"),
                    (25, "tilt during measurement")):
        num(n, what)
    conv = num(24, "conversion factor for luminous intensities")
    if not conv > 0:
        fail(24, f"conversion factor must be > 0, got {conv:g}")
    nsets = num(26, "number of lamp sets n", integer=True)
    if nsets < 1:
        fail(26, f"number of lamp sets must be >= 1, got {nsets}")
    n = 27
    for _ in range(nsets):
        num(n, "number of lamps")
        get(n + 1, "type of lamps")
        num(n + 2, "total luminous flux of lamps")
        get(n + 3, "colour temperature")
        get(n + 4, "colour rendering index")
        num(n + 5, "wattage including ballast")
        n += 6
    for k in range(10):
        num(n + k, f"direct ratio {k + 1} of 10")
    n += 10
    c_ang = np.array([num(n + k, f"C angle {k + 1} of {mc}") for k in range(mc)])
    c_lines = list(range(n, n + mc))
    n += mc
    g_ang = np.array([num(n + k, f"gamma angle {k + 1} of {ng}") for k in range(ng)])
    g_lines = list(range(n, n + ng))
    n += ng
    _check_increasing(c_ang, c_lines, "C angle", 0.0, 360.0, fail)
    if c_ang[0] != 0.0:
        fail(c_lines[0], f"the first C angle must be 0, got {c_ang[0]:g}")
    if c_ang[-1] >= 360.0:
        fail(c_lines[-1], f"C angles must be < 360 deg, got {c_ang[-1]:g}")
    _check_increasing(g_ang, g_lines, "gamma angle", 0.0, 180.0, fail)
    if g_ang[0] not in (0.0, 90.0):
        fail(g_lines[0], f"first gamma angle must be 0 or 90 deg, got {g_ang[0]:g}")
    if g_ang[-1] not in (90.0, 180.0):
        fail(g_lines[-1], f"last gamma angle must be 90 or 180 deg, got {g_ang[-1]:g}")

    def index_of(angle):
        hit = np.nonzero(np.isclose(c_ang, angle, atol=1e-9))[0]
        if len(hit) == 0:
            fail(c_lines[0], f"Isym {isym} needs a C plane at {angle:g} deg")
        return int(hit[0])

    if isym == 0:
        idx = list(range(mc))
        mirrors = []
    elif isym == 1:
        idx = [0]
        mirrors = [lambda c: c + 180.0]
    elif isym == 2:
        idx = list(range(index_of(0.0), index_of(180.0) + 1))
        mirrors = [lambda c: 360.0 - c]
    elif isym == 3:
        idx = list(range(index_of(90.0), index_of(270.0) + 1))
        mirrors = [lambda c: 180.0 - c]
    else:
        idx = list(range(index_of(0.0), index_of(90.0) + 1))
        mirrors = [lambda c: 180.0 - c, lambda c: 180.0 + c, lambda c: 360.0 - c]
    vals = np.empty((len(idx), ng))
    for a in range(len(idx)):
        for b in range(ng):
            v = num(n, f"intensity (C = {c_ang[idx[a]]:g}, gamma = {g_ang[b]:g})")
            if v < 0:
                fail(n, f"luminous intensities must be >= 0, got {v:g}")
            vals[a, b] = v
            n += 1
    for k in range(n, len(lines) + 1):
        if lines[k - 1].strip():
            fail(k, f"unexpected data after the {len(idx)} x {ng} intensities: {lines[k - 1].strip()[:40]!r}")
    c_full, tab = _expand(c_ang[idx], vals, mirrors, lambda r: fail(c_lines[0], r))
    return _from_table(c_full, g_ang, tab * conv, path, lambda r: fail(g_lines[0], r))


def read_ldt(path, field="photometry_file") -> Luminaire:
    """Read a EULUMDAT file (see :func:`parse_ldt`)."""
    return parse_ldt(_read_text(path, field), path, field)


def luminaire_from_scenario(sc) -> Luminaire | None:
    """The scenario's luminaire (``[leds]``: ``photometry_file``, ``tilt_deg``, ``tilt_azimuth_deg``,
    ``rotation_deg``), or None when it is today's untilted Lambertian of order m (the callers then
    keep their original formulas, so results stay bit-identical)."""
    led = sc.leds
    if led.photometry_file is None and led.tilt_deg == 0 and led.rotation_deg == 0:
        return None
    base = (load_photometry(led.photometry_file, "leds.photometry_file") if led.photometry_file is not None
            else lambertian(led.m))
    return base.oriented(math.radians(led.tilt_deg), math.radians(led.tilt_azimuth_deg),
                         math.radians(led.rotation_deg))


def efficacy_lm_per_w(sc) -> float:
    """Luminous efficacy eta (lm per optical W): ``leds.eta_lm_per_w``, or the value implied by
    ``leds.intensity_cd_per_w`` for the order-m Lambertian, ``I(0)/P 2 pi / (m + 1)``."""
    led = sc.leds
    if led.eta_lm_per_w is not None:
        return float(led.eta_lm_per_w)
    return led.intensity_per_watt_cd * 2.0 * math.pi / (led.m + 1.0)


def load_photometry(path, field="photometry_file") -> Luminaire:
    """Read an ``.ies`` or ``.ldt`` file (by suffix, case-insensitive) into a :class:`Luminaire`."""
    suffix = Path(path).suffix.lower()
    if suffix == ".ies":
        return read_ies(path, field)
    if suffix == ".ldt":
        return read_ldt(path, field)
    raise InputError(field, str(path), "photometry file must end in .ies (IES LM-63) or .ldt (EULUMDAT)")


# ---------------------------------------------------------------------------- writers
def _g(v) -> str:
    return f"{float(v):.12g}"


def format_ies(c_deg, gamma_deg, candela, lumens_per_lamp=-1.0, keywords=None, tilt=None) -> str:
    """Text of an IES LM-63-2002 Type C file.

    Parameters
    ----------
    c_deg : (nh,) horizontal angles as stored (0 | 0..90 | 0..180 | 90..270 | 0..360), deg.
    gamma_deg : (nv,) vertical angles, deg.
    candela : (nh, nv) luminous intensities, cd (12 significant digits are written).
    lumens_per_lamp : lamp flux, lm, or -1 for absolute photometry.
    keywords : dict of keyword -> text (``TEST``, ``MANUFAC``, ...).
    tilt : None for ``TILT=NONE``, or (angles_deg, factors) for ``TILT=INCLUDE``.
    """
    c = np.atleast_1d(np.asarray(c_deg, float))
    g = np.atleast_1d(np.asarray(gamma_deg, float))
    cd = np.asarray(candela, float).reshape(len(c), len(g))
    out = ["IESNA:LM-63-2002"]
    for k, v in (keywords or {}).items():
        out.append(f"[{k}] {v}")
    if tilt is None:
        out.append("TILT=NONE")
    else:
        ang, fac = (np.atleast_1d(np.asarray(x, float)) for x in tilt)
        out += ["TILT=INCLUDE", "1", str(len(ang)), " ".join(map(_g, ang)), " ".join(map(_g, fac))]
    out.append(f"1 {_g(lumens_per_lamp)} 1 {len(g)} {len(c)} 1 2 0 0 0")
    out.append("1 1 0")
    out.append(" ".join(map(_g, g)))
    out.append(" ".join(map(_g, c)))
    for row in cd:
        out.append(" ".join(map(_g, row)))
    return "\n".join(out) + "\n"


def format_ldt(isym, mc, c_deg, gamma_deg, cd_per_klm, name="isci", lamp_flux_lm=1000.0) -> str:
    """Text of a EULUMDAT file (Itype 1, one lamp set, cd/klm).

    ``c_deg`` are all ``mc`` C angles (0 ... 360 - 360/mc); ``cd_per_klm`` holds the planes that
    ``isym`` stores (see :func:`parse_ldt`), shape (n_stored, ng).
    """
    c = np.asarray(c_deg, float)
    g = np.asarray(gamma_deg, float)
    v = np.asarray(cd_per_klm, float).reshape(-1, len(g))
    dc = 360.0 / mc if mc > 1 else 0.0
    dg = float(g[1] - g[0]) if len(g) > 1 else 0.0
    head = [name, "1", str(int(isym)), str(int(mc)), _g(dc), str(len(g)), _g(dg), "isci-generated",
            name, name, f"{name}.ldt", "generated", "100", "100", "10", "100", "100", "0", "0", "0", "0",
            "100", "100", "1", "0", "1", "1", "LED", _g(lamp_flux_lm), "4000", "80", "10"]
    head += ["0"] * 10  # direct ratios (not used by isci)
    body = [_g(x) for x in c] + [_g(x) for x in g] + [_g(x) for x in v.ravel()]
    return "\n".join(head + body) + "\n"
