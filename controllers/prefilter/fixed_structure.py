"""The fixed structure of ``minimax``'s K and its solver: second-order sections in parallel
(``structured``), the paper K fitted by them (``fit``), and a minimax problem in epigraph form
(``epigraph``, SLSQP)."""

from __future__ import annotations

import control as ct
import numpy as np
from scipy.optimize import least_squares, minimize

from . import multimodel as mm


def structured(x: np.ndarray, sections: int) -> ct.StateSpace:
    """The SISO K of parameters ``x`` = [D, (ln w, ln z, c0, c1) per section] (module docstring)."""
    n = 2 * sections
    A, B, C = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n))
    for j in range(sections):
        lw, lz, c0, c1 = x[1 + 4 * j : 5 + 4 * j]
        w, z = np.exp(lw), np.exp(lz)
        A[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = [[0.0, 1.0], [-w * w, -2.0 * z * w]]
        B[2 * j + 1, 0] = 1.0
        C[0, 2 * j : 2 * j + 2] = [c0 * w * w, c1 * w]
    return ct.ss(A, B, C, [[x[0]]])


def fit(K: ct.StateSpace, sections: int, omega: np.ndarray) -> np.ndarray:
    """Parameters of ``structured`` whose poles are those of K's balanced truncation to 2 ``sections``
    states (paired: complex pairs, then real poles by size) and whose numerators fit K(jw) by
    linear least squares (relative error)."""
    n = 2 * sections
    Kr = ct.balred(ct.minreal(ct.ss(K), verbose=False), n) if ct.ss(K).nstates > n else ct.ss(K)
    poles = np.linalg.eigvals(np.atleast_2d(Kr.A)) if Kr.nstates else np.array([])
    poles = -np.abs(poles.real) + 1j * poles.imag  # mirrored into the left half plane if need be
    pairs, real = [], sorted(p.real for p in poles if abs(p.imag) < 1e-9)
    pairs += [(p, p.conjugate()) for p in poles if p.imag > 1e-9]
    pairs += [(real[i], real[i + 1]) for i in range(0, len(real) - 1, 2)]
    pairs += [(-1.0, -1.0)] * (sections - len(pairs))  # fewer states than sections: dummies
    x = np.zeros(1 + 4 * sections)
    for j, (p1, p2) in enumerate(pairs[:sections]):
        w = np.sqrt(max(abs(p1 * p2), 1e-8))
        x[1 + 4 * j : 3 + 4 * j] = np.log(w), np.log(max(-(p1 + p2).real / (2 * w), 1e-4))
    target = mm.response_ss(ct.ss(K), omega)
    cols = [np.ones_like(target)]  # K(jw) is linear in D and each section's (c0, c1)
    for j in range(sections):
        for i in range(2):
            e = np.zeros_like(x)
            e[1 + 4 * j : 3 + 4 * j] = x[1 + 4 * j : 3 + 4 * j]
            e[3 + 4 * j + i] = 1.0
            cols.append(mm.response_ss(structured(e, sections), omega))
    M = np.array(cols).T / np.abs(target)[:, None]
    coef = np.linalg.lstsq(
        np.vstack([M.real, M.imag]), np.r_[(target / np.abs(target)).real, (target / np.abs(target)).imag], rcond=None
    )[0]
    x[0] = coef[0]
    for j in range(sections):
        x[3 + 4 * j : 5 + 4 * j] = coef[1 + 2 * j : 3 + 2 * j]

    def log_ratio(z):  # then poles and numerators together, on the log of the response
        r = np.log(mm.response_ss(structured(z, sections), omega) / target)
        return np.r_[r.real, r.imag]

    return least_squares(log_ratio, x).x


def epigraph(objectives, constraints, x0: np.ndarray, maxiter: int = 40) -> tuple[np.ndarray, float]:
    """min over x of max_j objectives(x)_j subject to constraints(x) >= 0, as min t over (x, t) with
    t - objectives(x) >= 0 (SLSQP, finite-difference gradients).

    Parameters
    ----------
    objectives, constraints : callable
        x -> 1-D array (finite everywhere: a caller maps an unstable loop to a large value).
    x0 : numpy.ndarray
        The start.
    maxiter : int
        SLSQP's iteration limit.

    Returns
    -------
    (numpy.ndarray, float)
        The best x found and max_j objectives(x)_j there.
    """
    cache = {}

    def both(z):
        key = z[:-1].tobytes()
        if key not in cache:
            if len(cache) > 256:  # SLSQP's finite differences revisit each point once per constraint set
                cache.clear()
            cache[key] = (np.asarray(objectives(z[:-1]), float), np.asarray(constraints(z[:-1]), float))
        return cache[key]

    z0 = np.r_[x0, np.max(objectives(x0))]
    res = minimize(
        lambda z: z[-1],
        z0,
        jac=lambda z: np.r_[np.zeros(z.size - 1), 1.0],
        method="SLSQP",
        constraints=[
            {"type": "ineq", "fun": lambda z: z[-1] - both(z)[0]},
            {"type": "ineq", "fun": lambda z: both(z)[1]},
        ],
        options={"maxiter": maxiter, "ftol": 1e-6},
    )
    return res.x[:-1], float(np.max(objectives(res.x[:-1])))
