"""Model Exchange of the native units (fmus/native/model_exchange.py, runtime/varload_me.c).

Checked against independent computations: the directional derivatives against central finite
differences of the same FMU and against the complex-step Jacobian of the Python unit (its own
``derivatives()`` and ``compute_outputs()``, not the trace); the modelDescription's
dependencies against the Jacobian's sparsity; ME in fmpy's CVode against the co-simulation
unit; the crossed event indicator against the co-simulation step's message.
"""

import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from me_host import MeUnit

from varload.fmus.base import slave_class
from varload.fmus.build import unit_module
from varload.plants import crane, scara

UNITS = [
    "ScaraPlant",
    "CranePlant",
    "ScaraFeedback",
    "CraneFeedback",
    "ScaraReference",
    "CraneReference",
    "ScaraPreFilter",
    "CranePreFilter",
]
WITH_KNOWNS = [u for u in UNITS if not u.endswith("Reference")]


def uncertain(model, rng) -> dict:
    """Random parameters of the uncertainty box (Tables 1, 2): the plants' true ones, the
    feedbacks' nominal ones."""
    if model in ("ScaraPlant", "ScaraFeedback"):  # Fv1 is the FMU's Fv[1]
        return {u.name if u.name == "m4" else f"Fv[{u.name[2]}]": rng.uniform(u.low, u.high) for u in scara.UNCERTAIN}
    if model == "CranePlant":
        return {u.name: rng.uniform(u.low, u.high) for u in crane.UNCERTAIN}
    if model == "CraneFeedback":
        return {f"{u.name}0": rng.uniform(u.low, u.high) for u in crane.UNCERTAIN}
    return {"additive": True} if model == "CranePreFilter" else {}


def random_point(unit: MeUnit, model, rng) -> tuple[np.ndarray, dict]:
    """(states, inputs) inside the model's domain: the crane's rope taut, L > 0, |theta| < pi/2."""
    x = rng.uniform(-1.0, 1.0, unit.nx)
    u = {n: rng.uniform(-1.0, 1.0) for n in unit.inputs}
    if model == "CranePlant":
        x[1], x[2] = rng.uniform(1.0, 3.0), rng.uniform(-0.5, 0.5)
        u["T"] = rng.uniform(8.0, 12.0)
    if model == "CraneFeedback":
        x = np.array([rng.uniform(8.0, 12.0), rng.uniform(-1.0, 1.0)])  # zeta1: the rope tension
        u.update({"L": rng.uniform(1.0, 3.0), "theta": rng.uniform(-0.5, 0.5), "zr": rng.uniform(1.5, 2.5)})
    if model == "ScaraPlant":
        u["tau[3]"] = rng.uniform(-60.0, -40.0)  # about the slide's weight
    return x, u


@pytest.fixture
def me(native_dir, fmi3_dir, tmp_path):
    made = []

    def make(model, version=2):
        unit = MeUnit(
            (native_dir if version == 2 else fmi3_dir) / f"{model}.fmu", tmp_path / f"{model}{version}{len(made)}"
        )
        made.append(unit)
        return unit

    yield make
    for unit in made:
        unit.free()


@pytest.mark.parametrize("version", [2, 3])
def test_fmpy_validation_is_empty_with_model_exchange(native_dir, fmi3_dir, version):
    for model in UNITS:
        fmu = (native_dir if version == 2 else fmi3_dir) / f"{model}.fmu"
        assert validate_fmu(str(fmu)) == [], model
        with zipfile.ZipFile(fmu) as z:
            text = z.read("modelDescription.xml").decode()
        assert "<ModelExchange" in text and "<CoSimulation" in text
        assert text.count("providesDirectionalDerivative") == 2


def _at_point(me, model, version, seed):
    rng = np.random.default_rng(seed)
    unit = me(model, version)
    unit.initialize(uncertain(model, rng))
    unit.continuous()
    x, u = random_point(unit, model, rng)
    unit.set_states(x)
    unit.set(u)
    return unit, x, u


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("model", WITH_KNOWNS)
def test_directional_derivatives_equal_central_differences(me, model, version):
    """J from fmi*GetDirectionalDerivative against central differences of the same FMU, at three
    random points: relative 1e-6 of the Jacobian's scale (h = 1e-5: truncation ~1e-10, rounding ~1e-11)."""
    for seed in range(3):
        unit, x, u = _at_point(me, model, version, seed)
        unknowns, knowns = unit.derivatives + unit.outputs, unit.states + unit.inputs
        J = unit.jacobian(unknowns, knowns)
        point = dict(zip(unit.states, x)) | u

        def values(at):
            unit.set_states([at[s] for s in unit.states])
            unit.set({n: at[n] for n in unit.inputs})
            return np.concatenate([unit.get_derivatives(), unit.get(unit.outputs)])

        fd = np.empty_like(J)
        for j, k in enumerate(knowns):
            h = 1e-5 * max(1.0, abs(point[k]))
            fd[:, j] = (values(point | {k: point[k] + h}) - values(point | {k: point[k] - h})) / (2 * h)
        scale = max(1.0, np.abs(J).max())
        np.testing.assert_allclose(J, fd, rtol=0, atol=1e-6 * scale, err_msg=f"{model} seed {seed}")


def _python_unit(fmu, model, parameters, tmp_path):
    """The pythonfmu unit's slave object, configured with ``parameters``."""
    resources = tmp_path / f"py_{model}"
    resources.mkdir(exist_ok=True)
    with zipfile.ZipFile(fmu) as z:
        if "resources/unit_config.json" in z.namelist():
            (resources / "unit_config.json").write_bytes(z.read("resources/unit_config.json"))
    slave = slave_class(f"{unit_module(model)}.py")(instance_name="py", resources=str(resources))
    for name, value in parameters.items():
        d = slave.declared[name]
        if d.index is None:
            setattr(slave, d.attr, value)
        else:
            getattr(slave, d.attr)[d.index] = value
    slave.configure()
    slave.initialized = True
    return slave


def _complex_jacobian(slave, states, inputs, x, u, h=1e-30):
    """d(derivatives, outputs)/d(states, inputs) of the Python unit by the complex step (exact to
    rounding: no subtraction)."""
    declared = [d for d in slave.declared.values()]
    outputs = [d for d in declared if d.causality == "output"]
    attr = slave.hidden_state[0] if slave.hidden_state else None
    columns = []
    for j in range(len(states) + len(inputs)):
        for d in declared:  # complex copies of the inputs and outputs
            if d.causality in ("input", "output"):
                setattr(slave, d.attr, np.array(getattr(slave, d.attr), dtype=complex))
        for name, value in u.items():
            d = slave.declared[name]
            getattr(slave, d.attr)[d.index] = value + (1j * h if j == len(states) + inputs.index(name) else 0)
        if attr:
            setattr(slave, attr, np.array(x, dtype=complex) + 1j * h * (np.arange(len(x)) == j))
        dx = slave.derivatives() if attr else []
        slave.compute_outputs()
        y = [getattr(slave, d.attr)[d.index] for d in outputs]
        columns.append(np.imag(np.concatenate([np.asarray(dx, dtype=complex), np.asarray(y, dtype=complex)])) / h)
    return np.column_stack(columns), [d.name for d in outputs]


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("model", WITH_KNOWNS)
def test_directional_derivatives_equal_the_python_models_jacobian(me, native_dir, model, version, tmp_path):
    """The generated exact Jacobian equals the complex-step Jacobian of the Python unit (the maths
    of plants/ and controllers/ run on complex numbers) to 1e-10 of its scale."""
    for seed in range(3):
        rng = np.random.default_rng(seed)
        parameters = uncertain(model, rng)
        unit, x, u = _at_point(me, model, version, seed)
        slave = _python_unit(native_dir / f"{model}.fmu", model, parameters, tmp_path)
        J_py, outputs = _complex_jacobian(slave, unit.states, unit.inputs, x, u)
        assert outputs == unit.outputs
        J = unit.jacobian(unit.derivatives + unit.outputs, unit.states + unit.inputs)
        np.testing.assert_allclose(
            J, J_py, rtol=0, atol=1e-10 * max(1.0, np.abs(J_py).max()), err_msg=f"{model} seed {seed}"
        )


@pytest.mark.parametrize("model", WITH_KNOWNS)
def test_dependencies_are_the_jacobians_sparsity(me, model):
    """Outputs and Derivatives list exactly the knowns whose column of J is not zero (at three
    random points: a structural zero is zero at all of them). The pre-filter's A, B, C are
    parameters: its dependencies are those of dense matrices (D's zeros are enforced)."""
    nonzero = None
    for seed in range(3):
        unit, x, u = _at_point(me, model, 2, seed)
        if model.endswith("PreFilter"):  # A, B, C are parameters: dense ones show every structural entry
            unit = me(model)
            rng = np.random.default_rng(seed)
            dense = {
                v.name: rng.uniform(-1, 1)
                for v in unit.md.modelVariables
                if v.causality == "parameter" and v.name[0] in "ABC" and v.name[1] == "["
            }
            unit.initialize({**uncertain(model, rng), **dense})
            unit.continuous()
            unit.set_states(x)
            unit.set(u)
        unknowns, knowns = unit.derivatives + unit.outputs, unit.states + unit.inputs
        found = np.abs(unit.jacobian(unknowns, knowns)) > 0
        nonzero = found if nonzero is None else nonzero | found
    listed = {**{d.variable.name: d for d in unit.md.outputs}, **{d.variable.name: d for d in unit.md.derivatives}}
    for i, name in enumerate(unknowns):
        declared = {v.name for v in listed[name].dependencies}
        assert declared == {k for k, hit in zip(knowns, nonzero[i]) if hit}, name


def test_a_parameter_as_known_is_refused_with_its_name(me):
    unit, _, _ = _at_point(me, "CranePlant", 2, 0)
    with pytest.raises(FMICallException):
        unit.directional(["der(x[4])"], ["m"], [1.0])
    assert any("known m is not a continuous state or an input" in m for m in unit.messages), unit.messages
    with pytest.raises(FMICallException):
        unit.directional(["M"], ["F"], [1.0])
    assert any("unknown M is not an output or a state derivative" in m for m in unit.messages)


def _steps(model, n=20, seed=1):
    """A recorded piecewise-constant input: n levels 0.1 s apart (a master's held inputs)."""
    rng = np.random.default_rng(seed)
    names = {"CranePlant": ("F", "T"), "ScaraPlant": ("tau[1]", "tau[2]", "tau[3]", "tau[4]")}[model]
    base = {
        "F": (0.0, 0.5),
        "T": (9.81, 0.5),
        "tau[1]": (0.0, 1.0),
        "tau[2]": (0.0, 1.0),
        "tau[3]": (-49.05, 2.0),
        "tau[4]": (0.0, 0.1),
    }
    levels = np.array([[base[n][0] + base[n][1] * rng.uniform(-1, 1) for n in names] for _ in range(n)])
    rows = []
    for k in range(n):  # the level holds on [0.1 k, 0.1 (k + 1)): a jump at each change
        rows += [(0.1 * k, *levels[k]), (0.1 * (k + 1), *levels[k])]
    return np.array(rows, dtype=[("time", float)] + [(n, float) for n in names]), names, levels


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("model", ["CranePlant", "ScaraPlant"])
def test_model_exchange_in_cvode_equals_co_simulation(native_dir, fmi3_dir, model, version):
    """fmpy's CVode (rtol 1e-10) on the ME interface against the CS unit stepped at h = 1 ms with
    the same held input (RK4, global error ~1e-12 here): they agree to 1e-7, the CVode
    tolerance's reach on states of order 1 over 2 s, far below any control effect."""
    fmu = str((native_dir if version == 2 else fmi3_dir) / f"{model}.fmu")  # CS: the FMI 2 unit (same model.c)
    signal, names, levels = _steps(model)
    outputs = {"CranePlant": ["xm", "zm", "theta", "L"], "ScaraPlant": ["q[1]", "q[2]", "q[3]", "q[4]"]}[model]
    me = simulate_fmu(
        fmu,
        fmi_type="ModelExchange",
        stop_time=2.0,
        relative_tolerance=1e-10,
        output_interval=0.1,
        input=signal,
        output=outputs,
    )
    from varload.cosim.unit import Unit

    cs = Unit(native_dir / f"{model}.fmu", "cs")
    cs.initialize()
    h, got = 1e-3, []
    for k in range(2000):
        t = k * h
        if k % 100 == 0:
            got.append(cs.get(outputs))
            cs.set(dict(zip(names, levels[k // 100])))
        cs.step(t, h)
    got.append(cs.get(outputs))
    cs.free()
    at = {round(t, 9): i for i, t in enumerate(me["time"])}
    expected = np.array([[me[o][at[round(0.1 * k, 9)]] for o in outputs] for k in range(21)])
    np.testing.assert_allclose(np.array(got), expected, rtol=0, atol=1e-7)


@pytest.mark.parametrize("version", [2, 3])
def test_a_slack_rope_ends_the_run_with_the_co_simulation_message(native_dir, fmi3_dir, version):
    """T ramps down until the tension crosses zero: CVode's root finding stops there and the unit
    ends the run with the step's message; T_L = 0 is where the analytic tension (linear in T)
    vanishes."""
    fmu = str((native_dir if version == 2 else fmi3_dir) / "CranePlant.fmu")
    signal = np.array([(0.0, 0.0, 9.81), (2.0, 0.0, -20.0)], dtype=[("time", float), ("F", float), ("T", float)])
    logged = []

    def logger(*args):
        logged.append(args[-1].decode())

    with pytest.raises(Exception, match="CompletedIntegratorStep|NewDiscreteStates"):
        simulate_fmu(fmu, fmi_type="ModelExchange", stop_time=2.0, relative_tolerance=1e-8, input=signal, logger=logger)
    error = next(m for m in logged if "slack rope" in m)
    assert (
        "slack rope: tension T_L = " in error
        and "must stay > 0 (the rigid-rope model of eq 23 no longer holds)" in error
    )
    t = float(error.split("at t = ")[1].split(" s")[0])
    # at rest the load hangs: T_L = (Jw m g + m T) / (m + Jw) = 0 when T = -Jw g (F = 0, no swing)
    p = crane.CraneParams()
    T_zero = -p.Jw * p.g
    t_zero = (9.81 - T_zero) / (9.81 + 20.0) * 2.0
    assert abs(t - t_zero) < 1e-6


def test_reference_step_is_a_time_event(me):
    """The reference's step is announced as the next time event; its outputs jump there, from the
    initial values to the amplitudes."""
    unit = me("CraneReference")
    assert unit.initialize({"kind": 0, "t_step": 0.7}) == pytest.approx(0.7)
    unit.continuous()
    initial, amplitude = unit.get(["initial[1]", "initial[2]"]), unit.get(["amplitude[1]", "amplitude[2]"])
    assert not np.array_equal(initial, amplitude)
    unit.fmu.setTime(0.7 - 1e-6)
    np.testing.assert_array_equal(unit.get(["y[1]", "y[2]"]), initial)
    unit.fmu.enterEventMode()
    unit.fmu.setTime(0.7)
    assert unit.event_update() is None  # no time event after the step
    np.testing.assert_array_equal(unit.get(["y[1]", "y[2]"]), amplitude)


def test_two_instances_in_one_process_are_independent(me):
    """Two ME instances with different loads, interleaved: each one's derivatives and Jacobian
    equal those of an instance alone (no state shared through the library)."""
    a, xa, ua = _at_point(me, "CranePlant", 2, 11)
    b, xb, ub = _at_point(me, "CranePlant", 2, 12)
    together = []
    for unit in (a, b, a):
        together.append((unit.get_derivatives(), unit.jacobian(unit.derivatives, unit.states + unit.inputs)))
    alone, _, _ = _at_point(me, "CranePlant", 2, 11)
    np.testing.assert_array_equal(together[0][0], alone.get_derivatives())
    np.testing.assert_array_equal(together[2][1], alone.jacobian(alone.derivatives, alone.states + alone.inputs))
    assert not np.allclose(together[0][0], together[1][0])


@pytest.mark.slow  # a thousand ME life cycles per unit
def test_a_thousand_model_exchange_cycles_do_not_grow_memory(native_dir, tmp_path):
    """Instantiate, initialise, evaluate derivatives and a Jacobian column, free: 1000 times per
    unit in one process; the resident set grows less than 0.5 KiB per cycle after the first 100."""
    from fmpy import extract

    def rss_kib():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * 4  # 4 KiB pages

    for model in UNITS:  # one loaded library: what grows is the unit's, not the host's
        unit = MeUnit(extract(str(native_dir / f"{model}.fmu"), str(tmp_path / model)), None)
        for k in range(1000):
            unit.renew()
            unit.initialize()
            unit.continuous()
            unit.get_derivatives()
            if unit.states or unit.inputs:
                unit.directional(unit.derivatives + unit.outputs, [(unit.states + unit.inputs)[0]], [1.0])
            unit.fmu.terminate()
            if k == 99:
                warm = rss_kib()
        unit.fmu.freeInstance()
        growth = (rss_kib() - warm) / 900
        assert growth < 0.5, f"{model}: {growth:.2f} KiB per cycle"
