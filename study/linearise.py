"""The design's set-point linearisation from the native units' exact Jacobians (``varload linearise``).

``controllers.prefilter.linearize`` linearises the Python closed loop by central differences.
Here the same loop -- the plant at a vertex, the feedback at p0 given the position reference
only -- is linearised from the Model Exchange FMUs: each unit's directional derivatives at the
equilibrium (found by the design's own solve), coupled by the SSP system's connections
(``cosim.linearise.couple``). The two agree to the central differences' error (~1e-10).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from varload.controllers.prefilter.linearize import linearize
from varload.controllers.systems import CONTROLS
from varload.cosim.linearise import MeInstance, couple
from varload.machines import MACHINES

from .systems import SYSTEMS, vertex_parameters


def fmu_linearisation(machine: str, native_dir: Path, p, operating_point) -> tuple:
    """((A, B, C) from the FMUs, the Python loop's LinearLoop) at plant parameters ``p``."""
    system = SYSTEMS[f"{machine}_nominal"]
    control = CONTROLS[machine]
    model = control.model_loop(p, control.feedback(), operating_point)
    python = linearize(model, operating_point)
    plant = MeInstance(
        Path(native_dir) / f"{system.components['plant']}.fmu", vertex_parameters(system.name, p)["plant"]
    )
    feedback = MeInstance(Path(native_dir) / f"{system.components['feedback']}.fmu", {})
    try:
        links = [c for c in system.connections if c[0] != "reference" and c[2] != "reference"]
        from_reference = [b_in for a, _, b, b_in in system.connections if a == "reference" and b == "feedback"]
        position = [
            ("feedback", b_in)
            for a, a_out, b, b_in in system.connections
            if a == "reference" and a_out.startswith("y[")
        ]
        nx = len(plant.states)
        plant.set(dict(zip(plant.states, python.z_eq[:nx])))
        if feedback.states:
            feedback.set(dict(zip(feedback.states, python.z_eq[nx:])))
        held = {name: 0.0 for name in from_reference}  # the reference's derivatives: 0 at a set point
        held.update({name: y for (_, name), y in zip(position, python.ybar_eq)})
        feedback.set(held)
        units = {"plant": plant, "feedback": feedback}
        for _ in range(2):  # propagate the connected values (no algebraic loop: two passes)
            for a, a_out, b, b_in in links:
                units[b].set({b_in: units[a].get([a_out])[0]})
        outputs = [("plant", o) for o in MACHINES[machine].outputs]
        A, B, C, _ = couple({n: u.jacobian() for n, u in units.items()}, links, position, outputs)
    finally:
        plant.free()
        feedback.free()
    return (A, B, C), python


def compare(machine: str, native_dir: Path, vertices: list, operating_point) -> float:
    """The largest |FMU - Python| entry of A, B, C over ``vertices``, relative to max(1, |entry|)."""
    worst = 0.0
    for p in vertices:
        (A, B, C), python = fmu_linearisation(machine, native_dir, p, operating_point)
        for ours, theirs in ((A, python.A), (B, python.B), (C, python.C)):
            worst = max(worst, float(np.max(np.abs(ours - theirs) / np.maximum(1.0, np.abs(theirs)))))
    return worst
