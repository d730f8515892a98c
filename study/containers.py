"""Which parameters and outputs each closed loop's container FMU shows (cosim.container builds it)."""

from __future__ import annotations

from pathlib import Path

from varload.cosim.container import STEP_SIZE, build_container
from varload.machines import MACHINES

_SCARA_PLANT = ["m4", "Fv[1]", "Fv[2]", "Fv[3]", "Fv[4]"]
EXPOSED = {  # (unit, variable) pairs; the container names them "unit.variable"
    "scara": {
        "parameters": [("plant", v) for v in _SCARA_PLANT] + [("feedback", v) for v in _SCARA_PLANT],
        "outputs": (
            [("plant", f"q[{i}]") for i in range(1, 5)]
            + [("feedback", f"tau[{i}]") for i in range(1, 5)]
            + [("reference", f"y[{i}]") for i in range(1, 5)]
        ),
    },
    "crane": {
        "parameters": [("plant", "m"), ("plant", "M"), ("feedback", "m0"), ("feedback", "M0")],
        "outputs": (
            [("plant", v) for v in ("xm", "zm", "theta", "L", "R")]
            + [("feedback", v) for v in ("F", "T")]
            + [("reference", "y[1]"), ("reference", "y[2]")]
        ),
    },
}
PREFILTER_EXPOSED = {"parameters": [("prefilter", "enabled")], "outputs": []}


def exposed(system: str, units) -> dict[str, list[tuple[str, str]]]:
    """The (unit, variable) pairs the container of ``system`` shows, given its units: the
    uncertain parameters, each integrating unit's ``max_substep`` (the study runs them at one
    RK4 substep a step) and the outputs."""
    machine = "scara" if system.startswith("scara") else "crane"
    out = {k: list(v) for k, v in EXPOSED[machine].items()}
    out["parameters"] += [(unit, "max_substep") for unit in MACHINES[machine].integrating]
    if "prefilter" in units:
        n = 4 if system.startswith("scara") else 2
        out["parameters"] += PREFILTER_EXPOSED["parameters"]
        out["outputs"] += [("prefilter", f"u[{i}]") for i in range(1, n + 1)]
    return out


def build(ssp: Path, out_dir: Path, step_size: float = STEP_SIZE) -> Path:
    """The container FMU of a packed study system (``<out_dir>/<system>.fmu``)."""
    from .systems import SYSTEMS

    return build_container(ssp, out_dir, exposed(ssp.stem, SYSTEMS[Path(ssp).stem].components), step_size)
