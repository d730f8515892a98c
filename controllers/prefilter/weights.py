"""Weighting functions of the paper as SISO transfer functions (per channel).

SCARA: M eq 20 (omega_m = 2, xi_m = 0.8), Wu eq 21, We eq 22, the printed W1, W2 of eq 19.
Crane: M with omega_m = 0.5, We and Wu of eq 35, the printed W1 of eq 34, W2 = I.
Every weight is diagonal, so a system's weight is a list of SISO ``control.TransferFunction``.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np


def reference_model(omega_m: float, xi_m: float) -> ct.TransferFunction:
    """M(s) = omega_m^2 / (s^2 + 2 xi_m omega_m s + omega_m^2), eq 20."""
    return ct.tf([omega_m**2], [1.0, 2.0 * xi_m * omega_m, omega_m**2])


def tf2(num, den) -> ct.TransferFunction:
    return ct.tf(list(num), list(den))


@dataclass(frozen=True)
class Weights:
    """Per-channel weights of the augmented plant (eqs 8-11); lists of SISO transfer functions."""

    M: list
    We: list
    Wu: list
    W1: list | None = None  # None: fitted by the cover
    W2: list | None = None  # None: identity

    @property
    def n(self) -> int:
        return len(self.M)


def scara_weights(paper_cover: bool = False) -> Weights:
    wm = 2.0
    we1 = ct.tf([2000.0 * wm], [1.0, 2.0 * wm])
    wu = ct.tf([40.0], [1.0]) * ct.tf([1.0, 10.0 * wm], [1.0, 200.0 * wm]) ** 2
    W1 = W2 = None
    if paper_cover:  # eq 19 as printed
        W1 = [tf2([0.27, 0.06, 4.61e-4], [1, 0.93, 0.04]), tf2([0.35, 0.04, 1.27e-4], [1, 0.56, 0.01]),
              tf2([0.45, 0.05, 6.09e-4], [1, 2.26, 0.14]), tf2([1.18, 0.16, 5.04e-4], [1, 1.45, 0.03])]
        W2 = [tf2([0.71, 0.12, 8.13e-4], [1, 1.94, 0.07]), tf2([0.71, 0.10, 2.98e-4], [1, 1.06, 0.02]),
              tf2([0.45, 0.05, 6.09e-4], [1, 2.26, 0.14]), tf2([0.72, 0.11, 3.49e-4], [1, 1.07, 0.02])]
    return Weights(M=[reference_model(wm, 0.8)] * 4, We=[we1, 10 * we1, (9.0 / 20.0) * we1, 10 * we1],
                   Wu=[wu] * 4, W1=W1, W2=W2)


def crane_weights(paper_cover: bool = False) -> Weights:
    wm = 0.5
    we = ct.tf([8000.0 * wm], [1.0, 2.0 * wm])
    wu = ct.tf([500.0], [1.0]) * ct.tf([1.0, 10.0 * wm], [1.0, 200.0 * wm]) ** 2
    W1 = None
    if paper_cover:  # eq 34 as printed
        W1 = [tf2([0.5, 0.005, 1.9e-5], [1, 14.57, 0.21]), tf2([0.32, 0.01, 2e-6], [1, 0.7913, 0.72])]
    return Weights(M=[reference_model(wm, 0.8)] * 2, We=[we] * 2, Wu=[wu] * 2, W1=W1, W2=None)


def response(tf: ct.TransferFunction, omega: np.ndarray) -> np.ndarray:
    """Complex frequency response of a SISO transfer function on ``omega`` (rad/s)."""
    num, den = (np.asarray(c, dtype=float).ravel() for c in (tf.num[0][0], tf.den[0][0]))
    s = 1j * np.asarray(omega)
    return np.polyval(num, s) / np.polyval(den, s)


def coefficients(tf: ct.TransferFunction) -> dict:
    """JSON-ready numerator/denominator of a SISO transfer function."""
    return {"num": np.asarray(tf.num[0][0], float).ravel().tolist(), "den": np.asarray(tf.den[0][0], float).ravel().tolist()}
