"""Batch runner: one SSP over many parameter sets, in this process, in local worker processes or
on dask.distributed (``cosim.executors``).

Results go to one folder: ``<key>.csv`` per finished run (written atomically), the points of a
failed run up to its failure as ``<key>.failed.csv``, and ``index.csv`` with one row per run
(key, status, seconds, file, message and the run's parameters), rewritten at most once a second
and when the batch ends or is interrupted, so that a killed batch still lists what finished.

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

# the names a batch's caller uses, from where they live (``X as X``: re-exported on purpose)
from .executors import Dask as Dask
from .executors import Executor
from .executors import InProcess as InProcess
from .executors import LocalPool as LocalPool
from .executors import worker_pool as worker_pool
from .runs import _MASTERS as _MASTERS  # tests/test_batch_reuse.py
from .runs import RUNNING
from .runs import BatchOptions as BatchOptions
from .runs import RunSpec as RunSpec
from .runs import SspBytes as SspBytes
from .runs import _reusable_master as _reusable_master
from .runs import cached_ssp as cached_ssp
from .runs import close_masters as close_masters
from .runs import failed_row as failed_row
from .runs import run_one as run_one
from .runs import run_remote as run_remote

INDEX = "index.csv"
INDEX_EVERY = 1.0  # s between rewrites of index.csv during a batch
_OPTIONS = {f.name for f in dataclasses.fields(BatchOptions)}
_PICKERS = {"workers", "maxtasksperchild", "scheduler", "pool", "cancel"}  # pick_executor's keywords


def read_index(out_dir: Path, name: str = INDEX) -> list[dict]:
    """The rows of a batch's index (``name`` in ``out_dir``), as strings; [] when there is none."""
    path = Path(out_dir) / name
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _write_index(out_dir: Path, rows: list[dict], name: str = INDEX) -> None:
    columns = list(dict.fromkeys(k for r in rows for k in r))
    tmp = out_dir / (name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(sorted(rows, key=lambda r: r["key"]))
    os.replace(tmp, out_dir / name)


def _done(row: dict | None, spec: RunSpec) -> bool:
    """Whether an index row is this spec's finished run: ok, and the metadata it was run with."""
    if row is None or row.get("status") != "ok":
        return False
    return all(row.get(k) == ("" if v is None else str(v)) for k, v in spec.meta.items())


def pick_executor(workers: int = 2, maxtasksperchild: int = 200, scheduler=None, pool=None, cancel=None) -> Executor:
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
    """Run every spec; returns the index rows (also in ``out_dir/index.csv``).

    Parameters
    ----------
    ssp : path of the .ssp, or an ``SspBytes`` (dask only: the content, no file needed)
    specs : the runs (unique keys)
    out_dir : folder of ``index.csv`` and the CSVs (written by this process or its local workers)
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
    done = {r["key"]: r for r in read_index(out_dir, options.index)} if options.resume else {}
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
    written = -float("inf")  # the first finished run is on disk at once
    try:
        with contextlib.closing(executor.rows(ssp, todo, out_dir, options)) as finished:
            for row in finished:
                rows[row["key"]] = row
                # the index at most once a second (rewriting it per run is quadratic in the runs:
                # docs/performance.md, "Robustness map"); the finally below writes the rest
                if time.monotonic() - written >= INDEX_EVERY:
                    _write_index(out_dir, list(rows.values()), options.index)
                    written = time.monotonic()
                if bar is not None:
                    bar.update()
    finally:
        if bar is not None:
            bar.close()
        _write_index(out_dir, list(rows.values()), options.index)  # also when interrupted: nothing finished is lost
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


RUNS = "runs.csv"  # varload.batch's result table (runs.parquet beside it)
ROW_FIELDS = ("status", "message", "seconds", "file")


def batch(
    system,
    parameters,
    out=None,
    *,
    stop: float | None = None,
    step: float | None = None,
    record: list[str] | None = None,
    metrics=("stats",),
    track=(),
    settle: float = 0.0,
    workers: int = 2,
    scheduler=None,
    resume: bool = False,
    save: bool = True,
    output_interval: float | None = None,
    order: str = "gauss-seidel",
    progress: bool = True,
):
    """Run ``system`` once per row of ``parameters``; one row of results per run.

    The engine of ``varload batch``: the table is checked against the system's variables before
    any run, the runs go to local workers or a dask scheduler, each run's metrics are computed
    where it ran, and ``out`` gets ``runs.csv`` and ``runs.parquet`` (key, the run's parameters,
    status, message, seconds, file, settings, metrics) and, unless ``save`` is false, each
    run's result as ``<key>.csv`` in fmpy's format. A failed run is a row with its message; the
    others go on. An interrupted batch keeps every finished row, and ``resume`` runs only the
    keys missing from ``runs.csv``, failed there, or run with other values or settings.

    Parameters
    ----------
    system : str or Path
        An .ssp of FMI 2.0 / 3.0 co-simulation FMUs, or one such .fmu.
    parameters : path, pandas.DataFrame, dict or list of dict
        The runs (``cosim.table``): a CSV file, a TOML / YAML sampling spec, a DataFrame, a
        ``{column: values}`` dict or a sampling spec dict. Columns ``unit.variable`` (for one
        FMU ``variable``) and an optional ``key``.
    out : str or Path, optional
        The results' folder (default: a new temporary folder, in ``result.attrs["out"]``).
    stop, step : float, optional
        Stop time and communication step (default: the SSD's / FMU's default experiment).
    record : list of str, optional
        Columns to record (default: every output; the ``track`` columns are added).
    metrics : sequence
        ``"stats"`` (min / max / mean / RMS / final per recorded column), ``"module:function"``
        or callables ``result -> dict``; ``()`` for none.
    track : sequence of (y, ref) or "y=ref"
        Errors y - ref: worst and RMS after ``settle`` s.
    settle : float
        Start of the track errors' window.
    workers : int
        Local worker processes (1: in this process).
    scheduler : str or distributed.Client, optional
        A dask.distributed scheduler instead of local workers (the system travels by content).
    resume, save, output_interval, order, progress
        As ``BatchOptions``.

    Returns
    -------
    pandas.DataFrame
        One row per run of the table, in its order.

    Raises
    ------
    cosim.table.TableError
        Every problem of the table at once, before any run.
    ValueError
        A bad option (step, stop, record, track, metrics), named.

    Examples
    --------
    >>> import tempfile, varload
    >>> from varload.fmus.examples import oscillator_fmu
    >>> fmu = oscillator_fmu(tempfile.mkdtemp())  # x'' = -(k / m) x, x(0) = 1: x(t) = cos(sqrt(k / m) t)
    >>> runs = varload.batch(fmu, {"k": [1.0, 4.0]}, stop=1.0, step=0.01, workers=1, progress=False)
    >>> runs[["key", "k", "status"]].values.tolist()
    [['run0000', 1.0, 'ok'], ['run0001', 4.0, 'ok']]
    >>> [round(x, 9) for x in runs["x:final"]]  # cos(1), cos(2)
    [0.540302306, -0.416146837]
    """
    import tempfile

    from .metrics import Metrics
    from .table import read_table, system_variables

    system = Path(system)
    variables = system_variables(system)
    table = read_table(parameters, variables)
    stop, step = _times(stop, step, variables)
    pairs = tuple(_pair(t) for t in track)
    given = [m for m in metrics if not isinstance(m, str) or m not in ("stats", "none")]
    m = Metrics(stats="stats" in metrics, track=pairs, settle=settle, functions=tuple(given))
    columns = _recorded(record, variables, m)
    m.check(columns, stop)
    out = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="varload-batch-"))
    options = BatchOptions(stop, step, columns, order, m, save, output_interval, resume, progress, index=RUNS)
    settings = _settings(system, options, metrics)
    specs = [
        RunSpec(k, table.overrides(i), {**table.as_dict(i), "settings": settings}) for i, k in enumerate(table.keys)
    ]
    ssp = SspBytes(system.name, system.read_bytes()) if scheduler is not None else system
    try:
        run_batch(ssp, specs, out, options, executor=pick_executor(workers, scheduler=scheduler))
    finally:  # also when interrupted: the finished rows as a table
        frame = _frame(out, table)
        frame.to_csv(out / RUNS, index=False)
        frame.to_parquet(out / "runs.parquet", index=False)
    frame.attrs["out"] = str(out)
    return frame


def _times(stop, step, variables) -> tuple[float, float]:
    stop = variables.stop_time if stop is None else stop
    step = variables.step_size if step is None else step
    if stop is None:
        raise ValueError(f"{variables.path.name} has no default stop time: give stop")
    if step is None:
        raise ValueError(f"{variables.path.name} has no default step size: give step")
    for name, v in (("stop", stop), ("step", step)):
        if not (isinstance(v, (int, float)) and 0 < v < float("inf")):
            raise ValueError(f"{name} = {v!r}: must be > 0 and finite")
    n = round(stop / step)
    if n < 1 or abs(n * step - stop) > 1e-9 * max(1.0, stop):
        raise ValueError(f"stop {stop} is not a positive multiple of step {step}")
    return float(stop), float(step)


def _pair(track) -> tuple[str, str]:
    if isinstance(track, str):
        y, sep, ref = track.partition("=")
        if not (sep and y and ref):
            raise ValueError(f"--track {track!r}: expected Y=REF, two recorded columns")
        return y.strip(), ref.strip()
    y, ref = track
    return str(y), str(ref)


def _recorded(record, variables, metrics) -> list[str]:
    """The columns to record, checked: outputs or connected inputs of the system."""
    columns = list(variables.outputs) if record is None else list(record)
    columns += [c for c in metrics.needs() if c not in columns]
    bad = []
    for c in columns:
        v = variables.variables.get(c)
        if v is None or not (v.causality == "output" or v.fed_by is not None):
            bad.append(c)
    if bad:
        import difflib

        near = {c: difflib.get_close_matches(c, variables.outputs, n=1) for c in bad}
        hints = [f"{c!r}" + (f" (did you mean {near[c][0]!r}?)" if near[c] else "") for c in bad]
        raise ValueError(
            f"cannot record {', '.join(hints)}: neither an output nor a connected input of {variables.path.name}"
        )
    return columns


def _settings(system: Path, options: BatchOptions, metrics) -> str:
    """A short hash of what a run's result depends on besides its parameters (``resume`` reruns
    a row whose hash differs): the system's bytes, the times, the record, the metrics."""
    import hashlib

    names = [
        m if isinstance(m, str) else f"{getattr(m, '__module__', '')}:{getattr(m, '__qualname__', m)}" for m in metrics
    ]
    text = repr((options.stop, options.step, options.record, options.order, options.output_interval, options.save))
    text += repr((names, options.reduce.track, options.reduce.settle))
    return hashlib.sha256(hashlib.sha256(system.read_bytes()).digest() + text.encode()).hexdigest()[:16]


def _frame(out: Path, table):
    """The table's rows of ``runs.csv`` as a typed DataFrame, in the table's order (rows of
    another table left by an earlier batch in the folder are not the table's and are dropped)."""
    import pandas as pd

    rows = {r["key"]: r for r in read_index(out, RUNS)}
    records = []
    for i, key in enumerate(table.keys):
        row = rows.get(key)
        if row is None:  # not run: the batch was interrupted before it
            row = {"status": "missing", "message": "not run (the batch was interrupted)", "seconds": "", "file": ""}
        rest = {k: v for k, v in row.items() if k not in ("key", *table.columns, *ROW_FIELDS)}
        records.append({"key": key, **table.as_dict(i), **{f: row.get(f, "") for f in ROW_FIELDS}, **rest})
    frame = pd.DataFrame.from_records(records)
    for c in frame.columns:
        if c in ("key", *table.columns, "status", "message", "file", "settings"):
            continue
        numbers = pd.to_numeric(frame[c].replace("", float("nan")), errors="coerce")
        if numbers.notna().sum() == (frame[c] != "").sum():  # every given value is a number
            frame[c] = numbers
    for c in ("message", "file"):
        frame[c] = frame[c].fillna("").astype(str)
    return frame
