"""Each system of the paper declared once: what the units, the SSP systems, the design, the
study and the benchmarks read about it (issue 18). Plain data over ``plants``; nothing here
computes a model.

``MACHINES["scara"]``, ``MACHINES["crane"]``: the tracked outputs, the reference model M(s) of
eq 20 (omega_m = 2 rad/s for the SCARA, 0.5 for the crane, xi_m = 0.8), the derivatives of the
reference the feedback reads, the units that integrate (their RK4 substep follows the study's
step), the settling window of the claims and the horizon, the Reference unit's kind per wiring
and the design's operating point. ``WIRINGS``: the two ways K sits in the loop. Changing
omega_m is one edit here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DERIVATIVE_SUFFIX = ("", "_d", "_dd", "_d3", "_d4")  # FMI names y, y_d, ... of a reference's derivatives
SCARA_STEP = (1.0, 1.0, 0.1, 1.0)  # SCARA step amplitudes at t = 1 s: rad, rad, m, rad (not in the paper)
CRANE_STATES = (("R", "m", "cart position"), ("L", "m", "rope length"),
                ("theta", "rad", "rope angle from the vertical"), ("Rd", "m/s", "cart velocity"),
                ("Ld", "m/s", "rope length rate"), ("thetad", "rad/s", "rope angle rate"))


@dataclass(frozen=True)
class ReferenceModel:
    """M(s) = omega_m^2 / (s^2 + 2 xi_m omega_m s + omega_m^2), eq 20."""

    omega_m: float
    xi_m: float = 0.8

    def companion(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of M's state [y, y'] driven by the reference: y'' = -w^2 y - 2 xi w y' + w^2 r."""
        w, xi = self.omega_m, self.xi_m
        return np.array([[0.0, 1.0], [-w * w, -2.0 * xi * w]]), np.array([0.0, w * w])

    def transfer_function(self):
        """M(s) as a python-control TransferFunction (imported here: the FMUs do not need it)."""
        import control as ct

        w, xi = self.omega_m, self.xi_m
        return ct.tf([w * w], [1.0, 2.0 * xi * w, w * w])


@dataclass(frozen=True)
class Wiring:
    """How the pre-filter K sits in the loop (design.md 3): u = r + K (r - y) (``additive``) or
    u = K (r - y), and whether the feedback uses the reference's derivatives (``feedforward``)."""

    name: str
    additive: bool
    feedforward: bool


# the error wiring is the paper's eqs 8-11; additive is the default of both systems (the nominal
# loop tracks its reference exactly, so K sees only the parameter mismatch)
WIRINGS = {"error": Wiring("error", additive=False, feedforward=False),
           "additive": Wiring("additive", additive=True, feedforward=True)}
DEFAULT_WIRING = "additive"


@dataclass(frozen=True)
class Machine:
    """What the project declares once about one system."""

    name: str
    outputs: tuple[str, ...]  # FMI names of the tracked plant outputs (the flat / joint outputs)
    output_units: tuple[str, ...]  # their units (the Reference's and the PreFilter's channels)
    reference_order: int  # the feedback reads the reference and its derivatives 1..order
    model: ReferenceModel  # M(s) of eq 20
    integrating: tuple[str, ...]  # SSP units with an RK4 max_substep (set to the study's step)
    settle: float  # s: the claims' settling window (after the SCARA step / the crane's start-up)
    stop_time: float  # s: the study's horizon
    # the Reference unit's kind without K (None) and per wiring: 0 step, 1 step through M(s),
    # 2 sinusoid (eq 36), 3 eq 36 as the nominal loop follows it from rest (fmus/varload_reference.py)
    reference_kind: dict
    operating_point: dict  # per wiring: y* of the design's set-point linearisation
    reference_omega: float | None = None  # rad/s: the frequency of the paper's reference (eq 36)


MACHINES = {
    "scara": Machine("scara", tuple(f"q[{i}]" for i in range(1, 5)), ("rad", "rad", "m", "rad"), 2,
                     ReferenceModel(2.0), ("plant",),
                     settle=3.0, stop_time=10.0, reference_kind={None: 0, "error": 0, "additive": 1},
                     operating_point={"error": (0.0, math.pi / 2, 0.1, 0.0), "additive": (0.0, math.pi / 2, 0.1, 0.0)}),
    # the crane's additive design at the mean position of eq 36's load path (0, 3) m, where K
    # works; the paper's (error wiring) at the idle load (0, 2) m
    "crane": Machine("crane", ("xm", "zm"), ("m", "m"), 4, ReferenceModel(0.5), ("plant", "feedback"),
                     settle=5.0, stop_time=20.0, reference_kind={None: 2, "error": 2, "additive": 3},
                     operating_point={"error": (0.0, 2.0), "additive": (0.0, 3.0)}, reference_omega=2.0),
}


def fmi_name(parameter: str) -> str:
    """A parameter's FMI name: the SCARA's Fv1 .. Fv4 are the structured Fv[1] .. Fv[4]."""
    return f"Fv[{parameter[2:]}]" if parameter.startswith("Fv") and parameter[2:].isdigit() else parameter


def parameter_name(fmi: str) -> str:
    """The inverse of ``fmi_name``: Fv[2] -> Fv2."""
    return f"Fv{fmi[3:-1]}" if fmi.startswith("Fv[") and fmi.endswith("]") else fmi
