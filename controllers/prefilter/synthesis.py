"""Augmented plant (eqs 8-11) and H-infinity synthesis of K(s), per channel.

Signals: inputs [u_Delta, y_r, ybar_r], outputs [y_Delta, e_m, e_u, e] with
y = G0 ybar_r + W1 u_Delta, y_Delta = W2 G0 ybar_r, e_m = We (y - M y_r), e_u = Wu ybar_r,
e = y_r - y. So P11 = [[0, 0], [We W1, -We M], [0, 0]], P12 = [W2 G0; We G0; Wu],
P21 = [-W1, I], P22 = -G0 (eqs 9-10 as printed are garbled; docs/design.md, corrections), and the lower LFT
P11 + P12 K (I - P22 K)^-1 P21 is eq 11 -- except its (3, 1) entry, -Wu K So W1 (the printed
-Wu So W1 lacks the K; tests/test_prefilter.py checks the whole matrix).

All weights and G0 are diagonal, so the problem is one SISO synthesis per channel and
gamma = max over channels. Each channel is solved with slycot's sb10fd at candidate gammas
(bisection); a candidate counts only when the closed loop it gives is stable and its H-inf
norm, computed independently (slycot ab13dd through control.norm), is at most gamma.
sb10ad's own gamma is not used: its Riccati conditioning on these plants is 1e-14..1e-18.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import slycot

from .weights import response

INPUTS = ("u_delta", "y_r", "ybar")
OUTPUTS = ("y_delta", "e_m", "e_u", "e")


def augmented_plant(G0, W1, W2, M, We, Wu, Wi=None, rho: float = 1.0) -> ct.StateSpace:
    """The SISO channel plant with inputs INPUTS and outputs OUTPUTS (W2 None: identity).

    ``Wi``: an integral weight on the measured error, an extra output e_i = Wi e before e
    (weights.py: it places K's near-integrator); ``rho`` scales the y_Delta row (synthesis only).
    """
    blocks = [
        ct.ss(G0, inputs="ybar", outputs="y0"),
        ct.ss(W1, inputs="u_delta", outputs="w1"),
        ct.ss(M, inputs="y_r", outputs="ym"),
        ct.ss(We, inputs="em_in", outputs="e_m"),
        ct.ss(Wu, inputs="ybar", outputs="e_u"),
        ct.summing_junction(["y0", "w1"], "y"),
        ct.summing_junction(["y", "-ym"], "em_in"),
        ct.summing_junction(["y_r", "-y"], "e"),
    ]
    W2 = W2 if W2 is not None else ct.tf([1.0], [1.0])
    blocks.append(ct.ss(W2 * rho if rho != 1.0 else W2, inputs="y0", outputs="y_delta"))
    outputs = list(OUTPUTS)
    if Wi is not None:
        blocks.append(ct.ss(Wi, inputs="e", outputs="e_i"))
        outputs.insert(-1, "e_i")
    P = ct.interconnect(blocks, inplist=list(INPUTS), outlist=outputs)
    return ct.ss(P.A, P.B, P.C, P.D)


def gamma_lower_bound(W1, M, We, omega) -> float:
    """max_w |We| |1 - M| |W1| / sqrt(1 + |W1|^2): the e_m row of eq 11 alone forces it.

    For any K, with T = G0 K So, that row is We [(1 - T) W1, T - M]; its smallest norm over T is
    |We| |W1| |1 - M| / sqrt(1 + |W1|^2) at each frequency.
    """
    w1, m, we = np.abs(response(W1, omega)), response(M, omega), np.abs(response(We, omega))
    return float(np.max(we * np.abs(1 - m) * w1 / np.sqrt(1 + w1**2)))


def closed_loop(P: ct.StateSpace, K: ct.StateSpace, ncon: int = 1, nmeas: int = 1) -> ct.StateSpace:
    """Lower LFT of P with K (u = K y on the last nmeas outputs / ncon inputs)."""
    return P.lft(K, ncon, nmeas)


def hinf_norm(sys: ct.StateSpace) -> float:
    return float(ct.norm(sys, "inf", tol=1e-8, print_warning=False))


def sb10fd(P: ct.StateSpace, gamma: float, ncon: int = 1, nmeas: int = 1):
    """K for one gamma, or None when sb10fd finds the gamma not admissible."""
    n, m, p = P.nstates, P.ninputs, P.noutputs
    try:
        Ak, Bk, Ck, Dk, rcond = slycot.sb10fd(n, m, p, ncon, nmeas, gamma, P.A, P.B, P.C, P.D)
    except (ValueError, ArithmeticError, slycot.exceptions.SlycotError):
        return None
    return ct.ss(Ak, Bk, Ck, Dk), rcond


def verified(P, gamma, ncon=1, nmeas=1):
    """(K, achieved norm, rcond) if gamma is admissible and the closed loop is checked, else None."""
    out = sb10fd(P, gamma, ncon, nmeas)
    if out is None:
        return None
    K, rcond = out
    cl = closed_loop(P, K, ncon, nmeas)
    if not np.all(np.linalg.eigvals(cl.A).real < 0):
        return None
    achieved = hinf_norm(cl)
    if achieved > gamma * (1 + 1e-6):
        return None
    return K, achieved, rcond


@dataclass(frozen=True)
class ChannelDesign:
    K: ct.StateSpace
    gamma_opt: float  # smallest verified gamma found by bisection
    gamma: float  # the gamma K was built with (suboptimality factor applied)
    achieved: float  # H-inf norm of the closed loop with K
    rcond: tuple
    K_stable: bool


def synthesize(
    P: ct.StateSpace,
    gamma_low: float,
    *,
    suboptimal: float = 1.05,
    rel_tol: float = 1e-3,
    ncon: int = 1,
    nmeas: int = 1,
) -> ChannelDesign:
    """Bisection on gamma with sb10fd, then K at ``suboptimal`` x the optimum.

    If that K is unstable, gamma is raised in steps of 5 % (up to 2x the optimum) for a
    stable one; the result says which was used.
    """
    lo = max(gamma_low * (1 - 1e-9), 1e-9)
    hi = max(2.0 * lo, 1.0)
    while verified(P, hi, ncon, nmeas) is None:
        lo, hi = hi, 4.0 * hi
        if hi > 1e12:
            raise ArithmeticError("no admissible gamma below 1e12: check the weights (A1-A4 of sb10fd)")
    while (hi - lo) > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        if verified(P, mid, ncon, nmeas) is None:
            lo = mid
        else:
            hi = mid
    gamma_opt = hi
    factor = suboptimal
    best = None
    while factor <= 2.0 + 1e-12:
        got = verified(P, factor * gamma_opt, ncon, nmeas)
        if got is not None:
            K, achieved, rcond = got
            stable = bool(K.nstates == 0 or np.all(np.linalg.eigvals(K.A).real < 0))
            best = best or (K, factor, achieved, rcond, stable)
            if stable:
                best = (K, factor, achieved, rcond, stable)
                break
        factor += 0.05
    K, factor, achieved, rcond, stable = best
    return ChannelDesign(K, gamma_opt, factor * gamma_opt, achieved, (rcond,), stable)
