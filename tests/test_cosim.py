"""The master on the four SSP systems: schema, equality with the monolithic loop, ordering,
algebraic loops, initialisation, time grid, error reports."""

import itertools
from pathlib import Path

import numpy as np
import pytest
from conftest import design_filter
from lxml import etree

from varload.controllers.closed_loop import crane_loop, scara_loop
from varload.cosim.master import AlgebraicLoopError, Master, SimulationError
from varload.cosim.ssp import pack, source_files
from varload.cosim.unit import Unit
from varload.plants import crane, scara
from varload.plants.crane import CraneParams
from varload.plants.scara import ScaraParams
from varload.study.systems import DEFAULT_WIRING, SOURCE_DIR, SYSTEMS, WIRING_PARAMETERS, SystemSpec, vertex_parameters

SCHEMA = Path(__import__("fmpy.ssp", fromlist=["x"]).__file__).parent / "schema"


def corner(params_type, uncertain, pick):
    return params_type(**{u.name: (u.low, u.high)[b] for u, b in zip(uncertain, pick)})


SCARA_POINTS = [
    ScaraParams(),
    corner(ScaraParams, scara.UNCERTAIN, (0, 1, 0, 1, 0)),
    corner(ScaraParams, scara.UNCERTAIN, (1, 0, 1, 0, 1)),
]
CRANE_POINTS = [
    CraneParams(),
    corner(CraneParams, crane.UNCERTAIN, (1, 0)),
    corner(CraneParams, crane.UNCERTAIN, (1, 1)),
]


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_ssd_and_ssv_sources_validate_and_match_the_generator(name):
    folder = SOURCE_DIR / name
    ssd_schema = etree.XMLSchema(file=str(SCHEMA / "SystemStructureDescription.xsd"))
    ssv_schema = etree.XMLSchema(file=str(SCHEMA / "SystemStructureParameterValues.xsd"))
    ssd = etree.parse(str(folder / "SystemStructure.ssd"))
    assert ssd_schema.validate(ssd), ssd_schema.error_log
    for ssv in (folder / "resources").glob("*.ssv"):
        assert ssv_schema.validate(etree.parse(str(ssv))), (ssv, ssv_schema.error_log)
    # the committed sources are exactly what study.systems describes (python -m varload.cosim.ssp)
    committed = {p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    assert committed == source_files(SYSTEMS[name])


def test_every_declared_input_connector_is_connected():
    for spec in SYSTEMS.values():
        root = etree.fromstring(source_files(spec)["SystemStructure.ssd"])
        ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
        for comp in root.iterfind(".//ssd:Component", ns):
            for c in comp.iterfind(".//ssd:Connector", ns):
                ends = [(e[2], e[3]) if c.get("kind") == "input" else (e[0], e[1]) for e in spec.connections]
                assert (comp.get("name"), c.get("name")) in ends
        assert root.find("ssd:System/ssd:Connectors", ns) is None  # no system-level connectors


def monolithic(system, p, fmu_dir, h, t_final, wiring):
    """The same loop as one ODE; the references each wiring's Reference unit emits."""
    from varload.controllers.closed_loop import SCARA_STEP
    from varload.controllers.crane import CraneFeedback
    from varload.controllers.reference import ModelStep, NominalStart, crane_sinusoid

    pre = "prefilter" in system
    if system.startswith("scara"):
        ref = ModelStep(SCARA_STEP, 1.0) if pre and wiring == "additive" else None
        loop = scara_loop(p, prefilter=design_filter(fmu_dir, "scara") if pre else None, wiring=wiring, reference=ref)
        names = [f"plant.q[{i}]" for i in range(1, 5)]
    else:
        fb = CraneFeedback()
        ref = (
            NominalStart(crane_sinusoid(), [fb.lambda_x, fb.lambda_z], [[0.0, 2.0], [0, 0], [0, 0], [0, 0]])
            if pre and wiring == "additive"
            else None
        )
        loop = crane_loop(p, prefilter=design_filter(fmu_dir, "crane") if pre else None, wiring=wiring, reference=ref)
        names = ["plant.xm", "plant.zm"]
    return names, loop.simulate_sampled(t_final, h)


# every system at three Table points in its default wiring, the pre-filter loops also in the other one
CASES = [(s, i, DEFAULT_WIRING.get(s, "additive")) for s in sorted(SYSTEMS) for i in range(3)] + [
    (s, 1, "error") for s in sorted(WIRING_PARAMETERS)
]
# the fast loop takes the first point of each system in its default wiring; the rest is slow (2-12 s each)
CASES = [
    pytest.param(*c, marks=() if c[1] == 0 and c[2] == DEFAULT_WIRING.get(c[0], "additive") else pytest.mark.slow)
    for c in CASES
]


@pytest.mark.parametrize("system, vertex, wiring", CASES)
def test_cosimulation_equals_sampled_monolithic_loop(ssp_dir, fmu_dir, system, vertex, wiring):
    """Same sample-and-hold controller, same h: only the packaging differs (1e-6 rad, m)."""
    p = (SCARA_POINTS if system.startswith("scara") else CRANE_POINTS)[vertex]
    h, t_final = 0.01, SYSTEMS[system].stop_time
    names, ref = monolithic(system, p, fmu_dir, h, t_final, wiring)
    over = vertex_parameters(system, p)
    for unit, values in WIRING_PARAMETERS.get(system, {}).get(wiring, {}).items():
        over.setdefault(unit, {}).update(values)
    with Master(ssp_dir / f"{system}.ssp", over, record=names) as m:
        res = m.run(t_final, h)
    np.testing.assert_array_equal(res["time"], ref.t)
    co = np.column_stack([res[n] for n in names])
    assert np.abs(co - ref.y).max() < 1e-6
    assert np.ptp(co, axis=0).max() > 0.09  # the loop really moved


def test_master_equals_hand_ordered_loop(ssp_dir, fmu_dir):
    """The feedthrough order (reference, plant, feedback) written out by hand, to 1e-12."""
    h, n = 0.01, 300
    with Master(ssp_dir / "scara_nominal.ssp", {"plant": {"m4": 2.5}}, record=["plant.q[3]", "feedback.tau[1]"]) as m:
        assert m.order == ["reference", "plant", "feedback"]
        res = m.run(n * h, h)
    ref_names = [f"{s}[{i}]" for s in ("y", "y_d", "y_dd") for i in range(1, 5)]
    fb_in = [f"{s}[{i}]" for s in ("q", "qd", "yr", "yr_d", "yr_dd") for i in range(1, 5)]
    q_names = [f"{s}[{i}]" for s in ("q", "qd") for i in range(1, 5)]
    tau = [f"tau[{i}]" for i in range(1, 5)]
    with (
        Unit(fmu_dir / "ScaraReference.fmu", "r") as r,
        Unit(fmu_dir / "ScaraPlant.fmu", "p") as p,
        Unit(fmu_dir / "ScaraFeedback.fmu", "f") as f,
    ):
        r.initialize()
        p.initialize({"m4": 2.5})
        f.initialize()
        q3, tau1 = [], []
        for k in range(n + 1):
            refs, y = r.get(ref_names), p.get(q_names)
            f.set(dict(zip(fb_in, np.concatenate([y, refs]))))
            u = f.get(tau)
            p.set(dict(zip(tau, u)))
            q3.append(y[2])
            tau1.append(u[0])
            if k < n:
                for unit in (r, p, f):
                    unit.step(k * h, h)
    np.testing.assert_allclose(res["plant.q[3]"], q3, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["feedback.tau[1]"], tau1, rtol=0, atol=1e-12)


def test_algebraic_loop_is_an_error_naming_the_units(fmu_dir, tmp_path):
    """Two feedbacks whose torques feed each other's measurements: a real algebraic loop."""
    conns = tuple(
        itertools.chain.from_iterable(
            [("a", f"tau[{i}]", "b", f"q[{i}]"), ("b", f"tau[{i}]", "a", f"q[{i}]")] for i in range(1, 5)
        )
    )
    spec = SystemSpec("loop", "algebraic loop", {"a": "ScaraFeedback", "b": "ScaraFeedback"}, conns, {}, 1.0)
    ssp = pack(spec, fmu_dir, tmp_path, sources=None)
    with pytest.raises(AlgebraicLoopError, match="'a', 'b'"):
        Master(ssp)


def test_initialisation_propagates_consistent_inputs(ssp_dir):
    """After initialisation every input holds its source's output at t0: no zeros."""
    with Master(ssp_dir / "scara_nominal.ssp", {"plant": {"q0[2]": 0.4}}) as m:
        m.initialize(0.0, 1.0)
        for (dst, inp), slot in m.feeds.items():
            assert m.units[dst].get([inp])[0] == m.buffer[slot], (dst, inp)
        assert m.units["feedback"].get(["q[2]"])[0] == 0.4
        tau3 = m.units["plant"].get(["tau[3]"])[0]
        assert tau3 == pytest.approx(-(3.0 + 3.0) * 9.81, abs=1e-9)  # holding the slide, not 0


def test_time_grid_from_integer_steps(ssp_dir):
    with Master(ssp_dir / "scara_nominal.ssp", record=["plant.q[1]"]) as m:
        res = m.run(10.0, 1e-3)
    assert len(res) == 10001 and res["time"][-1] == 10.0 and res["time"][1000] == 1.0


def test_fmu_error_stops_the_run_naming_unit_time_and_log(ssp_dir):
    with Master(
        ssp_dir / "crane_nominal.ssp",
        {"reference": {"amplitude[2]": 0.5, "omega[2]": 10.0, "phase[2]": 0.0, "offset[2]": 2.0}},
    ) as m:
        with pytest.raises(SimulationError) as info:
            m.run(2.0, 0.01)
    err = info.value
    assert err.unit == "feedback" and 0.0 < err.time < 2.0
    assert "unit 'feedback'" in str(err) and "zeta1" in str(err) and "slack rope" in str(err)
    assert len(err.result) > 1 and err.result["time"][-1] <= err.time  # what ran is kept


def test_unknown_parameter_or_unit_is_a_clear_error(ssp_dir):
    with pytest.raises(ValueError, match="unknown unit 'plnt'"):
        Master(ssp_dir / "scara_nominal.ssp", {"plnt": {"m4": 2.0}})
    with pytest.raises(ValueError, match="unit 'plant' .ScaraPlant.fmu. has no variable 'm5'"):
        Master(ssp_dir / "scara_nominal.ssp", {"plant": {"m5": 2.0}})


@pytest.mark.parametrize(
    "system, p, names",
    [
        ("scara_nominal", SCARA_POINTS[1], [f"plant.q[{i}]" for i in range(1, 5)]),
        pytest.param("crane_nominal", CRANE_POINTS[2], ["plant.xm", "plant.zm"], marks=pytest.mark.slow),  # 15 s
    ],
)
def test_sampled_controller_converges_to_the_continuous_loop(ssp_dir, system, p, names):
    """Against the continuous loop (solve_ivp, rtol 1e-12): < 5e-3 at h = 1 ms and >= 5x smaller
    at h = 0.1 ms (first order). Over the first 3 s, which hold the largest deviation (the SCARA
    step at 1 s, the crane's start-up); the full horizons: benchmarks/convergence.py."""
    loop = scara_loop(p) if system.startswith("scara") else crane_loop(p)
    ref = loop.simulate(3.0, 1e-3, rtol=1e-12, atol=1e-12).y
    dev = {}
    for h in (1e-3, 1e-4):
        with Master(ssp_dir / f"{system}.ssp", vertex_parameters(system, p), record=names) as m:
            res = m.run(3.0, h)
        co = np.column_stack([res[n] for n in names])[:: int(round(1e-3 / h))]
        dev[h] = np.abs(co - ref).max()
    assert dev[1e-3] < 5e-3
    assert dev[1e-4] <= dev[1e-3] / 5
