"""dask.distributed without a shared file system (docs/cluster.md): a scheduler and two workers started
by dask's own command line, each in its own temporary working directory and TMPDIR."""

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from varload.cosim.batch import RunSpec, SspBytes, read_index, run_batch

pytestmark = pytest.mark.slow  # a dask scheduler and workers as processes

DASK = Path(sys.executable).with_name("dask")


def _wait(predicate, timeout, what):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise TimeoutError(f"{what} within {timeout} s")


@pytest.fixture()
def cluster(tmp_path):
    """(client, worker folders, worker processes); everything is stopped afterwards."""
    from distributed import Client

    if not DASK.is_file():
        pytest.fail(f"{DASK} missing: dask's command line comes with the 'distributed' dependency")
    sched_dir = tmp_path / "scheduler"
    sched_dir.mkdir()
    sched_file = sched_dir / "scheduler.json"
    sched_env = {**os.environ, "TMPDIR": str(sched_dir), "DASK_TEMPORARY_DIRECTORY": str(sched_dir)}
    procs = [
        subprocess.Popen(
            [
                str(DASK),
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(sched_file),
            ],
            cwd=sched_dir,
            env=sched_env,
            start_new_session=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    workers = []
    try:
        _wait(sched_file.is_file, 60, "the scheduler did not write its file")
        for i in range(2):
            wdir = tmp_path / f"worker{i}"
            wdir.mkdir()
            env = {
                **os.environ,
                "TMPDIR": str(wdir),
                "DASK_TEMPORARY_DIRECTORY": str(wdir),
                "OPENBLAS_NUM_THREADS": "1",
            }
            env.pop("PYTHONPATH", None)
            procs.append(
                subprocess.Popen(
                    [
                        str(DASK),
                        "worker",
                        "--scheduler-file",
                        str(sched_file),
                        "--nworkers",
                        "1",
                        "--nthreads",
                        "1",
                        "--no-dashboard",
                        "--local-directory",
                        str(wdir),
                        "--name",
                        f"w{i}",
                    ],
                    cwd=wdir,
                    env=env,
                    start_new_session=True,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
            workers.append(wdir)
        client = Client(scheduler_file=str(sched_file), timeout=60)
        client.wait_for_workers(2, timeout=120)
        yield client, workers, procs[1:]
        client.close()
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=30)


def test_workers_get_the_ssp_by_content_and_the_client_writes_identical_results(cluster, ssp_dir, tmp_path):
    client, workers, _ = cluster
    src = tmp_path / "client" / "scara_nominal.ssp"
    src.parent.mkdir()
    shutil.copy(ssp_dir / "scara_nominal.ssp", src)
    specs = [RunSpec(f"v{i}", {"plant": {"m4": m4}}, {"m4": m4}) for i, m4 in enumerate((2.0, 3.0, 4.0, 2.5))]
    kwargs = dict(stop=1.0, step=0.01, record=["plant.q[3]", "feedback.tau[1]"], progress=False)
    run_batch(src, specs, tmp_path / "local", workers=1, **kwargs)
    payload = SspBytes(src.name, src.read_bytes())
    src.unlink()  # the client's file is gone before any worker starts on it
    rows = run_batch(payload, specs, tmp_path / "dask", scheduler=client, **kwargs)
    assert [r["status"] for r in rows] == ["ok"] * 4
    for s in specs:
        assert (tmp_path / "local" / f"{s.key}.csv").read_bytes() == (tmp_path / "dask" / f"{s.key}.csv").read_bytes()
    for w in workers:  # nothing written into a worker's folder but its cache of the .ssp
        assert not list(w.glob("**/*.csv"))
    cached = [p for w in workers for p in w.glob(f"varload-ssp/{payload.sha256}/scara_nominal.ssp")]
    assert cached and all(p.read_bytes() == payload.data for p in cached)


def test_a_killed_worker_loses_no_finished_result(cluster, ssp_dir, tmp_path):
    """SIGKILL one worker while the batch runs: dask reruns its tasks on the other one (or the
    run is recorded as failed); every finished result is kept and every key has a row."""
    client, _, procs = cluster
    specs = [RunSpec(f"v{i}", {"plant": {"m": 1.0 + 0.1 * i}}, {"m": 1.0 + 0.1 * i}) for i in range(6)]
    out = tmp_path / "out"
    killed = {}

    def killer():
        _wait(lambda: len(read_index(out)) >= 1, 120, "no run finished")
        os.killpg(procs[0].pid, signal.SIGKILL)
        killed["at"] = len(read_index(out))

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    rows = run_batch(
        ssp_dir / "crane_nominal.ssp",
        specs,
        out,
        scheduler=client,
        stop=3.0,
        step=1e-3,
        record=["plant.zm"],
        progress=False,
    )
    t.join(timeout=10)
    assert killed, "the worker was not killed during the batch"
    assert {r["key"] for r in rows} == {s.key for s in specs} == {r["key"] for r in read_index(out)}
    for r in rows:
        assert r["status"] == "ok" or "dask" in r["message"]
        if r["status"] == "ok":
            assert (out / r["file"]).stat().st_size > 0
    assert sum(r["status"] == "ok" for r in rows) >= killed["at"]


def test_varload_batch_on_the_cluster_equals_the_local_batch_byte_for_byte(cluster, native_ssp_dir, tmp_path, capsys):
    """The user's command, `varload batch --scheduler ADDRESS`, on a cluster started by dask's own
    command line: every result file and every column of runs.csv but the wall times equal the
    local batch's, byte for byte."""
    from varload.study.cli import main

    client, _, _ = cluster
    table = tmp_path / "loads.csv"
    rows = [f"m{i:02d},{1.0 + 0.6 * i / 19!r},{0.2 + 0.01 * i!r}" for i in range(20)]
    table.write_text("key,plant.m,plant.M\n" + "\n".join(rows) + "\n")
    common = [
        "batch",
        str(native_ssp_dir / "crane_prefilter.ssp"),
        "--parameters",
        str(table),
        "--stop",
        "3",
        "--step",
        "0.01",
        "--record",
        "plant.xm",
        "plant.zm",
        "--track",
        "plant.xm=reference.y[1]",
        "--no-progress",
    ]
    assert main([*common, "--out", str(tmp_path / "local"), "--workers", "2"]) == 0
    assert main([*common, "--out", str(tmp_path / "dask"), "--scheduler", client.scheduler.address]) == 0
    assert "20 runs, 20 ok, 0 failed" in capsys.readouterr().out

    def without_seconds(path):
        lines = [line.split(",") for line in path.read_text().splitlines()]
        at = lines[0].index("seconds")
        return [line[:at] + line[at + 1 :] for line in lines]

    assert without_seconds(tmp_path / "local" / "runs.csv") == without_seconds(tmp_path / "dask" / "runs.csv")
    for i in range(20):
        name = f"m{i:02d}.csv"
        assert (tmp_path / "local" / name).read_bytes() == (tmp_path / "dask" / name).read_bytes(), name
