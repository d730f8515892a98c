"""One run of a batch, wherever it runs: its spec, the options every run of a batch shares, its
index row (the failed one built in one place, ``failed_row``), and the master a process keeps
open between runs.

``run_one`` is what a local worker (or the calling process) executes: it writes the run's file
into the batch's folder itself. ``run_remote`` is what a dask worker executes: the .ssp arrives by
content and the result array goes back to the client, which writes the file. Both never raise:
a run that fails is a row saying why.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from .results import decimate, samples_every, write_csv

RUNNING = ".running"  # folder of the batch's folder with one ``<key>.pid`` per run in a local process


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


@dataclass(frozen=True)
class BatchOptions:
    """What every run of a batch shares, and how the batch keeps its results.

    Parameters
    ----------
    stop, step : horizon and communication step of every run
    record : variables to record (default: every output)
    order : the master's step order (``Master.run``), e.g. "sequential" for the container FMUs
    reduce : ``result -> dict`` run where the run ran (picklable), on every step; rows hold its values
    save : write the result of every run (``<key>.csv``); False: the index only (with ``reduce``)
    output_interval : seconds between the saved samples, a multiple of ``step`` (default: every
        step); the last sample is always saved
    resume : skip keys the index lists as ok with the same metadata (a changed vertex, step or
        output interval in ``meta`` is run again)
    progress : show a tqdm bar

    Raises
    ------
    ValueError : an output interval that is not a multiple of the step

    Examples
    --------
    >>> BatchOptions(stop=1.0, step=0.01, output_interval=0.05).every
    5
    """

    stop: float
    step: float
    record: list | None = None
    order: str = "gauss-seidel"
    reduce: Callable | None = None
    save: bool = True
    output_interval: float | None = None
    resume: bool = False
    progress: bool = True

    def __post_init__(self):
        samples_every(self.step, self.output_interval)  # an interval off the step grid fails here, before any run

    @property
    def every(self) -> int:
        """Every how many steps a sample is saved."""
        return samples_every(self.step, self.output_interval)


def failed_row(spec: RunSpec, message: str, file: str = "", seconds: float = 0.0) -> dict:
    """The index row of a run that failed: why, and the file of its points up to the failure
    (``<key>.failed.csv``, "" when there are none). Every failure of a batch is this row: a run
    that raised, a failing ``reduce``, a worker that died, a task dask gave up on, a cancelled run."""
    return {"key": spec.key, "status": "failed", "seconds": seconds, "file": file, "message": message, **spec.meta}


def simulate(ssp: str, spec: RunSpec, options: BatchOptions):
    """(row, result or None): the run's index row and the array to save (partial if it failed;
    every ``options.every``-th sample; None when ``options.save`` is false or nothing was recorded)."""
    from .master import SimulationError

    start = time.perf_counter()
    row, result = None, None
    try:
        result = _reusable_master(ssp, spec.parameters, options.record).run(
            options.stop, options.step, order=options.order
        )
    except SimulationError as err:
        partial = err.result is not None and len(err.result) > 0
        row = failed_row(spec, str(err), f"{spec.key}.failed.csv" if partial else "")
        result = err.result if partial else None
    except Exception as err:  # a bad parameter set must not end the batch
        row = failed_row(spec, f"{type(err).__name__}: {err}")
    if row is None:
        row = {"key": spec.key, "status": "ok", "seconds": 0.0, "file": f"{spec.key}.csv", "message": "", **spec.meta}
        if options.reduce is not None:
            try:
                row.update(options.reduce(result))
            except Exception as err:  # the metrics of one run must not end the batch
                row = failed_row(spec, f"reduce: {type(err).__name__}: {err}", f"{spec.key}.failed.csv")
    if not options.save:
        row["file"], result = "", None
    elif result is not None:
        result = decimate(result, options.every)
    row["seconds"] = round(time.perf_counter() - start, 3)
    return row, result


def run_one(ssp: str, spec: RunSpec, out_dir: str, options: BatchOptions) -> dict:
    """Run one parameter set into ``out_dir``; never raises: failures come back as a row."""
    marker = Path(out_dir) / RUNNING / f"{spec.key}.pid"  # lets the parent find a run whose worker died
    marker.parent.mkdir(exist_ok=True)
    marker.write_text(str(os.getpid()))
    try:
        row, result = simulate(ssp, spec, options)
        if result is not None:
            write_csv(Path(out_dir) / row["file"], result)
    finally:
        marker.unlink(missing_ok=True)
    return row


def run_remote(payload: SspBytes, specs: list[RunSpec], options: BatchOptions) -> list[tuple]:
    """A dask task: the .ssp from its bytes (cached on this worker by hash), then each spec in
    turn on this process's reused master; a (row, result) per spec back, a failed run a row."""
    path = str(cached_ssp(payload))
    return [simulate(path, spec, options) for spec in specs]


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


_MASTERS: dict = {}  # (ssp, record) -> Master kept open in this process between runs


def _reusable_master(ssp: str, parameters: dict, record):
    """The process's open Master for ``ssp``, reset for ``parameters``, or a new one.

    Reusing the units through fmi2Reset saves unpacking and instantiating them per run (what
    that costs: docs/performance.md, "Getting a unit"); a master that cannot be reset (a unit
    failed fatally, or bad overrides) is closed and replaced. ``close_masters`` frees them (at
    exit, and when an in-process batch ends)."""
    from .master import Master

    key = (str(ssp), None if record is None else tuple(record))
    master = _MASTERS.pop(key, None)
    if master is not None:
        try:
            master.reset(parameters)
        except Exception:  # unusable: start afresh (a real error repeats below)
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
