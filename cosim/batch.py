"""Batch runner: one SSP over many parameter sets, in worker processes or on dask.distributed.

Results go to one folder: ``<key>.csv`` per finished run (written atomically), the points of a
failed run up to its failure as ``<key>.failed.csv``, and ``index.csv`` with one row per run
(key, status, seconds, file, message and the run's parameters), rewritten at most once a second
and when the batch ends or is interrupted, so that a killed batch still lists what finished.
Workers are ``multiprocessing.Pool`` processes recycled every ``maxtasksperchild`` runs
(default 200: a spawned worker costs ~0.5 s of imports, and pythonfmu's leak is down to ~2 kB
per instance, tests/test_lifetime.py; ``ProcessPoolExecutor(max_tasks_per_child=...)`` hangs on
CPython 3.11).

On dask.distributed nothing assumes a shared file system: the client reads the .ssp once and
broadcasts its bytes (one transfer per worker), a worker keeps them in its own temporary folder
under their SHA-256 (``cached_ssp``), runs, and sends the result array back; only the client
writes files. A worker needs varload installed and nothing else. A run whose worker dies is
rescheduled by dask on another worker; if dask gives up on it, it is recorded as failed.

``reduce``: a picklable function ``result -> dict`` evaluated where the run ran, on every step of
the run; its values go into the run's index row. ``save=False`` keeps no file per run (a sweep
of thousands of runs); ``output_interval`` saves every k-th sample only (a fine step whose
metrics come from ``reduce``: the files are for figures and people). ``worker_pool`` makes one
pool of local workers that several batches share (a spawned worker costs ~0.5 s of imports).
"""

from __future__ import annotations

import atexit
import csv
import hashlib
import multiprocessing
import os
import queue
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from .results import decimate, samples_every, write_csv

INDEX = "index.csv"
RUNNING = ".running"


@dataclass(frozen=True)
class RunSpec:
    """One run: a file-name-safe key, parameter overrides ``{unit: {var: value}}``, metadata."""

    key: str
    parameters: dict
    meta: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SspBytes:
    """An .ssp by content (what a dask worker receives): its file name and bytes."""

    name: str
    data: bytes

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()


def cached_ssp(payload: SspBytes, folder: Path | None = None) -> Path:
    """The payload as a file in this process's cache (``$TMPDIR/varload-ssp/<sha256>/<name>``),
    written once per content; returns its path."""
    root = Path(folder or tempfile.gettempdir()) / "varload-ssp" / payload.sha256
    path = root / Path(payload.name).name
    if not path.is_file():
        root.mkdir(parents=True, exist_ok=True)
        tmp = root / f".{os.getpid()}.tmp"
        tmp.write_bytes(payload.data)
        os.replace(tmp, path)
    return path


def _simulate(ssp: str, spec: RunSpec, stop: float, step: float, record, order: str, reduce=None,
              save: bool = True, every: int = 1):
    """(row, result or None): the run's index row and the array to save (partial if it failed;
    every ``every``-th sample; None when ``save`` is false or nothing was recorded)."""
    from .master import SimulationError

    start = time.perf_counter()
    row = {"key": spec.key, "status": "ok", "seconds": 0.0, "file": f"{spec.key}.csv", "message": "", **spec.meta}
    result = None
    try:
        m = _reusable_master(ssp, spec.parameters, record)
        result = m.run(stop, step, order=order)
    except SimulationError as err:
        row.update(status="failed", message=str(err), file="")
        if err.result is not None and len(err.result):
            row["file"] = f"{spec.key}.failed.csv"
            result = err.result
    except Exception as err:  # a bad parameter set must not end the batch
        row.update(status="failed", message=f"{type(err).__name__}: {err}", file="")
    if reduce is not None and row["status"] == "ok":
        try:
            row.update(reduce(result))
        except Exception as err:  # noqa: BLE001 -- the metrics of one run must not end the batch
            row.update(status="failed", message=f"reduce: {type(err).__name__}: {err}",
                       file=f"{spec.key}.failed.csv")
    if not save:
        row["file"], result = "", None
    elif result is not None:
        result = decimate(result, every)
    row["seconds"] = round(time.perf_counter() - start, 3)
    return row, result


def run_one(ssp: str, spec: RunSpec, stop: float, step: float, record, out_dir: str,
            order: str = "gauss-seidel", reduce=None, save: bool = True, every: int = 1) -> dict:
    """Run one parameter set into ``out_dir``; never raises: failures come back as a row."""
    marker = Path(out_dir) / RUNNING / f"{spec.key}.pid"  # lets the parent find a run whose worker died
    marker.parent.mkdir(exist_ok=True)
    marker.write_text(str(os.getpid()))
    try:
        row, result = _simulate(ssp, spec, stop, step, record, order, reduce, save, every)
        if result is not None:
            write_csv(Path(out_dir) / row["file"], result)
    finally:
        marker.unlink(missing_ok=True)
    return row


def run_remote(payload: SspBytes, spec: RunSpec, stop: float, step: float, record, order: str = "gauss-seidel",
               reduce=None, save: bool = True, every: int = 1):
    """A dask task: the .ssp from its bytes (cached on this worker by hash), the result back."""
    return _simulate(str(cached_ssp(payload)), spec, stop, step, record, order, reduce, save, every)


_MASTERS: dict = {}  # (ssp, record) -> Master kept open in this process between runs


def _reusable_master(ssp: str, parameters: dict, record):
    """The process's open Master for ``ssp``, reset for ``parameters``, or a new one.

    Reusing the units through fmi2Reset saves unpacking and instantiating them per run (about
    60 ms of a 0.35 s study run); a master that cannot be reset (a unit failed fatally, or bad
    overrides) is closed and replaced. ``close_masters`` frees them (at exit, and when an
    in-process batch ends)."""
    from .master import Master

    key = (str(ssp), None if record is None else tuple(record))
    master = _MASTERS.pop(key, None)
    if master is not None:
        try:
            master.reset(parameters)
        except Exception:  # noqa: BLE001 -- unusable: start afresh (a real error repeats below)
            master.close()
            master = None
    if master is None:
        master = Master(ssp, parameters, record)
    _MASTERS[key] = master
    return master


def close_masters() -> None:
    """Free every master this process keeps for reuse."""
    while _MASTERS:
        _, master = _MASTERS.popitem()
        master.close()


atexit.register(close_masters)  # free the units before the interpreter goes (a no-op if none)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a dead worker the pool has not reaped yet is a zombie
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][:1] != "Z"
    except OSError:
        return True


def _lost_runs(out_dir: Path, pending: dict) -> list[tuple[str, int]]:
    """(key, pid) of pending runs whose worker process is gone."""
    lost = []
    for marker in (out_dir / RUNNING).glob("*.pid"):
        try:
            pid = int(marker.read_text())
        except (OSError, ValueError):
            continue
        if marker.stem in pending and not _alive(pid):
            lost.append((marker.stem, pid))
            marker.unlink(missing_ok=True)
    return lost


def _run_packed(args):
    return run_one(*args)


def _worker_setup() -> None:
    """Pool initializer: one BLAS thread per worker (with 2 workers on 2 cores, OpenBLAS's
    spinning thread pools made the small matrix work of a run 6x slower, measured)."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def worker_pool(workers: int = 2, maxtasksperchild: int = 200):
    """A pool of ``workers`` spawned local processes for ``run_batch(pool=...)`` (a context
    manager: ``with worker_pool(2) as pool: ...``); ``pool.apply_async`` runs other work in it."""
    ctx = multiprocessing.get_context("spawn")  # no inherited FMU libraries or threads
    return ctx.Pool(processes=workers, maxtasksperchild=maxtasksperchild, initializer=_worker_setup)


def read_index(out_dir: Path) -> list[dict]:
    path = Path(out_dir) / INDEX
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


INDEX_EVERY = 1.0  # s between rewrites of index.csv during a batch


def _write_index(out_dir: Path, rows: list[dict]) -> None:
    columns = list(dict.fromkeys(k for r in rows for k in r))
    tmp = out_dir / (INDEX + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(sorted(rows, key=lambda r: r["key"]))
    os.replace(tmp, out_dir / INDEX)


def run_batch(ssp, specs: list[RunSpec], out_dir, *, stop: float, step: float, record=None, workers: int = 2,
              maxtasksperchild: int = 200, scheduler: str | None = None, progress: bool = True,
              resume: bool = False, order: str = "gauss-seidel", reduce=None, save: bool = True,
              output_interval: float | None = None, pool=None, cancel=None) -> list[dict]:
    """Run every spec; returns the index rows (also in ``out_dir/index.csv``).

    Parameters
    ----------
    ssp : path of the .ssp, or an ``SspBytes`` (dask only: the content, no file needed)
    specs : the runs (unique keys)
    out_dir : folder of ``index.csv`` and the CSVs (written by this process or its local workers)
    stop, step : horizon and communication step of every run
    record : variables to record (default: every output)
    workers : local worker processes (1: in this process)
    maxtasksperchild : runs after which a local worker process is replaced (bounds any leak)
    scheduler : address of a dask.distributed scheduler (or a ``distributed.Client``) instead of
        local processes; the .ssp travels by content and the results come back here
    progress : show a tqdm bar
    resume : skip keys the index lists as ok with the same metadata (a changed vertex, step or
        output interval in ``meta`` is run again)
    order : the master's step order (``Master.run``), e.g. "sequential" for the container FMUs
    reduce : ``result -> dict`` run where the run ran (picklable), on every step; rows hold its values
    save : write the result of every run (``<key>.csv``); False: the index only (with ``reduce``)
    output_interval : seconds between the saved samples, a multiple of ``step`` (default: every
        step); the last sample is always saved
    pool : a ``worker_pool`` to run in (shared by several batches; not closed here) instead of
        ``workers`` new processes
    cancel : a ``threading.Event``: once set, the batch stops waiting for its runs in worker
        processes and records those not finished as failed ("cancelled"); runs already handed
        to a shared ``pool`` may still finish there (terminate the pool to end them)

    Returns
    -------
    list of dict : one index row per spec, sorted by key

    Raises
    ------
    ValueError : duplicate keys, an SspBytes payload without a scheduler, or an output interval
        that is not a multiple of the step
    """
    out_dir = Path(out_dir)
    every = samples_every(step, output_interval)
    if isinstance(ssp, SspBytes) and scheduler is None:
        raise ValueError("an SspBytes payload needs a dask scheduler; give local runs the .ssp path")
    out_dir.mkdir(parents=True, exist_ok=True)
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise ValueError("run keys must be unique")
    done = {r["key"]: r for r in read_index(out_dir)} if resume else {}
    todo = [s for s in specs if not _done(done.get(s.key), s)]
    redo = {s.key for s in todo}
    rows = {k: r for k, r in done.items() if r.get("status") == "ok" and k not in redo}
    for stale in (out_dir / RUNNING).glob("*.pid"):  # left by a killed earlier batch: not a run of this one
        stale.unlink(missing_ok=True)
    jobs = [(str(ssp), s, stop, step, record, str(out_dir), order, reduce, save, every) for s in todo]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), unit="run", desc=Path(ssp).stem, leave=False, disable=None)

    written = [-float("inf")]  # the first finished run is on disk at once

    def collect(row):
        rows[row["key"]] = row
        # the index at most once a second (rewriting it per run is quadratic: 20000 runs of a
        # robustness map spent most of their time there); the finally below writes the rest
        if time.monotonic() - written[0] >= INDEX_EVERY:
            _write_index(out_dir, list(rows.values()))
            written[0] = time.monotonic()
        if bar is not None:
            bar.update()

    try:
        if scheduler is not None:
            from distributed import Client, as_completed

            payload = ssp if isinstance(ssp, SspBytes) else SspBytes(Path(ssp).name, Path(ssp).read_bytes())
            client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
            try:
                shipped = client.scatter(payload, broadcast=True, hash=False)  # once per worker
                futures = {client.submit(run_remote, shipped, s, stop, step, record, order, reduce, save, every,
                                         pure=False): s for s in todo}
                for fut in as_completed(futures):
                    spec = futures[fut]
                    try:
                        row, result = fut.result()
                    except Exception as err:  # noqa: BLE001 -- e.g. KilledWorker: recorded, the rest go on
                        row, result = ({"key": spec.key, "status": "failed", "seconds": 0.0, "file": "",
                                        "message": f"dask: {type(err).__name__}: {err}", **spec.meta}, None)
                    if result is not None:
                        write_csv(out_dir / row["file"], result)
                    collect(row)
            finally:
                if client is not scheduler:
                    client.close()
        elif workers <= 1 and pool is None:
            try:
                for job in jobs:
                    collect(run_one(*job))
            finally:
                close_masters()  # this process is the caller's: do not keep its FMUs loaded
        elif pool is not None:
            _run_in_pool(pool, jobs, out_dir, collect, cancel)
        else:
            with worker_pool(workers, maxtasksperchild) as own:
                _run_in_pool(own, jobs, out_dir, collect, cancel)
    finally:
        if bar is not None:
            bar.close()
        _write_index(out_dir, list(rows.values()))  # also when interrupted: nothing finished is lost
    return sorted(rows.values(), key=lambda r: r["key"])


def _done(row: dict | None, spec: RunSpec) -> bool:
    """Whether an index row is this spec's finished run: ok, and the metadata it was run with."""
    if row is None or row.get("status") != "ok":
        return False
    return all(row.get(k) == ("" if v is None else str(v)) for k, v in spec.meta.items())


def _run_in_pool(pool, jobs: list, out_dir: Path, collect, cancel=None) -> None:
    """Every job in ``pool``, each finished row to ``collect``; a run whose worker died is a failed
    row, and so is every unfinished one once ``cancel`` is set.

    Finished rows arrive through the pool's callback on a queue: the loop wakes for each one and
    does not scan every pending run (a robustness map has thousands) on a timer."""
    specs_by_key = {job[1].key: job[1] for job in jobs}
    finished: queue.Queue = queue.Queue()
    pending = {job[1].key: pool.apply_async(_run_packed, (job,), callback=finished.put,
                                            error_callback=finished.put) for job in jobs}

    def failed(k, message):
        pending.pop(k)
        collect({"key": k, "status": "failed", "seconds": 0.0, "file": "", "message": message,
                 **specs_by_key[k].meta})

    while pending:
        if cancel is not None and cancel.is_set():
            for k in list(pending):
                failed(k, "cancelled")
            return
        try:
            row = finished.get(timeout=0.05)
        except queue.Empty:  # nothing finished: is a run's worker gone?
            for k, pid in _lost_runs(out_dir, pending):  # the pool replaces the worker; its result never comes
                failed(k, f"worker process {pid} died during the run (killed or crashed)")
            continue
        if isinstance(row, BaseException):  # run_one never raises: a broken pool or pickling
            raise row
        if row["key"] in pending:  # not if it was given up as lost meanwhile
            pending.pop(row["key"])
            collect(row)
