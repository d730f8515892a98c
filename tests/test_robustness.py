"""The robustness map (docs/robustness.md) on a few vertices: its CSV equals a recomputation from the
master's own runs, its summary equals numpy on the CSV, resume keeps, failures are kept."""

import json

import numpy as np
import pytest

from varload.cosim.batch import RunSpec, run_batch
from varload.cosim.master import Master
from varload.study.cli import main
from varload.study.robustness import read_table, sample, vertex_metrics
from varload.study.systems import WIRING_PARAMETERS

pytestmark = [
    pytest.mark.slow,  # a robustness map of 2 x 6 runs
    pytest.mark.xdist_group("robustness"),
]  # the map once, in one xdist worker

N = 6


@pytest.fixture(scope="module")
def scara_map(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("robustness")
    assert (
        main(
            [
                "robustness",
                "scara",
                "--vertices",
                str(N),
                "--method",
                "lhs",
                "--seed",
                "3",
                "--out",
                str(out),
                "--build",
                str(fmu_dir),
                "--no-progress",
            ]
        )
        == 0
    )
    return out


def test_sampling_stays_in_the_box_and_is_reproducible():
    from varload.plants import scara

    for method in ("sobol", "lhs", "random"):
        names, v = sample("scara", 37, method, seed=5)
        assert v.shape == (37, 5) and names == tuple(u.name for u in scara.UNCERTAIN)
        assert np.all(v >= [u.low for u in scara.UNCERTAIN]) and np.all(v <= [u.high for u in scara.UNCERTAIN])
        np.testing.assert_array_equal(v, sample("scara", 37, method, seed=5)[1])
        assert not np.array_equal(v, sample("scara", 37, method, seed=6)[1])
    with pytest.raises(ValueError, match="--method"):
        sample("crane", 3, "grid")


def test_csv_equals_a_recomputation_from_the_master(scara_map, ssp_dir):
    rows = read_table(scara_map / "robustness.csv")
    assert len(rows) == N and all(r["status_without"] == r["status_with"] == "ok" for r in rows)
    r = rows[2]
    params = {n: float(r[n]) for n in ("m4", "Fv1", "Fv2", "Fv3", "Fv4")}
    over = {
        "plant": {"m4": params["m4"], **{f"Fv[{i}]": params[f"Fv{i}"] for i in range(1, 5)}, "max_substep": 0.01},
        **{u: dict(v) for u, v in WIRING_PARAMETERS["scara_prefilter"]["additive"].items()},
    }
    with Master(ssp_dir / "scara_prefilter.ssp", over, [f"plant.q[{i}]" for i in range(1, 5)]) as m:
        res = m.run(10.0, 0.01)
    t = res["time"]
    keep = t >= 3.0
    for j, amp in zip(range(1, 5), (1.0, 1.0, 0.1, 1.0)):
        e = res[f"plant.q[{j}]"] - np.where(t >= 1.0, amp, 0.0)
        assert float(r[f"worst_q[{j}]_with"]) == pytest.approx(np.abs(e[keep]).max(), rel=1e-12)
        assert float(r[f"bias_q[{j}]_with"]) == pytest.approx(e[keep].mean(), rel=1e-9, abs=1e-15)


def test_summary_equals_numpy_on_the_csv(scara_map):
    rows = read_table(scara_map / "robustness.csv")
    s = json.loads((scara_map / "summary.json").read_text())
    for j in range(1, 5):
        a = np.array([float(r[f"worst_q[{j}]_without"]) for r in rows])
        b = np.array([float(r[f"worst_q[{j}]_with"]) for r in rows])
        o = s["outputs"][f"q[{j}]"]
        assert o["worst_with"]["p90"] == pytest.approx(np.percentile(b, 90), rel=1e-12)
        assert o["worst_without"]["p100"] == pytest.approx(a.max(), rel=1e-12)
        assert o["share_improved"] == pytest.approx(np.mean(b < a))
        assert o["worst_vertex_with_K"]["key"] == rows[int(np.argmax(b))]["key"]
    for name in ("robustness_map.png", "robustness_cdf.png", "summary.md"):
        assert (scara_map / name).stat().st_size > 1000


def test_resume_reuses_every_finished_run(scara_map, fmu_dir):
    before = (scara_map / "robustness.csv").read_text()
    stamp = {p: p.stat().st_mtime_ns for p in (scara_map / "with").glob("runs.csv")}
    assert (
        main(
            [
                "robustness",
                "scara",
                "--vertices",
                str(N),
                "--method",
                "lhs",
                "--seed",
                "3",
                "--out",
                str(scara_map),
                "--build",
                str(fmu_dir),
                "--no-progress",
                "--resume",
            ]
        )
        == 0
    )
    assert (scara_map / "robustness.csv").read_text() == before
    assert stamp  # the index exists; its rows were kept (the CSV is byte-identical)


def test_a_failed_run_is_kept_with_its_message(ssp_dir, tmp_path):
    import functools

    reduce = functools.partial(vertex_metrics, "scara", {})
    specs = [
        RunSpec("good", {"plant": {"m4": 2.5}}, {"m4": 2.5}),
        RunSpec("bad", {"plant": {"m4": -1.0}}, {"m4": -1.0}),
    ]
    rows = {
        r["key"]: r
        for r in run_batch(
            ssp_dir / "scara_nominal.ssp",
            specs,
            tmp_path,
            stop=4.0,
            step=0.01,
            workers=1,
            progress=False,
            reduce=reduce,
            save=False,
            record=[f"plant.q[{i}]" for i in range(1, 5)],
        )
    }
    assert rows["good"]["status"] == "ok" and rows["good"]["file"] == "" and "worst_q[3]" in rows["good"]
    assert rows["bad"]["status"] == "failed" and "m4 = -1.0" in rows["bad"]["message"]
    assert sorted(p.name for p in tmp_path.glob("*.csv")) == ["runs.csv"]  # no CSV per run with save=False


def test_a_given_build_without_the_systems_is_refused_not_built_over(tmp_path, capsys):
    variant = tmp_path / "multimodel"
    (variant / "ssp").mkdir(parents=True)
    (variant / "ssp" / "scara_prefilter.ssp").write_bytes(b"not read")  # K's system, not the one without K
    argv = ["robustness", "scara", "--vertices", "2", "--out", str(tmp_path / "map"), "--build", str(variant)]
    assert main([*argv, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"build {variant} has no {variant / 'ssp' / 'scara_nominal.ssp'}" in err
    assert sorted(p.name for p in variant.rglob("*")) == ["scara_prefilter.ssp", "ssp"]  # nothing made there
