"""``varload export-crosscheck``: the FMI Cross-Check layout, checked by fmpy's own tools.

fmpy's report marks ScaraReference's _ref.csv with a warning (not an error): its checker
expects every output in the file, the rules allow at most 10 of its 12.
"""

import re
import subprocess
import sys

import fmpy
import numpy as np
import pytest
from fmpy.cross_check import validate_result
from fmpy.cross_check.validate_vendor_repo import validate_repo
from fmpy.util import read_csv, read_ref_opt_file
from fmpy.validation import validate_fmu

from varload.fmus.base import VERSION
from varload.study.cli import main
from varload.study.crosscheck import MAX_REF_VARIABLES, SOURCES, export_crosscheck

pytestmark = [
    pytest.mark.slow,  # fmpy's cross-check of every exported FMU
    pytest.mark.xdist_group("crosscheck"),
]  # each export once, in one xdist worker

NO_FEEDTHROUGH = {"ScaraPlant", "CranePlant", "ScaraReference", "CraneReference", "CranePreFilter"}


def scores(report) -> dict:
    """{model folder: its status labels} of fmpy's cross-check report; every row must be free of
    errors ("danger") and score 100 %."""
    out = {}
    for row in report.read_text().split("<tr>")[2:]:
        path = re.search(r"<td>([^<]*)</td>", row).group(1).rstrip("/")
        labels = re.findall(r'label label-(\w+)"[^>]*>([^<]*)<', row)
        assert not [lab for lab in labels if lab[0] == "danger"], (path, labels)
        assert labels[-1] == ("success", "100 %"), (path, labels)
        out[path] = labels
    return out


@pytest.fixture(scope="module")
def exported(fmu_dir, ssp_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("crosscheck")
    folders, missing = export_crosscheck(fmu_dir, ssp_dir, root)
    assert missing == [] and len(folders) == len(SOURCES)
    return root


def test_layout_passes_fmpys_vendor_repository_check(exported):
    fmu_count, result_count, problems = validate_repo(str(exported))
    assert (fmu_count, problems) == (len(SOURCES), [])
    for model in SOURCES:
        folder = exported / "fmus" / "2.0" / "cs" / "linux64" / "varload" / VERSION / model
        names = read_csv(folder / f"{model}_ref.csv").dtype.names
        assert names[0] == "time" and 1 <= len(names) - 1 <= MAX_REF_VARIABLES
        assert (folder / "README.md").is_file() and (folder / f"{model}.fmu").is_file()
        assert read_ref_opt_file(str(folder / f"{model}_ref.opt"))["StopTime"] == SOURCES[model].stop_time


def test_fmpy_cross_check_simulates_every_model_to_100_percent(exported, tmp_path):
    report = tmp_path / "report.html"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "fmpy.cross_check",
            "--fmus_dir",
            str(exported / "fmus"),
            "--report",
            str(report),
            "--simulate",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    seen = {path.split("/")[-1]: labels for path, labels in scores(report).items()}
    assert set(seen) == set(SOURCES)


def simulate_folder(folder, model, fmi_type=None):
    """(result, reference, options): fmpy on a cross-check folder's FMU and _in.csv with its _ref.opt."""
    opts = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
    me = {"fmi_type": "ModelExchange", "relative_tolerance": opts["RelTol"]} if fmi_type == "ModelExchange" else {}
    ref = read_csv(folder / f"{model}_ref.csv")
    in_file = folder / f"{model}_in.csv"
    res = fmpy.simulate_fmu(
        str(folder / f"{model}.fmu"),
        step_size=opts["StepSize"],
        stop_time=opts["StopTime"],
        output_interval=opts["StepSize"],
        input=read_csv(in_file) if in_file.is_file() else None,
        output=list(ref.dtype.names[1:]),
        **me,
    )
    return res, ref, opts


@pytest.mark.parametrize("model", sorted(SOURCES))
def test_fmpy_simulation_of_the_in_file_gives_the_ref_file(exported, model):
    folder = exported / "fmus" / "2.0" / "cs" / "linux64" / "varload" / VERSION / model
    res, ref, opts = simulate_folder(folder, model)
    assert validate_result(res, ref, opts["StartTime"], opts["StopTime"]) is None
    if model in NO_FEEDTHROUGH:
        # fmpy records after each step, with that step's inputs still set: the same values as
        # the reference for outputs that read no input
        assert max(np.abs(res[n] - ref[n]).max() for n in ref.dtype.names[1:]) < 1e-9


def test_cli_without_a_build_is_a_one_line_error(tmp_path, capsys):
    assert main(["export-crosscheck", str(tmp_path / "cc"), "--build", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert "nothing/fmus does not exist" in err and "varload build" in err and err.count("\n") == 1


@pytest.fixture(scope="module")
def exported_native(native_dir, native_ssp_dir, fmi3_dir, tmp_path_factory):
    """The native units and their FMI 3.0 twins (fmus/native/fmi3.py, conftest's fmi3_dir) in one tree."""
    root = tmp_path_factory.mktemp("crosscheck_native")
    folders, missing = export_crosscheck(native_dir, native_ssp_dir, root, fmi3_dir)
    assert missing == [] and len(folders) == 4 * len(SOURCES)  # FMI 2.0 and 3.0, cs/ and me/
    return root


def test_native_and_fmi3_trees_pass_the_vendor_check_and_simulate_to_100_percent(exported_native, tmp_path):
    fmu_count, result_count, problems = validate_repo(str(exported_native))
    assert (fmu_count, problems) == (4 * len(SOURCES), [])
    assert (exported_native / "fmus" / "3.0" / "cs" / "x86_64-linux" / "varload" / VERSION).is_dir()
    assert (exported_native / "fmus" / "2.0" / "me" / "linux64" / "varload" / VERSION).is_dir()
    report = tmp_path / "report.html"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "fmpy.cross_check",
            "--fmus_dir",
            str(exported_native / "fmus"),
            "--report",
            str(report),
            "--simulate",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    seen = scores(report)  # fmpy's cross_check scores FMI 1.0 and 2.0 only (it skips 3.0/): cs/ and me/
    assert len(seen) == 2 * len(SOURCES) and sum("/me/" in path for path in seen) == len(SOURCES)


@pytest.mark.parametrize("model", sorted(SOURCES))
def test_fmi3_folders_score_like_the_cross_check_does(exported_native, model):
    """What fmpy's cross_check computes per folder ("Res"), for the 3.0 tree it skips:
    simulate the FMU on the _in.csv with the _ref.opt settings, then validate_result."""
    folder = exported_native / "fmus" / "3.0" / "cs" / "x86_64-linux" / "varload" / VERSION / model
    assert validate_fmu(str(folder / f"{model}.fmu")) == []
    res, ref, opts = simulate_folder(folder, model)
    assert validate_result(res, ref, opts["StartTime"], opts["StopTime"]) is None


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
@pytest.mark.parametrize("model", sorted(SOURCES))
def test_model_exchange_folders_score_like_the_cross_check_does(exported_native, model, fmi):
    """The me/ folders: fmpy's CVode at the _ref.opt's RelTol on the _in.csv reproduces the
    reference within the cross-check's band (validate_result)."""
    folder = (
        exported_native
        / "fmus"
        / fmi
        / "me"
        / {"2.0": "linux64", "3.0": "x86_64-linux"}[fmi]
        / "varload"
        / VERSION
        / model
    )
    res, ref, opts = simulate_folder(folder, model, "ModelExchange")
    assert validate_result(res, ref, opts["StartTime"], opts["StopTime"]) is None
