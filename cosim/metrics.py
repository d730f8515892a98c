"""A batch's metrics, computed where each run ran, on every step of its result.

``Metrics`` is the batch's ``reduce``: picklable, so it travels to local and dask workers, and
evaluated on the full-resolution result (the saved file may be thinned by an output interval).

- ``stats``: per recorded variable ``<column>:min``, ``:max``, ``:mean``, ``:rms`` and ``:final``
  (mean and RMS over the samples, which are equally spaced in time);
- ``track``: pairs (y, ref) of recorded columns: ``<y>-<ref>:worst`` (largest |y - ref|) and
  ``<y>-<ref>:rms``, over the samples at t >= ``settle``;
- ``functions``: the user's own ``result -> dict``, as ``"module:function"`` (imported in the
  worker, so the module must be importable there) or a picklable callable.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

STATS = ("min", "max", "mean", "rms", "final")


def load_function(spec: str) -> Callable:
    """The function ``"module:function"`` names (``package.module:function`` too).

    Raises
    ------
    ValueError
        Not of the form module:function, a module that cannot be imported, or no such function.
    """
    module, sep, name = spec.partition(":")
    if not (sep and module and name):
        raise ValueError(f"metrics {spec!r}: expected MODULE:FUNCTION, e.g. mymetrics:overshoot")
    try:
        found = getattr(importlib.import_module(module), name)
    except ImportError as err:
        raise ValueError(f"metrics {spec!r}: cannot import {module!r} ({err})") from None
    except AttributeError:
        raise ValueError(f"metrics {spec!r}: module {module!r} has no {name!r}") from None
    if not callable(found):
        raise ValueError(f"metrics {spec!r}: {name!r} is not a function")
    return found


@dataclass(frozen=True)
class Metrics:
    """The metrics of one run, as one flat dict (the run's columns of the result table).

    Parameters
    ----------
    stats : bool
        Min, max, mean, RMS and final value of every recorded variable.
    track : tuple of (str, str)
        (y, ref) column pairs whose error y - ref is measured after ``settle``.
    settle : float
        Start (s) of the window of the track errors.
    functions : tuple
        ``"module:function"`` strings or callables, each ``result -> dict``.

    Examples
    --------
    >>> r = np.array([(0.0, 1.0, 0.0), (1.0, 3.0, 2.5)], dtype=[("time", float), ("y", float), ("r", float)])
    >>> Metrics(track=(("y", "r"),), settle=0.5)(r)
    {'y:min': 1.0, 'y:max': 3.0, 'y:mean': 2.0, 'y:rms': 2.23606797749979, 'y:final': 3.0, 'r:min': 0.0, 'r:max': 2.5, 'r:mean': 1.25, 'r:rms': 1.7677669529663689, 'r:final': 2.5, 'y-r:worst': 0.5, 'y-r:rms': 0.5}
    """

    stats: bool = True
    track: tuple = ()
    settle: float = 0.0
    functions: tuple = ()

    def needs(self) -> list[str]:
        """The columns the metrics read beyond the recorded ones' statistics (the track pairs)."""
        return list(dict.fromkeys(c for pair in self.track for c in pair))

    def check(self, columns, stop: float) -> None:
        """Refuse, before any run, a track column that is not recorded or a window after the stop.

        Raises
        ------
        ValueError
            Naming the column or the settle time.
        """
        missing = [c for c in self.needs() if c not in columns]
        if missing:
            raise ValueError(f"--track: {', '.join(map(repr, missing))} not recorded (record: {', '.join(columns)})")
        if self.track and not 0.0 <= self.settle < stop:
            raise ValueError(f"--settle {self.settle}: must be >= 0 and before the stop time {stop}")
        for f in self.functions:
            if isinstance(f, str):
                load_function(f)  # a misspelt module fails here, not in every worker

    def __call__(self, result: np.ndarray) -> dict:
        out: dict = {}
        names = result.dtype.names[1:]
        if self.stats and names:
            # one row per variable, each reduced along its contiguous row: the same pairwise sums
            # (the same doubles) as per column, in a third of the time (a 2 ms run paid 0.09 ms)
            y = np.stack([np.asarray(result[c], dtype=float) for c in names])
            columns = zip(
                names,
                y.min(axis=1).tolist(),
                y.max(axis=1).tolist(),
                y.mean(axis=1).tolist(),
                np.sqrt(np.mean(y * y, axis=1)).tolist(),
                y[:, -1].tolist(),
            )
            for c, *values in columns:
                out.update(zip((f"{c}:{s}" for s in STATS), values))
        if self.track:
            after = result["time"] >= self.settle - 1e-12 * max(1.0, abs(self.settle))  # a grid point at settle counts
            for y, ref in self.track:
                e = np.asarray(result[y][after], dtype=float) - np.asarray(result[ref][after], dtype=float)
                out[f"{y}-{ref}:worst"] = float(np.max(np.abs(e)))
                out[f"{y}-{ref}:rms"] = float(np.sqrt(np.mean(e * e)))
        for f in self.functions:
            fn = load_function(f) if isinstance(f, str) else f
            values = fn(result)
            if not isinstance(values, dict):
                raise TypeError(f"metrics {getattr(fn, '__name__', fn)!r} returned {type(values).__name__}, not a dict")
            out.update(values)
        return out
