"""run_batch's output options: files every k-th sample while ``reduce`` sees every step, no file
at all, and one worker pool shared by several batches -- each against a plain run."""

import numpy as np
import pytest

from varload.cosim.batch import RunSpec, read_index, run_batch, worker_pool
from varload.cosim.master import Master, SimulationError
from varload.cosim.results import read_csv

RECORD = [f"plant.q[{i}]" for i in range(1, 5)]
SPECS = [RunSpec("light", {"plant": {"m4": 2.0}}, {"m4": 2.0}), RunSpec("heavy", {"plant": {"m4": 4.0}}, {"m4": 4.0})]


def full_run(ssp, over, stop=1.0, step=0.01):
    with Master(ssp, over, RECORD) as m:
        return m.run(stop, step)


def test_output_interval_saves_every_kth_sample_and_reduce_sees_every_step(any_ssp_dir, tmp_path):
    ssp = any_ssp_dir / "scara_nominal.ssp"
    seen = {}

    def reduce(result):  # in this process (workers=1): a closure may record what it was given
        seen[len(result)] = float(result["time"][-1])
        return {"samples": len(result), "worst_q1": float(np.abs(result["plant.q[1]"]).max())}

    rows = {
        r["key"]: r
        for r in run_batch(
            ssp,
            SPECS,
            tmp_path,
            stop=1.0,
            step=0.01,
            record=RECORD,
            workers=1,
            progress=False,
            reduce=reduce,
            output_interval=0.05,
        )
    }
    assert seen == {101: 1.0}  # every step of the 1 s run reached reduce
    for spec in SPECS:
        full = full_run(ssp, spec.parameters)
        saved = read_csv(tmp_path / rows[spec.key]["file"])
        assert len(saved) == 21 and saved["time"][-1] == pytest.approx(1.0, abs=1e-12)
        for name in ("time", *RECORD):
            assert np.array_equal(saved[name], full[name][::5]), name
        assert rows[spec.key]["samples"] == 101
        assert rows[spec.key]["worst_q1"] == float(np.abs(full["plant.q[1]"]).max())
    index = {r["key"]: r for r in read_index(tmp_path)}  # the metrics are in runs.csv, exactly
    assert float(index["heavy"]["worst_q1"]) == rows["heavy"]["worst_q1"]


def test_save_false_keeps_the_index_only(any_ssp_dir, tmp_path):
    rows = run_batch(
        any_ssp_dir / "scara_nominal.ssp",
        SPECS,
        tmp_path,
        stop=0.5,
        step=0.01,
        record=RECORD,
        workers=1,
        progress=False,
        save=False,
    )
    assert [r["status"] for r in rows] == ["ok", "ok"] and all(r["file"] == "" for r in rows)
    assert sorted(p.name for p in tmp_path.glob("*.csv")) == ["runs.csv"]


def test_an_output_interval_off_the_step_grid_fails_before_any_run(any_ssp_dir, tmp_path):
    with pytest.raises(ValueError, match="output interval 0.015 s is not a positive multiple of the step 0.01 s"):
        run_batch(
            any_ssp_dir / "scara_nominal.ssp",
            SPECS,
            tmp_path / "b",
            stop=0.5,
            step=0.01,
            workers=1,
            progress=False,
            output_interval=0.015,
        )
    assert not (tmp_path / "b").exists()


def test_one_pool_serves_several_batches_and_other_work(native_ssp_dir, tmp_path):
    with worker_pool(2) as pool:
        side = pool.apply_async(sum, ([1.5, 2.5],))  # other work in the same pool (the study's continuous check)
        out = {}
        for name in ("scara_nominal", "scara_prefilter"):
            ssp = native_ssp_dir / f"{name}.ssp"
            out[name] = run_batch(
                ssp, SPECS, tmp_path / name, stop=1.0, step=0.01, record=RECORD, progress=False, pool=pool
            )
            assert [r["status"] for r in out[name]] == ["ok", "ok"]
            for spec in SPECS:
                saved, full = read_csv(tmp_path / name / f"{spec.key}.csv"), full_run(ssp, spec.parameters)
                for col in RECORD:
                    assert np.array_equal(saved[col], full[col]), (name, spec.key, col)
        assert side.get(timeout=30) == 4.0
        assert pool.apply_async(max, ([3, 7],)).get(timeout=30) == 7  # still open: run_batch did not close it


def test_the_study_way_pool_reduce_and_interval_equal_a_plain_run(native_ssp_dir, tmp_path):
    """What the main job does -- a shared pool, the metrics reduce, files every 5th step -- gives
    the metrics of the full run computed here, and the file its every 5th sample."""
    import functools

    from varload.study.metrics import vertex_metrics

    ssp = native_ssp_dir / "scara_nominal.ssp"
    with worker_pool(2) as pool:
        rows = {
            r["key"]: r
            for r in run_batch(
                ssp,
                SPECS,
                tmp_path,
                stop=4.0,
                step=0.01,
                record=RECORD,
                progress=False,
                pool=pool,
                output_interval=0.05,
                reduce=functools.partial(vertex_metrics, "scara"),
            )
        }
    for spec in SPECS:
        full = full_run(ssp, spec.parameters, stop=4.0)
        expected = vertex_metrics("scara", full)
        assert {k: rows[spec.key][k] for k in expected} == expected
        saved = read_csv(tmp_path / f"{spec.key}.csv")
        assert np.array_equal(saved["plant.q[2]"], full["plant.q[2]"][::5]) and len(saved) == 81


def test_a_failed_runs_points_are_decimated_up_to_the_failure(any_ssp_dir, tmp_path):
    ssp = any_ssp_dir / "crane_prefilter.ssp"
    slack = RunSpec("slack", {"reference": {"amplitude[2]": 0.3, "omega[2]": 7.0, "phase[2]": 0.0}})  # fails at 0.49 s
    (row,) = run_batch(
        ssp, [slack], tmp_path, stop=2.0, step=0.01, record=["plant.zm"], workers=1, progress=False, output_interval=0.1
    )
    assert row["status"] == "failed" and row["file"] == "slack.failed.csv"
    saved = read_csv(tmp_path / row["file"])
    with pytest.raises(SimulationError) as failure, Master(ssp, slack.parameters, ["plant.zm"]) as m:
        m.run(2.0, 0.01)
    points = failure.value.result
    assert saved["time"][:-1].tolist() == pytest.approx(points["time"][::10].tolist()[: len(saved) - 1], abs=1e-12)
    assert saved["time"][-1] == points["time"][-1]  # the moment it stopped is kept


def test_a_failing_reduce_keeps_the_points_under_the_failed_name(any_ssp_dir, tmp_path):
    def reduce(result):
        raise ZeroDivisionError("no metric")

    (row,) = run_batch(
        any_ssp_dir / "scara_nominal.ssp",
        SPECS[:1],
        tmp_path,
        stop=0.5,
        step=0.01,
        record=RECORD,
        workers=1,
        progress=False,
        reduce=reduce,
    )
    assert row["status"] == "failed" and row["message"] == "reduce: ZeroDivisionError: no metric"
    assert row["file"] == "light.failed.csv" and len(read_csv(tmp_path / row["file"])) == 51


def test_resume_redoes_the_runs_whose_metadata_changed(any_ssp_dir, tmp_path):
    ssp = any_ssp_dir / "scara_nominal.ssp"
    ran = []

    def reduce(result):
        ran.append(float(result["plant.q[1]"][-1]))
        return {}

    kwargs = dict(stop=0.5, step=0.01, record=RECORD, workers=1, progress=False, reduce=reduce, resume=True)
    first = [RunSpec(s.key, s.parameters, {**s.meta, "step": 0.01}) for s in SPECS]
    run_batch(ssp, first, tmp_path, **kwargs)
    assert len(ran) == 2
    (tmp_path / ".running").mkdir(exist_ok=True)
    (tmp_path / ".running" / "heavy.pid").write_text("999999")  # a marker a killed batch left behind
    again = [first[0], RunSpec("heavy", {"plant": {"m4": 3.0}}, {"m4": 3.0, "step": 0.01})]
    rows = {r["key"]: r for r in run_batch(ssp, again, tmp_path, **kwargs)}
    assert len(ran) == 3  # only the changed vertex ran again, and the stale marker did not fail it
    assert rows["heavy"]["status"] == "ok" and rows["heavy"]["m4"] == 3.0 and rows["light"]["m4"] == "2.0"


def test_a_cancelled_batch_stops_waiting_and_says_so(native_ssp_dir, tmp_path):
    import threading

    cancel = threading.Event()
    cancel.set()
    specs = [RunSpec(f"v{i}", {"plant": {"m4": 2.0 + i / 10}}, {"m4": 2.0 + i / 10}) for i in range(6)]
    with worker_pool(1) as pool:
        rows = run_batch(
            native_ssp_dir / "scara_nominal.ssp",
            specs,
            tmp_path,
            stop=1.0,
            step=0.01,
            progress=False,
            pool=pool,
            cancel=cancel,
        )
        pool.terminate()  # what the main job does next: the handed-over runs end with it
    assert [r["status"] for r in rows] == ["failed"] * 6 and {r["message"] for r in rows} == {"cancelled"}
    assert [r["key"] for r in read_index(tmp_path)] == [s.key for s in specs]  # the index says what happened


def test_the_index_is_rewritten_less_often_as_it_grows(tmp_path, monkeypatch):
    """A rewrite of runs.csv is O(rows); run_batch spaces them so that they take at most
    INDEX_SHARE of its time: with rewrites of 20 ms, a share of 5 % and rows arriving for 0.6 s,
    a few rewrites, not one per row, and the last one holds every row."""
    import time

    from varload.cosim import engine

    class Stub:  # rows as an executor yields them, one every millisecond
        by_content = False

        def rows(self, ssp, specs, out_dir, options):
            for s in specs:
                time.sleep(0.001)
                yield {"key": s.key, "status": "ok", "seconds": 0.001, "file": "", "message": ""}

    writes = []
    real = engine._write_index

    def slow_write(out_dir, rows):
        writes.append(len(rows))
        time.sleep(0.02)
        real(out_dir, rows)

    monkeypatch.setattr(engine, "_write_index", slow_write)
    monkeypatch.setattr(engine, "INDEX_EVERY", 0.0)  # without the share: a rewrite per row
    specs = [RunSpec(f"r{i:03d}", {}, {}) for i in range(500)]
    run_batch("unused.ssp", specs, tmp_path, stop=1.0, step=0.1, executor=Stub(), progress=False)
    assert writes[0] == 1  # the first finished run is on disk at once
    assert 2 <= len(writes) <= 8, writes  # 0.02 s / 0.05 = one rewrite per 0.4 s, and the last
    assert writes[-1] == 500 and len(read_index(tmp_path)) == 500
