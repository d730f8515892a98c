"""A linear time-invariant block x' = A x + B u, y = C x + D u: the pre-filter K(s) in state space."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from varload.plants import ParameterError, ops


def _array(x) -> np.ndarray:
    """A float array, or an object array of traced values (same shape)."""
    arr = np.asarray(x)
    return arr if arr.dtype == object else np.asarray(x, dtype=float)


def matrix_exponential(M) -> np.ndarray:
    """expm(M) (scipy's). The one place the model code calls it: the native build traces it as a
    call of its C runtime's vl_expm.

    Raises ArithmeticError("matrix exponential failed"), vl_expm's message, when M or the
    result is not finite (an overflow): the unit reports that instead of NaN outputs.
    """
    from scipy.linalg import expm  # not at import: the Reference unit needs it only for kinds 1, 3

    M = np.asarray(M)
    with np.errstate(all="ignore"):  # an overflow is reported below, not as a RuntimeWarning
        E = expm(M) if np.isfinite(M).all() else None
    if E is None or not np.isfinite(E).all():
        raise ArithmeticError("matrix exponential failed")
    return E


def affine(A, x, B, u) -> np.ndarray:
    """A x + B u. The pre-filter's matrix-vector products go through here: the native build
    traces it as one call of its C runtime's vl_affine (a loop), not as thousands of products."""
    return A @ x + B @ u


@dataclass(frozen=True)
class LinearFilter:
    """State-space matrices of K(s) and its initial state.

    Parameters
    ----------
    A, B, C, D : array_like
        Shapes (n, n), (n, m), (p, n), (p, m); n may be 0 (a static gain D).
    x0 : array_like, optional
        Initial state (default zeros).

    Examples
    --------
    >>> K = LinearFilter.static(np.eye(2))
    >>> K.output(np.zeros(0), np.array([1.0, 2.0])).tolist()
    [1.0, 2.0]
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    x0: np.ndarray | None = None

    def __post_init__(self):
        D = np.atleast_2d(_array(self.D))
        p, m = D.shape
        A = _array(self.A)
        n = A.shape[0] if A.size else 0
        A = A.reshape(n, n)
        B = _array(self.B).reshape(n, m)
        C = _array(self.C).reshape(p, n)
        x0 = np.zeros(n) if self.x0 is None else _array(self.x0).reshape(n)
        for name, arr in (("A", A), ("B", B), ("C", C), ("D", D), ("x0", x0)):
            if arr.dtype == object:  # traced (fmus/native): one recorded check per entry
                for v in arr.reshape(-1):
                    ops.check("finite", v, ParameterError, f"LinearFilter: {name} has non-finite entries")
            elif not np.all(np.isfinite(arr)):
                raise ParameterError(f"LinearFilter: {name} has non-finite entries")
            object.__setattr__(self, name, arr)

    @classmethod
    def static(cls, D) -> LinearFilter:
        D = np.atleast_2d(np.asarray(D, dtype=float))
        return cls(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D)

    @classmethod
    def from_statespace(cls, sys, x0=None) -> LinearFilter:
        """From a python-control StateSpace (or anything with A, B, C, D)."""
        return cls(sys.A, sys.B, sys.C, sys.D, x0)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    def derivative(self, x, u) -> np.ndarray:
        return affine(self.A, x, self.B, u)

    def output(self, x, u) -> np.ndarray:
        return affine(self.C, x, self.D, u)
