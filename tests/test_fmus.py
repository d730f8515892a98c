"""Every unit as an FMU, driven alone through fmpy: validation, equality with the numpy code
it wraps (an independent solve_ivp / python-control computation), FMU state, independence."""

import json

import control as ct
import numpy as np
import pytest
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from varload.controllers.crane import CraneFeedback as FlatFeedback
from varload.controllers.scara import ScaraFeedback as ComputedTorque
from varload.cosim.unit import Unit
from varload.plants import crane, scara
from varload.plants.crane import CraneParams
from varload.plants.scara import ScaraParams

ALL = [
    "ScaraPlant",
    "ScaraFeedback",
    "CranePlant",
    "CraneFeedback",
    "ScaraReference",
    "CraneReference",
    "ScaraPreFilter",
    "CranePreFilter",
]
Q = [f"q[{i}]" for i in range(1, 5)]
QD = [f"qd[{i}]" for i in range(1, 5)]
TAU = [f"tau[{i}]" for i in range(1, 5)]
CRANE_X = ["R", "L", "theta", "Rd", "Ld", "thetad"]
CRANE_REF = [f"{a}r{d}" for d in ("", "_d", "_dd", "_d3", "_d4") for a in ("x", "z")]
SCARA_REF = [f"{s}[{i}]" for s in ("yr", "yr_d", "yr_dd") for i in range(1, 5)]


@pytest.fixture
def unit(any_fmu_dir):
    made = []

    def make(model, name=None, **kwargs):
        u = Unit(any_fmu_dir / f"{model}.fmu", name or model.lower(), **kwargs)
        made.append(u)
        return u

    yield make
    for u in made:
        u.free()


@pytest.mark.parametrize("model", ALL)
def test_model_description_validates_clean(any_fmu_dir, model):
    assert validate_fmu(str(any_fmu_dir / f"{model}.fmu")) == []


def zoh_reference(rhs, x0, inputs, h):
    """solve_ivp over each communication step with the input held: the plant's exact answer."""
    xs, x = [np.asarray(x0, float)], np.asarray(x0, float)
    for u in inputs:
        x = solve_ivp(lambda t, z: rhs(z, u), (0.0, h), x, method="DOP853", rtol=1e-11, atol=1e-12).y[:, -1]
        xs.append(x)
    return np.array(xs)


def test_scara_plant_equals_solve_ivp(unit):
    p = ScaraParams(m4=2.4, Fv2=0.7)
    plant = unit("ScaraPlant")
    plant.initialize({"m4": p.m4, "Fv[2]": p.Fv2, "q0[2]": 0.3, "qd0[1]": 0.5})
    h, n = 0.01, 1000
    t = h * np.arange(n)
    inputs = np.column_stack(
        [2.0 * np.sin(t), 1.5 * np.cos(0.7 * t), -(p.m3 + p.m4) * p.g + np.sin(3 * t), 0.3 * np.sin(2 * t)]
    )
    out = [plant.get(Q + QD)]
    for k in range(n):
        plant.set(dict(zip(TAU, inputs[k])))
        plant.step(t[k], h)
        out.append(plant.get(Q + QD))
    x0 = np.array([0, 0.3, 0, 0, 0.5, 0, 0, 0])
    expected = zoh_reference(lambda x, u: scara.rhs(x, u, p), x0, inputs, h)
    assert np.abs(np.array(out) - expected).max() < 1e-7


def test_crane_plant_equals_solve_ivp(unit):
    p = CraneParams(m=1.3, M=0.5)
    plant = unit("CranePlant")
    plant.initialize({"m": p.m, "M": p.M})
    h, n = 0.01, 1000
    t = h * np.arange(n)
    inputs = np.column_stack([0.2 * np.sin(1.3 * t), p.m * p.g + 0.5 * np.sin(2.0 * t)])
    out = [plant.get(CRANE_X)]
    for k in range(n):
        plant.set(dict(zip(["F", "T"], inputs[k])))
        plant.step(t[k], h)
        out.append(plant.get(CRANE_X))
    expected = zoh_reference(lambda x, u: crane.rhs(x, u, p), crane.idle_state(0, 2, p), inputs, h)
    assert np.abs(np.array(out) - expected).max() < 1e-7
    xm = plant.get(["xm", "zm"])
    np.testing.assert_allclose(xm, crane.load_position(expected[-1], p), atol=1e-7)


def test_scara_feedback_equals_controller(unit):
    rng = np.random.default_rng(5)
    p0 = ScaraParams(m4=3.5)
    fb = unit("ScaraFeedback")
    fb.initialize({"m4": p0.m4, "lambda1[2]": 6.0, "lambda2[2]": 9.0})
    ref_fb = ComputedTorque(p0, lambda1=[4, 6, 4, 4], lambda2=[4, 9, 4, 4])
    for _ in range(20):
        q, qd, ref = rng.normal(size=4), rng.normal(size=4), rng.normal(size=(3, 4))
        fb.set(dict(zip(Q + QD + SCARA_REF, np.concatenate([q, qd, ref.reshape(-1)]))))
        np.testing.assert_allclose(fb.get(TAU), ref_fb.torque(q, qd, ref), rtol=1e-12, atol=1e-12)


def test_crane_feedback_equals_controller(unit):
    rng = np.random.default_rng(6)
    for _ in range(5):
        zeta = np.array([rng.uniform(5, 15), rng.normal()])
        fb = unit("CraneFeedback")
        fb.initialize({"zeta1_0": zeta[0], "zeta2_0": zeta[1], "m0": 1.2})
        ctrl = FlatFeedback(CraneParams(m=1.2))
        for _ in range(4):
            x = np.array([rng.normal(), rng.uniform(1, 3), rng.uniform(-0.5, 0.5), *rng.normal(size=3)])
            ref = rng.normal(size=(5, 2))
            fb.set(dict(zip(CRANE_X + CRANE_REF, np.concatenate([x, ref.reshape(-1)]))))
            u, _ = ctrl.control(x, zeta, ref)
            np.testing.assert_allclose(fb.get(["F", "T"]), u, rtol=1e-12, atol=1e-12)
            np.testing.assert_array_equal(fb.get(["zeta1", "zeta2"]), zeta)


@pytest.mark.parametrize("system, n", [("scara", 4), ("crane", 2)])
def test_prefilter_step_response_equals_forced_response(unit, fmu_dir, system, n):
    K = json.loads((fmu_dir / f"{system}.json").read_text())["K"]
    sysK = ct.ss(*(np.array(K[k]) for k in "ABCD"))
    pf = unit(f"{system.capitalize()}PreFilter")
    pf.initialize()
    h, steps = 0.01, 500
    r = np.linspace(0.5, 1.0, n)  # r - y held constant: a step into K at t = 0
    out = []
    for k in range(steps + 1):
        pf.set(dict(zip([f"r[{i}]" for i in range(1, n + 1)], r)))
        out.append(pf.get([f"u[{i}]" for i in range(1, n + 1)]))
        pf.step(k * h, h)
    T = h * np.arange(steps + 1)
    expected = ct.forced_response(sysK, T, np.tile(r[:, None], (1, T.size))).outputs
    np.testing.assert_allclose(np.array(out), expected.T, rtol=0, atol=1e-8)


def test_references_equal_controller_references(unit):
    from varload.controllers.reference import Step, crane_sinusoid

    ref = unit("CraneReference")
    ref.initialize()
    names = [f"y{d}[{i}]" for d in ("", "_d", "_dd", "_d3", "_d4") for i in (1, 2)]
    for k in range(50):
        expected = crane_sinusoid().evaluate(k * 0.1, 4).reshape(-1)
        np.testing.assert_allclose(ref.get(names), expected, rtol=0, atol=1e-13)
        ref.step(k * 0.1, 0.1)
    s = unit("ScaraReference")
    s.initialize({"amplitude[3]": 0.2})
    step = Step([1.0, 1.0, 0.2, 1.0], t_step=1.0)
    h = 0.1
    for k in range(20):  # time k*h: 10*0.1 lands 1e-16 off 1.0 and must count as the step
        np.testing.assert_array_equal(s.get([f"y[{i}]" for i in range(1, 5)]), step.evaluate(round(k * h, 9), 0)[0])
        s.step(k * h, h)


def drive_inputs(model):
    """A few inputs that keep every unit away from its singular points."""
    return {
        "ScaraPlant": {n: v for n, v in zip(TAU, [1.0, -0.5, -50.0, 0.2])},
        "ScaraFeedback": dict(zip(Q + QD + SCARA_REF, np.linspace(0.1, 0.9, 20))),
        "CranePlant": {"F": 0.5, "T": 9.0},
        "CraneFeedback": dict(
            zip(CRANE_X + CRANE_REF, [0.0, 2.0, 0.1, 0.1, 0.0, 0.1, 0.2, 2.1, 0.1, 0, 0, 0, 0, 0, 0, 0])
        ),
        "ScaraReference": {},
        "CraneReference": {},
        "ScaraPreFilter": {f"r[{i}]": 0.3 * i for i in range(1, 5)},
        "CranePreFilter": {"r[1]": 1.0, "r[2]": 2.0, "y[2]": 1.5},
    }[model]


def outputs_of(u):
    return [v.name for v in u.md.modelVariables if v.causality == "output"]


@pytest.mark.parametrize("model", ALL)
def test_state_rewind_and_replay_is_bit_identical(unit, model):
    u = unit(model)
    u.initialize()
    u.set(drive_inputs(model))
    names, h = outputs_of(u), 0.1  # 2.5 s: past the SCARA step at 1 s
    for k in range(5):
        u.step(k * h, h)
    state = u.get_state()
    blob = u.serialize(state)

    def run():
        rows = []
        for k in range(5, 25):
            u.step(k * h, h)
            rows.append(u.get(names))
        return np.array(rows)

    first = run()
    u.set_state(state)
    again = run()
    u.set_state(u.deserialize(blob))
    third = run()
    u.free_state(state)
    assert np.array_equal(first, again) and np.array_equal(first, third)
    if model != "ScaraFeedback":  # every other unit has a state or a clock: the replay is not trivial
        assert not np.array_equal(first[0], first[-1])


def test_instances_stay_independent(unit):
    """Two ScaraPlants with different loads and a CranePlant, stepped interleaved, equal solo runs."""

    def run(models_params):
        units = [unit(m, f"{m}-{i}") for i, (m, _) in enumerate(models_params)]
        for u, (m, p) in zip(units, models_params):
            u.initialize(p)
            u.set(drive_inputs(m))
        rows = []
        for k in range(50):
            for u in units:  # all alive at once, stepped in turn
                u.step(k * 0.01, 0.01)
        for u in units:
            rows.append(u.get(outputs_of(u)))
            u.free()
        return rows

    cases = [("ScaraPlant", {"m4": 2.0}), ("ScaraPlant", {"m4": 4.0}), ("CranePlant", {"m": 1.6})]
    together = run(cases)
    alone = [run([c])[0] for c in cases]
    for a, b in zip(together, alone):
        np.testing.assert_array_equal(a, b)
    assert not np.allclose(together[0], together[1])  # the loads really differ


@pytest.mark.parametrize("model", ["ScaraFeedback", "CraneFeedback", "ScaraPreFilter", "CranePreFilter"])
def test_declared_dependencies_equal_numerical_sparsity(unit, model):
    """Perturb each input at a regular point: the outputs that move are exactly the declared ones
    (the inputs among them; a native unit's outputs also list the Model Exchange states)."""
    u = unit(model)
    u.initialize({"additive": True} if model.endswith("PreFilter") else {})
    base = drive_inputs(model)
    inputs = [v.name for v in u.md.modelVariables if v.causality == "input"]
    point = {n: base.get(n, 0.3 + 0.01 * i) for i, n in enumerate(inputs)}
    u.set(point)
    outs = outputs_of(u)
    y0 = u.get(outs)
    found = {o: set() for o in outs}
    for n in inputs:
        u.set({n: point[n] + 1e-3})
        moved = np.abs(u.get(outs) - y0) > 1e-12
        u.set({n: point[n]})
        for o, m in zip(outs, moved):
            if m:
                found[o].add(n)
    declared = {
        o.variable.name: {d.name for d in (o.dependencies or []) if d.causality == "input"} for o in u.md.outputs
    }
    assert found == declared


def test_many_instances_leave_sys_path_and_temp_folders_as_they_were(any_fmu_dir):
    import sys

    before = list(sys.path)
    folders = []
    for k in range(20):
        with Unit(any_fmu_dir / ("ScaraPlant.fmu" if k % 2 else "CraneReference.fmu"), f"u{k}") as u:
            u.initialize()
            u.step(0.0, 0.01)
            folders.append(u._dir)
    assert sys.path == before
    assert not any(__import__("os").path.exists(f) for f in folders)
