"""The study's vertices and their runs: one sampler of the uncertainty box and one builder of
the batch's run specifications, for the main job and the robustness map alike.

A vertex is a parameters object of the machine (``machines.Machine.params``); its run sets the
plant there, the wiring's parameters, one RK4 substep per communication step and any further
overrides, and records the vertex's values (and whatever the caller adds) as its metadata.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from varload.cosim.batch import RunSpec
from varload.cosim.sampling import sample_box
from varload.machines import Machine, resolve

from .systems import substep_overrides, vertex_parameters

METHODS = ("sobol", "lhs", "random")
UNSEEN_SEED = 14  # the main job's unseen vertices: a Sobol set with its own seed, none on the design grid


def sample(system: str | Machine, n: int, method: str = "sobol", seed: int = 0) -> tuple[tuple[str, ...], np.ndarray]:
    """n points of the uncertainty box of Tables 1-2, or of a machine file's (``system`` a
    Machine): names, values of shape (n, parameters).

    Examples
    --------
    >>> names, values = sample("crane", 4, seed=1)
    >>> names, values.shape, bool((values[:, 0] >= 1.0).all() and (values[:, 0] <= 1.6).all())
    (('m', 'M'), (4, 2), True)
    """
    if n < 1:
        raise ValueError(f"--vertices {n}: need at least 1")
    if method not in METHODS:
        raise ValueError(f"--method {method!r}: expected one of {METHODS}")
    machine = resolve(system)
    lo, hi = machine.bounds
    return tuple(u.name for u in machine.uncertain), sample_box(lo, hi, n, method, seed)


def study_vertices(system: str | Machine, n: int, which: str = "grid"):
    """(names, parameter objects): the design grid's first n vertices (``grid``), the nominal
    one (``nominal``) or n unseen Sobol vertices (``unseen``, seed UNSEEN_SEED) of the machine."""
    machine = resolve(system)
    grid = machine.grid()
    if which == "grid":
        return grid.names, grid.params(machine.base())[:n]
    if which == "nominal":
        return grid.names, grid.params(machine.base())[:1]
    _, values = sample(machine, n, "sobol", UNSEEN_SEED)
    return grid.names, [machine.at(grid.names, row) for row in values]


def run_specs(
    ssp: str,
    vertices,
    *,
    step: float,
    wiring: dict | None = None,
    extra=(),
    meta: Callable[[object], dict] = lambda p: {},
    key: str = "v{:03d}",
) -> list[RunSpec]:
    """One ``RunSpec`` per vertex (a parameters object) of the SSP system ``ssp``.

    Parameters
    ----------
    ssp : str
        The SSP system's name (``study.systems.SYSTEMS``).
    vertices : sequence of parameters objects
        The plant's parameters per run.
    step : float
        The communication step: one RK4 substep per step in every unit that integrates.
    wiring : dict, optional
        unit -> {variable: value} of the pre-filter wiring (``study.systems.WIRINGS``).
    extra : sequence of (unit, variable, value)
        Further overrides (e.g. K disabled).
    meta : callable
        parameters object -> the run's metadata (what ``--resume`` compares).
    key : str
        The runs' keys, formatted with the vertex's index.
    """
    specs = []
    for i, p in enumerate(vertices):
        over = {u: dict(v) for u, v in (wiring or {}).items()}
        for unit, var, value in extra:
            over.setdefault(unit, {})[var] = value
        # one RK4 substep per communication step: the sampled controller, not RK4, limits accuracy
        for unit, values in substep_overrides(ssp, step).items():
            over.setdefault(unit, {}).update(values)
        for u, v in vertex_parameters(ssp, p).items():
            over.setdefault(u, {}).update(v)
        specs.append(RunSpec(key.format(i), over, meta(p)))
    return specs
