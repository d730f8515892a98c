"""Reference FMU: step, step through M(s), sinusoid, or sinusoid from the nominal start, with derivatives.

Wraps ``controllers.reference``. The size (channels, derivative order) and the defaults come
from ``unit_config.json`` written by the build (ScaraReference: 4 channels, derivatives up to
2; CraneReference: 2 channels, up to 4). Outputs at a communication point t are r(t); a step
time within 1e-9 s of t counts as reached, so a step at t = 1 s lands on the grid point 1.0
whether the host's time is 1.0 or 0.9999999999999999.
"""

import numpy as np
from pythonfmu import Integer

from varload.controllers.reference import ModelStep, NominalStart, Sinusoid, Step
from varload.fmus.base import VarloadSlave
from varload.fmus.bounds import POSITIVE, Bound
from varload.fmus.config import read_config
from varload.machines import DERIVATIVE_SUFFIX, ReferenceKind
from varload.plants import ParameterError, ops

KINDS = {int(k): k.text for k in ReferenceKind}
SUFFIX = DERIVATIVE_SUFFIX
SNAP = 1e-9  # s


class Reference(VarloadSlave):
    """Reference trajectory y_r and its derivatives."""

    enumerations = {"kind": KINDS}  # the native build traces each kind (its C switches on it)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        cfg = read_config(self.resources)
        self.modelName = cfg["model_name"]
        n, self.order = len(cfg["amplitude"]), int(cfg["order"])
        self.description = (
            f"Reference for the {cfg['system']}: {n} channels with derivatives up to "
            f"order {self.order}; kind 0 = step, 1 = step through M(s), 2 = sinusoid, "
            "3 = sinusoid from rest as the nominal loop follows it"
        )
        units = cfg["units"]  # per channel, position unit; derivatives get /s^k
        self.parameter(
            "kind",
            int(cfg["kind"]),
            None,
            "; ".join(f"{k} = {v}" for k, v in KINDS.items()),
            kind=Integer,
            bound=Bound(min(KINDS), max(KINDS)),
        )
        self.parameter_vector("amplitude", cfg["amplitude"], units, "step target or sine amplitude of channel")
        self.parameter_vector("initial", cfg.get("initial", [0.0] * n), units, "value before the step, channel")
        self.parameter("t_step", cfg.get("t_step", 1.0), "s", "time of the step")
        # M(s) of eq 20 is a stable second-order model for omega_m > 0 and xi_m > 0
        self.parameter("omega_m", cfg.get("omega_m", 2.0), "rad/s", "natural frequency of M(s), eq 20", bound=POSITIVE)
        self.parameter("xi_m", cfg.get("xi_m", 0.8), "1", "damping of M(s), eq 20", bound=POSITIVE)
        self.parameter_vector("offset", cfg.get("offset", [0.0] * n), units, "sine offset of channel")
        self.parameter_vector("omega", cfg.get("omega", [1.0] * n), "rad/s", "sine frequency of channel")
        self.parameter_vector("phase", cfg.get("phase", [0.0] * n), "rad", "sine phase of channel")
        # kind 3: the feedback's error-polynomial coefficients (must equal the feedback's lambda)
        lam = np.asarray(cfg["lambda"], dtype=float)  # (n, order)
        self.parameter_vector(
            "lam",
            lam.reshape(-1),
            None,
            "tracking-law coefficient lambda[channel, k] of e^(k) that kind 3 assumes (the feedback's)",
            names=[f"lambda[{i + 1},{k}]" for i in range(n) for k in range(self.order)],
            bound=POSITIVE,
        )  # the feedback's gains: > 0 (Hurwitz)
        self._attrs = []
        for k in range(self.order + 1):
            attr = f"out{k}"
            ku = [u if k == 0 else f"{u}/s" if k == 1 else f"{u}/s{k}" for u in units]
            self.output_vector(
                attr,
                [f"y{SUFFIX[k]}[{i + 1}]" for i in range(n)],
                ku,
                "reference" if k == 0 else f"derivative {k} of the reference",
            )
            self._attrs.append(attr)

    def configure(self):
        kind = int(self.kind)
        if kind not in KINDS:  # first, as the native unit's switch on kind; shown as its C shows a value
            raise ParameterError(f"parameter kind = {float(kind)!r}: expected one of {KINDS}")
        self.check_parameters()
        if kind == 0:
            self.ref = Step(self.amplitude.copy(), t_step=self.t_step, initial=self.initial.copy())
        elif kind == 1:
            self.ref = ModelStep(
                self.amplitude.copy(),
                t_step=self.t_step,
                omega_m=self.omega_m,
                xi_m=self.xi_m,
                initial=self.initial.copy(),
            )
        elif kind in (2, 3):
            self.ref = Sinusoid(self.offset.copy(), self.amplitude.copy(), self.omega.copy(), self.phase.copy())
            if kind == 3:  # from rest at the sinusoid's start position
                n = self.ref.n
                y0 = np.zeros((self.order, n), dtype=self.ref.offset.dtype)
                y0[0] = self.ref.evaluate(0.0, 0)[0]
                self.ref = NominalStart(self.ref, self.lam.reshape(n, self.order), y0)

    def event_times(self):
        return tuple(self.ref.breakpoints)  # the step's time: the outputs (or their derivatives) jump

    def compute_outputs(self):
        t = self.time
        for b in self.ref.breakpoints:
            t = ops.select(abs(t - b) <= SNAP, ops.select(t >= b, t, b), t)
        values = self.ref.evaluate(t, self.order)
        for k, attr in enumerate(self._attrs):
            getattr(self, attr)[:] = values[k]
