"""Every parameter and input of every unit, both kinds: NaN, +inf, -inf and, where the maths has a
bound, values outside it are fmi2Error with one message naming the variable and the value, the
same text from the pythonfmu and the native unit; the bounds are declared as min / max in the
modelDescription (native FMI 2.0 and FMI 3.0 carry them), and the value at an inclusive bound
is accepted.

The expected bounds and messages are written out here from the maths (plants/, controllers/),
not read from fmus/: a unit that loses a check or declares another bound fails.
"""

import json
import math
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_fuzz import MODELS, Extracted

ERROR = 3
HALF_PI = math.pi / 2
# (low, high, low excluded, high excluded)
POSITIVE, NONNEGATIVE, ANGLE = (
    (0.0, math.inf, True, False),
    (0.0, math.inf, False, False),
    (-HALF_PI, HALF_PI, True, True),
)
SCARA_POSITIVE = {"m1", "m2", "m3", "m4", "l1", "l2", "r", "max_substep"}
CRANE_POSITIVE = {"m", "M", "J", "rho", "m0", "M0", "L0", "zeta1_0", "max_substep"}
KIND_TEXT = (
    "{0: 'step', 1: 'step through M(s)', 2: 'sinusoid', 3: 'sinusoid as the nominal loop follows it "
    "from rest (minus the free error of the lambda dynamics)'}"
)


def expected_bound(model: str, name: str):
    """The range the maths gives a variable: eqs 13-18 (masses, lengths > 0, frictions, g >= 0),
    eq 23 (L > 0, |theta| < pi/2), Hurwitz gains (> 0 each), M(s) of eq 20 (omega_m, xi_m > 0);
    None for any finite value."""
    if model.startswith("Scara") and name in SCARA_POSITIVE or name.startswith("lambda"):
        return POSITIVE
    if model.startswith("Scara") and (name.startswith("Fv[") or name == "g"):
        return NONNEGATIVE
    if model in ("CranePlant", "CraneFeedback"):  # L and theta: the feedback's inputs
        if name in CRANE_POSITIVE or name == "L":
            return POSITIVE
        if name == "g":
            return NONNEGATIVE
        if name in ("theta0", "theta"):
            return ANGLE
    if model.endswith("Reference") and name in ("omega_m", "xi_m"):
        return POSITIVE
    return None


def bound_text(bound) -> str:
    low, high, open_low, open_high = bound
    if low == 0.0 and high == math.inf:
        return f"finite and {'>' if open_low else '>='} 0"
    return f"finite and in {'(' if open_low else '['}{low!r}, {high!r}{')' if open_high else ']'}"


def outside(bound) -> list[float]:
    """Values the bound rejects: an excluded bound itself, a value beyond each side, and next to an
    included bound the nearest value outside (-5e-324 below 0)."""
    low, high, open_low, open_high = bound
    values = []
    if low > -math.inf:
        values += [low, low - 1.0] if open_low else [low - 1.0, -5e-324 if low == 0.0 else low - 1e-9]
    if high < math.inf:
        values += [high, high + 1.0] if open_high else [high + 1.0]
    return values


def parameter_message(name, value, bound):
    return f"bad parameter at t = 0.0 s: parameter {name} = {value!r} must be " + (
        bound_text(bound) if bound else "finite"
    )


def input_message(model, name, value):
    """At fmi2SetReal for NaN/Inf; a finite input outside the range fails where the model uses it
    (the crane feedback's configuration check: fmi2GetReal of F)."""
    if not math.isfinite(value):
        return f"input {name} = {value!r} at t = 0.0 s is not finite"
    if name == "L":
        return f"at t = 0.0 s: crane rope length L = {value!r} must be > 0"
    return f"at t = 0.0 s: crane rope angle theta = {value!r} reached |theta| >= pi/2"


@pytest.fixture(scope="module")
def kinds(fmu_dir, native_dir, fmi3_dir):
    """{kind: {model: Extracted}} for the pythonfmu, the native FMI 2.0 and FMI 3.0 units."""
    units = {
        kind: {m: Extracted(folder / f"{m}.fmu") for m in MODELS}
        for kind, folder in (("python", fmu_dir), ("native", native_dir), ("fmi3", fmi3_dir))
    }
    yield units
    for by_model in units.values():
        for u in by_model.values():
            shutil.rmtree(u.dir, ignore_errors=True)


def run_fmi3(unit: Extracted, name: str, value, causality: str):
    """``run`` through FMI 3.0 (fmi3Set/GetFloat64, fmi3SetInt32)."""
    from fmpy.fmi3 import FMU3Slave

    log = []
    fmu = FMU3Slave(
        guid=unit.md.guid,
        unzipDirectory=unit.dir,
        instanceName="fuzz",
        modelIdentifier=unit.md.coSimulation.modelIdentifier,
    )
    fmu.instantiate(logMessage=lambda env, status, category, message: log.append((status, message.decode())))
    var = next(v for v in unit.md.modelVariables if v.name == name)
    setter = {"Float64": fmu.setFloat64, "Int32": fmu.setInt32}[var.type]
    outputs = [o.valueReference for o in unit.md.modelVariables if o.causality == "output"]
    return _calls(
        fmu,
        log,
        (
            ("EnterInitializationMode", lambda: fmu.enterInitializationMode(startTime=0.0)),
            ("Set", lambda: causality == "parameter" and setter([var.valueReference], [value])),
            ("ExitInitializationMode", fmu.exitInitializationMode),
            ("Set", lambda: causality == "input" and setter([var.valueReference], [value])),
            ("GetReal", lambda: fmu.getFloat64(outputs)),
        ),
    )


def _calls(fmu, log, calls):
    """Make ``calls`` ((name, action) in order) until one fails with an Error, then end the
    instance: (the call that failed or None, the error messages logged)."""
    failed = None
    try:
        for call, action in calls:
            try:
                action()
            except FMICallException as err:
                assert err.status == ERROR, f"{call}: status {err.status}"
                failed = call
                break
    finally:
        if failed is None:  # after an error the FMU is in its error state: no Terminate (FMI 2.0.4 4.2.4)
            fmu.terminate()
        fmu.freeInstance()
    return failed, [m for s, m in log if s >= ERROR]


def run(unit: Extracted, name: str, value, causality: str):
    """Set ``name`` = ``value`` (a parameter in initialisation mode, an input after it; then F
    read, where the feedback uses L and theta): (the call that failed or None, the error log)."""
    fmu, log = unit.instance()
    var = next(v for v in unit.md.modelVariables if v.name == name)
    setter = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean}[var.type]
    outputs = [o.valueReference for o in unit.md.modelVariables if o.causality == "output"]
    return _calls(
        fmu,
        log,
        (
            ("SetupExperiment", lambda: fmu.setupExperiment(startTime=0.0)),
            ("EnterInitializationMode", fmu.enterInitializationMode),
            ("Set", lambda: causality == "parameter" and setter([var.valueReference], [value])),
            ("ExitInitializationMode", fmu.exitInitializationMode),
            ("Set", lambda: causality == "input" and setter([var.valueReference], [value])),
            ("GetReal", lambda: fmu.getReal(outputs)),
        ),
    )


def cases():
    """(model, variable, causality, value, expected failing call, expected message) over every
    Real, Integer parameter and input of every unit."""
    out = []
    for model, variables in VARIABLES.items():
        for name, causality, kind in variables:
            bound = expected_bound(model, name)
            if kind == "Boolean":
                continue  # every fmi2Boolean is true or false: nothing to reject
            if kind == "Integer":  # reference.kind: an enumeration 0..3
                for value in (-1, 4):
                    out.append(
                        (
                            model,
                            name,
                            causality,
                            value,
                            "ExitInitializationMode",
                            f"bad parameter at t = 0.0 s: parameter kind = {float(value)!r}: expected one of "
                            f"{KIND_TEXT}",
                        )
                    )
                continue
            values = [math.nan, math.inf, -math.inf] + (outside(bound) if bound else [])
            for value in values:
                if causality == "parameter":
                    out.append(
                        (model, name, causality, value, "ExitInitializationMode", parameter_message(name, value, bound))
                    )
                else:
                    out.append(
                        (
                            model,
                            name,
                            causality,
                            value,
                            "Set" if not math.isfinite(value) else "GetReal",
                            input_message(model, name, value),
                        )
                    )
    return out


def _variables():
    """{model: [(name, causality, type)]} from the pythonfmu units' declarations (the test's
    table is over what the units declare; a unit that adds a variable adds rows)."""
    from conftest import make_designs

    from varload.fmus.base import slave_class
    from varload.fmus.build import FIXED_UNITS, prefilter_spec, reference_configs

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        specs = (
            FIXED_UNITS
            + reference_configs()
            + [prefilter_spec(json.loads(p.read_text())) for p in make_designs(Path(tmp))]
        )
        for spec in specs:
            if spec.config is not None:
                (Path(tmp) / "unit_config.json").write_text(json.dumps(spec.config))
            slave = slave_class(spec.script)(instance_name="table", resources=tmp)
            out[spec.model_name] = [
                (d.name, d.causality, d.kind) for d in slave.declared.values() if d.causality in ("parameter", "input")
            ]
    return out


VARIABLES = _variables()
CASES = cases()


def _every_model_fast(cases):
    """Each unit's first case of each kind of value runs in the fast loop, the rest is slow:
    the whole table is ~1000 runs of three FMUs, past the fast loop's budget."""
    seen, out = set(), []
    for c in cases:
        key = (c[0], c[2], type(c[3]).__name__, math.isnan(c[3]) if isinstance(c[3], float) else c[3] < 0)
        out.append(pytest.param(*c, id=f"{c[0]}-{c[1]}-{c[3]!r}", marks=() if key not in seen else pytest.mark.slow))
        seen.add(key)
    return out


@pytest.mark.parametrize("model, name, causality, value, call, message", _every_model_fast(CASES))
def test_bad_value_is_one_error_naming_it_in_both_kinds(kinds, model, name, causality, value, call, message):
    seen = {}
    for kind, units in kinds.items():
        failed, errors = (run_fmi3 if kind == "fmi3" else run)(units[model], name, value, causality)
        assert failed == call, f"{kind}: {name} = {value!r} failed at {failed}, expected {call}; log {errors}"
        assert errors[0] == f"fuzz: {message}", f"{kind}: {errors}"
        seen[kind] = errors[0]
    assert seen["python"] == seen["native"] == seen["fmi3"]


@pytest.mark.parametrize(
    "model, name",
    [
        (m, n)
        for m, vs in VARIABLES.items()
        for n, c, k in vs
        if k == "Real" and expected_bound(m, n) and not expected_bound(m, n)[2]
    ],
)
def test_inclusive_bound_itself_is_accepted(kinds, model, name):
    """g = 0 and a friction of 0 are a valid model (no gravity, no friction): both kinds run."""
    for kind in ("python", "native"):
        assert run(kinds[kind][model], name, expected_bound(model, name)[0], "parameter") == (None, []), kind


def declared_bounds(fmu) -> dict:
    """{name: (min, max)} of the variables with a min or max in ``fmu``'s modelDescription."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    out = {}
    for sv in root.iter():
        if sv.tag in ("ScalarVariable", "Float64", "Int32"):
            typed = sv if sv.tag != "ScalarVariable" else next(iter(sv))
            if typed.get("min") is not None or typed.get("max") is not None:
                out[sv.get("name")] = (typed.get("min"), typed.get("max"))
    return out


def expected_declared(model) -> dict:
    out = {}
    for name, _, kind in VARIABLES[model]:
        if kind == "Integer":
            out[name] = ("0", "3")
        elif (bound := expected_bound(model, name)) is not None:
            low, high = bound[:2]
            out[name] = (repr(low) if math.isfinite(low) else None, repr(high) if math.isfinite(high) else None)
    return out


@pytest.mark.parametrize("model", MODELS)
def test_min_max_declared_in_every_kind(fmu_dir, native_dir, fmi3_dir, model):
    expected = expected_declared(model)
    for folder in (fmu_dir, native_dir, fmi3_dir):
        assert declared_bounds(folder / f"{model}.fmu") == expected, folder


@pytest.mark.parametrize("model", MODELS)
def test_validate_fmu_stays_empty(fmu_dir, native_dir, fmi3_dir, model):
    from fmpy.validation import validate_fmu

    for folder in (fmu_dir, native_dir, fmi3_dir):
        assert validate_fmu(str(folder / f"{model}.fmu")) == [], folder


BOUNDED = [
    (m, n)
    for m, vs in VARIABLES.items()
    for n, c, k in vs
    if c == "parameter" and k == "Real" and expected_bound(m, n) and expected_bound(m, n)[0] == 0.0
]


@pytest.mark.slow  # 40 examples of three FMUs: 8 s
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=st.sampled_from(BOUNDED), magnitude=st.floats(min_value=5e-324, max_value=1.7e308))
def test_any_negative_value_of_a_nonnegative_parameter_is_rejected(kinds, case, magnitude):
    """Any value below a bound at 0 (hypothesis picks the magnitude: subnormal to near overflow)
    is the same error from both kinds, with the value printed as Python's repr."""
    model, name = case
    bound = expected_bound(model, name)
    value = -magnitude
    for kind in ("python", "native"):
        failed, errors = run(kinds[kind][model], name, value, "parameter")
        assert failed == "ExitInitializationMode"
        assert errors[0] == f"fuzz: {parameter_message(name, value, bound)}"
