"""A machine file (machines/file.py, docs/machines.md): every bad key refused with its name and
value before any design, the example machines read into new Machines (MACHINES unchanged), their
designs made for their own box and p0, and the units built with the file's start values."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from varload.machines import MACHINES
from varload.machines import file as mf
from varload.study.cli import main

ROOT = Path(__file__).resolve().parents[1]
SCARA_FILE, CRANE_FILE = ROOT / "examples" / "scara_heavy.toml", ROOT / "examples" / "crane_light.toml"


def write(tmp_path, text: str, name: str = "machine.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def problems(tmp_path, text: str, system=None) -> list[str]:
    with pytest.raises(mf.MachineFileError) as err:
        mf.load(write(tmp_path, text), system)
    return err.value.problems


@pytest.mark.parametrize(
    "text, expected",
    [
        ('system = "crane"\ncolour = "red"\n', "colour = 'red': unknown key"),
        ('system = "crane"\n[nominal]\nmass = 2.0\n', "nominal.mass = 2.0: crane has no parameter 'mass'"),
        ('system = "crane"\n[uncertain]\nm = [3.0, 0.5]\n', "uncertain.m = [3.0, 0.5]: min = 3.0 > max = 0.5"),
        ('system = "crane"\n[nominal]\nm = 4.0\n', "nominal.m = 4.0 is outside uncertain.m = [1.0, 1.6]"),
        ('system = "crane"\n[uncertain]\nm = [1.5, 3.0]\n', "the paper's nominal m = 1.0 is outside uncertain.m"),
        (
            'system = "crane"\n[nominal]\nM = -0.3\n',
            "nominal.M = -0.3: CraneParams: parameter M = -0.3 must be finite and > 0",
        ),
        ('system = "scara"\n[nominal]\nm4 = 0\n', "nominal.m4 = 0.0: ScaraParams: parameter m4 = 0.0 must be"),
        ('system = "crane"\n[uncertain]\nm = [0.0, 3.0]\n', "uncertain.m.min = 0.0: CraneParams: parameter m = 0.0"),
        ('system = "scara"\n[nominal]\nl2 = "long"\n', "nominal.l2 = 'long': must be a number"),
        ('system = "scara"\n[nominal]\nl2 = true\n', "nominal.l2 = True: must be a number"),
        ('system = "scara"\n[nominal]\nl2 = inf\n', "nominal.l2 = inf: must be finite"),
        ('system = "scara"\nnominal = 3\n', "nominal = 3: must be a table"),
        ('system = "scara"\n[uncertain]\nl2 = [0.4, 0.6]\n', "uncertain.l2 = [0.4, 0.6]: not uncertain in the scara"),
        ('system = "scara"\n[uncertain]\nm4 = {min = 1.0}\n', "uncertain.m4 = {'min': 1.0}: a range is"),
        ('system = "scara"\n[uncertain]\nm4 = [2.0, 2.0]\n', "needs min < max"),
        ('system = "scara"\n[grid]\nn = 20\n', "grid.n = 20: the SCARA grid needs at least 33 vertices"),
        ('system = "crane"\n[grid]\nn = 20\n', "grid.n = 20: the crane grid takes n_m, n_M"),
        ('system = "crane"\n[grid]\nn_m = 2.5\n', "grid.n_m = 2.5: must be an integer >= 0"),
        (
            'system = "crane"\n[reference]\nomega = [2.0, 3.0]\n',
            "reference.omega = [2.0, 3.0]: the crane design weights one",
        ),
        ('system = "crane"\n[reference]\nomega = [0.0, 0.0]\n', "must be > 0"),
        ('system = "crane"\n[reference]\noffset = [0.0]\n', "reference.offset = [0.0]: must be a list of 2 numbers"),
        (
            'system = "scara"\n[reference]\nt_step = 4.0\n',
            "settle = 3.0: must be after the step, reference.t_step = 4.0",
        ),
        (
            'system = "scara"\n[reference]\nshape = "ramp"\n',
            "reference.shape = 'ramp': the scara reference takes amplitude, t_step",
        ),
        ('system = "scara"\nsettle = 5.0\n', "settle = 5.0, quick_stop_time = 4.0, stop_time = 10.0: need settle <"),
        ('system = "scara"\nsettle = -1\n', "settle = -1.0: must be > 0"),
        (
            'system = "scara"\n[operating_point]\nadditive = [0.0, 1.0]\n',
            "operating_point.additive = [0.0, 1.0]: must be a list of 4",
        ),
        (
            'system = "scara"\n[operating_point]\nfancy = [0, 0, 0, 0]\n',
            "operating_point.fancy = [0, 0, 0, 0]: one entry per wiring",
        ),
        ('system = "lathe"\n', "system = 'lathe': must name one of scara, crane"),
        ("[nominal]\nm = 1.0\n", "system: missing"),
        ('system = "crane\n', "not TOML"),
    ],
)
def test_each_bad_key_is_refused_with_its_name_and_value(tmp_path, text, expected):
    found = problems(tmp_path, text)
    assert any(expected in p for p in found), found


def test_every_problem_of_a_file_is_listed_at_once(tmp_path):
    text = (
        'system = "scara"\ncolour = 1\n[nominal]\nm4 = -2.0\nl9 = 1.0\n[uncertain]\nFv1 = [0.8, 0.2]\n[grid]\nn = 3\n'
    )
    found = problems(tmp_path, text)
    assert len(found) == 5, found
    for key in ("colour", "nominal.m4", "nominal.l9", "uncertain.Fv1", "grid.n"):
        assert sum(p.startswith(key) for p in found) == 1, (key, found)


def test_the_commands_refuse_a_bad_file_before_any_design_with_one_line(tmp_path, capsys):
    bad = write(tmp_path, 'system = "crane"\n[nominal]\nm = 0.0\nfoo = 1\n')
    out = tmp_path / "out"
    for argv in (
        ["design", "crane", "--machine", str(bad), "--out", str(out)],
        ["build", "--machine", str(bad), "--out", str(out)],
        ["reproduce", "--quick", "--machine", str(bad), "--out", str(out)],
        ["robustness", "crane", "--machine", str(bad), "--out", str(out)],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "nominal.m = 0.0" in err and "nominal.foo = 1" in err, err
        assert not out.exists(), argv  # nothing designed, built or run
    assert main(["design", "scara", "--machine", str(CRANE_FILE), "--out", str(out)]) == 2
    assert "system = 'crane': the command asks for 'scara'" in capsys.readouterr().err


def test_the_example_files_are_new_machines_with_the_files_values():
    before = {name: (m.uncertain, m.base(), m.reference, m.grid) for name, m in MACHINES.items()}
    scara, crane = mf.load(SCARA_FILE), mf.load(CRANE_FILE, "crane")
    assert {name: (m.uncertain, m.base(), m.reference, m.grid) for name, m in MACHINES.items()} == before
    assert (scara.base().l2, scara.base().m4, scara.base().m1) == (0.5, 1.0, 15.0)  # l2, m4 from the file, m1 Table 1's
    assert [(u.name, u.low, u.high, u.nominal) for u in scara.uncertain][0] == ("m4", 1.0, 8.0, 1.0)
    assert scara.uncertain[1:] == MACHINES["scara"].uncertain[1:]  # the frictions: Table 1's
    assert (crane.base().m, crane.base().M, crane.bounds[0].tolist(), crane.bounds[1].tolist()) == (
        0.5,
        0.3,
        [0.5, 0.2],
        [3.0, 0.6],
    )
    assert scara.file.sha256 == __import__("hashlib").sha256(SCARA_FILE.read_bytes()).hexdigest()
    assert mf.changes(crane) == {"nominal.m": (1.0, 0.5), "uncertain.m": ([1.0, 1.6], [0.5, 3.0])}
    # the grid spans the file's box: SCARA nominal first, then the 32 corners of [1, 8] x Table 1's frictions
    g = scara.grid()
    assert g.values.shape == (50, 5) and g.values[0].tolist() == [1.0, 0.5, 0.5, 0.05, 0.05]
    assert sorted(set(g.values[1:33, 0])) == [1.0, 8.0] and g.values[:, 0].min() >= 1.0 and g.values[:, 0].max() <= 8.0
    c = crane.grid()  # 10 x 5 lattice: m = 0.5 (the nominal) is its low edge
    assert c.values.shape == (50, 2) and c.values[0].tolist() == [0.5, 0.3]
    np.testing.assert_allclose(sorted(set(c.values[:, 0])), np.linspace(0.5, 3.0, 10))


def test_a_nominal_off_the_crane_lattice_is_one_vertex_more(tmp_path):
    m = mf.load(
        write(tmp_path, 'system = "crane"\n[nominal]\nm = 1.75\n[uncertain]\nm = [0.5, 3.0]\n[grid]\nn_m = 4\n')
    )
    g = m.grid()
    assert g.values.shape == (4 * 5 + 1, 2) and g.values[0].tolist() == [1.75, 0.3]
    assert "+ the nominal point" in g.method
    assert MACHINES["crane"].grid().values.shape == (50, 2)  # the paper's lattice holds its nominal


def test_a_file_with_the_papers_values_is_the_papers_machine(tmp_path):
    same = mf.load(
        write(tmp_path, 'system = "scara"\nsettle = 3.0\n[nominal]\nl2 = 0.4\n[uncertain]\nm4 = [2.0, 4.0]\n')
    )
    assert mf.fingerprint(same) == mf.fingerprint(MACHINES["scara"]) and mf.changes(same) == {}
    assert mf.fingerprint(mf.load(SCARA_FILE)) != mf.fingerprint(MACHINES["scara"])
    np.testing.assert_array_equal(same.grid().values, MACHINES["scara"].grid().values)


def test_the_reference_and_windows_of_a_file(tmp_path):
    m = mf.load(
        write(
            tmp_path,
            'system = "crane"\nsettle = 6.0\nstop_time = 24.0\nquick_stop_time = 9.0\n'
            "[reference]\noffset = [0.5, 3.5]\nomega = [1.5, 1.5]\n[operating_point]\nadditive = [0.5, 3.5]\n",
        )
    )
    assert (m.settle, m.stop_time, m.quick_stop_time, m.reference_omega) == (6.0, 24.0, 9.0, 1.5)
    t = np.array([0.0, 1.0])
    # eq 36 with the file's offset and frequency: xm = 0.5 + sin(1.5 t), zm = 3.5 - cos(1.5 t)
    np.testing.assert_allclose(m.target(t), [[0.5, 2.5], [0.5 + math.sin(1.5), 3.5 - math.cos(1.5)]], rtol=1e-15)
    np.testing.assert_allclose(m.start_output(), [0.5, 2.5])
    assert m.operating_point == {"error": (0.0, 2.0), "additive": (0.5, 3.5)}


def test_two_files_for_one_system_are_refused(tmp_path):
    with pytest.raises(mf.MachineFileError, match="is a crane machine already"):
        mf.load_all([CRANE_FILE, write(tmp_path, 'system = "crane"\n')])


def test_the_units_start_values_are_the_files(tmp_path):
    """The plant's parameters and start, the feedback's p0, as each unit declares them from the
    build's unit_config.json (the modelDescription's start values), against the file's numbers."""
    from varload.fmus.base import slave_class
    from varload.fmus.build import machine_units

    crane = mf.load(CRANE_FILE)
    specs = {s.model_name: s for s in machine_units({"crane": crane, "scara": mf.load(SCARA_FILE)})}
    assert machine_units() == machine_units(dict(MACHINES))  # the paper's: no config, the paper's units
    assert all(s.config is None for s in machine_units())

    def declared(name):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "unit_config.json").write_text(json.dumps(specs[name].config))
        return slave_class(specs[name].script)(instance_name="t", resources=str(folder))

    plant, feedback = declared("CranePlant"), declared("CraneFeedback")
    assert (plant.m, plant.M, feedback.m0, feedback.M0) == (0.5, 0.3, 0.5, 0.3)
    assert plant.u[1] == pytest.approx(0.5 * 9.81) and feedback.zeta1_0 == pytest.approx(0.5 * 9.81)  # holds 0.5 kg
    np.testing.assert_allclose(plant.x0, [0.0 - 0.03, 2.0, 0, 0, 0, 0])  # idle at eq 36's start (0, 2) m
    arm, computed_torque = declared("ScaraPlant"), declared("ScaraFeedback")
    for unit in (arm, computed_torque):
        assert (unit.l2, unit.m4, unit.l1, unit.m1) == (0.5, 1.0, 0.5, 15.0)
    assert specs["CranePlant"].config["machine"] == {"path": str(CRANE_FILE), "sha256": crane.file.sha256}


def test_a_design_names_its_machine_and_a_build_refuses_another_machines(tmp_path):
    from varload.study.build import check_designs

    crane = mf.load(CRANE_FILE)
    made = {"system": "crane", "K": {}, "machine": mf.summary(crane)}
    path = write(tmp_path, json.dumps(made), "crane.json")
    check_designs([path], {"crane": crane})  # its own machine
    with pytest.raises(ValueError, match=r"was designed for .*crane_light.toml, not for the paper's crane"):
        check_designs([path], dict(MACHINES))
    paper = write(tmp_path, json.dumps({**made, "machine": mf.summary(MACHINES["crane"])}), "paper.json")
    with pytest.raises(ValueError, match=r"designed for the paper's crane, not for .*crane_light.toml"):
        check_designs([paper], {"crane": crane})
    check_designs([write(tmp_path, json.dumps({"system": "crane", "K": {}}), "hand.json")], {"crane": crane})


@pytest.mark.parametrize(
    "path, n_vertices, order",
    [(CRANE_FILE, 50, 22), pytest.param(SCARA_FILE, 50, 32, marks=pytest.mark.slow)],  # SCARA: 5-20 s
)
def test_the_example_designs_are_made_for_their_machine(path, n_vertices, order):
    """K stable, of the design's order, for the file's grid and p0; its RS index recomputed here on a
    frequency grid from the design file alone; below 1 or the reasons given."""
    from varload.controllers.prefilter.design import design
    from varload.study.machine_report import rs_note, rs_peaks, why_not_robust

    machine = mf.load(path)
    d = design(machine, n_freq=120)
    c, saved = d.checks, json.loads(json.dumps(d.to_json()))
    assert c["K_stable"] and c["K_max_pole_real"] < 0 and c["K_order"] == order
    assert np.max(np.linalg.eigvals(d.K.A).real) < 0  # numpy on K itself
    assert c["vertices"] == n_vertices and len(d.grid.values) == n_vertices
    lo, hi = machine.bounds
    np.testing.assert_array_equal(d.grid.values.min(axis=0), lo)
    np.testing.assert_array_equal(d.grid.values.max(axis=0), hi)
    assert saved["machine"]["file"]["sha256"] == machine.file.sha256
    assert saved["machine"]["values"]["nominal"] == mf.describe(machine)["nominal"]
    assert saved["machine"]["fingerprint"] == mf.fingerprint(machine) != mf.fingerprint(MACHINES[machine.name])
    # the vertex loops are those of the file's p0: the nominal vertex's loop is G0 (p = p0 exactly)
    w = np.array([0.3, 3.0])
    G = d.loops[0].frequency_response(w)
    from varload.controllers.prefilter.weights import response

    G0 = np.array([np.diag([response(g, [x])[0] for g in d.G0]) for x in w])
    np.testing.assert_allclose(G, G0, atol=1e-6)
    peaks = rs_peaks(saved)
    for p, value in zip(peaks, c["rs_index_per_channel"]):
        assert p["peak"] <= value * (1 + 1e-6) and p["peak"] == pytest.approx(value, rel=2e-2)
    reasons = why_not_robust(saved, machine.outputs)
    assert (c["rs_index"] < 1) == (not reasons)
    assert len(reasons) == sum(v >= 1 for v in c["rs_index_per_channel"])
    if reasons:
        assert "RS index" in reasons[0] and "cover |W1|" in reasons[0] and "sufficient" in rs_note(saved)


def test_a_file_that_changes_the_grid_or_p0_has_every_cover_fitted(tmp_path):
    """The printed W1, W2 of eq 19 cover the paper's grid only (docs/design.md)."""
    assert MACHINES["scara"].paper_cover == {"error": True, "additive": False}
    assert mf.load(SCARA_FILE).paper_cover == {"error": False, "additive": False}
    window = mf.load(write(tmp_path, 'system = "scara"\nsettle = 2.5\n'))
    assert window.paper_cover == MACHINES["scara"].paper_cover  # the window does not move the cover
    seed = mf.load(write(tmp_path, 'system = "scara"\n[grid]\nseed = 7\n'))
    assert seed.paper_cover["error"] is False and mf.changes(seed)["grid.seed"] == (20190912, 7)
