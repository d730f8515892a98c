"""ScaraPlant FMU: the SCARA arm of ``plants.scara`` (eqs 13-18), integrated by RK4."""

import numpy as np

from fmus.base import VarloadSlave
from fmus.integrate import rk4, substeps
from fmus.units import joint_unit
from plants import ParameterError, scara
from plants.scara import ScaraParams

JOINTS = range(1, scara.N_JOINTS + 1)
UNCERTAIN = {u.name for u in scara.UNCERTAIN}
SCALARS = [("m1", "kg", "mass of link 1"), ("m2", "kg", "mass of link 2"),
           ("m3", "kg", "mass of the vertical slide"), ("m4", "kg", "mass of the end disc with payload"),
           ("l1", "m", "length of link 1"), ("l2", "m", "length of link 2"),
           ("r", "m", "radius of the end disc")]
FV_UNITS = [joint_unit(i, "N.m.s/rad", "N.s/m") for i in JOINTS]
Q_UNITS = [joint_unit(i, "rad", "m") for i in JOINTS]
QD_UNITS = [joint_unit(i, "rad/s", "m/s") for i in JOINTS]


def declare_scara_parameters(slave, tunable_uncertain: bool) -> None:
    """The physical parameters of eqs 13-18 (shared by the plant and its feedback)."""
    p = ScaraParams()
    for name, unit, text in SCALARS:
        slave.parameter(name, getattr(p, name), unit, text, tunable=tunable_uncertain and name in UNCERTAIN)
    slave.parameter_vector("Fv", p.Fv, FV_UNITS, "viscous friction coefficient of joint", tunable=tunable_uncertain)
    slave.parameter("g", p.g, "m/s2", "gravitational acceleration")


def scara_params(slave) -> ScaraParams:
    fv = slave.Fv
    return ScaraParams(m1=slave.m1, m2=slave.m2, m3=slave.m3, m4=slave.m4, l1=slave.l1, l2=slave.l2,
                       r=slave.r, Fv1=fv[0], Fv2=fv[1], Fv3=fv[2], Fv4=fv[3], g=slave.g)


class ScaraPlant(VarloadSlave):
    """Four-DOF SCARA (RRTR): torques in, joint positions and velocities out (no feedthrough)."""

    description = ("SCARA arm of Wang & Kiss 2019, eqs 13-18 (D24, D44 added; Coriolis terms from "
                   "the Christoffel symbols); joint 3 is the vertical slide, positive downwards")
    hidden_state = ("x",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare_scara_parameters(self, tunable_uncertain=True)
        self.parameter_vector("q0", np.zeros(4), Q_UNITS, "initial position of joint")
        self.parameter_vector("qd0", np.zeros(4), QD_UNITS, "initial velocity of joint")
        self.parameter("max_substep", 1e-3, "s", "largest RK4 substep inside a communication step")
        self.input_vector("tau", [f"tau[{i}]" for i in JOINTS], [joint_unit(i, "N.m", "N") for i in JOINTS],
                          "actuator torque (force for the slide)")
        self.output_vector("q", [f"q[{i}]" for i in JOINTS], Q_UNITS, "joint position")
        self.output_vector("qd", [f"qd[{i}]" for i in JOINTS], QD_UNITS, "joint velocity")
        self.x = np.zeros(scara.N_STATES)

    def configure(self):
        self.p = scara_params(self)
        if not self.max_substep > 0:
            raise ParameterError(f"parameter max_substep = {self.max_substep!r} must be > 0")

    def start(self):
        self.x = np.concatenate([self.q0, self.qd0])
        if not np.all(np.isfinite(self.x)):
            raise ParameterError(f"initial state q0, qd0 = {self.x.tolist()} must be finite")

    def compute_outputs(self):
        x = self.x if self.initialized else np.concatenate([self.q0, self.qd0])
        self.q[:] = x[:4]
        self.qd[:] = x[4:]

    def step(self, t, h):
        tau, p = self.tau.copy(), self.p
        self.x = rk4(lambda x: scara.rhs(x, tau, p), self.x, h, substeps(h, self.max_substep))
