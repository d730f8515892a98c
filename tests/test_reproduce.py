"""The main job on a reduced grid: its report equals a recomputation from its CSVs, the paper's
claims hold, and the batch runner keeps results, reports failures, and gives the same answer
through dask.distributed as through local processes."""

import json
import re

import numpy as np
import pytest

from varload.cosim.batch import RunSpec, read_index, run_batch
from varload.study.cli import main

pytestmark = [
    pytest.mark.slow,  # the quick study and batch processes
    pytest.mark.xdist_group("reproduce"),
]  # the quick study once, in one xdist worker

N_VERTICES = 5  # nominal + 4 corners of each box


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """`varload reproduce --quick`: nominal + 4 corners, SCARA 4 s, crane 8 s, h = 10 ms."""
    out = tmp_path_factory.mktemp("study")
    assert main(["reproduce", "--quick", "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["settings"]["vertices"] == N_VERTICES
    return out, summary


def load(folder):
    """The batch's CSVs read with numpy alone (independent of fmpy's reader)."""
    runs = []
    for row in read_index(folder):
        assert row["status"] == "ok", row
        data = np.genfromtxt(folder / row["file"], delimiter=",", names=True, deletechars="")
        runs.append(data)
    return runs


def col(runs, name):
    return np.array([r[name.replace('"', "")] for r in runs])


def test_report_numbers_equal_a_recomputation_from_the_csvs(study):
    out, summary = study
    metrics = json.loads((out / "metrics.json").read_text())
    report = (out / "report.md").read_text()
    scara = load(out / "scara_nominal")
    t = scara[0]["time"]
    q3 = col(scara, "plant.q[3]")
    offset = np.abs(q3[:, -1] - 0.1).max()  # the step target of joint 3 is 0.1 m
    spread3 = np.ptp(q3[:, np.argmin(np.abs(t - 3.0))])
    m = metrics["studies"]["scara_nominal"]["plant.q[3]"]
    assert m["offset_at_end"] == pytest.approx(offset, rel=1e-12)
    assert m["spread_at_3s"] == pytest.approx(spread3, rel=1e-12)
    crane = load(out / "crane_additive")
    tc = crane[0]["time"]
    keep = tc >= 5.0
    ez = col(crane, "plant.zm") - (3.0 - np.cos(2.0 * tc))  # eq 36 itself, not the Reference unit's kind 3
    assert metrics["studies"]["crane_additive"]["plant.zm"]["bias"] == pytest.approx(
        np.abs(ez[:, keep].mean(axis=1)).max(), rel=1e-12
    )
    assert metrics["studies"]["crane_additive"]["plant.zm"]["worst_to_reference"] == pytest.approx(
        np.abs(ez[:, keep]).max(), rel=1e-12
    )
    # and the report prints those numbers
    row = next(line for line in report.splitlines() if line.startswith("| scara_nominal | plant.q[3] |"))
    assert f"{offset:.4g}" in row
    assert summary["designs"]["scara_additive"]["rs_index"] < 1 and "RS index" in report
    assert re.search(r"the \*\*(additive|error)\*\* wiring tracks the 2 rad/s sinusoid", report)


def worst_after(runs, name, target, settle):
    t = runs[0]["time"]
    return np.abs(col(runs, name) - target(t))[:, t >= settle].max(axis=1)


SCARA_TARGET = {j: (lambda t, a=a: np.where(t >= 1.0, a, 0.0)) for j, a in zip(range(1, 5), (1.0, 1.0, 0.1, 1.0))}
CRANE_TARGET = {"plant.xm": lambda t: np.sin(2.0 * t), "plant.zm": lambda t: 3.0 - np.cos(2.0 * t)}


def test_claims_table_equals_a_recomputation_and_the_paper_claims_hold(study):
    """The paper's claims on nominal + 4 corners (+ 3 unseen vertices), default wiring, from the CSVs with
    numpy alone: K transparent at p0, and lower worst error at every vertex, every output."""
    import csv

    out, s = study
    with open(out / "claims.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    by = {(r["system"], r["output"], r["claim"], r["where"]): r for r in rows}
    for system, names, target, settle in (
        ("scara", [f"plant.q[{j}]" for j in range(1, 5)], None, 3.0),
        ("crane", ["plant.xm", "plant.zm"], CRANE_TARGET, 5.0),
    ):
        for where, nominal, with_k in (
            ("design grid", f"{system}_nominal", f"{system}_additive"),
            ("unseen vertices", f"{system}_unseen_nominal", f"{system}_unseen_additive"),
        ):
            a, b = load(out / nominal), load(out / with_k)
            for j, name in enumerate(names, start=1):
                tg = SCARA_TARGET[j] if system == "scara" else target[name]
                wa, wb = worst_after(a, name, tg, settle), worst_after(b, name, tg, settle)
                share = by[system, name, "share of vertices whose worst error K lowers", where]
                assert float(share["value"]) == pytest.approx(np.mean(wb < wa), abs=1e-12)
                worst = by[system, name, "worst error over the vertices with K", where]
                assert float(worst["value"]) == pytest.approx(wb.max(), rel=1e-5)
                assert wb.max() < wa.max() and np.mean(wb < wa) >= 0.9, (system, name, where, wa, wb)
    check_transparency(out, s, by)
    for system in ("scara", "crane"):
        for wiring in ("additive", "error"):
            assert by[system, "all", f"K stable ({wiring} design)", wiring]["pass"] == "True"
            assert float(by[system, "all", f"RS index ||W2 G0 K So W1|| ({wiring} design)", wiring]["value"]) < 1
    assert not s["claims"]["failed"], s["claims"]["failed"]


def check_transparency(out, summary, by):
    """K transparent at p0, from the nominal runs' CSVs and the continuous loop with K disabled
    solved here by DOP853 (the claims' is LSODA): with K the sampled loop is no farther from it than
    without K; the continuous loop with K (not solved here: 40 s for the stiff SCARA) within 1e-6."""
    from varload.controllers.systems import control_for
    from varload.study.metrics import OUTPUTS

    interval = summary["settings"]["output_interval"]
    for system, baseline in (("scara", "scara_additive_noK"), ("crane", "crane_nominal")):
        loop = control_for(system).nominal_loop(None, additive=True)
        c0 = loop.simulate(summary["settings"]["horizons"][system], interval, rtol=1e-10, atol=1e-11).y
        a, b = load(out / baseline)[0], load(out / f"{system}_additive")[0]
        for j, name in enumerate(OUTPUTS[system]):
            d0, dk = np.abs(a[name] - c0[:, j]).max(), np.abs(b[name] - c0[:, j]).max()
            row = by[system, name, "nominal distance from the continuous loop with K, sampled loop", "nominal vertex"]
            assert float(row["value"]) == pytest.approx(dk, rel=1e-4) and f"<= {d0:.4g} " in row["limit"]
            assert dk <= d0 and row["pass"] == "True", (system, name, d0, dk)
            effect = by[system, name, "K's own effect at p0, continuous loop (transparent)", "nominal vertex"]
            assert float(effect["value"]) <= 1e-6 and effect["pass"] == "True"


def test_figures_exist(study):
    out, _ = study
    for name in ("scara_joints.png", "crane_zm.png", "crane_xm.png", "crane_theta.png", "crane_F.png", "crane_T.png"):
        assert (out / name).stat().st_size > 20_000


def test_batch_keeps_every_finished_result_when_one_run_fails(ssp_dir, tmp_path):
    specs = [
        RunSpec("good", {"plant": {"m4": 2.5}}, {"m4": 2.5}),
        RunSpec("bad", {"plant": {"m4": -1.0}}, {"m4": -1.0}),
        RunSpec("typo", {"plant": {"m44": 1.0}}, {"m4": None}),
    ]
    rows = run_batch(ssp_dir / "scara_nominal.ssp", specs, tmp_path, stop=0.5, step=0.01, workers=2, progress=False)
    by = {r["key"]: r for r in rows}
    assert by["good"]["status"] == "ok" and (tmp_path / "good.csv").is_file()
    assert by["bad"]["status"] == "failed" and "parameter m4 = -1.0" in by["bad"]["message"]
    assert by["typo"]["status"] == "failed" and "m44" in by["typo"]["message"]
    assert {r["key"] for r in read_index(tmp_path)} == {"good", "bad", "typo"}
    # resume runs only what is not ok
    rows2 = run_batch(
        ssp_dir / "scara_nominal.ssp", specs[:1], tmp_path, stop=0.5, step=0.01, workers=1, progress=False, resume=True
    )
    assert [r["key"] for r in rows2 if r["status"] == "ok"] == ["good"]


def test_dask_path_equals_local_path(ssp_dir, tmp_path):
    from distributed import Client, LocalCluster

    specs = [RunSpec(f"v{i}", {"plant": {"m4": m4}}, {"m4": m4}) for i, m4 in enumerate((2.0, 4.0))]
    kwargs = dict(stop=1.0, step=0.01, record=["plant.q[3]", "feedback.tau[1]"], progress=False)
    run_batch(ssp_dir / "scara_nominal.ssp", specs, tmp_path / "local", workers=2, **kwargs)
    import dask

    with (
        dask.config.set({"temporary-directory": str(tmp_path / "scratch")}),
        LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
    ):
        with Client(cluster) as client:
            run_batch(ssp_dir / "scara_nominal.ssp", specs, tmp_path / "dask", scheduler=client, **kwargs)
    for s in specs:
        assert (tmp_path / "local" / f"{s.key}.csv").read_bytes() == (tmp_path / "dask" / f"{s.key}.csv").read_bytes()


def test_a_killed_worker_is_reported_and_the_others_are_kept(ssp_dir, tmp_path):
    """SIGKILL the worker of one run: that run is 'failed' with the pid, the others finish."""
    import os
    import signal
    import threading
    import time

    specs = [RunSpec(f"v{i}", {"plant": {"m": m}}, {"m": m}) for i, m in enumerate((1.0, 1.3, 1.6))]
    killed = {}

    def killer():
        deadline = time.time() + 60
        while time.time() < deadline and not killed:
            for marker in (tmp_path / ".running").glob("v1.pid"):
                pid = int(marker.read_text())
                os.kill(pid, signal.SIGKILL)
                killed["pid"] = pid
            time.sleep(0.02)

    t = threading.Thread(target=killer)
    t.start()
    rows = run_batch(
        ssp_dir / "crane_nominal.ssp",
        specs,
        tmp_path,
        stop=4.0,
        step=1e-3,
        workers=2,
        progress=False,
        record=["plant.zm"],
    )
    t.join()
    by = {r["key"]: r for r in rows}
    assert killed, "the run never started"
    assert by["v1"]["status"] == "failed" and str(killed["pid"]) in by["v1"]["message"]
    assert by["v0"]["status"] == by["v2"]["status"] == "ok"
    assert {r["key"] for r in read_index(tmp_path)} == {"v0", "v1", "v2"}
    # --resume redoes only the killed one
    again = run_batch(
        ssp_dir / "crane_nominal.ssp",
        specs,
        tmp_path,
        stop=4.0,
        step=1e-3,
        workers=2,
        progress=False,
        record=["plant.zm"],
        resume=True,
    )
    assert all(r["status"] == "ok" for r in again)


def test_one_worker_runs_the_studies_after_the_build_with_the_same_results(study, tmp_path):
    """``--workers 1`` takes run_study's other path (no pool: every study after the build, in
    the main thread); its first two vertices equal the pooled quick study's, metric by metric
    (the paper's designs alone: the path is the same for the multimodel ones)."""
    out, _ = study
    argv = ["reproduce", "--quick", "--workers", "1", "--vertices", "2", "--methods", "paper", "--out", str(tmp_path)]
    assert main([*argv, "--no-progress"]) == 0
    assert not (tmp_path / "scara_multimodel").exists()  # --methods paper: the paper's designs alone
    for label in ("scara_additive", "crane_additive", "crane_unseen_nominal"):
        pooled, serial = read_index(out / label)[:2], read_index(tmp_path / label)[:2]
        assert len(serial) == 2
        for a, b in zip(pooled, serial):
            metrics = [k for k in a if "(" in k]  # the metric columns, e.g. worst(plant.q[1])
            assert metrics and all(a[k] == b[k] for k in metrics), label


# the designs beside the paper's (study.build.VARIANTS) and the systems each is made for
VARIANTS = {"multimodel": ("scara", "crane"), "multimodel_order4": ("scara",)}


def test_report_has_the_multimodel_rows_and_every_claim_the_paper_k_passes_passes(study):
    import csv

    out, summary = study
    rows = list(csv.DictReader((out / "claims.csv").open()))
    report = (out / "report.md").read_text()

    def paper_where(r):  # the additive paper design's rows: its design rows, its studies
        s = r["system"]
        where = ("additive", "design grid", "unseen vertices", "nominal vertex", f"{s}_additive", f"{s}_additive_60s")
        return r["where"] in where

    def variant_key(r, variant):  # a variant's row keyed as the paper design's, or None if not the variant's
        s, where = r["system"], r["where"]
        if where == variant or where in (f"{s}_{variant}", f"{s}_{variant}_60s"):
            where = where.replace(variant, "additive")
        elif where.endswith(f", {variant} design"):
            where = where[: -len(f", {variant} design")]
        else:
            return None
        return (s, r["output"], r["claim"].replace(f"({variant} design)", "(additive design)"), where)

    paper = {(r["system"], r["output"], r["claim"], r["where"]): r["pass"] for r in rows if paper_where(r)}
    assert sum(k[3] == "unseen vertices" for k in paper) == 18  # 4 SCARA + 2 crane outputs x 3 claims
    for variant, systems in VARIANTS.items():
        ours = {variant_key(r, variant): r["pass"] for r in rows if variant_key(r, variant) is not None}
        expected = {k: v for k, v in paper.items() if k[0] in systems}
        assert set(ours) == set(expected), set(expected) ^ set(ours)  # every claim, no other
        # every claim the paper K passes passes (the quick study: none fails for either)
        assert [k for k, v in expected.items() if v == "True" and ours[k] != "True"] == []
        for system in systems:
            assert f"| {system}_{variant} | multimodel" in report
            assert summary["designs"][f"{system}_{variant}"]["method"] == "multimodel"
    # the reduced K is reported with its order and what it keeps; the crane's is not made (it loses stability)
    assert summary["designs"]["scara_multimodel_order4"]["order"]["order_per_channel"] == 4
    assert summary["designs"]["scara_multimodel_order4"]["order"]["lost"] == []
    # the reduced design re-made the full one's choice instead of searching again
    full, reduced = (
        json.loads((out / "build" / "designs" / f"scara_{v}.json").read_text())["checks"]["method"]
        for v in ("multimodel", "multimodel_order4")
    )
    assert reduced["replayed"] and reduced["chosen"] == full["chosen"] and "replayed" not in full
    assert reduced["search_seconds"] == full["seconds"]
    assert "crane_multimodel_order4" not in summary["designs"]


def test_multimodel_design_files_record_the_method_and_their_fmus_equal_them(study):
    import control as ct
    from test_prefilter import fmu_response_error

    out, summary = study
    build = out / "build"
    for variant, systems in VARIANTS.items():
        for system in systems:
            data = json.loads((build / "designs" / f"{system}_{variant}.json").read_text())
            c = data["checks"]
            m = c["method"]
            assert m["method"] == "multimodel" and data["additive"] is True
            assert set(m["settings"]) >= {"rs_max", "decay", "gains", "peaks", "sweeps", "effort", "coupling"}
            assert len(m["objective_per_channel"]) == len(m["chosen"]) == (4 if system == "scara" else 2)
            assert max(m["objective_per_channel"]) < 1.0  # beats the paper K on the 50 vertex loops
            assert c["rs_index"] < 1 and c["mu"]["rs_peak"] < 1 and c["K_stable"]
            assert summary["designs"][f"{system}_{variant}"]["rs_index"] == c["rs_index"]
            K = ct.ss(*(np.array(data["K"][k], dtype=float) for k in "ABCD"))
            assert K.nstates == c["K_order"] == (16 if variant.endswith("order4") else K.nstates)
            omega = np.logspace(-3, 3, 200)
            for kind in ("fmus", "native"):  # pythonfmu's and the native unit the systems hold
                fmu = build / variant / kind / f"{system.capitalize()}PreFilter.fmu"
                assert fmu_response_error(fmu, K, omega) <= 1e-9


def test_effect_rows_equal_a_recomputation_from_the_csvs(study):
    """The report's dev per design on the unseen vertices: the largest |y - y_nominal| after the
    window over the unseen study's CSVs, y_nominal the design grid's first CSV (the nominal vertex)."""
    out, summary = study
    report = (out / "report.md").read_text()
    assert "## The uncertainty's effect on unseen vertices, per design" in report
    for system, settle in (("scara", 3.0), ("crane", 5.0)):
        rows = summary["effect"][system]
        keys = [r["design"] for r in rows]
        assert keys[0] == "additive" and "multimodel" in keys
        for r in rows:
            label = "additive" if r["design"] == "additive" else r["design"]
            nominal = load(out / f"{system}_{label}")[0]
            unseen = load(out / f"{system}_unseen_{label}")
            keep = nominal["time"] >= settle - 1e-9
            dev = np.abs(col(unseen, r["output"])[:, keep] - nominal[r["output"]][keep]).max()
            assert r["dev"] == pytest.approx(dev, rel=1e-9)  # the CSVs hold the same 10 ms samples
            paper = next(p for p in rows if p["design"] == "additive" and p["output"] == r["output"])
            assert r["ratio_to_paper"] == pytest.approx(dev / paper["dev"], rel=1e-9)
            assert f"| {system} | {r['design']} | {r['output']} |" in report
    floor = summary["effect_floor"]["scara"]
    assert floor["plant.q[1]"] == pytest.approx(np.exp(-0.8 * np.pi / 0.6), rel=1e-4)  # M(s)'s overshoot
