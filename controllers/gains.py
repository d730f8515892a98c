"""Tracking-law coefficients lambda from pole locations (eqs 5-6, 31).

The paper gives no lambda; the project's default puts every pole of the error dynamics at
-2 rad/s (design.md section 6).
"""

from __future__ import annotations

import numpy as np

from plants import ParameterError


def coefficients_from_poles(poles) -> np.ndarray:
    """Coefficients [lambda_1, ..., lambda_mu] of s^mu + lambda_1 s^(mu-1) + ... + lambda_mu.

    This is the numbering of eq 5/6 (lambda_1 multiplies the highest error derivative).

    Examples
    --------
    >>> coefficients_from_poles([-2, -2]).tolist()
    [4.0, 4.0]
    """
    poly = np.real(np.poly(np.asarray(poles, dtype=complex)))
    return poly[1:].astype(float)


def check_hurwitz(name: str, coeffs) -> np.ndarray:
    """Return coeffs (leading 1 implied) or raise ParameterError if the polynomial is not Hurwitz."""
    c = np.asarray(coeffs, dtype=float)
    if not np.all(np.isfinite(c)):
        raise ParameterError(f"{name} = {c.tolist()} must be finite")
    roots = np.roots(np.concatenate([[1.0], c]))
    if not np.all(roots.real < 0):
        raise ParameterError(
            f"{name} = {c.tolist()} gives error poles {np.round(roots, 6).tolist()}: not Hurwitz"
        )
    return c


def companion(coeffs) -> np.ndarray:
    """Companion matrix of the error ODE e^(mu) + lambda_1 e^(mu-1) + ... + lambda_mu e = 0.

    State [e, e', ..., e^(mu-1)]; used to compute eq 6 / eq 31 independently of any plant.
    """
    c = np.asarray(coeffs, dtype=float)
    mu = c.size
    A = np.zeros((mu, mu))
    A[:-1, 1:] = np.eye(mu - 1)
    A[-1, :] = -c[::-1]
    return A
