"""Each system's controllers declared once: what the design, the study's continuous check and
``varload linearise`` read about how a machine of ``machines.MACHINES`` is controlled.

``CONTROLS["scara"]``: the computed-torque feedback (section 3.1), its monolithic closed loop,
the model loop the design linearises, G0 of eq 7 and the design's weights. ``CONTROLS["crane"]``:
the same for the flatness-based feedback (section 4.1). A third machine adds one ``Control``
here beside its ``machines.Machine``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from varload.machines import MACHINES, Machine

from .closed_loop import ClosedLoop, crane_loop, scara_loop
from .crane import CraneFeedback
from .prefilter.linearize import LoopModel, crane_model_loop, scara_model_loop
from .reference import ModelStep, NominalStart, crane_sinusoid
from .scara import ScaraFeedback


@dataclass(frozen=True)
class Control:
    """How one machine is controlled."""

    machine: Machine
    feedback: type  # the linearising feedback (nominal p0 by default)
    loop: Callable[..., ClosedLoop]  # the monolithic closed loop (controllers.closed_loop)
    model_loop: Callable[..., LoopModel]  # (p, feedback, y*) -> the loop the design linearises
    gains: Callable[[object], list]  # feedback -> per channel (numerator, denominator) of G0, eq 7
    weights: Callable[[str, bool], object]  # (wiring, paper_cover) -> the design's Weights
    # feedback -> the reference of the additive wiring's monolithic loop (the Reference unit's kind)
    additive_reference: Callable[[object], object]

    @property
    def name(self) -> str:
        return self.machine.name

    def G0(self, feedback=None) -> list:
        """G0 of eq 7 per channel (python-control), from the feedback's default gains."""
        import control as ct  # python-control's imports are slow: not in every process

        return [ct.tf(num, den) for num, den in self.gains(self.feedback() if feedback is None else feedback)]

    def design_weights(self, wiring: str, paper_cover: bool = False):
        """The weights the design uses in ``wiring`` (controllers/prefilter/weights.py)."""
        return self.weights(wiring, paper_cover)

    def vertex_loops(self, params, operating_point) -> list:
        """The set-point linearised closed loops (``LinearLoop``) at each parameter object."""
        from .prefilter.linearize import linearize

        fb = self.feedback()
        return [linearize(self.model_loop(p, fb, operating_point), operating_point) for p in params]


def _scara_weights(wiring, paper_cover):
    from .prefilter.weights import scara_system_weights  # python-control: imported by the design only

    return scara_system_weights(wiring, paper_cover)


def _crane_weights(wiring, paper_cover):
    from .prefilter.weights import crane_system_weights

    return crane_system_weights(wiring, paper_cover)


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
        lambda fb: ModelStep(MACHINES["scara"].reference.amplitude, MACHINES["scara"].reference.t_step),
    ),
    "crane": Control(
        MACHINES["crane"],
        CraneFeedback,
        crane_loop,
        crane_model_loop,
        _crane_gains,
        _crane_weights,
        lambda fb: NominalStart(crane_sinusoid(), [fb.lambda_x, fb.lambda_z], [[0.0, 2.0], [0, 0], [0, 0], [0, 0]]),
    ),
}
