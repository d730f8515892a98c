"""ScaraFeedback FMU: computed-torque linearisation + eq 5 of ``controllers.scara``."""

import numpy as np
from pythonfmu import Boolean

from varload.controllers.scara import ScaraFeedback as ComputedTorque
from varload.fmus.base import VarloadSlave, feedforward_rows
from varload.fmus.bounds import POSITIVE
from varload.fmus.config import machine_values
from varload.fmus.scara_parameters import JOINTS, Q_UNITS, QD_UNITS, declare_scara_parameters, scara_params
from varload.fmus.si_units import joint_unit
from varload.plants.scara import ScaraParams

SIGNALS = ("q", "qd", "yr", "yr_d", "yr_dd")
FEEDFORWARD = (
    "use the reference derivatives (flat feed-forward, eq 5); false: treat them as 0, "
    "the error wiring of eqs 8-11 where the pre-filter output is the only reference"
)
REF_UNITS = {"yr": Q_UNITS, "yr_d": QD_UNITS, "yr_dd": [joint_unit(i, "rad/s2", "m/s2") for i in JOINTS]}


def torque_dependencies() -> list[tuple[str, ...]]:
    """tau_i reads the signals of the joints that H0 couples to joint i: joint 3 (D3j = 0)
    only its own; joints 1, 2, 4 those of 1, 2 and 4 (the Coriolis terms need q2, qd1, qd2)."""
    coupled = {1: (1, 2, 4), 2: (1, 2, 4), 3: (3,), 4: (1, 2, 4)}
    return [tuple(f"{s}[{j}]" for s in SIGNALS for j in coupled[i]) for i in JOINTS]


class ScaraFeedback(VarloadSlave):
    """tau = H0(q) v + C0 qd + B0 + G0 with v of eq 5, at the nominal parameters p0."""

    description = (
        "Computed-torque exact linearisation of the SCARA at nominal parameters with the "
        "tracking law of eq 5 (v = yr_dd + lambda1 (yr_d - qd) + lambda2 (yr - q)); "
        "feedthrough: tau is computed from the current inputs"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        values = machine_values(self.resources)  # a machine file's p0, {} for Table 1's
        declare_scara_parameters(self, tunable_uncertain=False, p=ScaraParams(**values.get("parameters", {})))
        default = ComputedTorque()
        # > 0: s^2 + lambda1 s + lambda2 is Hurwitz exactly then
        self.parameter_vector("lambda1", default.lambda1, "1/s", "tracking gain lambda1 of joint", bound=POSITIVE)
        self.parameter_vector("lambda2", default.lambda2, "1/s2", "tracking gain lambda2 of joint", bound=POSITIVE)
        self.parameter("feedforward", True, None, FEEDFORWARD, kind=Boolean)
        self.input_vector("q_in", [f"q[{i}]" for i in JOINTS], Q_UNITS, "measured joint position")
        self.input_vector("qd_in", [f"qd[{i}]" for i in JOINTS], QD_UNITS, "measured joint velocity")
        for sig in ("yr", "yr_d", "yr_dd"):
            self.input_vector(
                sig,
                [f"{sig}[{i}]" for i in JOINTS],
                REF_UNITS[sig],
                {"yr": "reference", "yr_d": "reference velocity", "yr_dd": "reference acceleration"}[sig],
            )
        self.output_vector(
            "tau",
            [f"tau[{i}]" for i in JOINTS],
            [joint_unit(i, "N.m", "N") for i in JOINTS],
            "actuator torque (force for the slide)",
            depends=torque_dependencies(),
        )

    def configure(self):
        self.check_parameters()
        self.fb = ComputedTorque(scara_params(self), lambda1=self.lambda1.copy(), lambda2=self.lambda2.copy())

    def compute_outputs(self):
        ref = feedforward_rows(np.vstack([self.yr, self.yr_d, self.yr_dd]), self.feedforward)
        self.tau[:] = self.fb.torque(self.q_in, self.qd_in, ref)
