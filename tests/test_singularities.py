"""The crane driven out of its model's domain in a closed loop: the plant stops with
fmi2Error naming the cause and the time, the master carries it to the user, a batch records
the vertex as failed and finishes the others."""

import pytest

from varload.cosim.batch import RunSpec, read_index, run_batch
from varload.cosim.master import SimulationError, simulate
from varload.study.cli import main

# eq 36 with offset 2.5 m: zr = 2.5 + A sin(w t); at A w^2 well above g the reference asks the
# load to fall faster than free fall (the tension must go negative) ...
SLACK = {"reference": {"amplitude[2]": 0.3, "omega[2]": 7.0, "phase[2]": 0.0}}
# ... and at A = 0.5, w = 8 the hoist winds the rope in completely before that
WOUND_IN = {"reference": {"amplitude[2]": 0.5, "omega[2]": 8.0}}


@pytest.mark.parametrize(
    "parameters, cause", [(SLACK, "slack rope: tension T_L = "), (WOUND_IN, "crane rope length L = ")]
)
def test_infeasible_reference_stops_with_the_cause_and_time(ssp_dir, parameters, cause):
    with pytest.raises(SimulationError) as info:
        simulate(ssp_dir / "crane_nominal.ssp", stop_time=5.0, step_size=1e-3, parameters=parameters)
    err = info.value
    assert err.unit == "plant" and 0.3 < err.time < 0.8, (err.unit, err.time)
    text = str(err)
    assert "fmi2DoStep returned fmi2Error" in text and cause in text
    assert f"at t = {err.time!r} s" in text and f"during the step from t = {err.time!r} s" in text
    # what ran before is kept: every point up to the failing step, none after it
    assert err.result["time"][-1] < err.time + 1e-12 and len(err.result) >= 300


def test_the_cli_reports_the_singularity_in_one_line_with_exit_1(ssp_dir, tmp_path, capsys):
    out = tmp_path / "run.csv"
    code = main(
        [
            "run",
            str(ssp_dir / "crane_nominal.ssp"),
            "--stop",
            "5",
            "--step",
            "1e-3",
            "--no-progress",
            "--set",
            "reference.amplitude[2]=0.3",
            "--set",
            "reference.omega[2]=7",
            "--set",
            "reference.phase[2]=0",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert code == 1, err
    assert "unit 'plant'" in err and "slack rope" in err and "at t = 0.4" in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert out.read_text().count("\n") == 1 + 491  # header + t = 0, 1 ms, ..., 0.49 s (the failing step starts there)


def test_a_batch_records_the_infeasible_vertex_and_finishes_the_others(ssp_dir, tmp_path):
    specs = [
        RunSpec("nominal", {}, {"m": 1.0}),
        RunSpec("slack", SLACK, {"m": 1.0}),
        RunSpec("heavy", {"plant": {"m": 1.6}}, {"m": 1.6}),
    ]
    rows = run_batch(ssp_dir / "crane_nominal.ssp", specs, tmp_path, stop=2.0, step=1e-2, workers=2, progress=False)
    by = {r["key"]: r for r in rows}
    assert by["nominal"]["status"] == "ok" and by["heavy"]["status"] == "ok"
    assert by["slack"]["status"] == "failed" and "slack rope" in by["slack"]["message"]
    assert (tmp_path / "nominal.csv").is_file() and (tmp_path / "heavy.csv").is_file()
    assert {r["key"]: r["status"] for r in read_index(tmp_path)} == {"nominal": "ok", "slack": "failed", "heavy": "ok"}
