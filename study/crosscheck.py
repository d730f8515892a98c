"""The FMUs in the FMI Cross-Check layout (``varload export-crosscheck DIR``).

Per FMU: ``fmus/2.0/cs/linux64/varload/<version>/<Model>/`` (the FMI 3.0 twins of the native
units: ``fmus/3.0/cs/x86_64-linux/...``) with the FMU, ``<Model>_in.csv``
(where it has inputs), ``<Model>_ref.csv`` (time and at most 10 outputs), ``<Model>_ref.opt``
and a README.md. The inputs are what the unit receives inside its closed loop (recorded by
the master from the SSP system the unit belongs to); the reference is the unit alone, at its
default parameters, driven by exactly those inputs -- what an importing tool computes.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fmpy import read_model_description
from fmpy.util import write_csv

from varload.cosim.master import Master
from varload.cosim.unit import Unit
from varload.fmus.base import VERSION

MAX_REF_VARIABLES = 10  # the cross-check rules' limit on _ref.csv columns besides time


@dataclass(frozen=True)
class Source:
    """Where a model's input signals come from: an SSP system, the unit's instance name in
    it, the horizon and the communication step of the exported experiment."""

    system: str
    instance: str
    stop_time: float
    step_size: float


SCARA, CRANE = (5.0, 0.01), (10.0, 0.02)  # 501 samples each: under the rules' 1000
SOURCES = {
    "ScaraReference": Source("scara_nominal", "reference", *SCARA),
    "ScaraFeedback": Source("scara_nominal", "feedback", *SCARA),
    "ScaraPlant": Source("scara_nominal", "plant", *SCARA),
    "ScaraPreFilter": Source("scara_prefilter", "prefilter", *SCARA),
    "CraneReference": Source("crane_nominal", "reference", *CRANE),
    "CraneFeedback": Source("crane_nominal", "feedback", *CRANE),
    "CranePlant": Source("crane_nominal", "plant", *CRANE),
    "CranePreFilter": Source("crane_prefilter", "prefilter", *CRANE),
}


def closed_loop_inputs(ssp: Path, instance: str, source: Source) -> tuple[list[str], np.ndarray]:
    """The inputs of ``instance`` over the experiment, as the master delivers them (the
    outputs feeding them, at every communication point)."""
    with Master(ssp, record=[]) as master:
        names = [inp for _, _, b, inp in master.description.connections if b == instance]
        if not names:
            return [], np.empty((0, 0))
        master.set_record([f"{instance}.{n}" for n in names])  # connected inputs
        res = master.run(source.stop_time, source.step_size)
    return names, np.column_stack([res["time"]] + [res[f"{instance}.{n}"] for n in names])


def unit_alone(fmu: Path, inputs: list[str], table: np.ndarray, source: Source, outputs: list[str]) -> np.ndarray:
    """The unit at its default parameters, inputs held from each row of ``table`` over a step;
    outputs read at every communication point after that point's inputs are set."""
    n = int(round(source.stop_time / source.step_size))
    times = source.step_size * np.arange(n + 1)
    rows = np.empty((n + 1, len(outputs)))
    with Unit(fmu, "crosscheck") as unit:
        unit.initialize(stop_time=source.stop_time)
        write = unit.writer(unit.refs(inputs)) if inputs else None
        read, step = unit.reader(unit.refs(outputs)), unit.stepper()
        for k, t in enumerate(times):
            if write is not None:
                write(table[k, 1:])
            rows[k] = read()
            if k < n:
                step(float(t), source.step_size)
    return np.column_stack([times, rows])


def _structured(names: list[str], data: np.ndarray) -> np.ndarray:
    return np.rec.fromarrays(data.T, dtype=[(n, np.float64) for n in names])


README = """# {model} (varload {version})

FMI {fmi} {interface} unit of varload (Wang & Kiss 2019 pre-filter design for exact
linearisation-based tracking of variable-load systems), {made}.

- `{model}_in.csv`: {inputs}
- `{model}_ref.csv`: the unit alone at its default parameters driven by that input, {how}.
- `{model}_ref.opt`: {opt} of {step} s from 0 to {stop} s.

{needs} Regenerate with `varload export-crosscheck DIR`.
"""

MADE = {
    "python": (
        "exported with pythonfmu 0.7 and the varload status shim (linux64)",
        "The importing process must be able to load CPython 3.11 with numpy and scipy "
        "(`resources/requirements.txt`); a non-Python host preloads libpython (LD_PRELOAD) and "
        "sets PYTHONPATH.",
    ),
    "native": (
        "C generated from varload's model code (fmus/native), sources in sources/",
        "The importing process needs nothing but libc and libm.",
    ),
}
HOW = {
    "cs": ("read at every communication point after that point's inputs are set", "a fixed communication step"),
    "me": (
        "integrated by fmpy's CVode (rtol 1e-6), the input held between its rows (each change an input event)",
        "an output interval",
    ),
}
TREES = {"2.0": "linux64", "3.0": "x86_64-linux"}  # the cross-check platform folder of each FMI version


def _kind(fmu: Path) -> str:
    return "native" if "varload native" in (read_model_description(str(fmu)).generationTool or "") else "python"


def export_model(model: str, fmu: Path, ssp: Path, root: Path, fmi3: Path | None = None) -> list[Path]:
    """The model's cross-check folder (and its FMI 3.0 twin's when ``fmi3`` is given: the same
    input and reference files, which the FMI 2.0 unit computes; the two units run the same C).
    A native unit also gets ``me/`` folders: the same FMU and input, the reference from fmpy's
    CVode on its Model Exchange interface."""
    folders = [_export(model, fmu, ssp, root, "2.0", fmu)]
    if fmi3 is not None:
        folders.append(_export(model, fmi3, ssp, root, "3.0", fmu))
    if _kind(fmu) == "native":
        folders.append(_export(model, fmu, ssp, root, "2.0", fmu, "me"))
        if fmi3 is not None:
            folders.append(_export(model, fmi3, ssp, root, "3.0", fmu, "me"))
    return folders


def held(table: np.ndarray) -> np.ndarray:
    """The recorded inputs as a master holds them: each row's values until the next row (a
    repeated time carries the jump, which fmpy reads as an input event)."""
    rows = [table[0]]
    for k in range(1, len(table)):
        rows += [np.r_[table[k, 0], table[k - 1, 1:]], table[k]]
    return np.array(rows)


def unit_alone_me(fmu: Path, inputs: list[str], table: np.ndarray, source: Source, outputs: list[str]) -> np.ndarray:
    """The unit alone as Model Exchange in fmpy's CVode (rtol 1e-6) on the input table as fmpy
    reads an _in.csv (``held``: piecewise constant), outputs every communication step."""
    from fmpy import simulate_fmu

    res = simulate_fmu(
        str(fmu),
        fmi_type="ModelExchange",
        stop_time=source.stop_time,
        relative_tolerance=1e-6,
        output_interval=source.step_size,
        output=outputs,
        input=_structured(["time", *inputs], table) if inputs else None,
    )
    times = source.step_size * np.arange(int(round(source.stop_time / source.step_size)) + 1)
    at = {round(t, 9): i for i, t in enumerate(res["time"])}  # an event time may repeat: the last row counts
    rows = [at[round(t, 9)] for t in times]
    return np.column_stack([times] + [res[o][rows] for o in outputs])


def _export(model: str, fmu: Path, ssp: Path, root: Path, fmi: str, reference_fmu: Path, interface: str = "cs") -> Path:
    source = SOURCES[model]
    folder = root / "fmus" / fmi / interface / TREES[fmi] / "varload" / VERSION / model
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    shutil.copy2(fmu, folder / f"{model}.fmu")
    fmu = reference_fmu
    inputs, table = closed_loop_inputs(ssp, source.instance, source)
    if interface == "me" and inputs:
        table = held(table)
    md = read_model_description(str(fmu))
    outputs = [v.name for v in md.modelVariables if v.causality == "output"][:MAX_REF_VARIABLES]
    ref = (unit_alone if interface == "cs" else unit_alone_me)(fmu, inputs, table, source, outputs)
    write_csv(str(folder / f"{model}_ref.csv"), _structured(["time", *outputs], ref))
    if inputs:
        write_csv(str(folder / f"{model}_in.csv"), _structured(["time", *inputs], table))
    (folder / f"{model}_ref.opt").write_text(
        f"StartTime, 0.0\nStopTime, {source.stop_time!r}\nStepSize, {source.step_size!r}\nRelTol, 0.0001\n"
    )
    what = (
        f"the unit's inputs inside the `{source.system}` closed loop (`{source.instance}` there), "
        "recorded by the varload master"
        if inputs
        else "none (the unit has no inputs)"
    )
    made, needs = MADE["native" if fmi == "3.0" else _kind(fmu)]
    (folder / "README.md").write_text(
        README.format(
            model=model,
            version=VERSION,
            inputs=what,
            fmi=fmi,
            made=made,
            interface={"cs": "co-simulation", "me": "Model Exchange"}[interface],
            how=HOW[interface][0],
            opt=HOW[interface][1],
            needs=needs,
            step=source.step_size,
            stop=source.stop_time,
        )
    )
    return folder


def export_crosscheck(
    fmu_dir: Path, ssp_dir: Path, out_dir: Path, fmi3_dir: Path | None = None
) -> tuple[list[Path], list[str]]:
    """Export every model of ``SOURCES`` whose FMU and source system exist; returns the model
    folders and a note per model left out.

    Parameters
    ----------
    fmu_dir : Path
        The FMI 2.0 units (pythonfmu or native).
    ssp_dir : Path
        The systems whose closed loops give each unit its input signals.
    out_dir : Path
        Root of the cross-check tree (gets ``fmus/2.0/...``).
    fmi3_dir : Path, optional
        The FMI 3.0 twins of the native units: also ``fmus/3.0/cs/x86_64-linux/...``.

    Returns
    -------
    (list of Path, list of str)
        The model folders written, and a note per model left out.
    """
    done, missing = [], []
    for model, source in SOURCES.items():
        fmu, ssp = Path(fmu_dir) / f"{model}.fmu", Path(ssp_dir) / f"{source.system}.ssp"
        if not fmu.is_file() or not ssp.is_file():
            missing.append(f"{model}: needs {fmu if not fmu.is_file() else ssp}")
            continue
        fmi3 = Path(fmi3_dir) / f"{model}.fmu" if fmi3_dir is not None else None
        if fmi3 is not None and not fmi3.is_file():
            missing.append(f"{model} (FMI 3.0): needs {fmi3}")
            fmi3 = None
        done += export_model(model, fmu, ssp, Path(out_dir), fmi3)
    return done, missing
