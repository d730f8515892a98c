"""varload.batch and `varload batch`: a user's table over any .ssp or .fmu (cosim/batch.py,
cosim/table.py, cosim/metrics.py), against closed forms, a hand-written loop and fmpy."""

import math
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fmpy.util import read_csv
from hypothesis import given, settings
from hypothesis import strategies as st

import varload
from varload.cosim.metrics import Metrics
from varload.cosim.sampling import sample_box
from varload.cosim.table import SystemVariables, TableError, Variable, read_table, system_variables
from varload.fmus.examples import oscillator_fmu
from varload.study.cli import main

# a force law the project does not ship: a PD controller whose output is computed in do_step
CONTROLLER = """
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class PD(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.kp, self.kd, self.r, self.x, self.v, self.F = 4.0, 1.0, 0.0, 0.0, 0.0, 0.0
        for name, c, v in (("kp", "parameter", "tunable"), ("kd", "parameter", "tunable"), ("r", "parameter", "tunable"),
                           ("x", "input", "continuous"), ("v", "input", "continuous"), ("F", "output", "continuous")):
            self.register_variable(Real(name, causality=getattr(Fmi2Causality, c), variability=getattr(Fmi2Variability, v)))

    def do_step(self, t, h):
        self.F = -self.kp * (self.x - self.r) - self.kd * self.v
        return True
"""

SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="pd_loop">
  <ssd:System name="pd_loop">
    <ssd:Elements>
      <ssd:Component name="mass" type="application/x-fmu-sharedlibrary" source="resources/Oscillator.fmu">
        <ssd:Connectors>
          <ssd:Connector name="F" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="x" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="pd" type="application/x-fmu-sharedlibrary" source="resources/PD.fmu">
        <ssd:Connectors>
          <ssd:Connector name="x" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="F" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="mass" startConnector="x" endElement="pd" endConnector="x"/>
      <ssd:Connection startElement="mass" startConnector="v" endElement="pd" endConnector="v"/>
      <ssd:Connection startElement="pd" startConnector="F" endElement="mass" endConnector="F"/>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="2.0"/>
</ssd:SystemStructureDescription>
"""


@pytest.fixture(scope="module")
def oscillator(tmp_path_factory):
    return oscillator_fmu(tmp_path_factory.mktemp("oscillator"))


@pytest.fixture(scope="module")
def pd_loop(tmp_path_factory, oscillator):
    """An SSP the project did not write: its SSD by hand, a PD controller FMU built here."""
    import sys

    from pythonfmu import FmuBuilder

    folder = tmp_path_factory.mktemp("pd_loop")
    script = folder / "pd.py"
    script.write_text(CONTROLLER)
    pd_fmu = FmuBuilder.build_FMU(script, dest=folder / "PD.fmu")
    sys.path[:] = [p for p in sys.path if p != str(folder)]
    ssp = folder / "pd_loop.ssp"
    with zipfile.ZipFile(ssp, "w") as z:
        z.writestr("SystemStructure.ssd", SSD)
        z.write(oscillator, "resources/Oscillator.fmu")
        z.write(pd_fmu, "resources/PD.fmu")
    return ssp


def exact_step(x, v, F, k, m, h):
    """The oscillator's closed-form step (fmus/examples/oscillator.py), in the same operations."""
    w = math.sqrt(k / m)
    xe = F / k
    c, s = math.cos(w * h), math.sin(w * h)
    return xe + (x - xe) * c + v / w * s, -(x - xe) * w * s + v * c


def pd_reference(k, m, x0, kp, kd, r, h, n):
    """The loop by hand: no unit declares feedthrough, so at each point every output is read, then
    every input set, then both step (the PD's F of step j is computed from x, v at j)."""
    x, v, F = x0, 0.0, 0.0
    out = [(x, v, F)]
    for _ in range(n):
        x, v, F = (*exact_step(x, v, F, k, m, h), -kp * (x - r) - kd * v)
        out.append((x, v, F))
    return np.array(out)


# -- the table ---------------------------------------------------------------------------------
def _variables():
    v = {
        "plant.m": Variable("plant", "m", "Real", "parameter", "fixed"),
        "plant.n": Variable("plant", "n", "Integer", "parameter", "fixed"),
        "plant.on": Variable("plant", "on", "Boolean", "parameter", "fixed"),
        "plant.x": Variable("plant", "x", "Real", "output", "continuous"),
        "plant.c": Variable("plant", "c", "Real", "calculatedParameter", "fixed"),
        "plant.g": Variable("plant", "g", "Real", "parameter", "constant"),
        "plant.F": Variable("plant", "F", "Real", "input", "continuous", fed_by="ctrl.F"),
        "plant.d": Variable("plant", "d", "Real", "input", "continuous"),
    }
    return SystemVariables(None, None, v, ("plant.x",), 1.0, 0.1)


def test_every_bad_column_and_row_is_listed_in_one_message():
    table = {
        "key": ["a", "a", "b/c"],
        "plant.m": [1.0, "heavy", ""],
        "plant.mass": [1, 2, 3],
        "plant.x": [0, 0, 0],
        "plant.c": [0, 0, 0],
        "plant.g": [9.8, 9.8, 9.8],
        "plant.F": [0, 0, 0],
        "plant.n": [1, 2.5, 3],
        "plant.on": ["true", "maybe", 0],
    }
    with pytest.raises(TableError) as err:
        read_table(table, _variables())
    problems = err.value.problems
    expected = [
        "column 'plant.mass' names no variable of the system (did you mean 'plant.m'?)",
        "column 'plant.x' cannot be set: it is an output",
        "column 'plant.c' cannot be set: it is a calculatedParameter",
        "column 'plant.g' cannot be set: it is a constant",
        "column 'plant.F' cannot be set: it is an input fed by ctrl.F",
        "row 1: key 'a' is already row 0's",
        "row 2: key 'b/c' is not a file name",
        "row 1 (key a), column 'plant.m': 'heavy' is not a number",
        "row 2 (key b/c), column 'plant.m': empty",
        "row 1 (key a), column 'plant.n': 2.5 is not an integer",
        "row 1 (key a), column 'plant.on': 'maybe' is not a Boolean",
    ]
    for text in expected:
        assert any(p.startswith(text) for p in problems), (text, problems)
    assert len(problems) == len(expected)
    assert str(err.value).count(";") == len(problems) - 1  # one line


def test_a_good_table_is_typed_and_keyed():
    t = read_table(
        {"plant.m": [1, 2.5], "plant.n": ["3", 4.0], "plant.on": ["True", 0], "plant.d": [0.5, 1]}, _variables()
    )
    assert t.keys == ("run0000", "run0001")
    assert t.rows == ((1.0, 3, True, 0.5), (2.5, 4, False, 1.0))
    assert t.overrides(1) == {"plant": {"m": 2.5, "n": 4, "on": False, "d": 1.0}}


def test_sampling_spec_toml_and_yaml_equal_the_sampler(tmp_path):
    toml = tmp_path / "spec.toml"
    toml.write_text(
        'method = "lhs"\nn = 7\nseed = 3\n[variables]\n"plant.m" = [0.5, 3.0]\n"plant.d" = {min = -1, max = 1}\n[fixed]\n"plant.n" = 2\n'
    )
    yaml = tmp_path / "spec.yaml"
    yaml.write_text(
        "method: lhs\nn: 7\nseed: 3\nvariables:\n  plant.m: [0.5, 3.0]\n  plant.d: {min: -1, max: 1}\nfixed:\n  plant.n: 2\n"
    )
    expected = sample_box([0.5, -1.0], [3.0, 1.0], 7, "lhs", 3)
    for spec in (toml, yaml):
        t = read_table(spec, _variables())
        assert t.columns == ("plant.m", "plant.d", "plant.n") and len(t.rows) == 7
        np.testing.assert_array_equal(np.array([r[:2] for r in t.rows]), expected)
        assert {r[2] for r in t.rows} == {2}
    grid = read_table({"method": "grid", "n": 3, "variables": {"plant.m": [1, 2], "plant.d": [0, 1]}}, _variables())
    assert len(grid.rows) == 9 and grid.rows[4] == (1.5, 0.5)  # the centre of the 3 x 3 grid


def test_a_bad_sampling_spec_is_refused_whole(tmp_path):
    spec = {"method": "halton", "n": 0, "seed": -2, "variables": {"plant.m": [3.0, 0.5], "plant.d": [1]}, "colour": 1}
    with pytest.raises(TableError) as err:
        read_table(spec, _variables())
    text = str(err.value)
    for part in (
        "unknown key 'colour'",
        "method 'halton'",
        "n = 0",
        "seed = -2",
        "plant.m: min 3.0 > max 0.5",
        "plant.d = [1]",
    ):
        assert part in text, part


def test_metrics_against_hand_computation():
    t = np.linspace(0.0, 1.0, 11)
    y, r = np.sin(t), t
    result = np.rec.fromarrays([t, y, r], names=["time", "y", "r"])
    got = Metrics(track=(("y", "r"),), settle=0.5)(result)
    e = (y - r)[5:]  # t >= 0.5
    assert got["y:rms"] == pytest.approx(math.sqrt(sum(v * v for v in y) / 11), rel=1e-15)
    assert got["y:mean"] == pytest.approx(sum(y) / 11, rel=1e-15)
    assert got["y:final"] == y[-1] and got["y:min"] == 0.0 and got["y:max"] == y[-1]
    assert got["y-r:worst"] == pytest.approx(max(abs(e)), rel=1e-15)
    assert got["y-r:rms"] == pytest.approx(math.sqrt(sum(e * e) / 6), rel=1e-15)


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 3000), st.integers(1, 6), st.integers(0, 2**32 - 1), st.floats(-6, 6))
def test_the_statistics_are_each_columns_own_reductions_bit_for_bit(n, k, seed, scale):
    """Metrics reduces all variables at once (one row each); every figure must be the double that
    numpy gives for that column alone (the same pairwise sums), whatever the length."""
    rng = np.random.default_rng(seed)
    data = rng.standard_normal((n, k + 1)) * 10.0**scale
    result = np.rec.fromarrays(data.T, names=["time", *(f"u.y{i}" for i in range(k))])
    got = Metrics()(result)
    for i in range(k):
        y = np.ascontiguousarray(data[:, i + 1])
        want = {"min": y.min(), "max": y.max(), "mean": y.mean(), "rms": np.sqrt(np.mean(y * y)), "final": y[-1]}
        for s, v in want.items():
            assert got[f"u.y{i}:{s}"] == float(v), (s, got[f"u.y{i}:{s}"], float(v))


# -- runs --------------------------------------------------------------------------------------
def test_single_fmu_equals_the_closed_form_and_a_plain_fmpy_loop(oscillator, tmp_path):
    from fmpy import simulate_fmu

    rows = pd.DataFrame({"key": [f"k{i}" for i in range(5)], "k": [0.5, 1.0, 2.0, 4.0, 9.0], "m": [1, 1, 2, 0.5, 3]})
    runs = varload.batch(oscillator, rows, tmp_path, stop=2.0, step=0.01, workers=1, progress=False)
    assert list(runs["status"]) == ["ok"] * 5 and list(runs["key"]) == list(rows["key"])
    t = np.linspace(0.0, 2.0, 201)
    for _, row in runs.iterrows():
        ours = read_csv(tmp_path / row["file"])
        w = math.sqrt(row["k"] / row["m"])
        assert np.abs(ours["x"] - np.cos(w * t)).max() < 1e-12  # the exact step: rounding only
        theirs = simulate_fmu(
            str(oscillator),
            stop_time=2.0,
            step_size=0.01,
            output_interval=0.01,
            start_values={"k": row["k"], "m": row["m"]},
        )
        # fmpy steps by t_(k+1) - t_k, which differs from 0.01 in the last bit: not bit-equal
        assert np.abs(ours["x"] - theirs["x"]).max() < 1e-12 and np.abs(ours["v"] - theirs["v"]).max() < 1e-12
        assert row["x:final"] == ours["x"][-1] and row["v:min"] == ours["v"].min()


def test_a_third_party_ssp_equals_the_loop_by_hand(pd_loop, tmp_path):
    table = {
        "mass.k": [1.0, 2.0, 5.0],
        "mass.x0": [1.0, -0.5, 0.2],
        "pd.kp": [4.0, 0.0, 10.0],
        "pd.r": [0.0, 0.3, -1.0],
    }
    runs = varload.batch(
        pd_loop, table, tmp_path, step=0.01, workers=2, progress=False, track=["mass.x=pd.x"], settle=1.0
    )  # stop: the SSD's 2 s
    assert list(runs["status"]) == ["ok"] * 3
    for _, row in runs.iterrows():
        ours = read_csv(tmp_path / row["file"])
        ref = pd_reference(row["mass.k"], 1.0, row["mass.x0"], row["pd.kp"], 1.0, row["pd.r"], 0.01, 200)
        for j, c in enumerate(("mass.x", "mass.v", "pd.F")):
            assert np.abs(ours[c] - ref[:, j]).max() < 1e-12, c
        assert row["mass.x-pd.x:worst"] == 0.0  # pd.x is the connected input: the same value


def test_a_refused_value_is_a_failed_row_naming_it_and_the_others_run(native_ssp_dir, tmp_path):
    table = {"key": ["ok1", "neg", "ok2"], "plant.m": [1.2, -1.0, 1.5]}
    runs = varload.batch(
        native_ssp_dir / "crane_nominal.ssp",
        table,
        tmp_path,
        stop=0.5,
        step=0.01,
        record=["plant.xm"],
        workers=2,
        progress=False,
    )
    assert list(runs["status"]) == ["ok", "failed", "ok"]
    msg = runs["message"][1]
    assert "unit 'plant'" in msg and "m = -1" in msg and "t = 0.0" in msg
    assert np.isnan(runs["plant.xm:max"][1]) and np.isfinite(runs["plant.xm:max"][[0, 2]]).all()


def test_fmi3_fmu_equals_fmpy(fmi3_dir, tmp_path):
    from fmpy import simulate_fmu

    fmu = fmi3_dir / "CranePlant.fmu"
    runs = varload.batch(
        fmu, {"m": [1.0, 1.6], "M": [0.3, 0.6]}, tmp_path, stop=1.0, step=1e-3, workers=1, progress=False
    )
    assert list(runs["status"]) == ["ok", "ok"]
    for _, row in runs.iterrows():
        ours = read_csv(tmp_path / row["file"])
        theirs = simulate_fmu(
            str(fmu),
            stop_time=1.0,
            step_size=1e-3,
            output_interval=1e-3,
            start_values={"m": row["m"], "M": row["M"]},
            fmi_type="CoSimulation",
        )
        for c in ("xm", "zm", "L"):
            assert np.abs(ours[c] - theirs[c]).max() < 1e-12, c


def test_resume_runs_only_missing_failed_or_changed_rows(oscillator, tmp_path):
    first = varload.batch(
        oscillator,
        {"key": ["a", "b", "c"], "k": [1.0, -1.0, 2.0]},
        tmp_path,
        stop=1.0,
        step=0.1,
        workers=1,
        progress=False,
    )
    assert list(first["status"]) == ["ok", "failed", "ok"]
    stamp = {k: (tmp_path / f"{k}.csv").stat().st_mtime_ns for k in ("a", "c")}
    again = varload.batch(
        oscillator,
        {"key": ["a", "b", "c", "d"], "k": [1.0, 3.0, 2.5, 4.0]},
        tmp_path,
        stop=1.0,
        step=0.1,
        workers=1,
        progress=False,
        resume=True,
    )
    assert list(again["status"]) == ["ok"] * 4
    assert again["seconds"][0] == first["seconds"][0]  # a: kept
    assert (tmp_path / "a.csv").stat().st_mtime_ns == stamp["a"]
    assert (tmp_path / "c.csv").stat().st_mtime_ns != stamp["c"]  # c: its k changed
    assert again["x:final"][2] == pytest.approx(math.cos(math.sqrt(2.5)), abs=1e-12)
    longer = varload.batch(
        oscillator, {"key": ["a"], "k": [1.0]}, tmp_path, stop=2.0, step=0.1, workers=1, progress=False, resume=True
    )
    assert longer["x:final"][0] == pytest.approx(math.cos(2.0), abs=1e-12)  # another stop: run again
    assert list(pd.read_parquet(tmp_path / "runs.parquet")["key"]) == ["a"]  # the table's rows only


def _interrupt_on_third(result):
    """A metrics function that is Ctrl-C on the third run (in this process: workers=1)."""
    _interrupt_on_third.calls = getattr(_interrupt_on_third, "calls", 0) + 1
    if _interrupt_on_third.calls == 3:
        raise KeyboardInterrupt
    return {}


def test_an_interrupted_batch_keeps_every_finished_row(oscillator, tmp_path):
    _interrupt_on_third.calls = 0
    with pytest.raises(KeyboardInterrupt):
        varload.batch(
            oscillator,
            {"k": [1.0, 2.0, 3.0, 4.0]},
            tmp_path,
            stop=0.5,
            step=0.1,
            workers=1,
            progress=False,
            metrics=["stats", _interrupt_on_third],
        )
    kept = pd.read_parquet(tmp_path / "runs.parquet")
    assert list(kept["status"]) == ["ok", "ok", "missing", "missing"]
    assert list(pd.read_csv(tmp_path / "runs.csv")["status"]) == ["ok", "ok", "missing", "missing"]
    done = varload.batch(
        oscillator,
        {"k": [1.0, 2.0, 3.0, 4.0]},
        tmp_path,
        stop=0.5,
        step=0.1,
        workers=1,
        progress=False,
        metrics=["stats", _interrupt_on_third],
        resume=True,
    )
    assert list(done["status"]) == ["ok"] * 4 and list(done["seconds"][:2]) == list(kept["seconds"][:2])


def test_bad_options_are_refused_before_any_run(oscillator, tmp_path):
    cases = [
        (dict(step=0.0), "step = 0.0: must be > 0"),
        (dict(step=0.3), "stop 1.0 is not a positive multiple of step 0.3"),
        (dict(record=["xx"]), "cannot record 'xx' (did you mean 'x'?)"),
        (dict(track=["x=F"]), "cannot record 'F': neither an output nor a connected input"),
        (dict(track=["x"]), "expected Y=REF"),
        (dict(track=["x=v"], settle=1.0), "--settle 1.0: must be >= 0 and before the stop time"),
        (dict(metrics=["nosuchmodule:f"]), "cannot import 'nosuchmodule'"),
    ]
    for kwargs, message in cases:
        with pytest.raises(ValueError, match=None) as err:
            varload.batch(oscillator, {"k": [1.0]}, tmp_path / "x", **{"stop": 1.0, "step": 0.1, **kwargs})
        assert message in str(err.value), (kwargs, str(err.value))
    assert not (tmp_path / "x").exists()  # nothing ran, nothing written


def test_cli_batch_end_to_end(pd_loop, tmp_path, capsys):
    table = tmp_path / "t.csv"
    table.write_text("key,mass.k,pd.kp\nsoft,1,2\nstiff,4,8\nbroken,-1,0\n")
    out = tmp_path / "out"
    rc = main(
        [
            "batch",
            str(pd_loop),
            "--parameters",
            str(table),
            "--step",
            "0.01",
            "--out",
            str(out),
            "--record",
            "mass.x",
            "--no-progress",
            "--output-interval",
            "0.1",
        ]
    )
    text = capsys.readouterr().out
    assert rc == 1 and "3 runs, 2 ok, 1 failed" in text and "failed broken:" in text
    runs = pd.read_csv(out / "runs.csv", keep_default_na=False)
    assert list(runs["key"]) == ["soft", "stiff", "broken"] and list(runs.columns[:3]) == ["key", "mass.k", "pd.kp"]
    assert len(read_csv(out / "soft.csv")) == 21  # every 10th of 201 samples; the metrics saw all of them
    ref = pd_reference(4.0, 1.0, 1.0, 8.0, 1.0, 0.0, 0.01, 200)
    assert float(runs["mass.x:rms"][1]) == pytest.approx(np.sqrt(np.mean(ref[:, 0] ** 2)), rel=1e-12)


@pytest.mark.parametrize(
    "content, message",
    [
        ("mass.kk\n1\n", "column 'mass.kk' names no variable of pd_loop.ssp (did you mean 'mass.k'?)"),
        ("mass.x\n1\n", "column 'mass.x' cannot be set: it is an output"),
        ("pd.x\n1\n", "column 'pd.x' cannot be set: it is an input fed by mass.x"),
        ("key,mass.k\na,1\na,x\n", "key 'a' is already row 0's; row 1 (key a), column 'mass.k': 'x' is not a number"),
    ],
)
def test_cli_bad_table_one_line_exit_2(pd_loop, tmp_path, capsys, content, message):
    table = tmp_path / "t.csv"
    table.write_text(content)
    rc = main(["batch", str(pd_loop), "--parameters", str(table), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and err.count("\n") == 1 and not (tmp_path / "o").exists()


def test_system_variables_of_a_varload_ssp(native_ssp_dir, native_dir):
    sv = system_variables(native_ssp_dir / "crane_prefilter.ssp")
    assert sv.single is None and sv.stop_time > 0 and sv.step_size > 0
    assert sv.variables["plant.m"].why_not_settable() is None
    assert "fed by" in sv.variables["plant.F"].why_not_settable()
    assert "plant.xm" in sv.outputs
    assert not sv.python_units  # native units: the batch's local workers are never replaced
    fmu = system_variables(native_dir / "CranePlant.fmu")
    assert fmu.single == "CranePlant" and "xm" in fmu.outputs and fmu.variables["m"].why_not_settable() is None


def test_system_variables_are_read_again_when_the_file_changes(native_ssp_dir, tmp_path):
    import shutil

    path = tmp_path / "system.ssp"
    shutil.copy(native_ssp_dir / "crane_prefilter.ssp", path)
    first = system_variables(path)
    assert system_variables(path) is first  # the same file: not read again
    shutil.copy(native_ssp_dir / "scara_nominal.ssp", tmp_path / "other.ssp")
    (tmp_path / "other.ssp").replace(path)  # another system under the same name
    other = system_variables(path)
    assert "plant.q[1]" in other.outputs and "plant.xm" not in other.outputs


@pytest.mark.slow  # 2 systems x 20 rows, each through our batch twice and a plain fmpy loop
@pytest.mark.xdist_group("containers")  # the worker that builds the container FMUs (test_containers)
@pytest.mark.parametrize(
    "name, columns, lo, hi, stop",
    [
        ("crane_prefilter", ["plant.m", "plant.M"], [1.0, 0.2], [1.6, 0.4], 6.0),
        ("scara_prefilter", ["plant.m4", "plant.Fv[1]"], [2.0, 0.4], [4.0, 0.8], 4.0),
    ],
)
def test_twenty_rows_equal_a_plain_fmpy_loop_over_the_container_fmu(
    native_ssp_dir, native_container_dir, tmp_path, name, columns, lo, hi, stop
):
    """What a user does by hand: fmpy's simulate_fmu over the system's container FMU, row by
    row. Our batch on the .ssp in the container's order, and on the container FMU itself, give
    the same numbers bit for bit (the container steps its units at its own fixed h)."""
    from fmpy import simulate_fmu

    from varload.cosim.container import STEP_SIZE

    points = sample_box(lo, hi, 20, "sobol", 1)
    table = pd.DataFrame(points, columns=columns)
    container = native_container_dir / f"{name}.fmu"
    ssp_runs = varload.batch(
        native_ssp_dir / f"{name}.ssp",
        table,
        tmp_path / "ssp",
        stop=stop,
        step=STEP_SIZE,
        order="sequential",
        progress=False,
    )
    fmu_runs = varload.batch(container, table, tmp_path / "fmu", stop=stop, step=STEP_SIZE, progress=False)
    assert list(ssp_runs["status"]) == list(fmu_runs["status"]) == ["ok"] * 20
    compared = 0
    for i in range(20):
        theirs = simulate_fmu(
            str(container),
            stop_time=stop,
            step_size=STEP_SIZE,
            output_interval=STEP_SIZE,
            start_values=dict(zip(columns, points[i])),
        )
        for folder in ("ssp", "fmu"):
            ours = read_csv(tmp_path / folder / f"run{i:04d}.csv")
            shared = [c for c in ours.dtype.names if c in theirs.dtype.names]
            assert len(ours) == len(theirs) and len(shared) >= 4
            for c in shared:
                assert np.abs(ours[c] - theirs[c]).max() <= 1e-12, (folder, i, c)
            compared += len(shared)
    assert compared > 200
    moved = ssp_runs[f"plant.{'xm' if name.startswith('crane') else 'q[1]'}:max"]
    assert moved.max() - moved.min() > 1e-4  # the rows are different runs


GAIN = """
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Gain(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._k, self.u = 1.0, 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                                    getter=lambda: self._k, setter=self._set_k))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output, getter=lambda: self._k * self.u))

    def _set_k(self, k):
        if k < 0:
            raise ValueError("refused")  # says nothing of the value: the master must
        self._k = k

    def do_step(self, t, h):
        return True
"""


def test_a_unit_that_refuses_a_value_silently_gets_it_named(tmp_path):
    """An FMU whose setter fails without naming the value (pythonfmu: fmi2Fatal): the failed row
    names the values of the refused call. The user's command in a process of its own: pythonfmu's
    fatal path corrupts the interpreter hosting the unit (in-process it crashes at a later
    garbage collection; the batch's default local workers keep that out of the caller)."""
    import subprocess
    import sys

    script = tmp_path / "gain.py"
    script.write_text(GAIN)
    fmu = tmp_path / "Gain.fmu"
    build = f"from pythonfmu import FmuBuilder; FmuBuilder.build_FMU({str(script)!r}, dest={str(fmu)!r})"
    subprocess.run([sys.executable, "-c", build], check=True, cwd=tmp_path)
    (tmp_path / "t.csv").write_text("k,u\n2,1\n-1,1\n3,2\n")
    command = [str(Path(sys.executable).with_name("varload")), "batch", str(fmu), "--parameters", "t.csv"]
    done = subprocess.run(
        [*command, "--stop", "0.1", "--step", "0.05", "--out", "out", "--no-progress"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 1, done.stderr[-2000:]  # 1: some runs failed
    runs = pd.read_csv(tmp_path / "out" / "runs.csv", keep_default_na=False)
    assert list(runs["status"])[1] == "failed"
    message = runs["message"][1]
    assert "fmi2SetReal returned fmi2Fatal" in message and "values set: k = -1.0, u = 1.0" in message
    assert float(runs["y:final"][0]) == 2.0  # the row before ran


def test_the_users_metrics_function_runs_in_the_workers(oscillator, tmp_path, monkeypatch):
    """``--metrics module:function``: imported where the run runs (spawned workers get this
    process's sys.path), on every step of the result, its values in the run's row."""
    (tmp_path / "user_metrics.py").write_text(
        "import os\n\ndef crossing(result):\n"
        "    t, x = result['time'], result['x']\n"
        "    i = next(k for k in range(len(x)) if x[k] <= 0)\n"
        "    return {'first_zero': float(t[i]), 'pid': os.getpid()}\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    runs = varload.batch(
        oscillator,
        {"k": [1.0, 4.0]},
        tmp_path / "out",
        stop=2.0,
        step=0.001,
        workers=2,
        metrics=["user_metrics:crossing"],
        save=False,
        progress=False,
    )
    assert list(runs["status"]) == ["ok", "ok"]
    # x = cos(w t) first reaches 0 at pi / (2 w), on the 1 ms grid
    assert runs["first_zero"][0] == pytest.approx(math.pi / 2, abs=1e-3)
    assert runs["first_zero"][1] == pytest.approx(math.pi / 4, abs=1e-3)
    assert "x:max" not in runs.columns  # the user's metrics only: stats not asked for
    import os

    assert os.getpid() not in set(runs["pid"])  # computed in the workers


def test_a_system_of_pythonfmu_units_is_known_as_one(ssp_dir):
    """pythonfmu units leak per instance: for them alone the local workers are recycled."""
    assert system_variables(ssp_dir / "crane_nominal.ssp").python_units


def test_resume_of_prepared_runs_redoes_them_when_the_system_changed(oscillator, tmp_path):
    """The main job's studies pass prepared runs: a system repacked with new content at the same
    path (a new K) must not keep the old system's rows (they were kept before: meta alone compared)."""
    import functools
    import shutil

    from varload.cosim.batch import RunSpec, batch
    from varload.fmus.examples import oscillator_fmu

    system = tmp_path / "system" / "Oscillator.fmu"
    system.parent.mkdir()
    shutil.copy(oscillator, system)
    specs = [RunSpec("a", {"Oscillator": {"k": 4.0}}, {"vertex": 1})]
    kw = dict(stop=1.0, step=0.1, workers=1, progress=False, resume=True)
    calls = tmp_path / "calls.txt"  # a line per run the metrics saw (the seconds column, in ms, may repeat)
    partial = functools.partial(_final_x, scale=2.0, log=str(calls))  # a partial's name is stable across processes
    first = batch(system, specs, tmp_path / "out", metrics=("stats", partial), **kw)
    assert first["x:final"][0] == pytest.approx(math.cos(2.0), abs=1e-12)
    kept = batch(system, specs, tmp_path / "out", metrics=("stats", partial), **kw)
    assert calls.read_text().count("\n") == 1  # same bytes, same settings: kept
    assert kept["seconds"][0] == first["seconds"][0]
    other = oscillator_fmu(tmp_path / "rebuilt")  # the same model, built again: other bytes
    assert other.read_bytes() != system.read_bytes()
    shutil.copy(other, system)
    again = batch(system, specs, tmp_path / "out", metrics=("stats", partial), **kw)
    assert again["settings"][0] != first["settings"][0]
    assert calls.read_text().count("\n") == 2  # run again
    assert again["twice_final"][0] == pytest.approx(2.0 * math.cos(2.0), abs=1e-12)


def _final_x(result, scale, log=None):
    if log is not None:
        with open(log, "a") as f:
            f.write("run\n")
    return {"twice_final": scale * float(result["x"][-1])}


_values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=8),
)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.dictionaries(st.sampled_from(["status", "m:a", "m:b", "note", "seconds"]), _values, max_size=5),
        min_size=1,
        max_size=6,
    ),
    st.randoms(use_true_random=False),
)
def test_the_index_does_not_depend_on_the_order_the_runs_finished_in(tmp_path_factory, dicts, rnd):
    """runs.csv's columns follow key order: a local or dask batch writes the same file whichever
    run came back first (rows with other columns, e.g. a failed run's, included)."""
    from varload.cosim.engine import _write_index

    rows = [{"key": f"run{i:04d}", **d} for i, d in enumerate(dicts)]
    finished = rows[:]
    rnd.shuffle(finished)  # the order the runs arrived in
    a, b = tmp_path_factory.mktemp("index"), tmp_path_factory.mktemp("index")
    _write_index(a, rows)
    _write_index(b, finished)
    assert (a / "runs.csv").read_bytes() == (b / "runs.csv").read_bytes()
