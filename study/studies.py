"""Which runs the main job makes: its studies (``Study``, ``STUDIES``: per machine the design
grid without K, with K in each wiring and with each variant's K; unseen vertices; long nominal
runs), one ``RunSpec`` per vertex of a study, and the fingerprint ``--resume`` compares."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from varload.cosim.batch import RunSpec
from varload.machines import MACHINES, Machine, ReferenceKind
from varload.machines import file as machine_file

from .build import default_variants
from .systems import WIRING_PARAMETERS
from .vertices import run_specs, study_vertices


@dataclass(frozen=True)
class Study:
    label: str  # folder of the batch
    system: str  # a machine of machines.MACHINES
    ssp: str  # SSP system name
    wiring: str | None  # the pre-filter wiring, and so the design (build/<wiring>/ssp for "error")
    vertices: str = "grid"  # grid | unseen | nominal (one run, long horizon)
    extra: tuple = ()  # further (unit, variable, value) overrides
    design: str | None = None  # a build.Variant's name (build/<design>/ssp): K of another method, additive wiring

    @property
    def key(self) -> str | None:
        """The build's key of its systems: the variant's name, else the wiring (None: without K)."""
        return self.design or self.wiring


def _studies(machines: dict[str, Machine] = MACHINES, variants=None) -> list[Study]:
    """Per machine, on the design grid: without K, K in each wiring (and, where the additive
    wiring shapes the reference by M(s), the same loop with K disabled: K's own share) and each
    variant's K (``build.VARIANTS`` made for it, additive wiring); then on unseen vertices without
    and with each additive K; then the long nominal runs of the step references. ``variants``
    default: ``build.default_variants()``."""
    variants = default_variants() if variants is None else variants

    def ssp(name, wiring):
        return f"{name}_prefilter" if wiring else f"{name}_nominal"

    grid, unseen = [], []
    for name, m in machines.items():
        for w in (None, "additive", "error"):
            grid.append(Study(f"{name}_{w or 'nominal'}", name, ssp(name, w), w))
            if w == "additive" and m.reference_kind[w] == ReferenceKind.MODEL_STEP:
                grid.append(
                    Study(f"{name}_additive_noK", name, ssp(name, w), w, extra=(("prefilter", "enabled", False),))
                )
        ours = [v.name for v in variants if v.systems is None or name in v.systems]
        grid += [Study(f"{name}_{v}", name, ssp(name, "additive"), "additive", design=v) for v in ours]
        unseen += [
            Study(f"{name}_unseen_{w or 'nominal'}", name, ssp(name, w), w, "unseen") for w in (None, "additive")
        ] + [Study(f"{name}_unseen_{v}", name, ssp(name, "additive"), "additive", "unseen", design=v) for v in ours]
    long = [
        Study(f"{name}_{w}_60s", name, ssp(name, w), w, "nominal")
        for name, m in machines.items()
        if m.steps
        for w in ("additive", "error")
    ] + [
        Study(f"{name}_{v.name}_60s", name, ssp(name, "additive"), "additive", "nominal", design=v.name)
        for name, m in machines.items()
        if m.steps
        for v in variants
        if v.systems is None or name in v.systems
    ]
    return grid + unseen + long


STUDIES = _studies()


def study_specs(
    st: Study, count: int, step: float, interval: float, machine: Machine | None = None
) -> tuple[list[str], list[RunSpec]]:
    """The vertex names and one RunSpec per vertex of a study (of ``machine``, default the paper's)."""
    names, params = study_vertices(machine or st.system, count, st.vertices)
    wiring = WIRING_PARAMETERS[st.ssp][st.wiring] if st.wiring else {}
    # the step and the files' interval in the metadata too: --resume redoes a run made with others
    return names, run_specs(
        st.ssp,
        params,
        step=step,
        wiring=wiring,
        extra=st.extra,
        meta=lambda p: {**{n: getattr(p, n) for n in names}, "step": step, "output_interval": interval},
    )


def fingerprint(st: Study, designs: Path, stop: float, fmus: str, machine: Machine) -> str:
    """A short hash of what a study's runs depend on besides their vertex, step and interval: the
    design's K (none without K), the horizon, the kind of units and the machine's values."""
    import hashlib

    K = None
    if st.key is not None:
        name = st.system if st.key == "additive" else f"{st.system}_{st.key}"
        K = json.loads((designs / f"{name}.json").read_text())["K"]
    text = json.dumps([K, stop, fmus, machine_file.summary(machine)["fingerprint"], st.extra], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
