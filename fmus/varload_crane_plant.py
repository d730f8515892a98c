"""CranePlant FMU: the 2-D overhead crane of ``plants.crane`` (eq 23 corrected), RK4."""

import math

from varload.fmus.base import VarloadSlave
from varload.fmus.bounds import FINITE, NONNEGATIVE, POSITIVE, Bound
from varload.fmus.config import machine_values
from varload.fmus.integrate import rk4, substeps
from varload.machines import CRANE_STATES, MACHINES
from varload.plants import crane
from varload.plants.crane import CraneParams

STATES = list(CRANE_STATES)
PHYSICAL = [
    ("m", "kg", "load mass"),
    ("M", "kg", "cart mass"),
    ("J", "kg.m2", "winch inertia"),
    ("rho", "m", "winch radius"),
    ("g", "m/s2", "gravitational acceleration"),
]
BOUNDS = {"m": POSITIVE, "M": POSITIVE, "J": POSITIVE, "rho": POSITIVE, "g": NONNEGATIVE}  # CraneParams.validate
ANGLE = Bound(-math.pi / 2, math.pi / 2, open_low=True, open_high=True)  # |theta| < pi/2: the rope hangs down
# the state's bounds: L > 0, |theta| < pi/2 (crane.check_configuration), the rest any finite value
STATE_BOUNDS = [FINITE, POSITIVE, ANGLE, FINITE, FINITE, FINITE]


class CranePlant(VarloadSlave):
    """Overhead crane: cart force F and winch pull T in, configuration and load position out."""

    description = (
        "2-D overhead crane of Wang & Kiss 2019, eq 23 from the Lagrangian (without the "
        "printed Rd*thetad*sin(theta) term); load at xm = R + rho + L sin(theta), zm = L cos(theta)"
    )
    hidden_state = ("x",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        values = machine_values(self.resources)  # a machine file's start values, {} for Table 2's
        p = CraneParams(**values.get("parameters", {}))
        uncertain = {u.name for u in crane.UNCERTAIN}
        for name, unit, text in PHYSICAL:
            self.parameter(name, getattr(p, name), unit, text, tunable=name in uncertain, bound=BOUNDS[name])
        idle = crane.idle_state(*values.get("y0", (0.0, 2.0)), p)  # at rest where the reference starts
        self.parameter_vector(
            "x0",
            idle,
            [u for _, u, _ in STATES],
            "initial state",
            names=[f"{n}0" for n, _, _ in STATES],
            bound=STATE_BOUNDS,
        )
        self.parameter("max_substep", 1e-3, "s", "largest RK4 substep inside a communication step", bound=POSITIVE)
        self.input_vector(
            "u", ["F", "T"], "N", "input force (F on the cart, T = tau/rho pulling the rope)", start=[0.0, p.m * p.g]
        )  # T holding the nominal load at rest
        self.output_vector("y_state", [n for n, _, _ in STATES], [u for _, u, _ in STATES], "crane state")
        self.output_vector(
            "y_load",
            list(MACHINES["crane"].outputs),
            list(MACHINES["crane"].output_units),
            "load position (flat output, eq 24)",
        )
        self.x = idle.copy()

    def configure(self):
        self.check_parameters()
        self.p = CraneParams(m=self.m, M=self.M, J=self.J, rho=self.rho, g=self.g)

    def start(self):
        self.x = self.x0.copy()  # L0 > 0, |theta0| < pi/2: check_parameters

    def compute_outputs(self):
        x = self.x if self.initialized else self.x0
        self.y_state[:] = x
        self.y_load[:] = crane.load_position(x, self.p)

    def derivatives(self):
        crane.check_taut(self.x, self.u, self.p)  # the step's domain: a taut rope, L > 0, |theta| < pi/2
        return crane.rhs(self.x, self.u, self.p)

    def step(self, t, h):
        u, p = self.u.copy(), self.p
        crane.check_taut(self.x, u, p)
        self.x = rk4(lambda x: crane.rhs(x, u, p), self.x, h, substeps(h, self.max_substep))
        crane.check_taut(self.x, u, p)
