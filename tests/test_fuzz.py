"""Every FMU under fuzzed parameters, inputs and step sizes, driven through fmpy's FMU2Slave.

Properties (FMI 2.0 section 2.1.3 on status codes):
* the process never crashes and no call returns fmi2Fatal or fmi2Pending;
* every call that does not return fmi2OK logged at least one message of status >= Warning
  during that call, and that message is what the host sees;
* after a model error every later fmi2DoStep is refused with fmi2Error (the unit is latched);
  a step refused for its size (h <= 0, not finite) is a misuse that latches nothing;
* while every call returned fmi2OK, every output read is finite;
* terminate and freeInstance succeed in any state.
"""

import math
import shutil
import tempfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from varload.cosim.archive import safe_extract

pytestmark = pytest.mark.slow  # hypothesis drives every FMU

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
MODELS = [
    "ScaraPlant",
    "ScaraFeedback",
    "CranePlant",
    "CraneFeedback",
    "ScaraReference",
    "CraneReference",
    "ScaraPreFilter",
    "CranePreFilter",
]
SPECIAL = [0.0, -0.0, -1.0, 1e-300, -1e-300, 1e300, -1e300, math.nan, math.inf, -math.inf]


class Extracted:
    """One FMU unpacked once; ``instance()`` makes fresh instances with a message log."""

    def __init__(self, fmu: Path):
        self.dir = tempfile.mkdtemp(prefix="varload_fuzz_")
        safe_extract(fmu, self.dir)
        self.md = read_model_description(self.dir)
        self.by_causality = {}
        for v in self.md.modelVariables:
            self.by_causality.setdefault(v.causality, []).append(v)

    def instance(self):
        log: list[tuple[int, str]] = []

        def on_log(env, name, status, category, message):
            log.append((status, message.decode("utf-8", "replace")))

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(on_log)
        fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName="fuzz",
        )
        fmu.instantiate(callbacks=callbacks, loggingOn=False)
        fmu._varload_keep = (callbacks, on_log)  # ctypes must not collect the callback
        return fmu, log


@pytest.fixture(scope="module")
def extracted(any_fmu_dir):
    units = {m: Extracted(any_fmu_dir / f"{m}.fmu") for m in MODELS}
    yield units
    for u in units.values():
        shutil.rmtree(u.dir, ignore_errors=True)


def around(start: float):
    """Values near a variable's start value (the valid region), or anything at all."""
    return st.one_of(
        st.floats(0.5, 1.5).map(lambda f: start * f),
        st.sampled_from(SPECIAL),
        st.floats(allow_nan=True, allow_infinity=True),
    )


def value_for(var):
    if var.type == "Real":
        return around(float(var.start) if var.start is not None else 0.0)
    if var.type == "Integer":
        return st.integers(-3, 5)
    if var.type == "Boolean":
        return st.booleans()
    raise AssertionError(f"unexpected type {var.type} of {var.name}")


@st.composite
def scenario(draw, unit: Extracted):
    params = unit.by_causality.get("parameter", [])
    inputs = unit.by_causality.get("input", [])
    chosen = draw(st.lists(st.sampled_from(params), max_size=4, unique_by=lambda v: v.name)) if params else []
    p_values = [(v, draw(value_for(v))) for v in chosen]
    steps = []
    for _ in range(draw(st.integers(1, 3))):
        changed = draw(st.lists(st.sampled_from(inputs), max_size=3, unique_by=lambda v: v.name)) if inputs else []
        h = draw(st.one_of(st.floats(1e-4, 0.05), st.sampled_from([0.0, -0.01, math.nan, math.inf, 1e9])))
        steps.append(([(v, draw(value_for(v))) for v in changed], h))
    return p_values, steps


def call(fmu, log, what, fn, *args):
    """Run one FMI call; return its status after checking the status-and-message rules."""
    before = len(log)
    try:
        fn(*args)
        status = OK
    except FMICallException as err:
        status = err.status
    assert status in (OK, WARNING, DISCARD, ERROR), f"{what} returned status {status}; log: {log[before:]}"
    if status != OK:
        assert any(s >= WARNING for s, _ in log[before:]), f"{what} returned {status} without a message"
    return status


def set_values(fmu, pairs):
    for var, value in pairs:
        setter = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean}[var.type]
        yield var.name, value, (lambda s=setter, r=var.valueReference, x=value: s([r], [x]))


def exercise(unit: Extracted, p_values, steps):
    fmu, log = unit.instance()
    outputs = [v.valueReference for v in unit.by_causality.get("output", [])]
    failed = False
    t = 0.0
    try:
        worst = call(fmu, log, "setupExperiment", fmu.setupExperiment, None, 0.0)
        worst = max(worst, call(fmu, log, "enterInitializationMode", fmu.enterInitializationMode))
        for name, value, do in set_values(fmu, p_values):
            worst = max(worst, call(fmu, log, f"set {name} = {value!r}", do))
        worst = max(worst, call(fmu, log, "exitInitializationMode", fmu.exitInitializationMode))
        for changes, h in steps:
            for name, value, do in set_values(fmu, changes):
                worst = max(worst, call(fmu, log, f"set {name} = {value!r}", do))
            if outputs:
                got = []
                status = call(fmu, log, "getReal", lambda: got.extend(fmu.getReal(outputs)))
                if max(worst, status) == OK:
                    assert all(math.isfinite(x) for x in got), f"OK with non-finite outputs {got}; log {log}"
                worst = max(worst, status)
            failed = failed or worst >= ERROR
            status = call(fmu, log, f"doStep({t!r}, {h!r})", fmu.doStep, t, h)
            if failed:
                assert status == ERROR, f"doStep after an error returned {status}"
            if math.isfinite(h) and h > 0.0:  # else refused: the unit stays as it was
                worst = max(worst, status)
            failed = failed or worst >= ERROR
            if status == OK:
                t += h
    finally:
        try:
            fmu.terminate()
        except FMICallException as err:
            assert err.status in (OK, WARNING, DISCARD, ERROR), f"terminate returned {err.status}"
        fmu.freeInstance()


@pytest.mark.parametrize("model", MODELS)
def test_fuzzed_calls_return_standard_statuses_with_messages(extracted, model):
    unit = extracted[model]

    @settings(
        max_examples=60,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(scenario(unit))
    def run(case):
        exercise(unit, *case)

    run()
