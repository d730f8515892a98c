"""The batch engine: one system over many prepared runs (``RunSpec``), in this process, in local
worker processes or on dask.distributed (``cosim.executors``). ``cosim.batch.batch`` is the entry
point above it (tables, checks, metrics, the result table); the tests drive this layer directly.

Results go to one folder: ``<key>.csv`` per finished run (written atomically), the points of a
failed run up to its failure as ``<key>.failed.csv``, and ``runs.csv`` with one row per run
(key, status, seconds, file, message and the run's parameters), rewritten at most once a second
(less often once a rewrite would take over ``INDEX_SHARE`` of the time) and when the batch ends
or is interrupted, so that a killed batch still lists what finished.

``reduce``: a picklable function ``result -> dict`` evaluated where the run ran, on every step of
the run; its values go into the run's index row. ``save=False`` keeps no file per run (a sweep
of thousands of runs); ``output_interval`` saves every k-th sample only (a fine step whose
metrics come from ``reduce``: the files are for figures and people). ``worker_pool`` makes one
pool of local workers that several batches share (their workers start once).

The options are one ``BatchOptions``; where the runs run is an executor (``InProcess``,
``LocalPool``, ``Dask``). ``run_batch`` also takes the options as keywords, and picks the
executor from ``workers``, ``pool`` and ``scheduler``.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import os
import time
from pathlib import Path

from .executors import Dask, Executor, InProcess, LocalPool
from .runs import RUNNING, BatchOptions, RunSpec, SspBytes

INDEX = "runs.csv"  # the batch folder's table of runs (cosim.batch.batch adds runs.parquet)
INDEX_EVERY = 1.0  # s between rewrites of the index during a batch, at least
INDEX_SHARE = 0.05  # and at most this share of the parent's time: a rewrite costs ~25 ms per 1,000 rows
_OPTIONS = {f.name for f in dataclasses.fields(BatchOptions)}
_PICKERS = {"workers", "maxtasksperchild", "scheduler", "pool", "cancel"}  # pick_executor's keywords


def read_index(out_dir: Path) -> list[dict]:
    """The rows of a batch's ``runs.csv`` in ``out_dir``, as strings; [] when there is none."""
    path = Path(out_dir) / INDEX
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _write_index(out_dir: Path, rows: list[dict]) -> None:
    rows = sorted(rows, key=lambda r: r["key"])
    # columns by first appearance in key order: the file does not depend on which run finished first
    columns = list(dict.fromkeys(k for r in rows for k in r))
    tmp = out_dir / (INDEX + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, out_dir / INDEX)


def _done(row: dict | None, spec: RunSpec) -> bool:
    """Whether an index row is this spec's finished run: ok, and the metadata it was run with."""
    if row is None or row.get("status") != "ok":
        return False
    return all(row.get(k) == ("" if v is None else str(v)) for k, v in spec.meta.items())


def pick_executor(
    workers: int = 2, maxtasksperchild: int | None = 200, scheduler=None, pool=None, cancel=None
) -> Executor:
    """The executor ``run_batch``'s keywords name: ``Dask`` for a scheduler, ``InProcess`` for one
    worker and no pool, else ``LocalPool`` (its own pool of ``workers``, or ``pool``)."""
    if scheduler is not None:
        return Dask(scheduler)
    if workers <= 1 and pool is None:
        return InProcess()
    return LocalPool(workers, maxtasksperchild, pool=pool, cancel=cancel)


def run_batch(
    ssp,
    specs: list[RunSpec],
    out_dir,
    options: BatchOptions | None = None,
    *,
    executor: Executor | None = None,
    **keywords,
) -> list[dict]:
    """Run every spec; returns the index rows (also in ``out_dir/runs.csv``).

    Parameters
    ----------
    ssp : path of the .ssp, or an ``SspBytes`` (dask only: the content, no file needed)
    specs : the runs (unique keys)
    out_dir : folder of ``runs.csv`` and the CSVs (written by this process or its local workers)
    options : a ``BatchOptions`` (stop, step, record, order, reduce, save, output_interval,
        resume, progress), or None and its fields as keywords
    executor : where the runs run (``InProcess``, ``LocalPool``, ``Dask``), or None and the
        keywords below pick it
    **keywords : the fields of ``BatchOptions`` when ``options`` is None (``stop`` and ``step``
        required), and, when ``executor`` is None:

        - ``workers`` : local worker processes (default 2; 1: in this process)
        - ``maxtasksperchild`` : runs after which a local worker process is replaced (bounds any leak)
        - ``scheduler`` : address of a dask.distributed scheduler (or a ``distributed.Client``)
          instead of local processes; the .ssp travels by content and the results come back here
        - ``pool`` : a ``worker_pool`` to run in (shared by several batches; not closed here)
          instead of ``workers`` new processes
        - ``cancel`` : a ``threading.Event``: once set, the batch stops waiting for its runs in
          worker processes and records those not finished as failed ("cancelled"); runs
          already handed to a shared ``pool`` may still finish there (terminate the pool to
          end them)

    Returns
    -------
    list of dict : one index row per spec, sorted by key

    Raises
    ------
    ValueError : duplicate keys, an SspBytes payload without a scheduler, or an output interval
        that is not a multiple of the step
    TypeError : an unknown keyword, or options or an executor given twice
    """
    options = _options(options, keywords)
    executor = _executor(executor, keywords)
    if isinstance(ssp, SspBytes) and not executor.by_content:
        raise ValueError("an SspBytes payload needs a dask scheduler; give local runs the .ssp path")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise ValueError("run keys must be unique")
    done = {r["key"]: r for r in read_index(out_dir)} if options.resume else {}
    todo = [s for s in specs if not _done(done.get(s.key), s)]
    redo = {s.key for s in todo}
    rows = {k: r for k, r in done.items() if r.get("status") == "ok" and k not in redo}
    for stale in (out_dir / RUNNING).glob("*.pid"):  # left by a killed earlier batch: not a run of this one
        stale.unlink(missing_ok=True)
    bar = None
    if options.progress:
        from tqdm import tqdm

        name = ssp.name if isinstance(ssp, SspBytes) else ssp
        bar = tqdm(total=len(todo), unit="run", desc=Path(name).stem, leave=False, disable=None)
    written, every = -float("inf"), INDEX_EVERY  # the first finished run is on disk at once
    try:
        with contextlib.closing(executor.rows(ssp, todo, out_dir, options)) as finished:
            for row in finished:
                rows[row["key"]] = row
                # the index at most once a second (rewriting it per run is quadratic in the runs:
                # docs/performance.md, "Robustness map"), the finally below writes the rest
                if time.monotonic() - written >= every:
                    start = time.monotonic()
                    _write_index(out_dir, list(rows.values()))
                    written = time.monotonic()
                    # a rewrite is O(rows): once a second, 10,000 rows took a quarter of the
                    # parent's time (on two cores, the workers'); spaced out, it stays a twentieth
                    every = max(INDEX_EVERY, (written - start) / INDEX_SHARE)
                if bar is not None:
                    bar.update()
    finally:
        if bar is not None:
            bar.close()
        _write_index(out_dir, list(rows.values()))  # also when interrupted: nothing finished is lost
    return sorted(rows.values(), key=lambda r: r["key"])


def _options(options: BatchOptions | None, keywords: dict) -> BatchOptions:
    given = {k: keywords.pop(k) for k in list(keywords) if k in _OPTIONS}
    if options is None:
        return BatchOptions(**given)
    if given:
        raise TypeError(f"run_batch: options given twice, as BatchOptions and as {sorted(given)}")
    return options


def _executor(executor: Executor | None, keywords: dict) -> Executor:
    unknown = set(keywords) - _PICKERS
    if unknown:
        raise TypeError(f"run_batch: unexpected keyword arguments {sorted(unknown)}")
    if executor is None:
        return pick_executor(**keywords)
    if keywords:
        raise TypeError(f"run_batch: an executor and {sorted(keywords)}: give one or the other")
    return executor
