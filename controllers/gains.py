"""Tracking-law coefficients lambda from pole locations (eqs 5-6, 31).

The paper gives no lambda; the project's default puts every pole of the error dynamics at
-2 rad/s (docs/design.md, conventions).
"""

from __future__ import annotations

import numpy as np

from varload.plants import ParameterError, ops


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


def routh_column(coeffs) -> list:
    """First column of the Routh array of s^mu + c_1 s^(mu-1) + ... + c_mu (after the leading 1).

    The polynomial is Hurwitz exactly when every entry is > 0; in scalars, so that the native
    units' configure makes the same check (``ops``).

    Examples
    --------
    >>> routh_column([4.0, 4.0])  # (s + 2)^2
    [4.0, 4.0]
    """
    c = list(coeffs)
    rows = [[1.0, *c[1::2]], list(c[0::2])]
    width = len(rows[0])
    rows = [r + [0.0] * (width + 1 - len(r)) for r in rows]
    for _ in range(len(c) - 1):
        up, low = rows[-2], rows[-1]
        rows.append([(low[0] * up[j + 1] - up[0] * low[j + 1]) / low[0] for j in range(width)] + [0.0])
    return [r[0] for r in rows[1:]]


def check_hurwitz(name: str, coeffs):
    """Return coeffs (leading 1 implied) or raise ParameterError if the polynomial is not Hurwitz
    (a Routh column entry <= 0, NaN included)."""
    c = list(coeffs)
    shown = f"{name} = [{', '.join('{}' for _ in c)}]"
    for k, entry in enumerate(routh_column(c)):
        ops.check(
            "finite > 0", entry, ParameterError, f"{shown}: not Hurwitz (Routh column entry {k + 1} = {{}})", *c, entry
        )
    return coeffs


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
