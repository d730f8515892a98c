"""The native units as Model Exchange in a third-party host: OpenModelica's
OMSimulator runs the four SSP systems in a strongly coupled ("sc") system, every unit's states
in its CVODE (study/omsimulator_me.py says how it is told), against the monolithic continuous
solve (controllers/closed_loop.py ``ClosedLoop.simulate``: DOP853, rtol = atol = 1e-10) with the
same plant point, K and wiring as the SSP.

That the units run as Model Exchange is checked on the FMUs' own entry points under gdb: every
fmi2Instantiate has fmuType = fmi2ModelExchange, fmi2DoStep is never called, fmi2GetDerivatives,
fmi2EnterContinuousTimeMode and fmi2NewDiscreteStates are (the unchanged, weakly coupled SSP
shows the opposite under the same probe). Without gdb that test skips; the host's log (CVODE's
statistics, printed only by an sc system) is checked on every run.

CVODE: rtol 1e-10, atol = rtol x nominal (1.0 for every state; OMSimulator's rule), max step h.
The OMSimulator here (v3.0.0.post111-gb3cd458) evaluates connections only between its CVode
calls: its ``cvode_rhs`` sets time and states and gets derivatives, with no update of the inputs
from the connected outputs (newer OMSimulator sources do update them there). Each unit sees its
inputs held over an output interval h, so the plant outputs approach the monolithic solve at
first order in h (measured below), and 1e-6 needs h ~ 1e-6 s. The 1e-6 check is a strict
xfail: an OMSimulator that couples inside the right-hand side makes it pass and so fail.

The horizons are cut to 3 s (SCARA: 2 s after the step) and 5 s (crane), and one Table corner
is run per system (the pre-filter then sees a tracking error), to keep the module short.
"""

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import design_filter
from lxml import etree

from varload.controllers.closed_loop import SCARA_STEP, crane_loop, scara_loop
from varload.controllers.crane import CraneFeedback
from varload.controllers.reference import ModelStep, NominalStart, crane_sinusoid
from varload.study.omsimulator_me import me_ssp
from varload.study.systems import DEFAULT_WIRING, SYSTEMS, machine_of, vertex_parameters

from .test_libcosim import OUTPUTS, POINTS
from .test_omsimulator import omsimulator, read_result

pytestmark = [
    pytest.mark.slow,  # third-party host OMSimulator
    pytest.mark.xdist_group("omsimulator_me"),
]  # the runs (module fixture) once, in one xdist worker

ROOT = Path(__file__).resolve().parents[2]
RTOL = 1e-10
DT = 0.01  # the comparison grid
STOP = {"scara": 3.0, "crane": 5.0}
STEPS = (1e-2, 1e-3)  # CVODE's max step = OMSimulator's output (and coupling) interval
# max |OMSimulator ME - monolithic| at h = 1 ms, measured: 5.9e-4 rad (scara_nominal), 5.4e-4
# (scara_prefilter), 5.2e-3 m (crane_nominal), 5.4e-3 m (crane_prefilter); about twice as bound.
# At 10 ms each is 9-10 times larger, at 0.1 ms 9-10 times smaller: first order in h.
LAG_BOUND = {"scara": 1.2e-3, "crane": 1.1e-2}
SCHEMA = Path(__import__("fmpy.ssp", fromlist=["x"]).__file__).parent / "schema"
GDB_SCRIPT = """set breakpoint pending on
set pagination off
dprintf fmi2Instantiate,"CALL fmi2Instantiate %s %d\\n", (char*)$rdi, (int)$rsi
dprintf fmi2DoStep,"CALL fmi2DoStep\\n"
dprintf fmi2EnterContinuousTimeMode,"CALL fmi2EnterContinuousTimeMode\\n"
dprintf fmi2NewDiscreteStates,"CALL fmi2NewDiscreteStates\\n"
dprintf fmi2GetDerivatives,"CALL fmi2GetDerivatives\\n"
dprintf fmi2CompletedIntegratorStep,"CALL fmi2CompletedIntegratorStep\\n"
run
"""


def api_env() -> dict:
    lib = omsimulator() / "lib" / "x86_64-linux-gnu"
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(lib), os.environ.get("PYTHONPATH", "")])}


def corner_ssp(ssp_dir, tmp_path, name, h) -> Path:
    """The Model Exchange variant of ``name`` with its plant at the Table corner POINTS[.][1]."""
    overrides = vertex_parameters(name, POINTS[machine_of(name)][1])
    values = {u: {**SYSTEMS[name].parameters.get(u, {}), **overrides.get(u, {})} for u in overrides}
    return me_ssp(ssp_dir / f"{name}.ssp", tmp_path / f"{name}_{h:g}.ssp", rtol=RTOL, max_step=h, values=values)


def run_api(ssp, stop, h, out, prefix=()):
    done = subprocess.run(
        [
            *prefix,
            sys.executable,
            "-m",
            "varload.study.omsimulator_me",
            str(ssp),
            repr(stop),
            str(out),
            "--rtol",
            repr(RTOL),
            "--max-step",
            repr(h),
        ],
        cwd=out.parent,
        env=api_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    log = done.stdout + done.stderr
    assert done.returncode == 0, log[-3000:]
    return log


def on_grid(path, name):
    """(time, plant outputs) of an OMSimulator CSV at the multiples of DT."""
    t, y = read_result(path, name, [f"plant.{o}" for o in OUTPUTS[machine_of(name)]])
    k = t / DT
    keep = np.abs(k - np.round(k)) < 1e-6
    return t[keep], y[keep]


def monolithic(name, fmu_dir):
    """The loop of ``name`` as one ODE: the SSP's plant point, reference kind, K and wiring."""
    machine, wiring = machine_of(name), DEFAULT_WIRING.get(name, "additive")
    p = POINTS[machine][1]
    pre = name.endswith("_prefilter")
    K = design_filter(fmu_dir, machine) if pre else None  # the design packed into the SSP's PreFilter
    if machine == "scara":
        ref = ModelStep(SCARA_STEP, 1.0) if pre and wiring == "additive" else None
        loop = scara_loop(p, prefilter=K, wiring=wiring, reference=ref)
    else:
        fb = CraneFeedback()
        ref = (
            NominalStart(crane_sinusoid(), [fb.lambda_x, fb.lambda_z], [[0.0, 2.0], [0, 0], [0, 0], [0, 0]])
            if pre and wiring == "additive"
            else None
        )
        loop = crane_loop(p, prefilter=K, wiring=wiring, reference=ref)
    return loop.simulate(STOP[machine], DT)  # DOP853, rtol = atol = 1e-10


@pytest.fixture(scope="module")
def runs(native_ssp_dir, fmu_dir, tmp_path_factory):
    """{system: (monolithic result, {h: (time, plant outputs) of OMSimulator's ME run})}, made once."""
    omsimulator()
    cache = {}

    def get(name):
        if name not in cache:
            work = tmp_path_factory.mktemp(f"me_{name}")
            results = {}
            for h in STEPS:
                out = work / f"{h:g}.csv"
                log = run_api(corner_ssp(native_ssp_dir, work, name, h), STOP[machine_of(name)], h, out)
                assert "error:" not in log and "warning:" not in log, log[-3000:]
                assert "Final Statistics for 'model.root'" in log and "NumRhsEvals" in log, log[-3000:]  # SystemSC
                results[h] = on_grid(out, name)
            cache[name] = monolithic(name, fmu_dir), results
        return cache[name]

    return get


def _error(runs, name, h):
    ref, results = runs(name)
    t, y = results[h]
    assert t.shape == ref.t.shape and np.abs(t - ref.t).max() < 1e-9
    assert np.ptp(ref.y, axis=0).max() > 0.09  # the loop moved
    return np.abs(y - ref.y).max(axis=0)


def test_me_ssd_is_valid_ssp_and_strongly_coupled(native_ssp_dir, tmp_path):
    schema = etree.XMLSchema(file=str(SCHEMA / "SystemStructureDescription.xsd"))
    for name in SYSTEMS:
        with zipfile.ZipFile(corner_ssp(native_ssp_dir, tmp_path, name, 1e-3)) as z:
            ssd = etree.fromstring(z.read("SystemStructure.ssd"))
        assert schema.validate(ssd), schema.error_log
        text = etree.tostring(ssd).decode()
        assert "FixedStepMaster" not in text and 'VariableStepSolver description="cvode"' in text
        assert text.count('implementation="ModelExchange"') == len(SYSTEMS[name].components)


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_plant_outputs_approach_the_monolithic_solve_at_first_order(runs, name):
    """OMSimulator's coupling lag: the difference shrinks ~10x from h = 10 ms to 1 ms."""
    coarse, fine = (_error(runs, name, h).max() for h in STEPS)
    assert fine < LAG_BOUND[machine_of(name)], fine
    assert 5 < coarse / fine < 20, (coarse, fine)


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="OMSimulator v3.0.0.post111 updates FMU inputs only between CVode calls "
    "(no input update in its cvode_rhs): the plant sees inputs held over h, an O(h) error",
)
@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_plant_outputs_equal_the_monolithic_solve(runs, name):
    err = _error(runs, name, STEPS[-1])
    assert err.max() < 1e-6, dict(zip(OUTPUTS[machine_of(name)], err))


def test_command_line_runs_the_me_ssd_as_the_python_api(runs, native_ssp_dir, tmp_path):
    """OMSimulator's command line (the importer OMEdit uses) reads the same SSD as an sc system;
    its --tolerance replaces the SSD's, so it is given. Same solver: the API's numbers (the CSV's
    12 digits)."""
    exe = omsimulator() / "bin" / "OMSimulator"
    h = STEPS[-1]
    for name in sorted(SYSTEMS):
        out = tmp_path / f"{name}.csv"
        done = subprocess.run(
            [
                str(exe),
                str(corner_ssp(native_ssp_dir, tmp_path, name, h)),
                f"--stopTime={STOP[machine_of(name)]!r}",
                f"--tolerance={RTOL!r}",
                f"--resultFile={out}",
            ],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=600,
        )
        log = done.stdout + done.stderr
        assert done.returncode == 0 and "error:" not in log and "warning:" not in log, log[-3000:]
        assert f"Final Statistics for '{name}.{name}'" in log, log[-3000:]  # the root system is SystemSC
        t, y = on_grid(out, name)
        t_api, y_api = runs(name)[1][h]
        assert np.array_equal(t, t_api) and np.abs(y - y_api).max() < 1e-9


def _calls(log) -> dict:
    counts = {}
    for line in log.splitlines():
        if line.startswith("CALL "):
            key = tuple(line.split()[1:])
            counts[key] = counts.get(key, 0) + 1
    return counts


@pytest.mark.parametrize("name", ["scara_prefilter", "crane_prefilter"])  # every unit of each machine
def test_units_are_instantiated_and_integrated_as_model_exchange(native_ssp_dir, tmp_path, name):
    """The FMUs' entry points under gdb (a short run; the SCARA's through the reference's step
    at t = 1 s, a time event: an event iteration in every unit)."""
    gdb = shutil.which("gdb")
    if gdb is None:
        pytest.skip("SKIPPED LOUDLY: no gdb (apt-get install -y gdb): the FMUs' ME entry points were not probed")
    (tmp_path / "probe.gdb").write_text(GDB_SCRIPT)
    stop = 1.1 if machine_of(name) == "scara" else 0.3
    log = run_api(
        corner_ssp(native_ssp_dir, tmp_path, name, 1e-2),
        stop,
        1e-2,
        tmp_path / "probe.csv",
        prefix=(gdb, "-q", "-batch", "-x", str(tmp_path / "probe.gdb"), "--args"),
    )
    calls = _calls(log)
    units = set(SYSTEMS[name].components)
    instantiated = {k[1]: k[2] for k in calls if k[0] == "fmi2Instantiate"}
    assert instantiated == {u: "0" for u in units}, log[-3000:]  # 0: fmi2ModelExchange
    assert ("fmi2DoStep",) not in calls
    assert calls[("fmi2EnterContinuousTimeMode",)] >= len(units)
    assert calls[("fmi2NewDiscreteStates",)] >= len(units) * (2 if machine_of(name) == "scara" else 1)
    assert calls[("fmi2GetDerivatives",)] > 100 and calls[("fmi2CompletedIntegratorStep",)] > 10


def test_the_probe_sees_co_simulation_in_the_unchanged_ssp(native_ssp_dir, tmp_path):
    """The same probe on the SSP as built (weakly coupled): fmuType = fmi2CoSimulation, fmi2DoStep."""
    gdb = shutil.which("gdb")
    if gdb is None:
        pytest.skip("SKIPPED LOUDLY: no gdb (apt-get install -y gdb)")
    (tmp_path / "probe.gdb").write_text(GDB_SCRIPT)
    done = subprocess.run(
        [
            gdb,
            "-q",
            "-batch",
            "-x",
            str(tmp_path / "probe.gdb"),
            "--args",
            str(omsimulator() / "bin" / "OMSimulator"),
            str(native_ssp_dir / "scara_nominal.ssp"),
            "--stopTime=0.1",
            f"--resultFile={tmp_path / 'cs.csv'}",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    calls = _calls(done.stdout + done.stderr)
    assert {k[2] for k in calls if k[0] == "fmi2Instantiate"} == {"1"}  # fmi2CoSimulation
    assert calls.get(("fmi2DoStep",), 0) >= 100 and ("fmi2GetDerivatives",) not in calls


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="OMSimulator v3.0.0.post111's Model Exchange component takes FMI 2.0 only "
    "(ComponentFMUME: 'Unsupported FMI version: 3')",
)
def test_fmi3_units_run_as_model_exchange(native_ssp_dir, fmi3_dir, tmp_path):
    src = corner_ssp(native_ssp_dir, tmp_path, "scara_nominal", 1e-2)
    ssp = tmp_path / "fmi3.ssp"
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(ssp, "w") as out:
        for item in z.infolist():
            fmu = fmi3_dir / Path(item.filename).name
            out.writestr(item, fmu.read_bytes() if item.filename.endswith(".fmu") else z.read(item))
    log = run_api(ssp, 1.1, 1e-2, tmp_path / "fmi3.csv")
    assert re.search(r"Final Statistics", log), log[-3000:]
