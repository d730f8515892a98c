"""A linear time-invariant block x' = A x + B u, y = C x + D u: the pre-filter K(s) in state space."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plants import ParameterError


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
        D = np.atleast_2d(np.asarray(self.D, dtype=float))
        p, m = D.shape
        A = np.asarray(self.A, dtype=float)
        n = A.shape[0] if A.size else 0
        A = A.reshape(n, n)
        B = np.asarray(self.B, dtype=float).reshape(n, m)
        C = np.asarray(self.C, dtype=float).reshape(p, n)
        x0 = np.zeros(n) if self.x0 is None else np.asarray(self.x0, dtype=float).reshape(n)
        for name, arr in (("A", A), ("B", B), ("C", C), ("D", D), ("x0", x0)):
            if not np.all(np.isfinite(arr)):
                raise ParameterError(f"LinearFilter: {name} has non-finite entries")
            object.__setattr__(self, name, arr)

    @classmethod
    def static(cls, D) -> "LinearFilter":
        D = np.atleast_2d(np.asarray(D, dtype=float))
        return cls(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D)

    @classmethod
    def from_statespace(cls, sys, x0=None) -> "LinearFilter":
        """From a python-control StateSpace (or anything with A, B, C, D)."""
        return cls(sys.A, sys.B, sys.C, sys.D, x0)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    def derivative(self, x, u) -> np.ndarray:
        return self.A @ x + self.B @ u

    def output(self, x, u) -> np.ndarray:
        return self.C @ x + self.D @ u
