"""CraneFeedback FMU: the dynamic flatness-based feedback of ``controllers.crane`` (eqs 26-33)."""

import numpy as np
from pythonfmu import Boolean

from varload.controllers.crane import CraneFeedback as FlatFeedback
from varload.fmus.base import VarloadSlave, feedforward_rows
from varload.fmus.bounds import POSITIVE
from varload.fmus.config import machine_values
from varload.fmus.integrate import rk4, substeps
from varload.fmus.varload_crane_plant import BOUNDS, STATE_BOUNDS
from varload.machines import CRANE_STATES, DERIVATIVE_SUFFIX
from varload.plants import crane
from varload.plants.crane import CraneParams

STATES = CRANE_STATES
DERIVATIVES = DERIVATIVE_SUFFIX
REF_UNITS = ("m", "m/s", "m/s2", "m/s3", "m/s4")
REF_NAMES = [f"{axis}r{d}" for d in DERIVATIVES for axis in ("x", "z")]


class CraneFeedback(VarloadSlave):
    """F, T from the crane state, zeta and the reference with derivatives 1..4 (feedthrough)."""

    description = (
        "Dynamic exact linearisation of the 2-D crane at nominal parameters, states "
        "zeta1 = rope tension, zeta2 = its rate (eqs 26-33, blocks A, B, C of Fig. 7), "
        "tracking law eq 32; F and T are computed from the current inputs"
    )
    hidden_state = ("zeta",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        values = machine_values(self.resources)  # a machine file's p0, {} for Table 2's
        p0 = CraneParams(**values.get("parameters", {}))
        for name, attr, unit, text in [
            ("m0", "m", "kg", "nominal load mass"),
            ("M0", "M", "kg", "nominal cart mass"),
            ("J", "J", "kg.m2", "winch inertia"),
            ("rho", "rho", "m", "winch radius"),
            ("g", "g", "m/s2", "gravitational acceleration"),
        ]:
            self.parameter(name, getattr(p0, attr), unit, text, bound=BOUNDS[attr])
        default = FlatFeedback(p0)
        for axis in ("x", "z"):  # > 0: necessary for a Hurwitz eq 31 (configure checks the rest)
            self.parameter_vector(
                f"lambda_{axis}",
                getattr(default, f"lambda_{axis}"),
                ["1/s4", "1/s3", "1/s2", "1/s"],
                f"eq 31 coefficient lambda_{axis},i",
                names=[f"lambda_{axis}[{i}]" for i in range(4)],
                bound=POSITIVE,
            )
        # > 0: the feedback divides by the rope tension (a slack rope is outside eq 23)
        self.parameter(
            "zeta1_0", p0.m * p0.g, "N", "initial rope tension zeta1 (m0 g for an idle start)", bound=POSITIVE
        )
        self.parameter("zeta2_0", 0.0, "N/s", "initial rate of the rope tension zeta2")
        self.parameter(
            "max_substep", 1e-3, "s", "largest RK4 substep for zeta inside a communication step", bound=POSITIVE
        )
        self.parameter(
            "feedforward",
            True,
            None,
            "use the reference derivatives (flat feed-forward, eq 32); "
            "false: treat them as 0, the error wiring of eqs 8-11",
            kind=Boolean,
        )
        # start values at the idle load (0, 2) m, not zeros: a host may read F, T before it
        # propagates the inputs (libcosim does), and L = 0 is a singular point
        idle = crane.idle_state(*values.get("y0", (0.0, 2.0)), p0)
        self.input_vector(
            "x_in",
            [n for n, _, _ in STATES],
            [u for _, u, _ in STATES],
            "measured crane state",
            start=idle,
            bound=STATE_BOUNDS,
        )
        ref0 = np.zeros(len(REF_NAMES))
        ref0[0] = values.get("y0", (0.0,))[0]  # xr
        ref0[1] = idle[1]  # zr
        self.input_vector(
            "ref", REF_NAMES, [u for u in REF_UNITS for _ in (0, 1)], "load reference and its derivatives", start=ref0
        )
        inputs = tuple(n for n, _, _ in STATES) + tuple(REF_NAMES)
        self.output_vector("u", ["F", "T"], "N", "input force (F on the cart, T on the rope)", depends=inputs)
        self.output_vector("zeta_out", ["zeta1", "zeta2"], ["N", "N/s"], "feedback state")
        self.zeta = np.array([self.zeta1_0, self.zeta2_0])

    def configure(self):
        self.check_parameters()
        p0 = CraneParams(m=self.m0, M=self.M0, J=self.J, rho=self.rho, g=self.g)
        self.fb = FlatFeedback(p0, lambda_x=self.lambda_x.copy(), lambda_z=self.lambda_z.copy())

    def start(self):
        self.zeta = np.array([self.zeta1_0, self.zeta2_0])

    def _ref(self):
        return feedforward_rows(self.ref.reshape(5, 2).copy(), self.feedforward)

    def compute_outputs(self):
        zeta = self.zeta if self.initialized else np.array([self.zeta1_0, self.zeta2_0])
        self.u[:], _ = self.fb.control(self.x_in, zeta, self._ref())
        self.zeta_out[:] = zeta

    def derivatives(self):
        return self.fb.zeta_rate(self.x_in, self.zeta, self._ref())

    def step(self, t, h):
        x, ref, fb = self.x_in.copy(), self._ref(), self.fb
        self.zeta = rk4(lambda z: fb.zeta_rate(x, z, ref), self.zeta, h, substeps(h, self.max_substep))
