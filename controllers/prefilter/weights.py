"""Weighting functions of the paper as SISO transfer functions (per channel), per wiring.

SCARA: M eq 20 (omega_m = 2, xi_m = 0.8), Wu eq 21, We eq 22, the printed W1, W2 of eq 19.
Crane: M with omega_m = 0.5, We and Wu of eq 35, the printed W1 of eq 34, W2 = I.
Every weight is diagonal, so a system's weight is a list of SISO ``control.TransferFunction``.

Two sets, one per pre-filter wiring (docs/design.md, the wirings):

- ``"error"`` (eqs 8-11 literally, ybar_r = K (r - y)): the paper's M, We, Wu, plus an integral
  weight Wi = wi / (s + eps) on the loop error e. Model matching T = M with M(0) = 1 needs
  So(0) = 0, i.e. K(0) infinite: without Wi the H-infinity solution approximates that by a pole
  near 0 whose side is left undetermined (the fitted SCARA cover got +0.019 and +0.10 rad/s with
  K(0) < 0 in joints 2 and 4). K inherits the poles of a weight on its measured signal, so Wi
  puts the near-integrator at s = -eps, stable.
- ``"additive"`` (ybar_r = r + K (r - y) with the flat feed-forward): the nominal loop already
  tracks r, so K must only reject what the mismatch adds: e = So e_0 with So = (1 + G K)^-1.
  The target is r itself, M = 1, and the e_m row becomes We So [W1, -1], a weighted
  sensitivity. We gets a low-frequency boost (offset-free: gravity on the SCARA slide, the
  crane's rope-length bias) and, for the crane, a peak at the reference's 2 rad/s (eq 36); the
  robust-stability row is weighted by ``rho`` so that ||W1 T|| < 1 holds although gamma >> 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from varload import machines
from varload.machines import MACHINES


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
    Wi: list | None = None  # integral weight on the loop error e (an extra row of eq 8), or None
    rho: float = 1.0  # weight of the y_Delta row in the synthesis only (the RS index uses W1, W2)
    wiring: str = "error"

    @property
    def n(self) -> int:
        return len(self.M)


UNITY = ct.tf([1.0], [1.0])
CRANE_REFERENCE_OMEGA = machines.MACHINES["crane"].reference_omega  # rad/s, omega_x = omega_z of eq 36


def lag(corner: float, ratio: float) -> ct.TransferFunction:
    """(s + corner) / (s + corner / ratio): gain ``ratio`` at DC, 1 above ``corner``."""
    return ct.tf([1.0, corner], [1.0, corner / ratio])


def peak(omega: float, xi_zero: float = 0.5, xi_pole: float = 0.05) -> ct.TransferFunction:
    """A resonant gain xi_zero / xi_pole at ``omega``, 1 far from it (a known reference frequency)."""
    return ct.tf([1.0, 2 * xi_zero * omega, omega**2], [1.0, 2 * xi_pole * omega, omega**2])


def integral_weight(gain: float, eps: float = 1e-4) -> ct.TransferFunction:
    """Wi = gain / (s + eps): a near-integrator that K inherits at s = -eps."""
    return ct.tf([gain], [1.0, eps])


def for_wiring(base: Weights, wiring: str, *, boost=None, extra=None, rho: float = 1.0) -> Weights:
    """The paper's ``base`` weights adapted to a wiring (module docstring).

    ``boost``: the low-frequency factor on We (additive); ``extra``: a further factor on We;
    Wi of the error wiring is set by the design from the gamma it reaches without Wi.
    """
    if wiring not in machines.WIRINGS:
        raise ValueError(f"wiring = {wiring!r}: expected one of {tuple(machines.WIRINGS)}")
    if wiring == "error":
        return Weights(base.M, base.We, base.Wu, base.W1, base.W2, None, 1.0, "error")
    factor = UNITY if boost is None else boost
    if extra is not None:
        factor = factor * extra
    return Weights([UNITY] * base.n, [w * factor for w in base.We], base.Wu, base.W1, base.W2, None, rho, "additive")


def scara_weights(paper_cover: bool = False) -> Weights:
    wm = MACHINES["scara"].model.omega_m  # We and Wu of eqs 21-22 scale with M's omega_m
    we1 = ct.tf([2000.0 * wm], [1.0, 2.0 * wm])
    wu = ct.tf([40.0], [1.0]) * ct.tf([1.0, 10.0 * wm], [1.0, 200.0 * wm]) ** 2
    W1 = W2 = None
    if paper_cover:  # eq 19 as printed
        W1 = [
            tf2([0.27, 0.06, 4.61e-4], [1, 0.93, 0.04]),
            tf2([0.35, 0.04, 1.27e-4], [1, 0.56, 0.01]),
            tf2([0.45, 0.05, 6.09e-4], [1, 2.26, 0.14]),
            tf2([1.18, 0.16, 5.04e-4], [1, 1.45, 0.03]),
        ]
        W2 = [
            tf2([0.71, 0.12, 8.13e-4], [1, 1.94, 0.07]),
            tf2([0.71, 0.10, 2.98e-4], [1, 1.06, 0.02]),
            tf2([0.45, 0.05, 6.09e-4], [1, 2.26, 0.14]),
            tf2([0.72, 0.11, 3.49e-4], [1, 1.07, 0.02]),
        ]
    return Weights(
        M=[MACHINES["scara"].model.transfer_function()] * 4,
        We=[we1, 10 * we1, (9.0 / 20.0) * we1, 10 * we1],
        Wu=[wu] * 4,
        W1=W1,
        W2=W2,
    )


def crane_weights(paper_cover: bool = False) -> Weights:
    wm = MACHINES["crane"].model.omega_m  # eq 35
    we = ct.tf([8000.0 * wm], [1.0, 2.0 * wm])
    wu = ct.tf([500.0], [1.0]) * ct.tf([1.0, 10.0 * wm], [1.0, 200.0 * wm]) ** 2
    W1 = None
    if paper_cover:  # eq 34 as printed
        W1 = [tf2([0.5, 0.005, 1.9e-5], [1, 14.57, 0.21]), tf2([0.32, 0.01, 2e-6], [1, 0.7913, 0.72])]
    return Weights(M=[MACHINES["crane"].model.transfer_function()] * 2, We=[we] * 2, Wu=[wu] * 2, W1=W1, W2=None)


def scara_system_weights(wiring: str, paper_cover: bool = False) -> Weights:
    """The SCARA design's weights in ``wiring`` (W1 None: fitted by the cover). Additive: We x
    lag(2, 1000) (its slide's gravity offset, 0.41 m at m4 = 2 or 4 without K, must come below
    1e-3 m)."""
    return for_wiring(scara_weights(paper_cover), wiring, boost=lag(2.0, 1000.0))


def crane_system_weights(wiring: str, paper_cover: bool = False, omega_r: float | None = None) -> Weights:
    """The crane design's weights in ``wiring`` (W1 None: fitted by the cover). Additive: We x
    lag(1, 1000) x peak(omega_r), rho = 2000; omega_r: the reference's frequency (default eq 36's
    2 rad/s; a machine file's reference may move it)."""
    omega_r = CRANE_REFERENCE_OMEGA if omega_r is None else omega_r
    return for_wiring(crane_weights(paper_cover), wiring, boost=lag(1.0, 1000.0), extra=peak(omega_r), rho=2000.0)


def response(tf: ct.TransferFunction, omega: np.ndarray) -> np.ndarray:
    """Complex frequency response of a SISO transfer function on ``omega`` (rad/s)."""
    num, den = (np.asarray(c, dtype=float).ravel() for c in (tf.num[0][0], tf.den[0][0]))
    s = 1j * np.asarray(omega)
    return np.polyval(num, s) / np.polyval(den, s)


def coefficients(tf: ct.TransferFunction) -> dict:
    """JSON-ready numerator/denominator of a SISO transfer function."""
    return {
        "num": np.asarray(tf.num[0][0], float).ravel().tolist(),
        "den": np.asarray(tf.den[0][0], float).ravel().tolist(),
    }
