"""Each closed loop as one container FMU (cosim/container.py): valid, equal to our master in
the container's step order, usable in plain fmpy sweeps and in libcosim."""

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import fmpy
import numpy as np
import pytest
from fmpy.util import read_csv
from fmpy.validation import validate_fmu

from varload.cosim.batch import RunSpec, run_batch
from varload.cosim.container import STEP_SIZE
from varload.cosim.master import Master
from varload.study.containers import exposed
from varload.study.systems import SYSTEMS

pytestmark = [
    pytest.mark.slow,  # container FMUs built and run in three hosts
    pytest.mark.xdist_group("containers"),
]  # one xdist worker builds the containers (conftest)

CORNER = {
    "scara": {"plant.m4": 2.0, "plant.Fv[1]": 0.8, "plant.Fv[2]": 0.2, "plant.Fv[3]": 0.08, "plant.Fv[4]": 0.02},
    "crane": {"plant.m": 1.6, "plant.M": 0.6},
}
STOP = {"scara": 4.0, "crane": 6.0}
ONE_SUBSTEP = {  # the study's setting, max_substep = h, through the container's own parameters
    "scara": {"plant.max_substep": STEP_SIZE},
    "crane": {"plant.max_substep": STEP_SIZE, "feedback.max_substep": STEP_SIZE},
}


def kind(name):
    return "scara" if name.startswith("scara") else "crane"


def outputs(name):
    return [f"{u}.{v}" for u, v in exposed(name, ["prefilter"] if "prefilter" in name else [])["outputs"]]


def as_overrides(values: dict) -> dict:
    out = {}
    for key, v in values.items():
        unit, var = key.split(".", 1)
        out.setdefault(unit, {})[var] = v
    return out


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_container_passes_validation_and_declares_units(container_dir, name):
    fmu = container_dir / f"{name}.fmu"
    assert validate_fmu(str(fmu)) == []
    md = fmpy.read_model_description(str(fmu))
    by = {v.name: v for v in md.modelVariables}
    for out in outputs(name):
        assert by[out].causality == "output" and by[out].unit, out
    for par in CORNER[kind(name)]:
        assert by[par].causality == "parameter" and by[par].unit and by[par].description.startswith("plant:"), par


@pytest.mark.parametrize("name", sorted(SYSTEMS))
@pytest.mark.parametrize("vertex", ["nominal", "corner", "corner_one_substep"])
def test_container_equals_master_in_sequential_order(container_dir, ssp_dir, name, vertex):
    corner = CORNER[kind(name)]
    values = {"nominal": {}, "corner": corner, "corner_one_substep": {**corner, **ONE_SUBSTEP[kind(name)]}}[vertex]
    cols = outputs(name)
    stop = STOP[kind(name)]
    res = fmpy.simulate_fmu(
        str(container_dir / f"{name}.fmu"),
        stop_time=stop,
        step_size=STEP_SIZE,
        output_interval=STEP_SIZE,
        start_values=values,
        output=cols,
    )
    with Master(ssp_dir / f"{name}.ssp", as_overrides(values), record=cols) as m:
        ours = m.run(stop, STEP_SIZE, order="sequential")
    assert len(res) == len(ours) == int(round(stop / STEP_SIZE)) + 1
    assert max(np.abs(res[c] - ours[c]).max() for c in cols) < 1e-9
    assert np.ptp(ours[cols[0]]) > 1e-3 or np.ptp(ours[cols[1]]) > 1e-3  # the loop moved
    if vertex == "corner_one_substep":  # the substep reached the units: not the default 1 ms run
        with Master(ssp_dir / f"{name}.ssp", as_overrides(CORNER[kind(name)]), record=cols) as m:
            default = m.run(stop, STEP_SIZE, order="sequential")
        assert max(np.abs(default[c] - ours[c]).max() for c in cols) > 1e-12


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_native_container_equals_master_in_sequential_order(native_container_dir, native_ssp_dir, name):
    values = CORNER[kind(name)]
    cols = outputs(name)
    stop = STOP[kind(name)]
    fmu = native_container_dir / f"{name}.fmu"
    assert validate_fmu(str(fmu)) == []
    res = fmpy.simulate_fmu(
        str(fmu), stop_time=stop, step_size=STEP_SIZE, output_interval=STEP_SIZE, start_values=values, output=cols
    )
    with Master(native_ssp_dir / f"{name}.ssp", as_overrides(values), record=cols) as m:
        ours = m.run(stop, STEP_SIZE, order="sequential")
    assert max(np.abs(res[c] - ours[c]).max() for c in cols) < 1e-9


def _fmpy_run(args):
    path, m4, stop = args
    res = fmpy.simulate_fmu(
        path,
        stop_time=stop,
        step_size=STEP_SIZE,
        output_interval=STEP_SIZE,
        start_values={"plant.m4": m4},
        output=["plant.q[1]", "plant.q[3]", "feedback.tau[3]"],
    )
    return m4, res


def test_a_plain_fmpy_sweep_in_worker_processes_equals_our_batch_runner(container_dir, ssp_dir, tmp_path):
    loads = np.linspace(2.0, 4.0, 10)
    stop = 2.0
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        theirs = dict(
            pool.map(_fmpy_run, [(str(container_dir / "scara_nominal.fmu"), float(m4), stop) for m4 in loads])
        )
    specs = [RunSpec(f"m4_{i}", {"plant": {"m4": float(m4)}}, {"m4": float(m4)}) for i, m4 in enumerate(loads)]
    rows = run_batch(
        ssp_dir / "scara_nominal.ssp",
        specs,
        tmp_path,
        stop=stop,
        step=STEP_SIZE,
        workers=2,
        progress=False,
        order="sequential",
        record=["plant.q[1]", "plant.q[3]", "feedback.tau[3]"],
    )
    assert [r["status"] for r in rows] == ["ok"] * len(loads)
    for spec in specs:
        ours = read_csv(tmp_path / f"{spec.key}.csv")
        res = theirs[spec.meta["m4"]]
        for c in ("plant.q[1]", "plant.q[3]", "feedback.tau[3]"):
            assert np.abs(res[c] - ours[c]).max() < 1e-9
    # the sweep is a sweep: joint 3's offset at 2 s grows with the load mismatch
    offsets = [abs(theirs[m4]["plant.q[3]"][-1] - 0.1) for m4 in loads]
    assert offsets[0] > 0.1 and offsets[-1] > offsets[4]


def test_container_runs_in_libcosim_to_the_same_answer(container_dir):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    name, stop, cols = "crane_prefilter", 6.0, ["plant.xm", "plant.zm", "feedback.T"]
    path = str(container_dir / f"{name}.fmu")
    n = int(round(stop / STEP_SIZE))
    ex = CosimExecution.from_step_size(step_size=int(round(STEP_SIZE * 1e9)))
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name="loop"))
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    ex.real_initial_value(idx, refs["plant.m"], 1.6)
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    for c in cols:
        obs.start_time_series(idx, refs[c], CosimVariableType.REAL)
    assert ex.simulate_until(n * int(round(STEP_SIZE * 1e9)))
    theirs = np.column_stack([np.array(obs.time_series_real_samples(idx, refs[c], 0, n + 1)[2]) for c in cols])
    res = fmpy.simulate_fmu(
        path, stop_time=stop, step_size=STEP_SIZE, output_interval=STEP_SIZE, start_values={"plant.m": 1.6}, output=cols
    )
    ours = np.column_stack([res[c] for c in cols])
    k = min(len(theirs), len(ours))
    assert k >= n
    assert np.abs(theirs[:k] - ours[:k]).max() < 1e-9
