"""ScaraPlant FMU: the SCARA arm of ``plants.scara`` (eqs 13-18), integrated by RK4."""

import numpy as np

from varload.fmus.base import VarloadSlave
from varload.fmus.bounds import POSITIVE
from varload.fmus.config import machine_values
from varload.fmus.integrate import rk4, substeps
from varload.fmus.scara_parameters import JOINTS, Q_UNITS, QD_UNITS, declare_scara_parameters, scara_params
from varload.fmus.si_units import joint_unit
from varload.machines import MACHINES
from varload.plants import scara
from varload.plants.scara import ScaraParams


class ScaraPlant(VarloadSlave):
    """Four-DOF SCARA (RRTR): torques in, joint positions and velocities out (no feedthrough)."""

    description = (
        "SCARA arm of Wang & Kiss 2019, eqs 13-18 (D24, D44 added; Coriolis terms from "
        "the Christoffel symbols); joint 3 is the vertical slide, positive downwards"
    )
    hidden_state = ("x",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        values = machine_values(self.resources)  # a machine file's start values, {} for Table 1's
        declare_scara_parameters(self, tunable_uncertain=True, p=ScaraParams(**values.get("parameters", {})))
        self.parameter_vector("q0", values.get("y0", np.zeros(4)), Q_UNITS, "initial position of joint")
        self.parameter_vector("qd0", np.zeros(4), QD_UNITS, "initial velocity of joint")
        self.parameter("max_substep", 1e-3, "s", "largest RK4 substep inside a communication step", bound=POSITIVE)
        self.input_vector(
            "tau",
            [f"tau[{i}]" for i in JOINTS],
            [joint_unit(i, "N.m", "N") for i in JOINTS],
            "actuator torque (force for the slide)",
        )
        self.output_vector("q", list(MACHINES["scara"].outputs), Q_UNITS, "joint position")
        self.output_vector("qd", [f"qd[{i}]" for i in JOINTS], QD_UNITS, "joint velocity")
        self.x = np.zeros(scara.N_STATES)

    def configure(self):
        self.check_parameters()
        self.p = scara_params(self)

    def start(self):
        self.x = np.concatenate([self.q0, self.qd0])  # finite: check_parameters

    def compute_outputs(self):
        x = self.x if self.initialized else np.concatenate([self.q0, self.qd0])
        self.q[:] = x[:4]
        self.qd[:] = x[4:]

    def derivatives(self):
        return scara.rhs(self.x, self.tau, self.p)

    def step(self, t, h):
        tau, p = self.tau.copy(), self.p
        self.x = rk4(lambda x: scara.rhs(x, tau, p), self.x, h, substeps(h, self.max_substep))
