"""The quick study of the two example machine files (docs/machines.md): the designs, units and
systems are the files' (start values read back from the native units themselves), the claims are
computed for them and equal a recomputation from the CSVs with the files' reference and window,
the report names each file and says why an RS index is not below 1, and the robustness map
samples the file's box with the K designed for it (and refuses a build made for another machine)."""

import csv
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from varload.cosim.batch import read_index
from varload.machines import file as mf
from varload.study.cli import main

pytestmark = [
    pytest.mark.slow,  # a quick study of two machines: designs, native units, 4 x 5 + 2 x 3 vertices per wiring
    pytest.mark.xdist_group("machine_study"),
]

ROOT = Path(__file__).resolve().parents[1]
FILES = {"scara": ROOT / "examples" / "scara_heavy.toml", "crane": ROOT / "examples" / "crane_light.toml"}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("machine_study")
    argv = ["reproduce", "--quick", "--out", str(out), "--no-progress"]
    for path in FILES.values():
        argv += ["--machine", str(path)]
    assert main(argv) == 0
    return out, {name: mf.load(path) for name, path in FILES.items()}


def load(folder):
    """The batch's CSVs read with numpy alone."""
    runs = []
    for row in read_index(folder):
        assert row["status"] == "ok", row
        runs.append((row, np.genfromtxt(folder / row["file"], delimiter=",", names=True, deletechars="")))
    return runs


def test_the_designs_are_the_files_and_their_claims_are_computed(study):
    out, machines = study
    with open(out / "claims.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    by = {(r["system"], r["output"], r["claim"], r["where"]): r for r in rows}
    for name, machine in machines.items():
        for wiring, stem in (("additive", name), ("error", f"{name}_error")):
            d = json.loads((out / "build" / "designs" / f"{stem}.json").read_text())
            assert d["machine"]["fingerprint"] == mf.fingerprint(machine)
            assert d["machine"]["file"] == {"path": str(FILES[name]), "sha256": machine.file.sha256}
            assert np.max(np.linalg.eigvals(np.array(d["K"]["A"])).real) < 0  # K stable, by numpy
            rs = by[name, "all", f"RS index ||W2 G0 K So W1|| ({wiring} design)", wiring]
            assert float(rs["value"]) == pytest.approx(d["checks"]["rs_index"], rel=1e-5)
            assert rs["pass"] == str(d["checks"]["rs_index"] < 1)
            assert by[name, "all", f"K stable ({wiring} design)", wiring]["pass"] == "True"
        # the tracking claims from the CSVs, against the file's reference after its window
        for where, without, with_k in (
            ("design grid", f"{name}_nominal", f"{name}_additive"),
            ("unseen vertices", f"{name}_unseen_nominal", f"{name}_unseen_additive"),
        ):
            a, b = load(out / without), load(out / with_k)
            for rows_a, rows_b in ((a, b),):
                for k, output in enumerate(f"plant.{o}" for o in machine.outputs):
                    t = rows_a[0][1]["time"]
                    keep = t >= machine.settle - 1e-9
                    target = machine.target(t)[:, k]
                    wa = np.array([np.abs(r[output] - target)[keep].max() for _, r in rows_a])
                    wb = np.array([np.abs(r[output] - target)[keep].max() for _, r in rows_b])
                    worst = by[name, output, "worst error over the vertices with K", where]
                    assert float(worst["value"]) == pytest.approx(wb.max(), rel=1e-5)
                    assert worst["pass"] == str(bool(wb.max() < wa.max()))
                    share = by[name, output, "share of vertices whose worst error K lowers", where]
                    assert float(share["value"]) == pytest.approx(np.mean(wb < wa), abs=1e-12)
    # the vertices are the files' boxes: SCARA m4 over [1, 8] (the grid's first corners vary the
    # frictions, the unseen vertices the payload), crane m over [0.5, 3]
    scara = [float(r["m4"]) for r, _ in load(out / "scara_nominal")]
    unseen = [float(r["m4"]) for r, _ in load(out / "scara_unseen_nominal")]
    crane = [float(r["m"]) for r, _ in load(out / "crane_nominal")]
    assert scara == [1.0] * 5 and min(unseen) >= 1.0 and max(unseen) <= 8.0 and max(unseen) > 4.0  # beyond Table 1
    assert crane[0] == 0.5 and {0.5, 3.0} <= set(crane)


def test_the_units_and_systems_hold_the_files_values(study):
    """The native units' own start values (read from the loaded C library before anything is set)
    and the SSPs' parameter sets are the files' nominal values."""
    from varload.cosim.unit import Unit

    out, _ = study
    native = out / "build" / "native"
    expected = {
        "CranePlant": {"m": 0.5, "M": 0.3, "T": 0.5 * 9.81, "L0": 2.0},
        "CraneFeedback": {"m0": 0.5, "M0": 0.3, "zeta1_0": 0.5 * 9.81},
        "ScaraPlant": {"m4": 1.0, "l2": 0.5, "l1": 0.5},
        "ScaraFeedback": {"m4": 1.0, "l2": 0.5, "m1": 15.0},
    }
    for model, values in expected.items():
        with Unit(native / f"{model}.fmu", model) as unit:
            unit.setup_experiment()
            unit.enter_initialization()  # the first state where FMI 2.0 lets a host read a value
            got = unit.get(list(values))
        np.testing.assert_allclose(got, list(values.values()), rtol=1e-15, err_msg=model)
        with zipfile.ZipFile(native / f"{model}.fmu") as z:
            config = json.loads(z.read("resources/unit_config.json"))
        assert config["machine"]["sha256"] == mf.sha256(FILES["crane" if model.startswith("Crane") else "scara"])
    with zipfile.ZipFile(out / "build" / "ssp" / "crane_prefilter.ssp") as z:
        plant, feedback = (z.read(f"resources/{u}.ssv").decode() for u in ("plant", "feedback"))
    assert '<ssv:Parameter name="m">\n      <ssv:Real value="0.5" />' in plant
    assert '<ssv:Parameter name="m0">\n      <ssv:Real value="0.5" />' in feedback


def test_the_report_names_the_files_and_says_why_an_rs_index_is_not_below_1(study):
    out, machines = study
    report = (out / "report.md").read_text()
    summary = json.loads((out / "metrics.json").read_text())
    for name, machine in machines.items():
        assert f"machine file `{FILES[name]}` (sha256 `{machine.file.sha256}`)" in report
        assert summary["machines"][name]["file"]["sha256"] == machine.file.sha256
        assert summary["machines"][name]["values"] == mf.describe(machine)
        for wiring in ("additive", "error"):
            rs = summary["designs"][f"{name}_{wiring}"]["rs_index"]
            why = f"Why the {machine.label} {wiring} design's RS index is not below 1"
            assert (why in report) == (rs >= 1), (name, wiring, rs)
    assert "l2 = 0.5 (paper 0.4)" in report and "uncertain.m = [0.5, 3.0] (paper [1.0, 1.6])" in report


def test_the_robustness_map_samples_the_files_box_with_its_k(study, tmp_path, capsys):
    out, machines = study
    rob = tmp_path / "rob"
    argv = ["robustness", "crane", "--vertices", "4", "--build", str(out / "build"), "--out", str(rob)]
    assert main([*argv, "--machine", str(FILES["crane"]), "--no-progress"]) == 0
    s = json.loads((rob / "summary.json").read_text())
    assert s["settings"]["machine"]["file"]["sha256"] == machines["crane"].file.sha256
    with open(rob / "robustness.csv", newline="") as f:
        m = [float(r["m"]) for r in csv.DictReader(f)]
    assert len(m) == 4 and min(m) >= 0.5 and max(m) <= 3.0 and max(m) > 1.6  # outside Table 2's box
    assert "Machine file" in (rob / "summary.md").read_text()
    capsys.readouterr()
    assert main([*argv, "--out", str(tmp_path / "paper")]) == 2  # the paper's crane, K made for the file's
    assert "was designed for" in capsys.readouterr().err
