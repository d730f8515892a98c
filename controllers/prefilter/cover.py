"""Output multiplicative uncertainty cover, G_i = (I + W1 Delta W2) G0, ||Delta|| <= 1.

The method of MATLAB's ``ucover`` after G. J. Balas, A. K. Packard, P. J. Seiler, "Uncertain
model set calculation from frequency domain data", in *Topics in Robust Control*, Springer
2009 (also implemented by ``dkpy.compute_uncertainty_weight_response`` and
``dkpy.fit_uncertainty_weight``):

1. per frequency, the relative errors E_i = (G_i - G0) G0^-1 of every vertex;
2. per frequency, diagonal scalings D with sigma_max(D^-1 E_i) <= 1 for every i (here W2 = I);
3. per channel, a stable minimum-phase weight whose magnitude stays above D at every grid
   frequency, fitted on log magnitude.

dkpy solves step 2 as a semidefinite program per frequency and step 3 by log-Chebyshev
bisection, both through cvxpy: correct, but several seconds per system and a heavy dependency.
With W2 = I the condition is D^2 >= E_i E_i^H, and two closed-form feasible D bracket the
optimum: the diagonal of E_i E_i^H scaled up uniformly until it dominates, and Gershgorin row
sums; the smaller one is taken per frequency (exact when E_i is diagonal). W2 is fixed to I
because with E block-triangular (the SCARA) a free W1/W2 split has no unique minimiser.
"""

from __future__ import annotations

import control as ct
import numpy as np
from scipy.optimize import least_squares

from .weights import response


def relative_error(G: np.ndarray, G0: np.ndarray) -> np.ndarray:
    """E_i(jw) = (G_i - G0) G0^-1 for G of shape (vertices, freqs, p, p), G0 (freqs, p, p)."""
    G0inv = np.linalg.inv(G0)
    return (G - G0[None]) @ G0inv[None]


def diagonal_scaling(E: np.ndarray, floor: float = 1e-12) -> np.ndarray:
    """Per frequency and channel a scaling d >= 0 with sigma_max(diag(d)^-1 E_i) <= 1 for all i.

    Returns shape (freqs, p).
    """
    MM = E @ np.conj(np.swapaxes(E, -1, -2))  # E E^H: (vertices, freqs, p, p)
    diag = np.maximum(np.max(np.real(np.diagonal(MM, axis1=-2, axis2=-1)), axis=0), floor**2)  # (F, p)
    # uniform scale-up of the necessary diagonal bound until D^2 >= E E^H for every vertex
    inv = 1.0 / np.sqrt(diag)
    scaled = MM * inv[None, :, :, None] * inv[None, :, None, :]
    alpha = np.maximum(np.max(np.linalg.eigvalsh(scaled)[..., -1], axis=0), 1.0)  # (F,)
    d_alpha = diag * alpha[:, None]
    d_gersh = np.maximum(np.max(np.abs(MM).sum(axis=-1), axis=0), floor**2)
    use_alpha = d_alpha.sum(axis=1) <= d_gersh.sum(axis=1)
    return np.sqrt(np.where(use_alpha[:, None], d_alpha, d_gersh))


def cover_index(E: np.ndarray, W1: np.ndarray, W2: np.ndarray | None = None) -> np.ndarray:
    """max over vertices of sigma_max(W1^-1 E_i W2^-1) per frequency (<= 1: covered).

    W1, W2: diagonal responses of shape (freqs, p).
    """
    X = E / W1[None, :, :, None]
    if W2 is not None:
        X = X / W2[None, :, None, :]
    return np.max(np.linalg.svd(X, compute_uv=False)[..., 0], axis=0)


def _second_order(theta):
    k, a1, a0, b1, b0 = np.exp(np.clip(theta, -80.0, 80.0))
    return ct.tf([k, k * a1, k * a0], [1.0, b1, b0])


def _log_mag(theta, s):
    k, a1, a0, b1, b0 = np.exp(np.clip(theta, -80.0, 80.0))  # keep trial steps finite
    return np.log(k) + np.log(np.abs(s * s + a1 * s + a0)) - np.log(np.abs(s * s + b1 * s + b0))


def fit_weight(omega: np.ndarray, d: np.ndarray, under_penalty: float = 30.0) -> ct.TransferFunction:
    """Stable, minimum-phase W(s) = k (s^2 + a1 s + a0) / (s^2 + b1 s + b0) with |W(jw)| >= d(w).

    Positive coefficients make both quadratics Hurwitz. Least squares on log magnitude with
    under-bounding penalised ``under_penalty`` times, from a few starting corners; the gain is
    then raised by the largest remaining ratio d / |W|, so the bound holds at every w.
    """
    s = 1j * np.asarray(omega)
    target = np.log(np.maximum(d, 1e-300))

    def residual(theta):
        r = _log_mag(theta, s) - target
        return np.where(r < 0, under_penalty * r, r)

    k0 = max(d[-1], 1e-12)
    dc = max(d[0], 1e-14)
    best = None
    for wp in np.logspace(-2, 2, 9):
        wz = wp * np.sqrt(dc / k0) if dc < k0 else wp
        theta0 = np.log([k0, 1.4 * wz, wz * wz, 1.4 * wp, wp * wp])
        sol = least_squares(residual, theta0, method="lm", max_nfev=2000)
        if best is None or sol.cost < best.cost:
            best = sol
    W = _second_order(best.x)
    lift = np.max(d / np.abs(response(W, omega)))
    return W * float(max(lift, 1.0) * (1.0 + 1e-9))
