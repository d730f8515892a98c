"""Where a batch's runs run: one executor per backend behind one interface.

An executor's ``rows(ssp, specs, out_dir, options)`` runs every spec and yields each run's index
row as the run finishes (in any order), the run's file already in ``out_dir``; a run that fails,
a worker that dies or a task given up on is a failed row (``runs.failed_row``), never an
exception. ``cosim.batch.run_batch`` adds what every backend shares: resume, the index, the
progress bar.

- ``InProcess``: one run after the other in the calling process (its masters freed at the end).
- ``LocalPool``: ``multiprocessing.Pool`` processes, its own or a shared ``worker_pool``; finds
  a run whose worker died, and stops waiting once ``cancel`` is set.
- ``Dask``: a dask.distributed scheduler, several runs to a task; nothing assumes a shared file system: the .ssp is
  broadcast by content (one transfer per worker), a worker keeps it in its own temporary folder
  under its SHA-256 (``runs.cached_ssp``), and the result array comes back here, where the file
  is written. A worker needs varload installed and nothing else. A run whose worker dies is
  rescheduled by dask on another worker; if dask gives up on it, it is a failed row.

Local workers are spawned (no inherited FMU libraries or threads) and recycled every
``maxtasksperchild`` runs (default 200: a spawned worker pays its imports again, so not every
run, and what pythonfmu leaks per instance stays bounded, docs/fmus.md "Known issues";
``ProcessPoolExecutor(max_tasks_per_child=...)`` hangs on CPython 3.11). ``worker_pool`` makes
one pool that several batches share, so that their workers start once (what a start costs:
docs/performance.md, "Batch throughput").
"""

from __future__ import annotations

import collections
import itertools
import multiprocessing
import os
import queue
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol

from .results import write_csv
from .runs import RUNNING, BatchOptions, RunSpec, SspBytes, close_masters, failed_row, run_one, run_remote
from .threads import one_blas_thread


class Executor(Protocol):
    """Runs a batch's specs somewhere and yields their rows as they finish."""

    by_content: bool
    """Whether an ``SspBytes`` is enough (the runs get the .ssp by content, not by path)."""

    def rows(self, ssp, specs: list[RunSpec], out_dir: Path, options: BatchOptions) -> Iterator[dict]:
        """Run every spec of ``ssp`` (a path, or an ``SspBytes`` if ``by_content``) with ``options``;
        yield one index row per spec as it finishes, its file (if any) written into ``out_dir``."""
        ...


def _local_path(ssp) -> str:
    if isinstance(ssp, SspBytes):
        raise ValueError("an SspBytes payload needs a dask scheduler; give local runs the .ssp path")
    return str(ssp)


class InProcess:
    """The runs one after the other in this process; its masters are freed when the batch ends
    (this process is the caller's: it does not keep their FMUs loaded)."""

    by_content = False

    def rows(self, ssp, specs: list[RunSpec], out_dir: Path, options: BatchOptions) -> Iterator[dict]:
        path = _local_path(ssp)
        try:
            for spec in specs:
                yield run_one(path, spec, str(out_dir), options)
        finally:
            close_masters()


def _worker_setup() -> None:
    """Pool initializer: one BLAS thread per worker (``cosim.threads``; ``worker_pool`` sets it
    before the spawn too: a spawned worker has imported numpy by the time its initializer runs)."""
    one_blas_thread()


def worker_pool(workers: int = 2, maxtasksperchild: int | None = 200):
    """A pool of ``workers`` spawned local processes for ``run_batch(pool=...)`` or
    ``LocalPool(pool=...)`` (a context manager: ``with worker_pool(2) as pool: ...``);
    ``pool.apply_async`` runs other work in it. A worker is replaced after ``maxtasksperchild``
    runs (None: never; right for native units, whose batch lost a third of its rate when its
    workers were replaced every 200 runs; a pythonfmu unit's instances leak, docs/batch.md "Speed")."""
    ctx = multiprocessing.get_context("spawn")  # no inherited FMU libraries or threads
    one_blas_thread()  # in the environment the workers inherit: their imports load numpy before _worker_setup
    return ctx.Pool(processes=workers, maxtasksperchild=maxtasksperchild, initializer=_worker_setup)


def _run_chunk(args) -> list[dict]:
    ssp, specs, out_dir, options = args
    return [run_one(ssp, spec, out_dir, options) for spec in specs]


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


class LocalPool:
    """The runs in local worker processes: a pool of its own for each batch, or a shared one.

    Runs go to the pool a few at a time (``local_chunk``): each task of a multiprocessing pool
    costs the parent about half a millisecond of CPU (a fifth of a 2 ms run), and on two
    cores the parent's CPU is the workers'. The first tasks are single runs; later ones hold
    about ``TASK_SECONDS`` of runs as measured so far, so a Ctrl-C loses at most that much
    finished work per worker (``resume`` redoes it).

    Parameters
    ----------
    workers : processes of its own pool
    maxtasksperchild : runs after which a process of its own pool is replaced (bounds any leak);
        its tasks are then single runs, so that the count is in runs
    pool : a ``worker_pool`` to run in instead (shared by several batches; not closed here)
    cancel : a ``threading.Event``: once set, the batch stops waiting for its runs and yields
        those not finished as failed ("cancelled"); runs already handed to a shared ``pool``
        (at most two tasks per worker) may still finish there (terminate the pool to end them)
    chunk : runs per task instead of ``local_chunk``'s measured size
    """

    by_content = False

    def __init__(self, workers: int = 2, maxtasksperchild: int = 200, pool=None, cancel=None, chunk=None):
        if chunk is not None and chunk < 1:
            raise ValueError(f"chunk = {chunk}: runs per local task must be >= 1")
        self.workers, self.maxtasksperchild, self.pool, self.cancel = workers, maxtasksperchild, pool, cancel
        self.chunk = chunk

    def rows(self, ssp, specs: list[RunSpec], out_dir: Path, options: BatchOptions) -> Iterator[dict]:
        path = _local_path(ssp)
        if self.pool is not None:
            workers = getattr(self.pool, "_processes", self.workers)  # multiprocessing.Pool's own count
            yield from self._in_pool(self.pool, workers, path, specs, Path(out_dir), options)
        else:
            with worker_pool(self.workers, self.maxtasksperchild) as own:  # terminated on leaving
                yield from self._in_pool(own, self.workers, path, specs, Path(out_dir), options)

    def _in_pool(self, pool, workers: int, ssp: str, specs: list[RunSpec], out_dir: Path, options: BatchOptions):
        """Every spec in ``pool``, at most two tasks per worker handed over at a time; a run whose
        worker died is a failed row and the other runs of its task go again, and every
        unfinished run is a failed row once ``cancel`` is set.

        Finished tasks arrive through the pool's callback on a queue: the loop wakes for each one
        and does not scan every pending run (a robustness map has thousands) on a timer."""
        finished: queue.Queue = queue.Queue()
        by_key = {s.key: s for s in specs}
        todo = collections.deque(specs)
        tasks: dict[int, list[RunSpec]] = {}  # task id -> its specs not yet reported
        ids = itertools.count()
        seconds = collections.deque(maxlen=64)  # of the last finished runs: the next tasks' size
        single = self.pool is None and self.maxtasksperchild is not None

        def hand_over():
            while todo and len(tasks) < 2 * max(1, workers):
                size = 1 if single else self.chunk or local_chunk(seconds)
                chunk = [todo.popleft() for _ in range(min(size, len(todo)))]
                tid = next(ids)
                tasks[tid] = chunk
                pool.apply_async(
                    _run_chunk,
                    ((ssp, chunk, str(out_dir), options),),
                    callback=lambda rows, tid=tid: finished.put((tid, rows)),
                    error_callback=lambda err, tid=tid: finished.put((tid, err)),
                )

        hand_over()
        while tasks:
            if self.cancel is not None and self.cancel.is_set():
                for s in [s for chunk in tasks.values() for s in chunk] + list(todo):
                    yield failed_row(s, "cancelled")
                return
            try:
                tid, rows = finished.get(timeout=0.05)
            except queue.Empty:  # nothing finished: is a run's worker gone?
                pending = {s.key: t for t, chunk in tasks.items() for s in chunk}
                for k, pid in _lost_runs(out_dir, pending):  # the pool replaces the worker; its task never returns
                    chunk = tasks.pop(pending[k], [])
                    todo.extendleft(reversed([s for s in chunk if s.key != k]))  # the rest of its task again
                    lost = by_key[k]
                    yield failed_row(lost, f"worker process {pid} died during the run (killed or crashed)")
                hand_over()
                continue
            if isinstance(rows, BaseException):  # run_one never raises: a broken pool or pickling
                raise rows
            chunk = tasks.pop(tid, None)
            if chunk is None:  # given up as lost meanwhile
                continue
            seconds.extend(r["seconds"] for r in rows)
            hand_over()
            yield from rows


TASK_SECONDS = 0.05  # s of runs a local task holds once their time is known


def local_chunk(seconds) -> int:
    """Runs per local task: 1 until a run has finished, then about ``TASK_SECONDS`` of runs at the
    mean time of ``seconds`` (the last runs' times), at most ``MAX_CHUNK``.

    Examples
    --------
    >>> local_chunk([]), local_chunk([0.003, 0.003]), local_chunk([2.0]), local_chunk([0.0])
    (1, 16, 1, 25)
    """
    if not seconds:
        return 1
    mean = sum(seconds) / len(seconds)
    return max(1, min(MAX_CHUNK, int(TASK_SECONDS / mean) if mean > 0 else MAX_CHUNK))


def dask_chunk(runs: int, threads: int) -> int:
    """Runs per dask task before any run's time is known: about eight tasks per worker thread,
    at most ``MAX_CHUNK`` runs each.

    Examples
    --------
    >>> dask_chunk(1000, 2), dask_chunk(20, 2), dask_chunk(1, 4), dask_chunk(10**6, 8)
    (25, 1, 1, 25)
    """
    return max(1, min(MAX_CHUNK, runs // (8 * max(1, threads))))


def guided_chunks(specs: list, threads: int, seconds: float) -> list[list]:
    """``specs`` in dask tasks once a run takes ``seconds``: each task half of what is left per
    worker thread (guided self-scheduling), between ``DASK_TASK_SECONDS`` / 10 and
    ``DASK_TASK_SECONDS`` of runs.

    A task costs the scheduler and the client milliseconds, and a worker waits for its next one
    about as long: with 2 ms runs, tasks of 25 runs left the two workers of a LocalCluster a
    third idle (docs/batch.md "Speed"). Large tasks first and small ones last keep the workers
    finishing together; the upper bound limits what a lost worker takes with it and keeps the
    progress bar moving.

    Examples
    --------
    >>> [len(c) for c in guided_chunks(list(range(1000)), 2, 0.002)]
    [250, 188, 141, 106, 79, 59, 45, 33, 25, 25, 25, 24]
    >>> [len(c) for c in guided_chunks(list(range(5)), 2, 3.0)]
    [1, 1, 1, 1, 1]
    """
    lo = max(1, int(DASK_TASK_SECONDS / 10 / seconds)) if seconds > 0 else len(specs)
    hi = max(lo, int(DASK_TASK_SECONDS / seconds)) if seconds > 0 else len(specs)
    chunks, i = [], 0
    while i < len(specs):
        size = min(hi, max(lo, -(-(len(specs) - i) // (2 * max(1, threads)))))
        chunks.append(specs[i : i + size])
        i += size
    return chunks


MAX_CHUNK = 25  # runs per task: a local one, and a dask one while the runs' time is unknown
DASK_TASK_SECONDS = 0.5  # s of runs the largest dask task holds once their time is known
PROBE_RUNS = 3  # runs of each first dask task: the first opens the units, the median is a run


class Dask:
    """The runs on a dask.distributed scheduler, several to a task (``dask_chunk``); the .ssp
    travels by content and the results come back here, where their files are written.

    The first wave is one task of ``PROBE_RUNS`` runs per worker thread; when the first of them
    returns, the rest go in tasks sized by its runs' median time (``guided_chunks``).

    Parameters
    ----------
    scheduler : address of a dask.distributed scheduler, or a ``distributed.Client`` (used, not
        closed; a client made from an address is closed when the batch ends)
    chunk : runs per task (default: sized by the cluster's threads and the measured run time)
    """

    by_content = True

    def __init__(self, scheduler, chunk: int | None = None):
        if chunk is not None and chunk < 1:
            raise ValueError(f"chunk = {chunk}: runs per dask task must be >= 1")
        self.scheduler, self.chunk = scheduler, chunk

    def rows(self, ssp, specs: list[RunSpec], out_dir: Path, options: BatchOptions) -> Iterator[dict]:
        import statistics

        from distributed import Client, as_completed

        payload = ssp if isinstance(ssp, SspBytes) else SspBytes(Path(ssp).name, Path(ssp).read_bytes())
        client = self.scheduler if isinstance(self.scheduler, Client) else Client(self.scheduler)
        try:
            shipped = client.scatter(payload, broadcast=True, hash=False)  # once per worker
            threads = sum(client.nthreads().values())
            futures = {}

            def submit(chunks):
                new = [client.submit(run_remote, shipped, c, options, pure=False) for c in chunks]
                futures.update(zip(new, chunks))
                return new

            if self.chunk is not None:
                rest, first = [], [specs[i : i + self.chunk] for i in range(0, len(specs), self.chunk)]
            else:
                n = PROBE_RUNS * max(1, threads)
                rest, first = specs[n:], [specs[i : i + PROBE_RUNS] for i in range(0, min(n, len(specs)), PROBE_RUNS)]
            pending = as_completed(submit(first))
            for fut in pending:
                try:
                    done = fut.result()
                except Exception as err:  # e.g. KilledWorker: each run of the task recorded, the rest go on
                    done = [(failed_row(s, f"dask: {type(err).__name__}: {err}"), None) for s in futures[fut]]
                if rest:  # the first task back: its runs' time sizes the rest
                    times = [row["seconds"] for row, _ in done if row["status"] == "ok"]
                    if times:
                        chunks = guided_chunks(rest, threads, statistics.median(times))
                    else:  # no run of it finished: sized as before any time is known
                        size = dask_chunk(len(rest), threads)
                        chunks = [rest[i : i + size] for i in range(0, len(rest), size)]
                    pending.update(submit(chunks))
                    rest = []
                for row, result in done:
                    if result is not None:
                        write_csv(Path(out_dir) / row["file"], result)
                    yield row
        finally:
            if client is not self.scheduler:
                client.close()
