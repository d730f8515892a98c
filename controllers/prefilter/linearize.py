"""Set-point linearisation of the true closed loop from ybar_r to y (section 2).

The loop: plant at the vertex p, linearising feedback at the nominal p0, the feedback given
the position reference ybar_r only (no derivatives: the transfer eq 7 describes). Around the
equilibrium whose output is the operating point y*, central differences give
z' = A z + B ybar, y = C z, and G_i(jw) = C (jw I - A)^-1 B on a frequency grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import root

from varload.plants import crane as crane_model
from varload.plants import scara as scara_model


def state_space_response(A, B, C, D, omega) -> np.ndarray:
    """C (jw I - A)^-1 B + D for every w: shape (len(omega), p, m)."""
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C, D))
    omega = np.asarray(omega)
    if A.size == 0:
        return np.broadcast_to(D.astype(complex), (len(omega),) + D.shape).copy()
    n = A.shape[0]
    X = np.linalg.solve(1j * omega[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (len(omega),) + B.shape))
    return C @ X + D


@dataclass(frozen=True)
class LinearLoop:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    z_eq: np.ndarray  # closed-loop state at the equilibrium
    ybar_eq: np.ndarray  # the reference that holds it

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """G(jw) for every w: shape (len(omega), p, m)."""
        return state_space_response(self.A, self.B, self.C, np.zeros((self.C.shape[0], self.B.shape[1])), omega)

    def is_stable(self) -> bool:
        return bool(np.all(np.linalg.eigvals(self.A).real < 0))


@dataclass(frozen=True)
class LoopModel:
    """The nonlinear closed loop as f(z, ybar) and y = h(z), with a starting guess."""

    n_x: int
    rhs: object  # plant rhs(x, u)
    output: object  # plant output(x)
    feedback: object
    z_guess: np.ndarray

    def f(self, z, ybar):
        x, zeta = z[: self.n_x], z[self.n_x :]
        ref = np.zeros((self.feedback.n_ref_derivatives + 1, len(ybar)))
        ref[0] = ybar
        u, zeta_dot = self.feedback.control(x, zeta, ref)
        return np.concatenate([self.rhs(x, u), zeta_dot])

    def h(self, z):
        return self.output(z[: self.n_x])


def scara_model_loop(p, feedback, q_star) -> LoopModel:
    x0 = np.concatenate([np.asarray(q_star, float), np.zeros(4)])
    return LoopModel(scara_model.N_STATES, lambda x, u: scara_model.rhs(x, u, p), lambda x: x[:4], feedback, x0)


def crane_model_loop(p, feedback, y_star) -> LoopModel:
    x0 = crane_model.idle_state(y_star[0], y_star[1], p)
    z0 = np.concatenate([x0, [p.m * p.g, 0.0]])  # the true tension at rest as the guess
    return LoopModel(
        crane_model.N_STATES,
        lambda x, u: crane_model.rhs(x, u, p),
        lambda x: crane_model.load_position(x, p),
        feedback,
        z0,
    )


def linearize(model: LoopModel, y_star, eps: float = 1e-6) -> LinearLoop:
    """Equilibrium with output y* (solved for the state and the reference), then Jacobians."""
    y_star = np.asarray(y_star, float)
    nz, ny = model.z_guess.size, y_star.size

    def residual(w):
        z, ybar = w[:nz], w[nz:]
        return np.concatenate([model.f(z, ybar), model.h(z) - y_star])

    w0 = np.concatenate([model.z_guess, y_star])
    # hybr stops with "not making good progress" once at machine precision: judge the residual
    w = root(residual, w0, method="hybr", tol=1e-14).x
    if not np.abs(residual(w)).max() <= 1e-9:
        sol = root(residual, w0, method="lm", tol=1e-14)
        w = sol.x
        if not np.abs(residual(w)).max() <= 1e-9:
            raise ArithmeticError(f"no equilibrium with output {y_star.tolist()}: {sol.message}")
    z_eq, ybar_eq = w[:nz], w[nz:]

    def jac(fun, at, n):
        cols = []
        for k in range(n):
            d = np.zeros(n)
            d[k] = eps * max(1.0, abs(at[k]))
            cols.append((fun(at + d) - fun(at - d)) / (2 * d[k]))
        return np.array(cols).T

    A = jac(lambda z: model.f(z, ybar_eq), z_eq, nz)
    B = jac(lambda yb: model.f(z_eq, yb), ybar_eq, ny)
    C = jac(model.h, z_eq, nz)
    return LinearLoop(A, B, C, z_eq, ybar_eq)
