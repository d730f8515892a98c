"""Each system of the paper declared once: what the units, the SSP systems, the design, the
study and the benchmarks read about it. Data over ``plants`` plus what follows from the data
alone (the grid, the paper's reference as a signal); nothing here integrates a model. What a
system needs from the controllers (its feedback, loops and weights) is declared once more, one
layer up, in ``controllers.systems``.

``MACHINES["scara"]``, ``MACHINES["crane"]``: the plant's parameters class and uncertainty box
(Tables 1 and 2), the design grid, the tracked outputs, the reference model M(s) of eq 20
(omega_m = 2 rad/s for the SCARA, 0.5 for the crane, xi_m = 0.8), the paper's reference (the
SCARA's steps, the crane's eq 36), the units that integrate (their RK4 substep follows the
study's step), the settling window of the claims and the horizon, the Reference unit's kind per
wiring, the design's operating point, the paper's RS index and the figures' axes. ``WIRINGS``:
the two ways K sits in the loop. Changing omega_m is one edit here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import numpy as np

from varload.plants import crane, scara
from varload.plants.crane import CraneParams
from varload.plants.scara import ScaraParams

from .grid import Grid, crane_grid, scara_grid

DERIVATIVE_SUFFIX = ("", "_d", "_dd", "_d3", "_d4")  # FMI names y, y_d, ... of a reference's derivatives
SCARA_STEP = (1.0, 1.0, 0.1, 1.0)  # SCARA step amplitudes at t = 1 s: rad, rad, m, rad (not in the paper)
CRANE_STATES = (
    ("R", "m", "cart position"),
    ("L", "m", "rope length"),
    ("theta", "rad", "rope angle from the vertical"),
    ("Rd", "m/s", "cart velocity"),
    ("Ld", "m/s", "rope length rate"),
    ("thetad", "rad/s", "rope angle rate"),
)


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


class ReferenceKind(IntEnum):
    """The Reference unit's ``kind`` (fmus/varload_reference.py, controllers/reference.py)."""

    STEP = 0  # a step at t_step
    MODEL_STEP = 1  # the step through M(s) of eq 20
    SINUSOID = 2  # eq 36
    NOMINAL_START = 3  # eq 36 as the nominal loop follows it from rest (minus the lambda dynamics' free error)

    @property
    def text(self) -> str:
        return {
            0: "step",
            1: "step through M(s)",
            2: "sinusoid",
            3: "sinusoid as the nominal loop follows it from rest (minus the free error of the lambda dynamics)",
        }[self]


@dataclass(frozen=True)
class StepReference:
    """The paper's SCARA reference: steps of ``amplitude`` per output at ``t_step``."""

    amplitude: tuple[float, ...]
    t_step: float = 1.0

    def at(self, t: np.ndarray) -> np.ndarray:
        """The reference at the sample times, shape (len(t), outputs)."""
        return np.where(t[:, None] >= self.t_step, np.asarray(self.amplitude)[None], 0.0)


@dataclass(frozen=True)
class SineReference:
    """The paper's crane reference (eq 36): offset + amplitude sin(omega t + phase) per output."""

    offset: tuple[float, ...]
    amplitude: tuple[float, ...]
    omega: tuple[float, ...]
    phase: tuple[float, ...]

    def at(self, t: np.ndarray) -> np.ndarray:
        """The reference at the sample times, shape (len(t), outputs)."""
        a, w, ph, off = (np.asarray(v, dtype=float) for v in (self.amplitude, self.omega, self.phase, self.offset))
        return a * np.sin(np.asarray(t, dtype=float)[:, None] * w + ph) + off


@dataclass(frozen=True)
class Wiring:
    """How the pre-filter K sits in the loop (docs/design.md): u = r + K (r - y) (``additive``) or
    u = K (r - y), and whether the feedback uses the reference's derivatives (``feedforward``)."""

    name: str
    additive: bool
    feedforward: bool


# the error wiring is the paper's eqs 8-11; additive is the default of both systems (the nominal
# loop tracks its reference exactly, so K sees only the parameter mismatch)
WIRINGS = {
    "error": Wiring("error", additive=False, feedforward=False),
    "additive": Wiring("additive", additive=True, feedforward=True),
}
DEFAULT_WIRING = "additive"


@dataclass(frozen=True)
class Machine:
    """What the project declares once about one system (the plant's side; its controllers'
    side is ``controllers.systems.CONTROLS[name]``)."""

    name: str
    params: type  # the plant's parameters class (nominal values by default)
    uncertain: tuple  # plants.common.UncertainParameter per uncertain parameter (Table 1 / 2)
    grid: Callable[[], Grid]  # the design grid of 50 vertices (machines/grid.py)
    outputs: tuple[str, ...]  # FMI names of the tracked plant outputs (the flat / joint outputs)
    output_units: tuple[str, ...]  # their units (the Reference's and the PreFilter's channels)
    reference_order: int  # the feedback reads the reference and its derivatives 1..order
    model: ReferenceModel  # M(s) of eq 20
    reference: StepReference | SineReference  # the paper's reference, the claims' target
    integrating: tuple[str, ...]  # SSP units with an RK4 max_substep (set to the study's step)
    settle: float  # s: the claims' settling window (after the SCARA step / the crane's start-up)
    stop_time: float  # s: the study's horizon
    quick_stop_time: float  # s: the horizon of ``varload reproduce --quick``
    # the Reference unit's kind without K (None) and per wiring
    reference_kind: dict[str | None, ReferenceKind]
    operating_point: dict  # per wiring: y* of the design's set-point linearisation
    paper_cover: dict  # per wiring: whether the design uses the printed W1, W2 (else fitted by the cover)
    paper_rs_index: float  # ||W2 G0 K So W1||_inf as the paper prints it (section 3.3 / 4.3)
    record: tuple[str, ...]  # what the study records beyond the tracked outputs
    axes: tuple[str, ...]  # the two parameters the figures and the representative vertices use
    stem: str  # the units' model-name stem (ScaraPlant, ScaraFeedback, ...)
    # parameters that the representative corners hold at the same relative bound as axes[1]
    same_bound: tuple[str, ...] = ()
    paper_figures: tuple = ()  # (file stem, ((column, label), ...)) per figure like the paper's
    # every vertex of the grid studies: (file stem, title, ((column, label, reference column or None), ...))
    vertex_figures: tuple = ()
    colormap: str = "viridis"  # the vertices' colour, by the value of axes[0]
    # (parameter, value) pairs that differ from the parameters class's defaults (a machine file's [nominal])
    nominal_values: tuple[tuple[str, float], ...] = ()
    file: object = None  # the machines.file.MachineFile this machine was read from; None: the paper's

    @property
    def reference_omega(self) -> float | None:
        """rad/s: the one frequency of a sinusoidal reference (eq 36), None for a step."""
        omega = set(getattr(self.reference, "omega", ()))
        return omega.pop() if len(omega) == 1 else None

    def base(self):
        """The nominal parameters (the fixed ones of the tables, the uncertain at their nominal;
        a machine file's values where it gives them)."""
        return self.params(**dict(self.nominal_values))

    def start_output(self) -> np.ndarray:
        """The tracked outputs where the plant starts at rest: the reference at t = 0 (the
        SCARA's joints before the step, the crane's load where eq 36 starts, (0, 2) m)."""
        return self.reference.at(np.zeros(1))[0]

    @property
    def label(self) -> str:
        """The machine as the report names it: ``scara``, or ``scara (arm.toml)`` from a file."""
        return self.name if self.file is None else f"{self.name} ({Path(self.file.path).name})"

    def at(self, names, row):
        """The parameters object with ``names`` set to ``row`` (a vertex)."""
        return self.base().with_values(**dict(zip(names, row)))

    def nominal(self, name: str) -> float:
        """The nominal value of the uncertain parameter ``name``."""
        return next(u.nominal for u in self.uncertain if u.name == name)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of the uncertainty box."""
        return np.array([u.low for u in self.uncertain]), np.array([u.high for u in self.uncertain])

    @property
    def steps(self) -> bool:
        """Whether the reference settles to constants (a step: an end offset is a claim) or moves
        on (a sinusoid: its mean error, the bias, is reported)."""
        return isinstance(self.reference, StepReference)

    def target(self, t: np.ndarray) -> np.ndarray:
        """The paper's reference at the sample times, shape (len(t), outputs)."""
        return self.reference.at(t)


_SCARA_OUT = tuple(f"q[{i}]" for i in range(1, 5))
CRANE_OMEGA = 2.0  # rad/s: omega_x = omega_z of eq 36
# eq 36, starting from the idle load position (0, 2) m
CRANE_REFERENCE = SineReference(
    offset=(0.0, 3.0), amplitude=(1.0, 1.0), omega=(CRANE_OMEGA, CRANE_OMEGA), phase=(0.0, -math.pi / 2.0)
)
MACHINES = {
    "scara": Machine(
        "scara",
        ScaraParams,
        scara.UNCERTAIN,
        scara_grid,
        _SCARA_OUT,
        ("rad", "rad", "m", "rad"),
        2,
        ReferenceModel(2.0),
        StepReference(SCARA_STEP, 1.0),
        ("plant",),
        settle=3.0,
        stop_time=10.0,
        quick_stop_time=4.0,
        reference_kind={None: ReferenceKind.STEP, "error": ReferenceKind.STEP, "additive": ReferenceKind.MODEL_STEP},
        operating_point={"error": (0.0, math.pi / 2, 0.1, 0.0), "additive": (0.0, math.pi / 2, 0.1, 0.0)},
        # error wiring: the printed W1, W2 of eq 19 cover our grid (cover index 0.988)
        paper_cover={"error": True, "additive": False},
        paper_rs_index=0.5025,
        record=tuple(f"reference.y[{i}]" for i in range(1, 5)),
        axes=("m4", "Fv1"),
        same_bound=("Fv1", "Fv2", "Fv3", "Fv4"),
        paper_figures=(
            (
                "fig4_5_scara",
                tuple((f"plant.q[{j}]", f"q{j} ({u})") for j, u in zip(range(1, 5), ("rad", "rad", "m", "rad"))),
            ),
        ),
        vertex_figures=(
            (
                "scara_joints",
                "SCARA joint trajectories at every vertex (paper Figs. 4 and 5)",
                tuple((f"plant.q[{j}]", f"q{j} ({u})", None) for j, u in zip(range(1, 5), ("rad", "rad", "m", "rad"))),
            ),
        ),
        stem="Scara",
    ),
    # the crane's additive design at the mean position of eq 36's load path (0, 3) m, where K
    # works; the paper's (error wiring) at the idle load (0, 2) m
    "crane": Machine(
        "crane",
        CraneParams,
        crane.UNCERTAIN,
        crane_grid,
        ("xm", "zm"),
        ("m", "m"),
        4,
        ReferenceModel(0.5),
        CRANE_REFERENCE,
        ("plant", "feedback"),
        settle=5.0,
        stop_time=20.0,
        quick_stop_time=8.0,
        reference_kind={
            None: ReferenceKind.SINUSOID,
            "error": ReferenceKind.SINUSOID,
            "additive": ReferenceKind.NOMINAL_START,
        },
        operating_point={"error": (0.0, 2.0), "additive": (0.0, 3.0)},
        # the crane's printed eq 34 does not cover our grid (index 20): fitted in both wirings
        paper_cover={"error": False, "additive": False},
        paper_rs_index=0.2021,
        record=("plant.theta", "feedback.F", "feedback.T", "reference.y[1]", "reference.y[2]"),
        axes=("m", "M"),
        paper_figures=(
            ("fig8_crane_zm", (("plant.zm", "zm (m)"),)),
            ("fig9_crane_xm", (("plant.xm", "xm (m)"),)),
            ("fig10_crane_theta", (("plant.theta", "theta (rad)"),)),
            ("fig11_crane_T", (("feedback.T", "T (N)"),)),
            ("fig12_crane_F", (("feedback.F", "F (N)"),)),
        ),
        vertex_figures=tuple(
            (
                f"crane_{short}",
                f"Crane {label.split(' (')[0]} at every vertex (paper Figs. 8-12)",
                ((column, label, ref),),
            )
            for short, column, label, ref in (
                ("zm", "plant.zm", "vertical load position zm (m)", "reference.y[2]"),
                ("xm", "plant.xm", "horizontal load position xm (m)", "reference.y[1]"),
                ("theta", "plant.theta", "rope angle theta (rad)", None),
                ("F", "feedback.F", "cart force F (N)", None),
                ("T", "feedback.T", "winch force T (N)", None),
            )
        ),
        colormap="plasma",
        stem="Crane",
    ),
}


def resolve(system: str | Machine) -> Machine:
    """``system`` itself when it is a Machine (e.g. from a machine file, ``machines.file``), else
    the paper's machine of that name.

    Raises
    ------
    ValueError : a name that is no machine of ``MACHINES``
    """
    if isinstance(system, Machine):
        return system
    if system not in MACHINES:
        raise ValueError(f"system {system!r}: expected one of {tuple(MACHINES)}")
    return MACHINES[system]


def fmi_name(parameter: str) -> str:
    """A parameter's FMI name: the SCARA's Fv1 .. Fv4 are the structured Fv[1] .. Fv[4]."""
    return f"Fv[{parameter[2:]}]" if parameter.startswith("Fv") and parameter[2:].isdigit() else parameter


def parameter_name(fmi: str) -> str:
    """The inverse of ``fmi_name``: Fv[2] -> Fv2."""
    return f"Fv{fmi[3:-1]}" if fmi.startswith("Fv[") and fmi.endswith("]") else fmi
