"""The four closed loops as one FMI 2.0 Model Exchange FMU each (cosim/me_container.py), run by
a third-party ME host: fmpy's own Model Exchange loop with its CVode (BDF, rtol 1e-10, atol =
rtol x nominal), against the monolithic continuous solve (controllers/closed_loop.py, DOP853,
rtol = atol = 1e-10) at the Table corner and over the horizons of the OMSimulator ME test
(3 s SCARA, 5 s crane).

Measured max |fmpy ME container - monolithic| on the plant outputs: 1.0e-9 rad (scara_nominal),
3.4e-9 rad (scara_prefilter), 7.0e-9 m (crane_nominal), 1.1e-8 m (crane_prefilter).
"""

import ctypes

import numpy as np
import pytest
from conformance.test_libcosim import OUTPUTS, POINTS
from conformance.test_omsimulator_me import DT, STOP, monolithic
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model
from fmpy.validation import validate_fmu

from varload.cosim.me_container import MeContainerError, build_me_container, write_me_container
from varload.cosim.me_system import MeSystem
from varload.study.systems import SYSTEMS, machine_of, vertex_parameters

pytestmark = pytest.mark.xdist_group("me_container")  # the containers (module fixture) once, in one xdist worker

RTOL = 1e-10
TOL = 1e-6  # rad / m
# eq 36 with offset 2.5 m at A w^2 > g: the reference asks the load to fall faster than free fall
SLACK = {"reference.amplitude[2]": 0.3, "reference.omega[2]": 7.0, "reference.phase[2]": 0.0}


def corner(name) -> dict:
    """The plant at the Table corner POINTS[.][1], as the container's start values."""
    return {f"plant.{k}": v for k, v in vertex_parameters(name, POINTS[machine_of(name)][1])["plant"].items()}


@pytest.fixture(scope="module")
def containers(native_ssp_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("me_containers")
    return {name: build_me_container(native_ssp_dir / f"{name}.ssp", out) for name in sorted(SYSTEMS)}


def run(fmu, stop, start_values, logged=None, rtol=RTOL, **options):
    """fmpy's Model Exchange loop over the container; the log's messages into ``logged``."""
    logged = [] if logged is None else logged
    return simulate_fmu(
        str(fmu),
        fmi_type="ModelExchange",
        solver="CVode",
        relative_tolerance=rtol,
        stop_time=stop,
        output_interval=DT,
        start_values=start_values,
        logger=lambda *args: logged.append(args[-1].decode()),
        **options,
    )


def on_grid(result, names, n):
    """The rows at t = k DT, k < n; at an event time the row after the event."""
    k = result["time"] / DT
    rows = {}
    for i in np.flatnonzero(np.abs(k - np.round(k)) < 1e-9):
        rows[int(round(k[i]))] = i  # the last one of a time wins
    pick = [rows[j] for j in range(n)]
    return np.column_stack([result[v][pick] for v in names])


def test_the_containers_model_descriptions_are_valid(containers, native_dir):
    for name, fmu in containers.items():
        assert validate_fmu(str(fmu)) == [], name
        md = read_model_description(str(fmu))
        assert md.modelExchange is not None and md.coSimulation is None
        units = [read_model_description(str(native_dir / f"{m}.fmu")) for m in SYSTEMS[name].components.values()]
        assert md.numberOfContinuousStates == sum(len(u.derivatives) for u in units)
        assert md.numberOfEventIndicators == sum(u.numberOfEventIndicators for u in units)
        assert {f"plant.{o}" for o in OUTPUTS[machine_of(name)]} <= {u.variable.name for u in md.outputs}


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_fmpy_model_exchange_equals_the_monolithic_solve(containers, fmu_dir, name):
    machine = machine_of(name)
    outputs = [f"plant.{o}" for o in OUTPUTS[machine]]
    logged = []
    result = run(containers[name], STOP[machine], corner(name), logged, output=outputs)
    ref = monolithic(name, fmu_dir)
    assert not [m for m in logged if "rror" in m], logged
    assert np.ptp(ref.y, axis=0).max() > 0.09  # the loop moved
    y = on_grid(result, outputs, len(ref.t))
    err = np.abs(y - ref.y).max(axis=0)
    assert err.max() < TOL, dict(zip(outputs, err))


def _container(fmu, tmp_path):
    md = read_model_description(str(fmu))
    f = FMU2Model(
        guid=md.guid,
        unzipDirectory=extract(str(fmu), str(tmp_path / "unzipped")),
        modelIdentifier=md.modelExchange.modelIdentifier,
        instanceName="container",
    )
    f.instantiate()
    return md, f


@pytest.mark.parametrize("name", ["scara_prefilter", "crane_prefilter"])  # every kind of unit of each machine
def test_derivatives_indicators_and_outputs_equal_me_systems(containers, native_dir, tmp_path, name):
    """At a random state near the initial one (in the model's domain) and a time after the step."""
    spec = SYSTEMS[name]
    start = corner(name)
    parameters = {u: dict(spec.parameters.get(u, {})) for u in spec.components}
    parameters["plant"].update({k.split(".", 1)[1]: v for k, v in start.items()})
    system = MeSystem({n: native_dir / f"{m}.fmu" for n, m in spec.components.items()}, spec.connections, parameters)
    md, fmu = _container(containers[name], tmp_path)
    try:
        vr = {v.name: v.valueReference for v in md.modelVariables}
        fmu.setupExperiment(startTime=0.0)
        fmu.setReal([vr[k] for k in start], list(start.values()))
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.newDiscreteStates()
        fmu.enterContinuousTimeMode()
        states = [d.variable.derivative.name for d in md.derivatives]
        assert states == [f"{u}.{s}" for u, unit in system.units.items() for s in unit.states]
        rng = np.random.default_rng(7)
        z = system.state() + rng.normal(scale=0.02, size=system.n)
        t = 1.3
        expected = system.derivative(t, z)
        fmu.setTime(t)
        fmu.setContinuousStates((len(z) * ctypes.c_double)(*z), len(z))
        dx = (len(z) * ctypes.c_double)()
        fmu.getDerivatives(dx, len(z))
        np.testing.assert_allclose(np.array(dx[:]), expected, rtol=0, atol=1e-12)
        nz = md.numberOfEventIndicators
        ind = (nz * ctypes.c_double)()
        fmu.getEventIndicators(ind, nz)
        parts = []
        for unit in system.units.values():
            n = unit.md.numberOfEventIndicators or 0
            if n:
                part = (n * ctypes.c_double)()
                unit.fmu.getEventIndicators(part, n)
                parts += part[:]
        np.testing.assert_allclose(np.array(ind[:]), parts, rtol=0, atol=1e-12)
        outputs = [u.variable.name for u in md.outputs]
        got = fmu.getReal([vr[o] for o in outputs])
        np.testing.assert_allclose(got, [system._get(o) for o in outputs], rtol=0, atol=1e-12)
    finally:
        fmu.terminate()
        fmu.freeInstance()
        system.free()


def test_a_bad_parameter_is_an_error_naming_the_unit_and_the_variable(containers):
    logged = []
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode") as info:
        run(containers["crane_nominal"], 1.0, {"plant.m": float("nan")}, logged)
    assert info.value.status == 3  # fmi2Error
    assert "plant: bad parameter at t = 0.0 s: parameter m = nan must be finite and > 0" in logged
    assert any(m.startswith("unit plant (CranePlant): ") and "returned fmi2Error" in m for m in logged), logged


def test_a_slack_rope_ends_the_run_with_the_units_message(containers):
    """The plant's tension indicator crosses zero: CVode's root finding stops there and the plant
    ends the run when the integrator step is completed. At rtol 1e-8: at 1e-10 CVode shrinks its
    steps short of the crossing (the feedback divides by its tension estimate) until mxstep."""
    logged = []
    with pytest.raises(FMICallException, match="CompletedIntegratorStep|NewDiscreteStates"):
        run(containers["crane_nominal"], 2.0, SLACK, logged, rtol=1e-8)
    error = next(m for m in logged if "slack rope" in m)
    assert error.startswith("plant: at t = 0.48") and "slack rope: tension T_L = " in error, logged
    assert any(m.startswith("unit plant (CranePlant): fmi2") and "returned fmi2Error" in m for m in logged), logged


def test_an_algebraic_loop_is_refused(native_dir, tmp_path):
    """The pre-filter's u feeds the feedback's reference, the feedback's torque the pre-filter's
    measurement: both outputs have feedthrough."""
    fmus = {"prefilter": native_dir / "ScaraPreFilter.fmu", "feedback": native_dir / "ScaraFeedback.fmu"}
    loop = [("prefilter", "u[1]", "feedback", "yr[1]"), ("feedback", "tau[1]", "prefilter", "y[1]")]
    with pytest.raises(MeContainerError, match="algebraic loop"):
        write_me_container("loop", fmus, loop, tmp_path / "loop.fmu")
    assert not (tmp_path / "loop.fmu").exists()


def test_an_unconnected_input_is_the_containers_input(native_dir, tmp_path):
    """One plant alone: its inputs are the container's, and fmpy's ME loop over the container
    gives what it gives over the unit itself."""
    unit = native_dir / "CranePlant.fmu"
    fmu = write_me_container("plant_alone", {"plant": unit}, [], tmp_path / "alone.fmu", {"plant": {"m": 1.3}})
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert [v.name for v in md.modelVariables if v.causality == "input"] == ["plant.F", "plant.T"]
    levels = [(0.0, 0.0, 9.81), (1.0, 0.5, 11.0), (2.0, 0.5, 11.0)]
    options = dict(fmi_type="ModelExchange", relative_tolerance=1e-10, stop_time=2.0, output_interval=DT)
    inner = simulate_fmu(
        str(unit),
        input=np.array(levels, dtype=[("time", float), ("F", float), ("T", float)]),
        start_values={"m": 1.3},
        output=["xm", "zm"],
        **options,
    )
    outer = simulate_fmu(
        str(fmu),
        input=np.array(levels, dtype=[("time", float), ("plant.F", float), ("plant.T", float)]),
        output=["plant.xm", "plant.zm"],
        **options,
    )
    assert np.ptp(inner["xm"]) > 0.05
    np.testing.assert_allclose(outer["plant.xm"], inner["xm"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(outer["plant.zm"], inner["zm"], rtol=0, atol=1e-12)
