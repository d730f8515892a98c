"""PreFilter FMU: the linear pre-filter K(s) of the paper in state space.

u = K (r - y) (wiring "error", eqs 8-11) or u = r + K (r - y) (wiring "additive"), or u = r
with ``enabled`` false (the same loop without K), with
K: xK' = A xK + B e, k = C xK + D e, e = r - y. The state is advanced exactly over each
communication step with e held (the matrix exponential of [[A, B], [0, 0]] h, cached per h).
Dimensions come from the design the FMU was built from (``unit_config.json``).
"""

import numpy as np
from pythonfmu import Boolean

from varload.controllers import linear
from varload.controllers.linear import LinearFilter
from varload.fmus.base import VarloadSlave
from varload.fmus.config import read_config
from varload.plants import ParameterError, ops


def output_dependencies(D: np.ndarray, channel_names) -> list[tuple[str, ...]]:
    """u_i reads r_i (additive wiring) and r_j, y_j wherever D[i, j] != 0."""
    deps = []
    for i in range(D.shape[0]):
        names = {f"r[{i + 1}]"}
        for j in np.flatnonzero(D[i]):
            names |= {f"r[{j + 1}]", f"y[{j + 1}]"}
        deps.append(tuple(sorted(names)))
    return deps


class PreFilter(VarloadSlave):
    """Robustifying pre-filter K(s): reference r and measured output y in, ybar_r out."""

    hidden_state = ("xK",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        cfg = read_config(self.resources)
        self.modelName = cfg["model_name"]
        self.description = (
            f"H-infinity pre-filter K(s) of Wang & Kiss 2019 for the {cfg['system']}, "
            f"order {len(cfg['A'])}; u = K (r - y), or r + K (r - y) when additive"
        )
        A, B, C, D = (np.atleast_2d(np.array(cfg[k], dtype=float)) for k in "ABCD")
        n, p, m = A.shape[0] if A.size else 0, D.shape[0], D.shape[1]
        if m != p:
            raise ValueError(f"pre-filter must be square, D is {D.shape}")
        self.n_states, self.n_channels = n, p
        self.declared_D_pattern = D != 0
        unit = cfg.get("units", ["1"] * p)  # per channel, e.g. rad, rad, m, rad for the SCARA
        for name, mat, rows, cols in (("A", A, n, n), ("B", B, n, m), ("C", C, p, n), ("D", D, p, m)):
            mat = mat.reshape(rows, cols)
            self.parameter_vector(
                name,
                mat.reshape(-1),
                "1/s" if name == "A" else "1",
                f"K(s) state-space matrix {name}, row-major",
                names=[f"{name}[{i + 1},{j + 1}]" for i in range(rows) for j in range(cols)],
            )
        self.parameter_vector("x0", np.zeros(n), None, "initial state of K(s)")
        self.parameter(
            "additive",
            bool(cfg.get("additive", False)),
            None,
            "wiring: true gives u = r + K (r - y), false gives u = K (r - y)",
            kind=Boolean,
        )
        self.parameter("enabled", True, None, "false bypasses K(s): u = r (the loop without pre-filter)", kind=Boolean)
        ch = [f"{i + 1}" for i in range(p)]
        self.input_vector("r", [f"r[{c}]" for c in ch], unit, "reference")
        self.input_vector("y", [f"y[{c}]" for c in ch], unit, "measured output")
        self.output_vector(
            "u", [f"u[{c}]" for c in ch], unit, "modified reference ybar_r", depends=output_dependencies(D, ch)
        )
        self.xK = np.zeros(n)
        self._phi = {}

    def configure(self):
        self.check_parameters()
        n, p = self.n_states, self.n_channels
        D = self.D.reshape(p, p)
        for i, j in np.argwhere(~self.declared_D_pattern):
            ops.check(
                "== 0",
                D[i, j],
                ParameterError,
                f"parameter D[{i + 1},{j + 1}] = {{}}: this FMU was built "
                "with D[i,j] = 0 there, so its output does not declare that feedthrough",
                D[i, j],
            )
        self.K = LinearFilter(self.A.reshape(n, n), self.B.reshape(n, p), self.C.reshape(p, n), D)
        self._phi = {}

    def start(self):
        self.xK = self.x0.copy()

    def compute_outputs(self):
        e = self.r - self.y
        xK = self.xK if self.initialized else self.x0
        if not (ops.is_symbol(self.enabled) or self.enabled):
            self.u[:] = self.r
            return
        k = self.K.output(xK, e)
        u = [ops.select(self.additive, r + k_i, k_i) for r, k_i in zip(self.r, k)]
        self.u[:] = [ops.select(self.enabled, u_i, r) for u_i, r in zip(u, self.r)]

    def derivatives(self):
        """xK' = A xK + B (r - y): the continuous form the step's exact discretisation integrates."""
        return self.K.derivative(self.xK, self.r - self.y)

    def transition(self, h: float):
        """(Phi, Gamma) with xK(t + h) = Phi xK(t) + Gamma e for e held over the step."""
        if h not in self._phi:
            n, m = self.n_states, self.n_channels
            M = np.zeros((n + m, n + m), dtype=self.K.A.dtype)
            M[:n, :n], M[:n, n:] = self.K.A, self.K.B
            try:
                E = linear.matrix_exponential(M * h)
            except ArithmeticError:  # worded as the native unit's cached exponential
                raise ArithmeticError(f"the matrix exponential for h = {h!r} s overflows") from None
            self._phi[h] = (E[:n, :n], E[:n, n:])
        return self._phi[h]

    def step(self, t, h):
        Phi, Gamma = self.transition(h)
        self.xK = linear.affine(Phi, self.xK, Gamma, self.r - self.y)
