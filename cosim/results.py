"""Result arrays on disk: fmpy's CSV format, written and read at numpy's speed.

A result is fmpy's structured array (``time`` and one float field per recorded variable).
``write_csv`` writes byte for byte what ``fmpy.util.write_csv`` writes for such an array (a
quoted header, every value as Python's shortest round-trip repr) but formats whole rows at
once instead of element by element. ``read_csv`` parses with ``numpy.loadtxt`` (C) instead of
``genfromtxt``: the same array. Both against fmpy's: ``python benchmarks/results_csv.py``
(figures in docs/performance.md). ``decimate`` keeps every k-th sample for the file while the metrics see every
step.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np


def write_csv(path, result: np.ndarray) -> Path:
    """Write ``result`` to ``path`` atomically (a ``.tmp`` file, then renamed) and return the path.

    Parameters
    ----------
    path : path of the CSV
    result : structured array of float fields (fmpy's result format)

    Examples
    --------
    >>> import tempfile
    >>> r = np.array([(0.0, 1.5), (0.1, 2.0)], dtype=[("time", float), ("y", float)])
    >>> p = write_csv(Path(tempfile.mkdtemp()) / "r.csv", r)
    >>> p.read_text()
    '"time","y"\\n0.0,1.5\\n0.1,2.0\\n'
    """
    path = Path(path)
    names = result.dtype.names
    rows = np.column_stack([np.asarray(result[n], dtype=float) for n in names]).tolist() if len(result) else []
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(",".join(f'"{n}"' for n in names) + "\n")
        f.writelines(",".join(map(repr, row)) + "\n" for row in rows)
    os.replace(tmp, path)
    return path


def read_csv(path) -> np.ndarray:
    """The structured array of a CSV that ``write_csv`` (or fmpy's) wrote.

    Raises
    ------
    ValueError : a file without a header or with rows of another width (the message names it)
    """
    path = Path(path)
    with open(path) as f:
        header = f.readline().strip()
        if not header:
            raise ValueError(f"{path}: empty file, no header")
        names = [n.strip().strip('"') for n in header.split(",")]
        try:
            with warnings.catch_warnings():  # a header without rows is an empty result, not a warning
                warnings.filterwarnings("ignore", "loadtxt: input contained no data")
                data = np.loadtxt(f, delimiter=",", ndmin=2, dtype=float)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None
    if data.size == 0:
        data = np.empty((0, len(names)))
    if data.shape[1] != len(names):
        raise ValueError(f"{path}: {data.shape[1]} columns, the header names {len(names)}")
    out = np.empty(data.shape[0], dtype=[(n, float) for n in names])
    for i, n in enumerate(names):
        out[n] = data[:, i]
    return out


def decimate(result: np.ndarray, every: int) -> np.ndarray:
    """Every ``every``-th sample of ``result`` from the first, and always the last one (the end
    of the run, or the moment a failed run stopped)."""
    if every < 1:
        raise ValueError(f"every = {every}: need a positive integer")
    if every == 1 or len(result) == 0:
        return result
    keep = np.arange(0, len(result), every)
    if keep[-1] != len(result) - 1:
        keep = np.append(keep, len(result) - 1)
    return result[keep]


def samples_every(step: float, interval: float | None) -> int:
    """How many steps of size ``step`` make one output ``interval`` (None: every step).

    Raises
    ------
    ValueError : an interval that is not a positive multiple of the step

    Examples
    --------
    >>> samples_every(1e-3, 1e-2), samples_every(1e-2, None)
    (10, 1)
    """
    if interval is None:
        return 1
    k = int(round(interval / step))
    if k < 1 or abs(k * step - interval) > 1e-9 * interval:
        raise ValueError(f"output interval {interval} s is not a positive multiple of the step {step} s")
    return k
