"""Vertices of the uncertainty box (section 2: "a grid of 50 vertices").

SCARA (Table 1, 5 parameters): the nominal point, the 32 corners and 17 seeded Latin-hypercube
points (scipy.stats.qmc). Crane (Table 2): a 10 (m) x 5 (M) lattice, which holds the corners
and the nominal point (m = 1, M = 0.3). Both reproducible: method and seed are recorded. Each
maker takes the box (``box``, default the paper's) and its size as keywords: a machine file's
``[grid]`` table sets those (``machines.file``).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from varload.plants import crane, scara

DEFAULT_SEED = 20190912


@dataclass(frozen=True)
class Grid:
    names: tuple[str, ...]
    values: np.ndarray  # (n_vertices, n_parameters)
    method: str
    seed: int | None

    def params(self, base):
        """The vertices as parameter objects (``base`` gives the fixed parameters)."""
        return [base.with_values(**dict(zip(self.names, row))) for row in self.values]

    def to_json(self) -> dict:
        return {"names": list(self.names), "values": self.values.tolist(), "method": self.method, "seed": self.seed}


def scara_grid(n: int = 50, seed: int = DEFAULT_SEED, *, box=scara.UNCERTAIN) -> Grid:
    """The nominal point, the 2^d corners of ``box`` and n - 1 - 2^d seeded Latin-hypercube points."""
    names = tuple(u.name for u in box)
    lo, hi = np.array([u.low for u in box]), np.array([u.high for u in box])
    rows = [np.array([u.nominal for u in box])]
    rows += [np.array(c) for c in itertools.product(*zip(lo, hi))]
    if n < len(rows):
        raise ValueError(f"the SCARA grid needs at least {len(rows)} vertices (nominal + 32 corners), got {n}")
    from scipy.stats import qmc  # not at import: scipy.stats costs every process that imports the machines ~0.6 s

    lhs = qmc.LatinHypercube(d=len(box), seed=seed).random(n - len(rows))
    rows += list(qmc.scale(lhs, lo, hi))
    return Grid(names, np.array(rows), "nominal + 32 corners + Latin hypercube", seed)


def crane_grid(n_m: int = 10, n_M: int = 5, *, box=crane.UNCERTAIN) -> Grid:
    """An n_m (m) x n_M (M) lattice of ``box``, its nominal point and corners first; a nominal
    point off the lattice is one vertex more (the paper's box has it on the lattice)."""
    if n_m < 2 or n_M < 2:
        raise ValueError(f"the crane lattice needs at least 2 x 2 points (its corners), got {n_m} x {n_M}")
    m, M = box
    values = np.array([(a, b) for a in np.linspace(m.low, m.high, n_m) for b in np.linspace(M.low, M.high, n_M)])
    # nominal first, then the corners, as for the SCARA (a study of the first n vertices sees both)
    nominal = np.array([m.nominal, M.nominal])
    first = [nominal] + [np.array(c) for c in itertools.product((m.low, m.high), (M.low, M.high))]
    idx = []
    for point in first:
        k = int(np.argmin(np.abs(values - point).sum(axis=1)))
        if not np.allclose(values[k], point):  # only the nominal point can miss: linspace holds the corners
            values = np.vstack([values, point])
            k = len(values) - 1
        if k not in idx:
            idx.append(k)
    extra = " + the nominal point" if len(values) > n_m * n_M else ""
    values = np.vstack([values[idx], np.delete(values, idx, axis=0)])
    return Grid(("m", "M"), values, f"{n_m} x {n_M} lattice{extra} (nominal, corners first)", None)
