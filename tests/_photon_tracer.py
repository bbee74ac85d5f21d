"""An independent Monte Carlo photon tracer for a diffuse box room (must-hold 2 of issue 12).

Written separately from ``isci.physics.radiosity`` (shares no code with it): photons leave a
point LED with a Lambertian (m = 1) downward distribution, fly in straight lines to the box
walls, and are reflected diffusely (cosine-weighted about the inward normal) carrying their
weight times the wall's reflectivity, with Russian roulette below a weight of 0.05. A tally
square in the plane z = z_t (transparent) counts every downward crossing: its irradiance
estimate is (sum of crossing weights) / (photons x area), W/m^2 per W emitted.
"""

from __future__ import annotations

import numpy as np


def _cos_hemisphere(rng, normal_axis, sign, n):
    """Cosine-weighted unit vectors about +-e_axis, (n, 3)."""
    u1, u2 = rng.random(n), rng.random(n)
    r = np.sqrt(u1)
    phi = 2 * np.pi * u2
    a, b, c = r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u1)
    d = np.empty((n, 3))
    others = [k for k in range(3) if k != normal_axis]
    d[np.arange(n), normal_axis] = sign * c
    d[:, others[0]], d[:, others[1]] = a, b
    return d


def trace(dims, rho, led, square, z_t, n_photons, seed, max_bounces=200):
    """Irradiance estimate on the square [x0,x1]x[y0,y1] at z_t facing up, and its std error.

    ``rho``: dict with keys floor, ceiling, x0, x1, y0, y1. Returns (mean, standard error).
    """
    rng = np.random.default_rng(seed)
    dims = np.asarray(dims, float)
    x0, x1, y0, y1 = square
    area = (x1 - x0) * (y1 - y0)
    p = np.tile(np.asarray(led, float), (n_photons, 1))
    d = _cos_hemisphere(rng, 2, -1.0, n_photons)
    w = np.ones(n_photons)
    owner = np.arange(n_photons)
    tally = np.zeros(n_photons)
    rho_of = {(0, 0): rho["x0"], (0, 1): rho["x1"], (1, 0): rho["y0"], (1, 1): rho["y1"],
              (2, 0): rho["floor"], (2, 1): rho["ceiling"]}
    for _ in range(max_bounces):
        if not len(p):
            break
        # distance to the box boundary along d
        with np.errstate(divide="ignore", invalid="ignore"):
            t_hi = np.where(d > 0, (dims - p) / d, np.inf)
            t_lo = np.where(d < 0, -p / d, np.inf)
        t_ax = np.minimum(t_hi, t_lo)
        ax = np.argmin(t_ax, axis=1)
        t = t_ax[np.arange(len(p)), ax]
        hit = p + t[:, None] * d
        # downward crossing of the tally plane between p and hit
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = (z_t - p[:, 2]) / d[:, 2]
        cross = (d[:, 2] < 0) & (tc > 0) & (tc < t)
        xc = p[:, 0] + tc * d[:, 0]
        yc = p[:, 1] + tc * d[:, 1]
        inside = cross & (xc >= x0) & (xc <= x1) & (yc >= y0) & (yc <= y1)
        np.add.at(tally, owner[inside], w[inside])
        # reflect
        hi = d[np.arange(len(p)), ax] > 0
        r = np.array([rho_of[(a, int(h))] for a, h in zip(ax, hi)]) if len(p) < 64 else \
            np.choose(ax * 2 + hi, [rho_of[(0, 0)], rho_of[(0, 1)], rho_of[(1, 0)], rho_of[(1, 1)],
                                     rho_of[(2, 0)], rho_of[(2, 1)]])
        w = w * r
        nd = np.empty_like(d)
        for a in range(3):
            for h in (0, 1):
                sel = (ax == a) & (hi == bool(h))
                if np.any(sel):
                    nd[sel] = _cos_hemisphere(rng, a, -1.0 if h else 1.0, int(sel.sum()))
        # Russian roulette keeps the estimator unbiased
        low = w < 0.05
        survive = rng.random(len(w)) < w / 0.05
        w = np.where(low, np.where(survive, 0.05, 0.0), w)
        keep = w > 0
        p, d, w, owner = hit[keep], nd[keep], w[keep], owner[keep]
        # nudge off the wall
        p = p + 1e-12 * d
    est = tally / area
    return float(est.mean()), float(est.std(ddof=1) / np.sqrt(n_photons))
