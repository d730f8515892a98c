"""CranePlant FMU: the 2-D overhead crane of ``plants.crane`` (eq 23 corrected), RK4."""

from fmus.base import VarloadSlave
from fmus.integrate import rk4, substeps
from machines import CRANE_STATES, MACHINES
from plants import ParameterError, crane, ops
from plants.crane import CraneParams

STATES = list(CRANE_STATES)
PHYSICAL = [("m", "kg", "load mass"), ("M", "kg", "cart mass"), ("J", "kg.m2", "winch inertia"),
            ("rho", "m", "winch radius"), ("g", "m/s2", "gravitational acceleration")]


class CranePlant(VarloadSlave):
    """Overhead crane: cart force F and winch pull T in, configuration and load position out."""

    description = ("2-D overhead crane of Wang & Kiss 2019, eq 23 from the Lagrangian (without the "
                   "printed Rd*thetad*sin(theta) term); load at xm = R + rho + L sin(theta), zm = L cos(theta)")
    hidden_state = ("x",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = CraneParams()
        uncertain = {u.name for u in crane.UNCERTAIN}
        for name, unit, text in PHYSICAL:
            self.parameter(name, getattr(p, name), unit, text, tunable=name in uncertain)
        idle = crane.idle_state(0.0, 2.0, p)
        self.parameter_vector("x0", idle, [u for _, u, _ in STATES], "initial state",
                              names=[f"{n}0" for n, _, _ in STATES])
        self.parameter("max_substep", 1e-3, "s", "largest RK4 substep inside a communication step")
        self.input_vector("u", ["F", "T"], "N", "input force (F on the cart, T = tau/rho pulling the rope)",
                          start=[0.0, p.m * p.g])  # T holding the nominal load at rest
        self.output_vector("y_state", [n for n, _, _ in STATES], [u for _, u, _ in STATES], "crane state")
        self.output_vector("y_load", list(MACHINES["crane"].outputs), list(MACHINES["crane"].output_units),
                           "load position (flat output, eq 24)")
        self.x = idle.copy()

    def configure(self):
        self.p = CraneParams(m=self.m, M=self.M, J=self.J, rho=self.rho, g=self.g)
        ops.positive(self.max_substep, ParameterError, "parameter max_substep = {} must be > 0", self.max_substep)

    def start(self):
        for v in self.x0:
            ops.check("finite", v, ParameterError, f"initial state [{', '.join(['{}'] * len(self.x0))}] must be finite",
                      *self.x0)
        ops.positive(self.x0[1], ParameterError, "parameter L0 = {} (rope length) must be > 0", self.x0[1])
        crane.check_configuration(self.x0[1], self.x0[2])
        self.x = self.x0.copy()

    def compute_outputs(self):
        x = self.x if self.initialized else self.x0
        self.y_state[:] = x
        self.y_load[:] = crane.load_position(x, self.p)

    def step(self, t, h):
        u, p = self.u.copy(), self.p
        crane.check_taut(self.x, u, p)
        self.x = rk4(lambda x: crane.rhs(x, u, p), self.x, h, substeps(h, self.max_substep))
        crane.check_taut(self.x, u, p)
