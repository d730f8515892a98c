"""The FMI 3.0 twins of the native units (fmus/native/fmi3.py, runtime/fmi3_api.c): a valid FMI 3
modelDescription, the FMI 2.0 unit's numbers, FMU state round trips, and the same errors."""

import math
import shutil
import zipfile
from ctypes import POINTER, byref, c_bool, c_double, c_int, c_void_p

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.validation import validate_fmu

UNITS = [
    "ScaraPlant",
    "ScaraFeedback",
    "CranePlant",
    "CraneFeedback",
    "ScaraReference",
    "CraneReference",
    "ScaraPreFilter",
    "CranePreFilter",
]
FMI3_ERROR = 3
STEP, HORIZON = 1e-3, 1.0
pytestmark = [
    pytest.mark.slow,  # compiles eight FMI 3.0 units
    pytest.mark.xdist_group("native_fmi3"),
]  # once, in one xdist worker (module fixture)


@pytest.fixture(scope="module")
def units(native_dir, fmi3_dir):
    """{name: (native FMI 2.0 FMU, its FMI 3.0 twin)} for every unit (conftest's native units and
    their to_fmi3 twins, which conftest's fmi3_dir has built already; the tests only read them)."""
    natives = sorted(native_dir.glob("*.fmu"))
    out = {p.stem: (p, fmi3_dir / p.name) for p in natives}
    assert sorted(out) == sorted(UNITS) and sorted(fmi3_dir.glob("*.fmu")) == [q for _, q in out.values()]
    return out


@pytest.fixture(scope="module")
def unzipped(units, tmp_path_factory):
    root = tmp_path_factory.mktemp("fmi3_unzipped")
    return {name: extract(str(fmu3), str(root / name)) for name, (_, fmu3) in units.items()}


def variables(md):
    return {v.name: v for v in md.modelVariables}


def signals(md, times):
    """Smooth inputs near every input's start value (None for a unit without inputs)."""
    inputs = [v for v in md.modelVariables if v.causality == "input"]
    if not inputs:
        return None
    table = np.zeros(len(times), dtype=[("time", np.float64)] + [(v.name, np.float64) for v in inputs])
    table["time"] = times
    for k, v in enumerate(inputs):
        table[v.name] = float(v.start or 0.0) + 0.2 * np.sin(3.0 * times + k)
    return table


class Logged:
    """An FMI 3 logger callback that keeps the messages."""

    def __init__(self):
        self.messages = []

    def __call__(self, env, status, category, message):
        self.messages.append((status, message.decode()))

    def errors(self):
        return "\n".join(m for s, m in self.messages if s == FMI3_ERROR)


def slave(unzipdir, md, log=None):
    fmu = FMU3Slave(
        guid=md.guid, unzipDirectory=unzipdir, instanceName="probe", modelIdentifier=md.coSimulation.modelIdentifier
    )
    fmu.instantiate(logMessage=log)
    return fmu


@pytest.mark.parametrize("name", UNITS)
def test_model_description(units, name):
    fmu2, fmu3 = units[name]
    assert validate_fmu(str(fmu3)) == []
    md2, md3 = read_model_description(str(fmu2)), read_model_description(str(fmu3))
    assert md3.fmiVersion == "3.0" and md3.guid == md2.guid
    cs = md3.coSimulation
    assert cs.modelIdentifier == name and cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert cs.canHandleVariableCommunicationStepSize and not cs.hasEventMode
    v2, v3 = variables(md2), variables(md3)
    time = v3.pop("time")
    assert time.causality == "independent" and time.valueReference == len(v2)
    assert list(v3) == list(v2)
    for n, a in v2.items():
        b = v3[n]
        assert b.type == {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}[a.type]
        for attr in ("valueReference", "causality", "variability", "description", "unit", "start"):
            assert getattr(b, attr) == getattr(a, attr), (n, attr)

    def unit_table(md):  # fmpy's BaseUnit compares by identity
        fields = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")
        return {
            u.name: (u.baseUnit and tuple(getattr(u.baseUnit, f) for f in fields), [d.name for d in u.displayUnits])
            for u in md.unitDefinitions
        }

    assert unit_table(md3) == unit_table(md2)
    for l2, l3 in ((md2.outputs, md3.outputs), (md2.initialUnknowns, md3.initialUnknowns)):
        assert [(u.variable.name, [d.name for d in u.dependencies]) for u in l2] == [
            (u.variable.name, [d.name for d in u.dependencies]) for u in l3
        ]
    de2, de3 = md2.defaultExperiment, md3.defaultExperiment
    assert (de3.startTime, de3.stopTime, de3.stepSize) == (de2.startTime, de2.stopTime, de2.stepSize)
    files = zipfile.ZipFile(fmu3).namelist()
    assert f"binaries/x86_64-linux/{name}.so" in files
    assert not [f for f in files if "fmi2" in f]
    assert {
        "sources/fmi3_api.c",
        "sources/fmi3Functions.h",
        "sources/model.c",
        "sources/model_config.h",
        "sources/buildDescription.xml",
    } <= set(files)
    sources = md3.buildConfigurations[0].sourceFileSets[0]
    assert md3.buildConfigurations[0].modelIdentifier == name and sources.language == "C99"
    assert sources.sourceFiles == ["model.c", "varload_runtime.c", "varload_me.c", "fmi3_api.c", "fmi3_me.c"]


@pytest.mark.parametrize("name", UNITS)
def test_same_outputs_as_fmi2(units, name):
    fmu2, fmu3 = units[name]
    md2 = read_model_description(str(fmu2))
    outputs = [v.name for v in md2.modelVariables if v.causality == "output"]
    table = signals(md2, np.linspace(0.0, HORIZON, 201))
    runs = [
        simulate_fmu(str(f), stop_time=HORIZON, output_interval=STEP, input=table, output=outputs) for f in (fmu2, fmu3)
    ]
    r2, r3 = runs
    assert len(r2) == len(r3) == round(HORIZON / STEP) + 1
    assert np.array_equal(r2["time"], r3["time"])
    moved = False
    for n in outputs:
        a, b = r2[n].astype(float), r3[n].astype(float)
        assert np.all(np.isfinite(a)), n
        assert np.all(np.abs(b - a) <= 1e-12 * np.maximum(1.0, np.abs(a))), n
        moved |= bool(np.ptp(a) > 0)
    assert moved, "no output changed over the horizon: the comparison proves little"


@pytest.mark.parametrize("name", UNITS)
def test_state_round_trip(units, unzipped, name):
    md = read_model_description(unzipped[name])
    inputs = [v for v in md.modelVariables if v.causality == "input"]
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    vr_time = variables(md)["time"].valueReference
    fmu = slave(unzipped[name], md)
    fmu.enterInitializationMode(startTime=0.0)
    if name.endswith("Reference"):  # the sinusoid: the default step is flat where the replay runs
        fmu.setInt32([variables(md)["kind"].valueReference], [2])
    fmu.exitInitializationMode()

    def run(t, n):
        trace = []
        for _ in range(n):
            if inputs:
                fmu.setFloat64(
                    [v.valueReference for v in inputs],
                    [float(v.start or 0.0) + 0.2 * math.sin(3.0 * t + k) for k, v in enumerate(inputs)],
                )
            event, terminate, early, last = fmu.doStep(t, STEP)
            assert not (event or terminate or early) and last == t + STEP
            t = t + STEP
            assert fmu.getFloat64([vr_time]) == [t]
            trace.append(fmu.getFloat64(outputs))
        return t, np.array(trace)

    t, _ = run(0.0, 50)
    state = fmu.getFMUState()
    blob = fmu.serializeFMUState(state)
    _, first = run(t, 100)
    fmu.setFMUState(state)
    _, again = run(t, 100)
    assert again.tobytes() == first.tobytes()
    _, _ = run(t + 100 * STEP, 20)  # elsewhere, then back through the serialized bytes
    restored = fmu.deserializeFMUState(blob)
    fmu.setFMUState(restored)
    _, replay = run(t, 100)
    assert replay.tobytes() == first.tobytes()
    assert np.ptp(first, axis=0).max() > 0  # the replayed stretch is not a constant
    fmu.freeFMUState(state)
    fmu.freeFMUState(restored)
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize("name", [n for n in UNITS if not n.endswith("Reference")])
def test_nan_input_is_an_error_naming_it(units, unzipped, name):
    md = read_model_description(unzipped[name])
    target = next(v for v in md.modelVariables if v.causality == "input")
    log = Logged()
    fmu = slave(unzipped[name], md, log)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    fmu.doStep(0.0, STEP)
    with pytest.raises(FMICallException) as info:
        fmu.setFloat64([target.valueReference], [float("nan")])
    assert info.value.status == FMI3_ERROR
    assert f"input {target.name} = nan at t = 0.001 s is not finite" in log.errors()
    # the error is latched: the next step fails too, without moving time (fmi3_api.c's DoStep)
    do_step = fmu.dll["fmi3DoStep"]  # a pointer of our own: fmpy's doStep raises before the outputs
    do_step.argtypes = [c_void_p, c_double, c_double, c_bool] + [POINTER(c_bool)] * 3 + [POINTER(c_double)]
    do_step.restype = c_int
    flags, last = [c_bool(True) for _ in range(3)], c_double(-1.0)
    assert do_step(fmu.component, STEP, STEP, True, *(byref(f) for f in flags), byref(last)) == FMI3_ERROR
    assert [f.value for f in flags] == [False] * 3 and last.value == STEP
    assert "after an earlier error" in log.errors().splitlines()[-1]
    fmu.freeInstance()


def test_bad_parameter_fails_exit_initialization(unzipped):
    md = read_model_description(unzipped["CranePlant"])
    log = Logged()
    fmu = slave(unzipped["CranePlant"], md, log)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.setFloat64([variables(md)["m"].valueReference], [-1.0])
    with pytest.raises(FMICallException) as info:
        fmu.exitInitializationMode()
    assert info.value.function == "fmi3ExitInitializationMode" and info.value.status == FMI3_ERROR
    assert "parameter m = -1.0" in log.errors()
    fmu.freeInstance()


def test_types_and_unsupported_calls(unzipped):
    md = read_model_description(unzipped["ScaraReference"])
    v = variables(md)
    kind = v["kind"]
    assert kind.type == "Int32"
    log = Logged()
    fmu = slave(unzipped["ScaraReference"], md, log)
    fmu.enterInitializationMode(startTime=0.5)
    assert fmu.getInt32([kind.valueReference]) == [int(kind.start)]
    fmu.setInt32([kind.valueReference], [2])
    assert fmu.getInt32([kind.valueReference]) == [2]
    assert fmu.getFloat64([v["time"].valueReference]) == [0.5]
    for call, pattern in [
        (lambda: fmu.getFloat64([kind.valueReference]), f"variable {kind.name} is of type Int32, not Float64"),
        (lambda: fmu.getBoolean([kind.valueReference]), f"variable {kind.name} is of type Int32, not Boolean"),
        (lambda: fmu.getFloat32([kind.valueReference]), "has no Float32 variables"),
        (lambda: fmu.setInt8([0], [1]), "has no Int8 variables"),
        (lambda: fmu.getUInt64([0]), "has no UInt64 variables"),
        (lambda: fmu.getString([0]), "has no String variables"),
        (lambda: fmu.setFloat64([v["time"].valueReference], [1.0]), "independent variable time"),
        (lambda: fmu.getFloat64([len(v) + 5]), f"unknown value reference {len(v) + 5}"),
        (
            lambda: fmu.getDirectionalDerivative([0], [0], [1.0]),
            f"known {next(x.name for x in md.modelVariables if x.valueReference == 0)} is not an input",
        ),
        (lambda: fmu.enterEventMode(), "fmi3EnterEventMode is not allowed in state InitializationMode"),
        (lambda: fmu.getOutputDerivatives([0], [1]), "fmi3GetOutputDerivatives is not supported"),
    ]:
        with pytest.raises(FMICallException) as info:
            call()
        assert info.value.status == FMI3_ERROR and pattern in log.errors().splitlines()[-1], pattern
    assert fmu.getFloat32([]) == []  # nothing asked, nothing wrong
    fmu.exitInitializationMode()  # the refused calls latched nothing; Step Mode now (no event mode)
    fmu.doStep(0.5, STEP)
    assert fmu.getVersion() == "3.0"
    fmu.reset()
    fmu.freeInstance()


def test_boolean_parameter(unzipped):
    md = read_model_description(unzipped["ScaraFeedback"])
    flag = variables(md)["feedforward"]
    assert flag.type == "Boolean" and flag.start == "true"
    fmu = slave(unzipped["ScaraFeedback"], md, Logged())
    fmu.enterInitializationMode(startTime=0.0)
    assert fmu.getBoolean([flag.valueReference]) == [True]
    fmu.setBoolean([flag.valueReference], [False])
    assert fmu.getBoolean([flag.valueReference]) == [False]
    fmu.exitInitializationMode()
    fmu.doStep(0.0, STEP)
    fmu.freeInstance()


def test_model_exchange_instantiates_and_a_wrong_token_is_refused(unzipped):
    md = read_model_description(unzipped["CranePlant"])
    log = Logged()
    me = FMU3Model(guid=md.guid, unzipDirectory=unzipped["CranePlant"], instanceName="me", modelIdentifier="CranePlant")
    me.instantiate(logMessage=log)  # Model Exchange: tests/test_model_exchange.py
    me.freeInstance()
    wrong = FMU3Slave(
        guid="{not-the-token}",
        unzipDirectory=unzipped["CranePlant"],
        instanceName="wrong",
        modelIdentifier="CranePlant",
    )
    with pytest.raises(Exception, match="Failed to instantiate"):
        wrong.instantiate(logMessage=log)
    assert "instantiation token {not-the-token} does not match" in log.errors()
    wrong.freeLibrary()


def test_fmu_from_its_sources(units, tmp_path):
    """buildDescription.xml is enough for fmpy to rebuild the binary, to the same numbers."""
    pytest.importorskip("fmpy.build")
    if shutil.which("cmake") is None:
        pytest.skip("no cmake")
    from fmpy.build import build_platform_binary

    fmu3 = units["CranePlant"][1]
    unzipdir = tmp_path / "CranePlant"
    extract(str(fmu3), str(unzipdir))
    shutil.rmtree(unzipdir / "binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(unzipdir, build_dir=tmp_path / "build")
    md = read_model_description(str(fmu3))
    table = signals(md, np.linspace(0.0, 0.2, 21))
    kw = dict(stop_time=0.2, output_interval=STEP, input=table)
    rebuilt, shipped = simulate_fmu(str(unzipdir), **kw), simulate_fmu(str(fmu3), **kw)
    assert rebuilt.tobytes() == shipped.tobytes()
