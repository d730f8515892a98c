"""Points of a box of parameters: Sobol, Latin hypercube, a full grid or plain random.

One sampler for the batch's sampling specs (``cosim.table``) and the study's unseen vertices
(``study.vertices``); every method is reproducible from its seed (scipy.stats.qmc, numpy's
default generator).
"""

from __future__ import annotations

import itertools

import numpy as np

METHODS = ("sobol", "lhs", "random", "grid")


def sample_box(lo, hi, n: int, method: str = "sobol", seed: int = 0) -> np.ndarray:
    """Points in the box ``lo <= x <= hi``, shape (points, dimensions).

    Parameters
    ----------
    lo, hi : sequence of float
        The box's corners (``lo[i] <= hi[i]``; an equal pair is a fixed value).
    n : int
        Points (``grid``: points per dimension, so ``n ** d`` in all, corners included).
    method : {"sobol", "lhs", "random", "grid"}
        Sobol takes the first n points of the smallest power-of-2 set (which keeps its balance),
        scrambled by ``seed``; ``lhs`` a Latin hypercube; ``random`` uniform points.
    seed : int
        Seed of the scrambling or generator (``grid`` has none).

    Returns
    -------
    numpy.ndarray

    Raises
    ------
    ValueError
        n < 1, an unknown method, or ``lo > hi`` somewhere.

    Examples
    --------
    >>> sample_box([0.0, 10.0], [1.0, 20.0], 3, "grid")[:4].tolist()
    [[0.0, 10.0], [0.0, 15.0], [0.0, 20.0], [0.5, 10.0]]
    >>> sample_box([0.0], [1.0], 5, "sobol", seed=1).shape
    (5, 1)
    """
    from scipy.stats import qmc

    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if n < 1:
        raise ValueError(f"n = {n}: need at least 1 point")
    if method not in METHODS:
        raise ValueError(f"method {method!r}: expected one of {', '.join(METHODS)}")
    if np.any(lo > hi):
        raise ValueError(f"a box with min > max: {lo.tolist()} > {hi.tolist()}")
    d = len(lo)
    if method == "grid":
        axes = [np.linspace(a, b, n) if n > 1 else np.array([(a + b) / 2]) for a, b in zip(lo, hi)]
        return np.array(list(itertools.product(*axes)), dtype=float).reshape(-1, d)
    if method == "sobol":
        m = int(np.ceil(np.log2(n)))
        unit = qmc.Sobol(d=d, seed=seed).random_base2(m)[:n]
    elif method == "lhs":
        unit = qmc.LatinHypercube(d=d, seed=seed).random(n)
    else:
        unit = np.random.default_rng(seed).random((n, d))
    return lo + unit * (hi - lo)  # qmc.scale refuses lo == hi, a fixed value here
