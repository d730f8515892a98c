"""Each executor of cosim.executors on its own (no run_batch around it): in this process, in a
local pool of its own or a shared one, on a dask LocalCluster. They give the same index rows
(but for the seconds), the same result files and the same failed row for a bad parameter."""

import threading

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from varload.cosim import runs
from varload.cosim.batch import run_batch
from varload.cosim.executors import Dask, InProcess, LocalPool, worker_pool
from varload.cosim.master import Master
from varload.cosim.results import read_csv
from varload.cosim.runs import BatchOptions, RunSpec, SspBytes, failed_row

RECORD = ["plant.q[1]", "plant.q[3]", "feedback.tau[1]"]
OPTIONS = BatchOptions(stop=0.5, step=0.01, record=RECORD, output_interval=0.05, progress=False)
SPECS = [
    RunSpec("light", {"plant": {"m4": 2.0}}, {"m4": 2.0}),
    RunSpec("heavy", {"plant": {"m4": 4.0}}, {"m4": 4.0}),
    RunSpec("bad", {"plant": {"m4": -1.0}}, {"m4": -1.0}),
]  # refused by the plant's parameter check


def run(executor, ssp, out):
    """The executor's rows sorted by key, and the result array of every ok run."""
    out.mkdir(parents=True, exist_ok=True)
    rows = sorted(executor.rows(ssp, SPECS, out, OPTIONS), key=lambda r: r["key"])
    return rows, {r["key"]: read_csv(out / r["file"]) for r in rows if r["file"]}


def without_seconds(rows):
    return [[(k, v) for k, v in r.items() if k != "seconds"] for r in rows]  # the columns' order too


@pytest.fixture(scope="module")
def ssp(ssp_dir):
    return ssp_dir / "scara_nominal.ssp"


@pytest.fixture(scope="module")
def reference(ssp, tmp_path_factory):
    """The in-process executor's rows, arrays and folder: what the others must give."""
    out = tmp_path_factory.mktemp("in_process")
    return (*run(InProcess(), ssp, out), out)


def assert_same_as_reference(reference, rows, arrays, out):
    ref_rows, ref_arrays, ref_out = reference
    assert without_seconds(rows) == without_seconds(ref_rows)
    assert arrays.keys() == ref_arrays.keys() == {"light", "heavy"}
    for key, array in arrays.items():
        assert array.dtype == ref_arrays[key].dtype and np.array_equal(array, ref_arrays[key]), key
        assert (out / f"{key}.csv").read_bytes() == (ref_out / f"{key}.csv").read_bytes(), key


def test_in_process_gives_the_plain_runs_and_a_failed_row_and_frees_its_masters(reference, ssp):
    rows, arrays, out = reference
    assert [r["key"] for r in rows] == ["bad", "heavy", "light"]
    bad, heavy, light = rows
    assert list(light) == ["key", "status", "seconds", "file", "message", "m4"]
    assert light["status"] == heavy["status"] == "ok" and light["file"] == "light.csv" and light["message"] == ""
    assert bad["status"] == "failed" and "parameter m4 = -1.0" in bad["message"]
    assert bad == failed_row(SPECS[2], bad["message"], seconds=bad["seconds"])  # the one failed row
    assert sorted(p.name for p in out.iterdir()) == [".running", "heavy.csv", "light.csv"]
    assert not list((out / ".running").iterdir())
    for spec in SPECS[:2]:
        with Master(ssp, spec.parameters, RECORD) as m:
            full = m.run(OPTIONS.stop, OPTIONS.step)
        assert np.array_equal(arrays[spec.key], full[::5]), spec.key  # every 5th of the 51 samples
    assert runs._MASTERS == {}  # this process is the caller's: nothing kept loaded


def test_local_pool_of_its_own(reference, ssp, tmp_path):
    assert_same_as_reference(reference, *run(LocalPool(workers=2), ssp, tmp_path), tmp_path)


def test_local_pool_in_a_shared_pool_leaves_it_open(reference, ssp, tmp_path):
    with worker_pool(1) as pool:
        assert_same_as_reference(reference, *run(LocalPool(pool=pool), ssp, tmp_path), tmp_path)
        assert pool.apply_async(max, ([3, 7],)).get(timeout=30) == 7


def test_local_pool_cancelled_gives_the_failed_rows(ssp, tmp_path):
    cancel = threading.Event()
    cancel.set()
    with worker_pool(1) as pool:
        rows = list(LocalPool(pool=pool, cancel=cancel).rows(ssp, SPECS, tmp_path, OPTIONS))
        pool.terminate()
    assert rows == [failed_row(s, "cancelled") for s in SPECS]


@pytest.mark.parametrize("executor", [InProcess(), LocalPool(workers=1)], ids=["in_process", "local_pool"])
def test_local_executors_refuse_an_ssp_by_content(executor, ssp, tmp_path):
    with pytest.raises(ValueError, match="an SspBytes payload needs a dask scheduler"):
        list(executor.rows(SspBytes(ssp.name, ssp.read_bytes()), SPECS, tmp_path, OPTIONS))


def test_dask_by_content_with_a_client_and_by_address(reference, ssp, tmp_path):
    import dask
    from distributed import Client, LocalCluster

    with (
        dask.config.set({"temporary-directory": str(tmp_path / "scratch")}),
        LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
    ):
        with Client(cluster) as client:
            payload = SspBytes(ssp.name, ssp.read_bytes())
            # the three runs in one task: the refused one is its own failed row, the others ok
            three = Dask(client, chunk=3)
            assert_same_as_reference(reference, *run(three, payload, tmp_path / "client"), tmp_path / "client")
            assert client.status == "running"  # the caller's client: not closed
        assert_same_as_reference(
            reference, *run(Dask(cluster.scheduler_address), ssp, tmp_path / "address"), tmp_path / "address"
        )


def test_dask_chunk_is_refused_below_one_and_sized_by_the_threads():
    from varload.cosim.executors import MAX_CHUNK, dask_chunk

    with pytest.raises(ValueError, match="chunk = 0: runs per dask task must be >= 1"):
        Dask("tcp://localhost:1", chunk=0)
    assert [dask_chunk(n, 2) for n in (15, 16, 31, 32, 400, 401, 10**6)] == [1, 1, 1, 2, 25, 25, MAX_CHUNK]


def test_run_batch_takes_options_and_an_executor_or_the_keywords(reference, ssp, tmp_path):
    kwargs = dict(stop=OPTIONS.stop, step=OPTIONS.step, record=RECORD, output_interval=0.05, progress=False)
    by_keywords = run_batch(ssp, SPECS, tmp_path / "k", workers=1, **kwargs)
    by_objects = run_batch(ssp, SPECS, tmp_path / "o", OPTIONS, executor=InProcess())
    assert without_seconds(by_keywords) == without_seconds(by_objects) == without_seconds(reference[0])
    with pytest.raises(TypeError, match="options given twice"):
        run_batch(ssp, SPECS, tmp_path / "x", OPTIONS, stop=1.0)
    with pytest.raises(TypeError, match="an executor and"):
        run_batch(ssp, SPECS, tmp_path / "x", OPTIONS, executor=InProcess(), workers=2)


def test_local_pool_a_worker_killed_in_a_task_of_three_runs_loses_only_that_run(ssp, tmp_path):
    """One task holds v0, v1, v2 (chunk=3). SIGKILL its worker during v1: v1 is the failed row
    naming the pid, and v0 (finished, its row lost with the worker) and v2 run again, ok."""
    import os
    import signal
    import time

    specs = [RunSpec(f"v{i}", {"plant": {"m4": 2.0 + i}}, {"m4": 2.0 + i}) for i in range(3)]
    options = BatchOptions(stop=2.0, step=1e-3, record=RECORD, progress=False)
    killed = {}

    def killer():
        deadline = time.time() + 120
        while time.time() < deadline and not killed:
            for marker in (tmp_path / ".running").glob("v1.pid"):
                killed["pid"] = int(marker.read_text())
                os.kill(killed["pid"], signal.SIGKILL)
            time.sleep(0.01)

    t = threading.Thread(target=killer)
    t.start()
    rows = {
        r["key"]: r for r in LocalPool(workers=1, maxtasksperchild=None, chunk=3).rows(ssp, specs, tmp_path, options)
    }
    t.join()
    assert killed, "v1 never started"
    assert rows["v1"]["status"] == "failed" and f"worker process {killed['pid']} died" in rows["v1"]["message"]
    assert rows["v0"]["status"] == rows["v2"]["status"] == "ok"
    assert sorted(rows) == ["v0", "v1", "v2"]


def test_local_chunk_grows_with_the_measured_run_time():
    from varload.cosim.executors import MAX_CHUNK, TASK_SECONDS, local_chunk

    assert local_chunk([]) == 1  # nothing measured yet: one run a task
    assert local_chunk([TASK_SECONDS / 4.5] * 3) == 4  # whole runs: 4.5 rounded down
    assert local_chunk([TASK_SECONDS * 3]) == 1
    assert local_chunk([1e-6]) == MAX_CHUNK
    with pytest.raises(ValueError, match="chunk = 0: runs per local task must be >= 1"):
        LocalPool(chunk=0)


@given(
    runs=st.integers(0, 5000),
    threads=st.integers(1, 16),
    seconds=st.floats(1e-5, 5.0),
)
def test_guided_chunks_cover_every_run_once_largest_first(runs, threads, seconds):
    from varload.cosim.executors import DASK_TASK_SECONDS, guided_chunks

    chunks = guided_chunks(list(range(runs)), threads, seconds)
    assert [i for c in chunks for i in c] == list(range(runs))  # each run once, in order
    sizes = [len(c) for c in chunks]
    assert all(a >= b for a, b in zip(sizes, sizes[1:-1]))  # largest first (the last takes what is left)
    assert all(s * seconds <= DASK_TASK_SECONDS or s == 1 for s in sizes)  # no task over the time bound
    floor = max(1, int(DASK_TASK_SECONDS / 10 / seconds))
    assert all(s >= floor for s in sizes[:-1])  # none so small that its overhead dominates
