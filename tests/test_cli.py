"""The varload command line: run writes fmpy-format CSVs equal to the master; bad input exits 2."""

import numpy as np
import pytest
from fmpy.util import read_csv

from varload.cosim.master import simulate
from varload.study.cli import main, parse_assignment


def test_run_writes_the_masters_result_as_csv(ssp_dir, tmp_path, capsys):
    out = tmp_path / "run.csv"
    rc = main(
        [
            "run",
            str(ssp_dir / "scara_nominal.ssp"),
            "--stop",
            "2",
            "--step",
            "0.01",
            "--set",
            "plant.m4=4",
            "--record",
            "plant.q[3]",
            "feedback.tau[3]",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    csv = read_csv(out)
    direct = simulate(
        ssp_dir / "scara_nominal.ssp", 2.0, 0.01, {"plant": {"m4": 4.0}}, ["plant.q[3]", "feedback.tau[3]"]
    )
    assert len(csv) == 201
    for name in ("time", "plant.q[3]", "feedback.tau[3]"):
        np.testing.assert_array_equal(csv[name], direct[name])
    assert "plant.q[3]" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--set", "plant.m4"], "expected UNIT.VARIABLE=VALUE"),
        (["--set", "plant.m4=heavy"], "not a number"),
        (["--set", "plant.nope=1"], "has no variable 'nope'"),
        (["--wiring", "error"], "--wiring applies to"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(ssp_dir, capsys, args, message):
    rc = main(["run", str(ssp_dir / "scara_nominal.ssp"), "--stop", "0.1", "--step", "0.01", *args])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err and err.count("\n") == 1


def test_failed_run_keeps_what_ran(ssp_dir, tmp_path, capsys):
    out = tmp_path / "fail.csv"
    rc = main(
        [
            "run",
            str(ssp_dir / "crane_nominal.ssp"),
            "--stop",
            "2",
            "--step",
            "0.01",
            "--no-progress",
            "--set",
            "reference.omega[2]=10",
            "--set",
            "reference.amplitude[2]=0.5",
            "--set",
            "reference.phase[2]=0",
            "--out",
            str(out),
        ]
    )
    assert rc == 1  # a unit failed (2 is for bad input)
    assert "unit 'feedback'" in capsys.readouterr().err
    assert 1 < len(read_csv(out)) < 201


def test_parse_assignment_types():
    assert parse_assignment("prefilter.additive=false") == ("prefilter", "additive", False)
    assert parse_assignment("reference.kind=1") == ("reference", "kind", 1)
    assert parse_assignment("plant.Fv[2]=0.7") == ("plant", "Fv[2]", 0.7)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "x.ssp", "--step", "0"], "argument --step: 0: must be > 0"),
        (["run", "x.ssp", "--stop", "-1"], "argument --stop: -1: must be > 0"),
        (["run", "x.ssp", "--step", "inf"], "must be > 0 and finite"),
        (["run", "x.ssp", "--step", "fast"], "'fast' is not a number"),
        (["reproduce", "--vertices", "0"], "argument --vertices: 0: must be >= 1"),
        (["reproduce", "--workers", "0"], "argument --workers: 0: must be >= 1"),
        (["reproduce", "--output-interval", "-0.01"], "must be > 0"),
        (["reproduce", "--methods", "multimodel"], "paper among them"),
        (["reproduce", "--methods", "paper,systune"], "expected comma-separated methods of paper,multimodel"),
        (["robustness", "crane", "--seed", "-1"], "argument --seed: -1: must be >= 0"),
        (["robustness", "crane", "--vertices", "2.5"], "'2.5' is not an integer"),
        (["design", "scara", "--reduce", "0"], "argument --reduce: 0: must be >= 1"),
        (["design", "scara", "--order", "0"], "argument --order: 0: must be >= 1"),
        (["design", "scara", "--method", "systune"], "argument --method: invalid choice: 'systune'"),
        (["linearise", "crane", "--tolerance", "0"], "argument --tolerance: 0: must be > 0"),
    ],
)
def test_numeric_options_are_checked_before_anything_runs(argv, message, capsys):
    """Every command refuses a step <= 0, a count < 1 and a non-number the same way: argparse's
    usage and one error line, exit 2 (``varload run --step 0`` once ended in a ZeroDivisionError)."""
    with pytest.raises(SystemExit) as stop:
        main(argv)
    err = capsys.readouterr().err
    assert stop.value.code == 2 and message in err and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith(f"varload {argv[0]}: error: ")


def test_design_refuses_an_odd_minimax_order_in_one_line(tmp_path, capsys):
    # minimax's --order is its structure (2 states per section): refused before any design work
    argv = ["design", "crane", "--method", "minimax", "--order", "3", "--out", str(tmp_path), "--no-plots"]
    try:
        code = main(argv)
    except SystemExit as stop:
        code = stop.code
    err = capsys.readouterr().err
    assert code == 2 and "even order" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())  # no design file written


def test_the_command_line_imports_neither_the_fmu_build_nor_the_design_tools():
    """The varload command and every spawned batch worker (which imports the command's module:
    multiprocessing's spawn) start without sympy, the FMU build or python-control: they cost a
    worker a quarter of a second before its first run."""
    import subprocess
    import sys

    heavy = ("sympy", "varload.fmus.build", "control", "slycot")
    code = f"import sys, varload.study.cli; print([m for m in {heavy!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
