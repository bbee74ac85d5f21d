"""Time-resolved multi-bounce channel: impulse response h(t), delay spread, 3-dB bandwidth.

The recursive method of Barry et al. (1993) written as radiosity in time: with patches k of
the room (``isci.physics.radiosity``, here of side ``reflections.time_patch_m``) the
radiosity of bounce n is a function of time,

    B^(1)_k(t)   = rho_k sum_i w_i E0_ki delta(t - d_ik / c)
    B^(n+1)_j(t) = rho_j sum_k F_jk B^(n)_k(t - d_kj / c)
    h^(n)(t)     = sum_k G_k B^(n)_k(t - d_kr / c),       G_k = A T_s g F_{r->k}

(E0 the LED -> patch irradiance per watt, F the exact form factors, F_{r->k} the exact
point -> patch factor; a Lambertian patch of radiosity B has radiance B / pi), plus the LOS
term ``h^(0)(t) = sum_i w_i H_i delta(t - d_ir / c)`` (Kahn & Barry 1997, Eq. 7).
Distances are between patch centres and c = 299,792,458 m/s.

Computation (P patches, T bins of width dt): B^(1) is P M impulses at exact times; B^(2)
is a scatter of P^2 M weighted impulses at the exact time ``d_ik + d_kj`` into (P, T) bins.
For the receiver, ``W^(2)_j(t) = sum_k G_k rho_k F_kj delta(t - (d_jk + d_kr)/c)`` is another
P^2 scatter, and every later order is the correlation ``h^(n) = sum_j B^(n-1)_j * W^(2)_j``
(one FFT product over (P, T)), so three bounces never need the P^2 T dense hop; from the
fourth order on, B^(n) is propagated by that hop (slow path, grouped by delay bin).
Timing error: orders 1 and 2 are binned once from exact times (error < dt); from order 3
two binned halves are added (error < 2 dt).

Each order is rescaled to the steady-state DC gain of the finer patch grid of
``reflections.patch_m`` (the shape comes from the coarse grid, the area from the fine one);
the factors are returned (``rescale``), typically within a few per cent of 1.

Bandwidth: ``H(f) = sum_b h_b exp(-2 pi i f t_b)`` over the bin centres t_b (the binned h as a
train of impulses, so binning does not add its own sinc roll-off); f_3dB is the first f
with ``|H(f)| <= |H(0)| / sqrt 2`` (-3 dB of the electrical power |H|^2), searched up to
the Nyquist frequency 1/(2 dt) of the bins; if |H| never drops that far (a strong LOS
component), f_3dB is reported as 1/(2 dt) with ``capped = True``.

References
----------
.. [1] J. R. Barry, J. M. Kahn, W. J. Krause, E. A. Lee, D. G. Messerschmitt, "Simulation of
   multipath impulse response for indoor wireless optical channels," IEEE JSAC 11(3), 1993.
.. [2] J. M. Kahn and J. R. Barry, "Wireless infrared communications," Proc. IEEE 85(2), 1997.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .radiosity import (RoomSurfaces, Transport, emission_irradiance, receiver_factors,
                        receiver_factors_quadrature)

__all__ = ["C_LIGHT_M_S", "TimeModel", "ImpulseResult", "delay_metrics", "bandwidth_3db"]

C_LIGHT_M_S = 299_792_458.0  #: speed of light in vacuum, m/s (exact)


@dataclass
class ImpulseResult:
    """Binned impulse responses of L receivers.

    h : (L, K+1, T) per bounce order n = 0 (LOS) .. K, W/W per bin (sum over bins = DC gain)
    dt_s : bin width, s; bin b covers [b dt, (b+1) dt) and is represented by its centre
    rescale : (L, K) factors applied to orders 1..K (fine DC gain / coarse DC gain)
    """

    h: np.ndarray
    dt_s: float
    rescale: np.ndarray

    @property
    def total(self) -> np.ndarray:
        """(L, T) all orders summed."""
        return self.h.sum(axis=1)

    @property
    def t_s(self) -> np.ndarray:
        """Bin centres (T,), s."""
        return (np.arange(self.h.shape[-1]) + 0.5) * self.dt_s


def delay_metrics(h, dt_s):
    """Mean delay, mean excess delay and RMS delay spread of binned responses h (..., T), s.

    ``tau_mean = sum t h / sum h``, ``tau_rms = sqrt(sum (t - tau_mean)^2 h / sum h)`` over the
    bin centres (Kahn & Barry 1997, Eq. 9); the excess delay is measured from the first bin
    above 1e-9 of the peak (the first arrival; FFT round-off never counts as an arrival).
    """
    h = np.asarray(h, float)
    t = (np.arange(h.shape[-1]) + 0.5) * dt_s
    tot = h.sum(axis=-1)
    mean = (h * t).sum(axis=-1) / tot
    rms = np.sqrt(np.clip((h * (t - mean[..., None]) ** 2).sum(axis=-1) / tot, 0.0, None))
    first = np.argmax(h > 1e-9 * h.max(axis=-1, keepdims=True), axis=-1)
    return mean, mean - (first + 0.5) * dt_s, rms


def bandwidth_3db(h, dt_s, oversample: int = 16):
    """3-dB bandwidth (Hz) of binned responses h (..., T) and whether it was capped at 1/(2 dt).

    |H(f)| on ``oversample x T`` points up to the Nyquist frequency; linear interpolation
    between the two samples around the crossing of ``|H(0)|/sqrt 2``.
    """
    h = np.asarray(h, float)
    T = h.shape[-1]
    nfft = 2 * oversample * T
    t = (np.arange(T) + 0.5) * dt_s
    H = np.abs(np.fft.rfft(h, n=nfft, axis=-1))  # the bin-centre phase does not change |H|
    f = np.fft.rfftfreq(nfft, dt_s)
    del t
    ref = H[..., :1] / math.sqrt(2.0)
    below = H <= ref
    below[..., 0] = False
    any_below = below.any(axis=-1)
    i = np.argmax(below, axis=-1)
    i0 = np.maximum(i - 1, 0)
    H0 = np.take_along_axis(H, i0[..., None], -1)[..., 0]
    H1 = np.take_along_axis(H, i[..., None], -1)[..., 0]
    r = ref[..., 0]
    frac = np.where(H0 > H1, (H0 - r) / np.where(H0 > H1, H0 - H1, 1.0), 0.0)
    fc = f[i0] + frac * (f[1] - f[0])
    nyq = 0.5 / dt_s
    return np.where(any_below, fc, nyq), ~any_below


class TimeModel:
    """The room's time-resolved transport on a coarse patch grid, for given source weights.

    Parameters
    ----------
    dims_m, rho : room size (3,) and reflectivities (dict of the six faces).
    led_xyz : (M, 3) LED positions, m; ``m`` Lambertian order; ``luminaire`` or None.
    weights : (M,) source weights (LED powers in W, or a unit vector for one LED-receiver pair).
    patch_m : coarse patch side, m; ``dt_s`` bin width, s; ``bounces`` K >= 1.

    Memory: dense F and delays of the coarse grid, 2 P^2 float64 (paper room, 0.25 m,
    P = 1,760: 50 MB), B^(n) arrays (P, T) float64 (T ~ 200: 2.8 MB each).
    """

    def __init__(self, dims_m, rho, led_xyz, m, weights, patch_m, dt_s, bounces, luminaire=None,
                 emission_order=6, pd_order=6):
        self.S = RoomSurfaces(dims_m, rho, patch_m)
        S = self.S
        self.dt = float(dt_s)
        self.K = int(bounces)
        self.led = np.asarray(led_xyz, float).reshape(-1, 3)
        self.w = np.asarray(weights, float).reshape(-1)
        self.pd_order = pd_order
        diag = float(np.sqrt((np.asarray(dims_m, float) ** 2).sum()))
        self.T = int(math.ceil((self.K + 1) * diag / C_LIGHT_M_S / self.dt)) + 4
        self.F = Transport(S).dense()  # (P, P), F[j, k]: j receives from k
        q = S.centres
        diff = q[:, None, :] - q[None, :, :]
        self.tau = np.sqrt(np.einsum("jkc,jkc->jk", diff, diff)) / C_LIGHT_M_S  # (P, P) s
        del diff
        E0 = emission_irradiance(S, self.led, m, luminaire, emission_order)  # (P, M)
        v = q[:, None, :] - self.led[None, :, :]
        self.tau_led = np.sqrt(np.einsum("kmc,kmc->km", v, v)) / C_LIGHT_M_S  # (P, M)
        self.a1 = S.rho[:, None] * E0 * self.w[None, :]  # (P, M) amplitude of B^(1) impulses
        self.B = {1: self._bin_rows(self.a1, self.tau_led)}
        if self.K >= 2:
            self.B[2] = self._second()
        for n in range(3, self.K):
            self.B[n] = self._hop(self.B[n - 1])
        self._Bf = {n: np.fft.rfft(self.B[n], n=2 * self.T, axis=1) for n in range(2, self.K)}

    # ------------------------------------------------------------------ forward fields
    def _bin(self, t):
        return np.minimum((t / self.dt).astype(np.intp), self.T - 1)

    def _bin_rows(self, amp, t):
        """(P, T) from impulses amp (P, C) at times t (P, C) (row = patch)."""
        P = amp.shape[0]
        idx = np.arange(P)[:, None] * self.T + self._bin(t)
        return np.bincount(idx.ravel(), weights=amp.ravel(), minlength=P * self.T).reshape(P, self.T)

    def _second(self, block: int = 128):
        """B^(2) (P, T): rho_j sum_k F_jk sum_i a1_ki at exact times d_ik + d_kj (blocks of j)."""
        S, P, T = self.S, self.S.n, self.T
        out = np.zeros(P * T)
        for j0 in range(0, P, block):
            js = np.arange(j0, min(P, j0 + block))
            amp = S.rho[js, None, None] * self.F[js][:, :, None] * self.a1[None, :, :]  # (b, P, M)
            t = self.tau[js][:, :, None] + self.tau_led[None, :, :]
            idx = js[:, None, None] * T + self._bin(t)
            out += np.bincount(idx.ravel(), weights=amp.ravel(), minlength=P * T)
        return out.reshape(P, T)

    def _hop(self, Bn):
        """B^(n+1) = rho F B^(n) delayed by the patch-to-patch time (P^2 T work, by delay bin)."""
        from scipy import sparse

        d = self._bin(self.tau)
        out = np.zeros_like(Bn)
        for s in np.unique(d):
            Sd = sparse.csr_matrix(np.where(d == s, self.F, 0.0))
            if s < self.T:
                out[:, s:] += Sd @ Bn[:, :self.T - s]
        return self.S.rho[:, None] * out

    # ------------------------------------------------------------------ receivers
    def responses(self, rx_xyz, rx_normal, area_m2, fov_rad, n, filter_gain=1.0, los_gain=None,
                  steady=None) -> ImpulseResult:
        """Impulse responses of receivers (L, 3) with normal ``rx_normal`` (3,) (straight up/down
        uses exact factors at FOV 90 deg, else quadrature), PD area A, FOV, concentrator index n.

        los_gain : (L, M) LOS DC gains (W/W) or None (no LOS term);
        steady : (L, K) fine-grid DC gains of orders 1..K for the rescale, or None.
        """
        S, T, dt = self.S, self.T, self.dt
        rx = np.asarray(rx_xyz, float).reshape(-1, 3)
        nr = np.asarray(rx_normal, float)
        L = len(rx)
        g = float(n) ** 2 / math.sin(fov_rad) ** 2
        if fov_rad >= math.pi / 2 - 1e-12 and abs(abs(nr[2]) - 1) < 1e-12:
            Fr = receiver_factors(S, rx, up=nr[2] > 0)
        else:
            Fr = receiver_factors_quadrature(S, rx, nr, fov_rad, self.pd_order)
        G = area_m2 * filter_gain * g * Fr  # (L, P)
        v = rx[:, None, :] - S.centres[None, :, :]
        tau_r = np.sqrt(np.einsum("lpc,lpc->lp", v, v)) / C_LIGHT_M_S  # (L, P)
        h = np.zeros((L, self.K + 1, T))
        if los_gain is not None:
            vl = rx[:, None, :] - self.led[None, :, :]
            tl = np.sqrt(np.einsum("lmc,lmc->lm", vl, vl)) / C_LIGHT_M_S
            for l in range(L):
                h[l, 0] = np.bincount(self._bin(tl[l]), weights=np.asarray(los_gain)[l] * self.w, minlength=T)[:T]
        for l in range(L):
            # order 1: exact times d_ik + d_kr
            amp = G[l][:, None] * self.a1
            h[l, 1] = np.bincount(self._bin(self.tau_led + tau_r[l][:, None]).ravel(), weights=amp.ravel(),
                                  minlength=T)[:T]
            if self.K >= 2:
                # order 2: B^(2) shifted by d_jr
                idx = self._bin(np.arange(T)[None, :] * dt + 0.5 * dt + tau_r[l][:, None])
                h[l, 2] = np.bincount(idx.ravel(), weights=(G[l][:, None] * self.B[2]).ravel(), minlength=T)[:T]
            if self.K >= 3:
                # W^(2)_j(t) = sum_k G_k rho_k F_kj delta(t - d_jk - d_kr)
                amp = (G[l] * S.rho)[:, None] * self.F  # (k, j)
                t = self.tau + tau_r[l][:, None]  # (k, j): d_kj + d_kr
                idx = np.arange(S.n)[None, :] * T + self._bin(t)
                W2 = np.bincount(idx.ravel(), weights=amp.ravel(), minlength=S.n * T).reshape(S.n, T)
                W2f = np.fft.rfft(W2, n=2 * T, axis=1)
                for order in range(3, self.K + 1):
                    c = np.fft.irfft((self._Bf[order - 1] * W2f).sum(axis=0), n=2 * T)
                    c[c < 1e-12 * max(c.max(), 0.0)] = 0.0  # FFT round-off (~1e-16 of the peak) in empty bins
                    # bins b1 + b2 hold times in [(b1+b2) dt, (b1+b2+2) dt): half to each of the two bins
                    h[l, order] = 0.5 * c[:T]
                    h[l, order, 1:] += 0.5 * c[:T - 1]
        rescale = np.ones((L, self.K))
        if steady is not None:
            coarse = h[:, 1:].sum(axis=2)
            st = np.asarray(steady, float)
            rescale = np.where(coarse > 0, st / np.where(coarse > 0, coarse, 1.0), 1.0)
            h[:, 1:] *= rescale[:, :, None]
        return ImpulseResult(h, dt, rescale)
