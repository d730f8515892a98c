"""``batch``: one system over many parameter sets, one table of results -- the entry point of
``varload batch``, of ``varload.batch`` in Python, of the study and of the robustness map.

It reads and checks the runs (``cosim.table``), builds the metrics (``cosim.metrics``), runs
them through the engine (``cosim.engine.run_batch``, on ``cosim.executors``) and writes the
folder's ``runs.csv`` and ``runs.parquet``. The engine's names are re-exported here.
"""

from __future__ import annotations

from pathlib import Path

# the engine's names, from where they live (``X as X``: re-exported on purpose)
from .engine import INDEX as INDEX
from .engine import pick_executor as pick_executor
from .engine import read_index as read_index
from .engine import run_batch as run_batch
from .executors import Dask as Dask
from .executors import InProcess as InProcess
from .executors import LocalPool as LocalPool
from .executors import worker_pool as worker_pool
from .runs import _MASTERS as _MASTERS  # tests/test_batch_reuse.py
from .runs import BatchOptions as BatchOptions
from .runs import RunSpec as RunSpec
from .runs import SspBytes as SspBytes
from .runs import _reusable_master as _reusable_master
from .runs import cached_ssp as cached_ssp
from .runs import close_masters as close_masters
from .runs import failed_row as failed_row
from .runs import run_one as run_one
from .runs import run_remote as run_remote

RUNS = INDEX  # runs.csv; runs.parquet beside it

ROW_FIELDS = ("status", "message", "seconds", "file")
_NOT_METRICS = frozenset(("key", *ROW_FIELDS))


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
    pool=None,
    cancel=None,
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
    parameters : path, pandas.DataFrame, dict, list of dict or list of RunSpec
        The runs (``cosim.table``): a CSV file, a TOML / YAML sampling spec, a DataFrame, a
        ``{column: values}`` dict or a sampling spec dict. Columns ``unit.variable`` (for one
        FMU ``variable``) and an optional ``key``. Or prepared runs (the study's): their
        overrides are checked the same way, and their ``meta`` are their rows' columns; ``resume``
        compares them and the ``settings`` column (the system's bytes and the options, as for a
        table) unless a run's ``meta`` sets its own ``settings``.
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
    pool, cancel
        A shared ``worker_pool`` and a ``threading.Event`` that stops the wait (``run_batch``).
    resume, save, output_interval, order, progress
        As ``BatchOptions``. A script that uses local workers needs the
        ``if __name__ == "__main__":`` guard, as every spawned multiprocessing program.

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
    prepared = isinstance(parameters, (list, tuple)) and bool(parameters) and isinstance(parameters[0], RunSpec)
    table = None if prepared else read_table(parameters, variables)
    stop, step = _times(stop, step, variables)
    pairs = tuple(_pair(t) for t in track)
    given = [m for m in metrics if not isinstance(m, str) or m not in ("stats", "none")]
    m = Metrics(stats="stats" in metrics, track=pairs, settle=settle, functions=tuple(given))
    columns = _recorded(record, variables, m)
    m.check(columns, stop)
    out = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="varload-batch-"))
    options = BatchOptions(stop, step, columns, order, m, save, output_interval, resume, progress)
    settings = _settings(system, options, metrics)
    if prepared:  # the caller's metadata are the rows' columns; resume compares them and the system's bytes
        specs = [
            s if "settings" in s.meta else RunSpec(s.key, s.parameters, {**s.meta, "settings": settings})
            for s in check_runs(parameters, variables)
        ]
    else:
        specs = [
            RunSpec(k, table.overrides(i), {**table.as_dict(i), "settings": settings}) for i, k in enumerate(table.keys)
        ]
    ssp = SspBytes(system.name, system.read_bytes()) if scheduler is not None else system
    # a worker is replaced after 200 runs only where a pythonfmu unit may leak; native units do not,
    # and a replaced worker pays its imports again (docs/batch.md, "Speed")
    recycle = 200 if variables.python_units else None
    executor = pick_executor(workers, recycle, scheduler=scheduler, pool=pool, cancel=cancel)
    try:
        run_batch(ssp, specs, out, options, executor=executor)
    finally:  # also when interrupted: the finished rows as a table
        frame = _frame(out, [s.key for s in specs], [s.meta for s in specs])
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

    names = [_callable_name(m) for m in metrics]
    text = repr((options.stop, options.step, options.record, options.order, options.output_interval, options.save))
    text += repr((names, options.reduce.track, options.reduce.settle))
    return hashlib.sha256(hashlib.sha256(system.read_bytes()).digest() + text.encode()).hexdigest()[:16]


def _callable_name(m) -> str:
    """A metrics function's name that is the same in every process (``_settings``): module:qualname,
    and for a functools.partial its function's with its arguments' repr (memory addresses dropped)."""
    import functools
    import re

    if isinstance(m, str):
        return m
    if isinstance(m, functools.partial):
        return _callable_name(m.func) + re.sub(r" at 0x[0-9a-fA-F]+", "", repr((m.args, m.keywords)))
    return f"{getattr(m, '__module__', '')}:{getattr(m, '__qualname__', type(m).__qualname__)}"


def _frame(out: Path, keys: list, fixed: list):
    """The rows of ``runs.csv`` for ``keys`` as a typed DataFrame in their order: key, the run's
    own columns (``fixed``: its parameters or metadata, with their types), status, message,
    seconds, file, the metrics. Rows of other keys left by an earlier batch are dropped."""
    import pandas as pd

    rows = {r["key"]: r for r in read_index(out)}
    records = []
    for key, own in zip(keys, fixed):
        row = rows.get(key)
        if row is None:  # not run: the batch was interrupted before it
            row = {"status": "missing", "message": "not run (the batch was interrupted)", "seconds": "", "file": ""}
        rest = {k: v for k, v in row.items() if k not in own and k not in _NOT_METRICS}
        records.append({"key": key, **own, **{f: row.get(f, "") for f in ROW_FIELDS}, **rest})
    frame = pd.DataFrame.from_records(records)
    typed = {"key", "status", "message", "file", *(k for own in fixed for k in own)}
    for c in frame.columns:
        if c in typed:
            continue
        given = frame[c].notna() & (frame[c] != "")
        numbers = pd.to_numeric(frame[c].where(given), errors="coerce")
        if numbers.notna().sum() == given.sum():  # every given value is a number
            frame[c] = numbers
    for c in ("message", "file"):
        frame[c] = frame[c].fillna("").astype(str)
    return frame


def check_runs(specs: list, variables) -> list:
    """Prepared runs whose overrides name settable variables with values of their types.

    Raises
    ------
    cosim.table.TableError
        Every problem at once (an unknown unit or variable, one that cannot be set, a bad value,
        a duplicate key).
    """
    from .table import TableError, _value

    problems, seen = [], set()
    for spec in specs:
        if spec.key in seen:
            problems.append(f"run key {spec.key!r} twice")
        seen.add(spec.key)
        for unit, values in spec.parameters.items():
            for name, value in values.items():
                column = variables.column(unit, name)
                var = variables.variables.get(column)
                why = "names no variable of the system" if var is None else var.why_not_settable()
                if why is None:
                    why = _value(value, var)[1]
                if why is not None:
                    problems.append(f"run {spec.key}, {column} = {value!r}: {why}")
    if problems:
        raise TableError("runs", sorted(set(problems), key=problems.index))
    return list(specs)
