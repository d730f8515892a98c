"""The four closed loops (docs/design.md) as plain data: units, wiring, parameter sets.

``ssp/`` holds these as SSP 1.0 sources (written by ``python -m varload.study.systems``); ``varload build``
packs them with the FMUs into ``build/ssp/*.ssp``. ``machine_systems(machine)`` gives a machine
file's two loops (its nominal values in the .ssv files, its horizon), packed from memory.
"""

from __future__ import annotations

import sys
from dataclasses import fields
from pathlib import Path

from varload.cosim.ssp import SystemSpec, source_files
from varload.machines import CRANE_STATES as CRANE_STATE_DECL
from varload.machines import DEFAULT_WIRING as MACHINE_DEFAULT_WIRING
from varload.machines import DERIVATIVE_SUFFIX, MACHINES, Machine, fmi_name, parameter_name, resolve
from varload.machines import WIRINGS as MACHINE_WIRINGS
from varload.plants import scara

JOINTS = range(1, scara.N_JOINTS + 1)
CRANE_STATES = tuple(name for name, _, _ in CRANE_STATE_DECL)
CRANE_REF_SUFFIX = DERIVATIVE_SUFFIX


def _scara_connections(prefilter: bool):
    c = []
    for i in JOINTS:
        if prefilter:
            c += [
                ("reference", f"y[{i}]", "prefilter", f"r[{i}]"),
                ("plant", f"q[{i}]", "prefilter", f"y[{i}]"),
                ("prefilter", f"u[{i}]", "feedback", f"yr[{i}]"),
            ]
        else:
            c.append(("reference", f"y[{i}]", "feedback", f"yr[{i}]"))
        c += [
            ("reference", f"y_d[{i}]", "feedback", f"yr_d[{i}]"),
            ("reference", f"y_dd[{i}]", "feedback", f"yr_dd[{i}]"),
            ("plant", f"q[{i}]", "feedback", f"q[{i}]"),
            ("plant", f"qd[{i}]", "feedback", f"qd[{i}]"),
            ("feedback", f"tau[{i}]", "plant", f"tau[{i}]"),
        ]
    return tuple(c)


def _crane_connections(prefilter: bool):
    c = []
    for i, axis in enumerate(("x", "z"), start=1):
        if prefilter:
            c += [
                ("reference", f"y[{i}]", "prefilter", f"r[{i}]"),
                ("plant", f"{axis}m", "prefilter", f"y[{i}]"),
                ("prefilter", f"u[{i}]", "feedback", f"{axis}r"),
            ]
        else:
            c.append(("reference", f"y[{i}]", "feedback", f"{axis}r"))
        c += [("reference", f"y{d}[{i}]", "feedback", f"{axis}r{d}") for d in CRANE_REF_SUFFIX[1:]]
    c += [("plant", s, "feedback", s) for s in CRANE_STATES]
    c += [("feedback", "F", "plant", "F"), ("feedback", "T", "plant", "T")]
    return tuple(c)


def _nominal_uncertain(uncertain, rename=lambda n: n):
    return {rename(u.name): u.nominal for u in uncertain}


_fv = fmi_name  # Fv1 -> Fv[1] (FMI structured name)


def machine_of(system: str) -> str:
    """The machine of ``machines.MACHINES`` an SSP system name (``<machine>_<loop>``) belongs to."""
    machine = system.split("_")[0]
    if machine not in MACHINES:
        raise ValueError(
            f"system {system!r}: expected <machine>_nominal or <machine>_prefilter, machine one of {sorted(MACHINES)}"
        )
    return machine


def substep_overrides(system: str, h: float) -> dict[str, dict[str, float]]:
    """``max_substep = h`` for every unit of ``system`` that integrates (machines.Machine.integrating):
    one RK4 substep per communication step, as the study runs it."""
    return {unit: {"max_substep": h} for unit in MACHINES[machine_of(system)].integrating}


UNCERTAIN = {name: _nominal_uncertain(m.uncertain, _fv) for name, m in MACHINES.items()}  # FMI name -> nominal
SCARA_UNCERTAIN, CRANE_UNCERTAIN = UNCERTAIN["scara"], UNCERTAIN["crane"]


def wiring_parameters(machine: str, wiring: str) -> dict[str, dict]:
    """What a pre-filter loop of ``machine`` sets for ``wiring`` (machines.WIRINGS): the
    PreFilter's ``additive``, the feedback's ``feedforward`` and the Reference's kind."""
    w = MACHINE_WIRINGS[wiring]
    return {
        "prefilter": {"additive": w.additive},
        "feedback": {"feedforward": w.feedforward},
        "reference": {"kind": MACHINES[machine].reference_kind[wiring]},
    }


# Per wiring, what the pre-filter loops set (docs/design.md): K on the error with the feedback
# told to ignore the reference derivatives, or ybar_r = r + K (r - y) with the flat feed-forward
# (for the SCARA with r = M y_r, the Reference's kind 1; for the crane kind 3). Each wiring has
# its own design (controllers/prefilter/weights.py): the SSP's PreFilter holds the additive one.
WIRING_PARAMETERS = {f"{m}_prefilter": {w: wiring_parameters(m, w) for w in ("error", "additive")} for m in MACHINES}
DEFAULT_WIRING = {name: MACHINE_DEFAULT_WIRING for name in WIRING_PARAMETERS}


def _with_wiring(name: str, params: dict) -> dict:
    out = {k: dict(v) for k, v in params.items()}
    for unit, values in WIRING_PARAMETERS[name][DEFAULT_WIRING[name]].items():
        out.setdefault(unit, {}).update(values)
    return out


# per machine: the feedback's nominal parameters (from the plant's uncertain ones at their
# nominal), the connections and the description (without K, and what K adds)
_LOOPS = {
    "scara": (
        dict,
        _scara_connections,
        "SCARA: steps at t = 1 s through the computed-torque feedback (nominal p0) to the arm",
        ", with the H-infinity pre-filter K(s) between reference and feedback",
    ),
    "crane": (
        lambda uncertain: {"m0": uncertain["m"], "M0": uncertain["M"]},
        _crane_connections,
        "2-D crane: the sinusoid of eq 36 through the dynamic flatness-based feedback (nominal p0)",
        ", with the H-infinity pre-filter K(s)",
    ),
}


def _system(machine: str | Machine, prefilter: bool) -> SystemSpec:
    m = resolve(machine)
    nominal, connections, text, with_k = _LOOPS[m.name]
    stem = m.stem
    name = f"{m.name}_prefilter" if prefilter else f"{m.name}_nominal"
    components = {"reference": f"{stem}Reference", "feedback": f"{stem}Feedback", "plant": f"{stem}Plant"}
    uncertain = _nominal_uncertain(m.uncertain, _fv)
    params = {
        "reference": {"kind": m.reference_kind[None]},
        "feedback": {**nominal(dict(uncertain)), "feedforward": True},
        "plant": dict(uncertain),
    }
    if prefilter:
        components["prefilter"] = f"{stem}PreFilter"
        params = _with_wiring(name, params)
    return SystemSpec(
        name,
        text + (with_k if prefilter else ""),
        components,
        connections(prefilter),
        params,
        stop_time=m.stop_time,
    )


SYSTEMS = {s.name: s for s in (_system(m, k) for m in MACHINES for k in (False, True))}


def machine_systems(machine: str | Machine) -> dict[str, SystemSpec]:
    """{name: SystemSpec} of a machine's two loops (the paper's: those of ``SYSTEMS``)."""
    return {s.name: s for s in (_system(machine, k) for k in (False, True))}


def committed(spec: SystemSpec) -> bool:
    """Whether ``spec`` is one of the paper's systems, whose SSP sources ``ssp/`` holds."""
    return SYSTEMS.get(spec.name) == spec


def vertex_parameters(system: str, params) -> dict[str, dict[str, float]]:
    """Overrides that put the *plant* of ``system`` at a grid vertex (a Scara/CraneParams)."""
    names = UNCERTAIN[machine_of(system)]
    values = {f.name: getattr(params, f.name) for f in fields(params)}
    out = {}
    for n in names:
        key = parameter_name(n)
        out[n] = values[key]
    return {"plant": out}


SOURCE_DIR = Path(__file__).resolve().parent.parent / "ssp"  # the committed SSP sources (package data)


def write_sources(folder: Path = SOURCE_DIR) -> list[Path]:
    """Rewrite ``ssp/<system>/`` from ``SYSTEMS`` (the committed sources)."""
    written = []
    for spec in SYSTEMS.values():
        for member, data in source_files(spec).items():
            path = folder / spec.name / member
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
            written.append(path)
    return written


if __name__ == "__main__":
    for _p in write_sources(Path(sys.argv[1]) if len(sys.argv) > 1 else SOURCE_DIR):
        print(_p)
