"""Each system's controllers declared once: what the design, the study's continuous check and
``varload linearise`` read about how a machine of ``machines.MACHINES`` is controlled.

``CONTROLS["scara"]``: the computed-torque feedback (section 3.1), its monolithic closed loop,
the model loop the design linearises, G0 of eq 7 and the design's weights. ``CONTROLS["crane"]``:
the same for the flatness-based feedback (section 4.1). A third machine adds one ``Control``
here beside its ``machines.Machine``. ``control_for(machine)`` gives the same control of another
machine of that name (a machine file's, ``machines.file``): its feedback at that machine's p0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

from varload.machines import MACHINES, Machine, resolve

from .closed_loop import ClosedLoop, crane_loop, scara_loop
from .crane import CraneFeedback
from .prefilter.linearize import LoopModel, crane_model_loop, scara_model_loop
from .reference import ModelStep, NominalStart, Step, crane_sinusoid
from .scara import ScaraFeedback


@dataclass(frozen=True)
class Control:
    """How one machine is controlled."""

    machine: Machine
    feedback: type  # the linearising feedback (nominal p0 by default)
    loop: Callable[..., ClosedLoop]  # the monolithic closed loop (controllers.closed_loop)
    model_loop: Callable[..., LoopModel]  # (p, feedback, y*) -> the loop the design linearises
    gains: Callable[[object], list]  # feedback -> per channel (numerator, denominator) of G0, eq 7
    weights: Callable[[Machine, str, bool], object]  # (machine, wiring, paper_cover) -> the design's Weights
    # (machine, feedback) -> the reference of the additive wiring's monolithic loop (the Reference unit's kind)
    additive_reference: Callable[[Machine, object], object]
    # (machine, feedback) -> the reference of the loop without K (the paper's reference as a signal)
    reference: Callable[[Machine, object], object]

    @property
    def name(self) -> str:
        return self.machine.name

    def nominal_feedback(self):
        """The feedback at the machine's nominal parameters p0, with its default gains."""
        return self.feedback(self.machine.base())

    def G0(self, feedback=None) -> list:
        """G0 of eq 7 per channel (python-control), from the feedback's default gains."""
        import control as ct  # python-control's imports are slow: not in every process

        return [ct.tf(num, den) for num, den in self.gains(self.nominal_feedback() if feedback is None else feedback)]

    def design_weights(self, wiring: str, paper_cover: bool = False):
        """The weights the design uses in ``wiring`` (controllers/prefilter/weights.py)."""
        return self.weights(self.machine, wiring, paper_cover)

    def vertex_loops(self, params, operating_point) -> list:
        """The set-point linearised closed loops (``LinearLoop``) at each parameter object."""
        from .prefilter.linearize import linearize

        fb = self.nominal_feedback()
        return [linearize(self.model_loop(p, fb, operating_point), operating_point) for p in params]

    def nominal_loop(self, prefilter=None, additive: bool | None = None) -> ClosedLoop:
        """The monolithic loop at the nominal vertex: without K (``prefilter`` None) on the
        machine's reference, or with K in the additive wiring on its additive reference;
        ``additive`` True without K: that wiring's reference with K disabled."""
        fb = self.nominal_feedback()
        additive = prefilter is not None if additive is None else additive
        ref = (self.additive_reference if additive else self.reference)(self.machine, fb)
        return self.loop(
            self.machine.base(),
            feedback=fb,
            prefilter=prefilter,
            wiring="additive",
            reference=ref,
            y0=self.machine.start_output(),
        )


def control_for(machine: str | Machine) -> Control:
    """The control of ``machine`` (a name: the paper's; a Machine, e.g. a machine file's)."""
    machine = resolve(machine)
    control = CONTROLS[machine.name]
    return control if machine is control.machine else replace(control, machine=machine)


def _scara_weights(machine, wiring, paper_cover):
    from .prefilter.weights import scara_system_weights  # python-control: imported by the design only

    return scara_system_weights(wiring, paper_cover)


def _crane_weights(machine, wiring, paper_cover):
    from .prefilter.weights import crane_system_weights

    # the additive We peaks at the machine's reference frequency (eq 36's 2 rad/s for the paper's)
    return crane_system_weights(wiring, paper_cover, omega_r=machine.reference_omega)


def _crane_start(machine):
    """y and its derivatives 1..3 of a crane at rest where the machine's reference starts."""
    return [list(machine.start_output()), [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]


def _scara_gains(fb):
    return [([l2], [1.0, l1, l2]) for l1, l2 in zip(fb.lambda1, fb.lambda2)]


def _crane_gains(fb):
    return [([lam[0]], [1.0, *lam[::-1][:-1], lam[0]]) for lam in (fb.lambda_x, fb.lambda_z)]


CONTROLS = {
    "scara": Control(
        MACHINES["scara"],
        ScaraFeedback,
        scara_loop,
        scara_model_loop,
        _scara_gains,
        _scara_weights,
        lambda m, fb: ModelStep(m.reference.amplitude, m.reference.t_step),
        lambda m, fb: Step(m.reference.amplitude, t_step=m.reference.t_step),
    ),
    "crane": Control(
        MACHINES["crane"],
        CraneFeedback,
        crane_loop,
        crane_model_loop,
        _crane_gains,
        _crane_weights,
        lambda m, fb: NominalStart(crane_sinusoid(declared=m.reference), [fb.lambda_x, fb.lambda_z], _crane_start(m)),
        lambda m, fb: crane_sinusoid(declared=m.reference),
    ),
}
