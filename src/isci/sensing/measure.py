"""Measurement simulator: the "actual" power change of Eq. 8 with receiver noise.

For a person at a continuous position x (the body placed exactly there, not snapped to a
candidate) under LED powers p, sample n of PD j reads

    P_j[n] = P_r_j^(t0) + sum_i p_i D[x, i, j] + e_j[n],   e ~ N(0, sigma_j^2),
    sigma_j = sqrt(sigma_shot^2(P_j) + sigma_thermal^2) / R                  [W]

with the shot and thermal variances of :mod:`isci.physics.noise` (Komine & Nakagawa 2004) for the
sensing PD at ``sensing.sensing_bandwidth_hz`` (background current included); the shot
term uses the power actually received (empty room plus change).

Empty-room reference P(t0): measured while the room is empty, for the power vector in use
(the controller keeps one reference per lighting mode), as the mean of
``sensing.reference_samples`` samples. Its error has std ``sigma_j(P^(t0)) / sqrt(n_ref)``;
it is included, drawn independently for every simulated sample (so the detection statistic
is exactly chi-square, see :mod:`isci.sensing.localize`). With n_ref = 1000 it adds 0.1 %
to the noise variance.

Measured change: ``DeltaP_j = | P_j[n] - Pbar_j^(t0) |`` (Eq. 8). The optional
``sensing.relative_noise`` r adds model mismatch ``r |c_j| z`` (z standard normal) to the
signed change c_j before the absolute value.

Per-LED features (``features = "per-led"``): LED i carries its own pilot, the PD separates
the pilots and measures ``p_i D[x, i, j]`` for every (i, j). Each pilot occupies 1/M of
the sensing bandwidth, so each of the M N features has the noise of the PD (shot noise of
its total received power) at bandwidth ``B_s / M``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["measure", "measure_batch", "signed_change", "noisy_change"]


def signed_change(model, D, powers_w) -> np.ndarray:
    """Signed noise-free change of each feature for change tensors D (B, M, N): (B, F), W."""
    p = model._p(powers_w)
    if model.features == "aggregate":
        return np.einsum("i,bij->bj", p, D)
    return (D * p[None, :, None]).reshape(len(D), -1)


def _noise_coefficients(model, powers_w):
    """Per power vector (cached on the model): empty-room power P0 (N,), W, the reference
    error std (F,), W, and ``(c0, c1, R)`` with the per-sample current variance
    ``c0 + c1 P`` in A^2 (``c1 = 2 q R B``, ``c0 = 2 q I_B I_2 B + sigma_thermal^2``)."""
    key = np.asarray(powers_w, float).tobytes()
    hit = model._noise_cache.get(key)
    if hit is None:
        from ..physics.noise import Q_E, thermal_variance

        npar = model.feature_noise_params()
        R, B = npar.responsivity_a_per_w, npar.bandwidth_hz
        c1 = 2.0 * Q_E * R * B
        c0 = 2.0 * Q_E * npar.background_current_a * npar.i2 * B + thermal_variance(npar)
        p0 = model.empty_power(powers_w)
        sig_ref = model.sample_sigma(p0) / math.sqrt(model.scenario.sensing.reference_samples)
        hit = (p0, sig_ref, c0, c1, R)
        model._noise_cache[key] = hit
        if len(model._noise_cache) > 16:
            model._noise_cache.pop(next(iter(model._noise_cache)))
    return hit


def _noisy(model, c, powers_w, rng):
    """Add receiver, reference and relative noise to signed changes c (B, F); return |.|.

    The per-sample std is ``sqrt(c0 + c1 P_j) / R`` (the same shot + thermal variance as
    :func:`isci.physics.noise.shot_variance` + :func:`isci.physics.noise.thermal_variance`, a test checks it)
    with P_j the power received with the person present.
    """
    p0, sig_ref, c0, c1, R = _noise_coefficients(model, powers_w)
    if model.features == "aggregate":
        rx = p0 + c
    else:
        rx = p0 + c.reshape(len(c), model.M, model.N).sum(axis=1)
    sig = np.sqrt(c0 + c1 * rx) * (1.0 / R)
    if model.features == "per-led":
        sig = np.repeat(sig[:, None, :], model.M, axis=1).reshape(len(c), -1)
    z = rng.standard_normal((2,) + c.shape)
    out = c + sig * z[0] - sig_ref * z[1]
    rel = model.scenario.sensing.relative_noise
    if rel > 0:
        out = out + rel * np.abs(c) * rng.standard_normal(c.shape)
    return np.abs(out)


def measure_batch(model, xy, powers_w, rng: np.random.Generator) -> np.ndarray:
    """Simulated measured changes for people at positions ``xy`` (B, 2), m: (B, F), W.

    Rows of ``xy`` that are NaN stand for an empty room (no person).
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    empty = np.isnan(xy).any(axis=1)
    D = np.zeros((len(xy), model.M, model.N))
    if (~empty).any():
        D[~empty] = model.change_tensor(xy[~empty])
    return _noisy(model, signed_change(model, D, powers_w), powers_w, rng)


def measure(model, xy, powers_w, rng: np.random.Generator) -> np.ndarray:
    """One simulated measured change (F,), W, for a person at ``xy`` (m) or ``None`` (empty room).

    Same model as :func:`measure_batch`; D(xy) is cached per position (a standing person
    costs one evaluation) and the noise constants per power vector.
    """
    p = np.asarray(powers_w, dtype=float)
    p0, sig_ref, c0, c1, R = _noise_coefficients(model, p)
    F = model.n_features
    if xy is None:
        c = np.zeros(F)
        rx = p0
    else:
        D = model.change_at(xy)
        if model.features == "aggregate":
            c = p @ D
            rx = p0 + c
        else:
            c = (D * p[:, None]).ravel()
            rx = p0 + p @ D
    sig = np.sqrt(c0 + c1 * rx) * (1.0 / R)
    if model.features == "per-led":
        sig = np.tile(sig, model.M)
    z = rng.standard_normal(2 * F)
    out = c + sig * z[:F] - sig_ref * z[F:]
    rel = model.scenario.sensing.relative_noise
    if rel > 0:
        out = out + rel * np.abs(c) * rng.standard_normal(F)
    return np.abs(out)


#: Public name of the noise step (signed changes (B, F) -> measured |changes|), for callers
#: that compute D once per position and measure it under several power vectors.
noisy_change = _noisy
