"""Oscillator: an undamped mass on a spring, stepped exactly (a plain pythonfmu unit, no varload).

m x'' = -k x + F with F held over the step: x - F/k turns on the ellipse of frequency
w = sqrt(k / m), so doStep is the closed-form solution and a run equals x(t) to rounding.
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Oscillator(Fmi2Slave):
    author = "varload examples"
    description = "undamped mass-spring oscillator, exact step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k, self.m, self.x0, self.F = 1.0, 1.0, 1.0, 0.0
        self.x, self.v = self.x0, 0.0
        for name, causality, variability in (
            ("k", Fmi2Causality.parameter, Fmi2Variability.tunable),
            ("m", Fmi2Causality.parameter, Fmi2Variability.tunable),
            ("x0", Fmi2Causality.parameter, Fmi2Variability.fixed),
            ("F", Fmi2Causality.input, Fmi2Variability.continuous),
            ("x", Fmi2Causality.output, Fmi2Variability.continuous),
            ("v", Fmi2Causality.output, Fmi2Variability.continuous),
        ):
            self.register_variable(Real(name, causality=causality, variability=variability))

    def exit_initialization_mode(self):
        self.x, self.v = self.x0, 0.0

    def do_step(self, current_time, step_size):
        if not (self.k > 0 and self.m > 0):
            return False  # pythonfmu: fmi2Error
        w = math.sqrt(self.k / self.m)
        xe = self.F / self.k
        c, s = math.cos(w * step_size), math.sin(w * step_size)
        self.x, self.v = xe + (self.x - xe) * c + self.v / w * s, -(self.x - xe) * w * s + self.v * c
        return True
