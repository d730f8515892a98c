"""The co-simulation master (docs/design.md, "The closed loops and their wirings"): an SSP
system of FMUs, fixed step.

* Order: a unit whose output reads an input (declared ``dependencies``) comes after the unit
  that feeds that input -- Gauss-Seidel over the feedthrough graph; a cycle in it is an
  algebraic loop and an error naming the units.
* Exchange at a communication point: for each unit in that order, set the inputs whose sources
  are already evaluated, then get its outputs; afterwards set the remaining (non-feedthrough)
  inputs. One vectorised get and normally one set per unit.
* Initialisation: parameters from the SSP's bindings and the caller's overrides, then the same
  exchange inside initialisation mode, so every unit leaves it with consistent inputs.
* Time is ``t0 + k h`` from the integer k; ``n`` steps record ``n + 1`` points.
* Every exit path frees the units and removes the extracted folders.
"""

from __future__ import annotations

import tempfile
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .archive import safe_extract
from .orders import ORDERS
from .ssp import read_system, single_system
from .unit import Unit, UnitError
from .unit3 import open_unit


class AlgebraicLoopError(ValueError):
    """The feedthrough graph has a cycle (the message names the units on it)."""


class SimulationError(RuntimeError):
    """A unit failed during a run; ``result`` holds the points recorded before the failure."""

    def __init__(self, message: str, unit: str | None, time: float | None, result=None):
        super().__init__(message)
        self.unit, self.time, self.result = unit, time, result


def feedthrough_order(names: list[str], edges: set[tuple[str, str]]) -> list[str]:
    """Topological order of ``names`` under ``edges`` (a, b): a before b; stable (Kahn).

    Examples
    --------
    >>> feedthrough_order(["plant", "feedback", "reference"], {("reference", "feedback"), ("plant", "feedback")})
    ['plant', 'reference', 'feedback']
    """
    indegree = {n: 0 for n in names}
    for _, b in edges:
        indegree[b] += 1
    ready = [n for n in names if indegree[n] == 0]
    order = []
    while ready:
        n = ready.pop(0)
        order.append(n)
        for a, b in sorted(edges, key=lambda e: names.index(e[1])):
            if a == n:
                indegree[b] -= 1
                if indegree[b] == 0:
                    ready.append(b)
    if len(order) < len(names):
        stuck = [n for n in names if n not in order]
        raise AlgebraicLoopError(
            "algebraic loop: the feedthrough outputs of units "
            f"{', '.join(repr(n) for n in stuck)} depend on each other in a cycle"
        )
    return order


@dataclass
class _Port:
    """How one unit is fed: which of its inputs come from which buffer slots, early or late."""

    early_vrs: list[int]
    early_src: np.ndarray
    late_vrs: list[int]
    late_src: np.ndarray


class Master:
    """Load an ``.ssp``, instantiate its FMUs and run it.

    Parameters
    ----------
    ssp : str or Path
        The ``.ssp`` archive (SSP 1.0: SystemStructure.ssd, its FMUs and parameter sets) of FMI
        2.0 or 3.0 co-simulation FMUs, or one such ``.fmu`` (a system of one unit, named by its
        model identifier).
    parameters : dict, optional
        ``{unit: {variable: value}}`` applied after the SSP's own parameter sets; for one FMU
        also ``{variable: value}``.
    record : list of str, optional
        ``"unit.variable"`` outputs (or connected inputs) to record, for one FMU ``"variable"``;
        default every output.

    Raises
    ------
    FileNotFoundError
        The .ssp does not exist.
    ValueError
        A malformed archive or SSD, an override naming an unknown unit or variable, an
        algebraic loop (``AlgebraicLoopError``), or an input connected twice.
    UnitError
        An FMU could not be instantiated (its log is in the message).

    Examples
    --------
    With any SSP 1.0 archive of FMI 2.0 co-simulation FMUs::

        with Master("system.ssp", {"plant": {"mass": 2.0}}) as m:
            result = m.run(stop_time=10.0, step_size=1e-3)
    """

    def __init__(self, ssp, parameters: dict | None = None, record: list[str] | None = None):
        self.ssp = Path(ssp)
        self.single: str | None = None  # the unit's name when ``ssp`` is one FMU
        self._stack = ExitStack()
        try:
            self._open(parameters or {}, record)
        except BaseException:
            self._stack.close()
            raise

    def _open(self, parameters, record):
        if not self.ssp.is_file():
            raise FileNotFoundError(f"{self.ssp}: no such file")
        if self.ssp.suffix.lower() == ".fmu":  # one FMU: a system of one unit, no connections
            self.description = desc = single_system(self.ssp)
            self.single = next(iter(desc.components))
        else:
            folder = Path(self._stack.enter_context(tempfile.TemporaryDirectory(prefix="varload_ssp_")))
            safe_extract(self.ssp, folder)
            try:
                self.description = desc = read_system(self.ssp, folder)
            except (ValueError, FileNotFoundError):
                raise
            except Exception as err:  # fmpy's reader raises plain Exception (schema, XML syntax)
                raise ValueError(f"{self.ssp}: {err}") from None
        self.units: dict[str, Unit] = {}
        for name, path in desc.components.items():
            unit = open_unit(path, name)
            self._stack.callback(unit.free)
            self.units[name] = unit
        self._set_parameters(parameters)
        self._wire(desc.connections)
        self.set_record(record)

    def _set_parameters(self, parameters: dict) -> None:
        if self.single is not None and not all(isinstance(v, dict) for v in parameters.values()):
            parameters = {self.single: parameters}  # one FMU: {variable: value} is enough
        for name in parameters:
            if name not in self.units:
                raise ValueError(
                    f"{self.ssp.name}: parameter override for unknown unit {name!r} (units: {', '.join(self.units)})"
                )
        desc = self.description
        self.parameters = {n: {**desc.parameters.get(n, {}), **parameters.get(n, {})} for n in self.units}
        for n, values in self.parameters.items():
            for var in values:
                if var not in self.units[n].variables:
                    raise ValueError(
                        f"{self.ssp.name}: unit {n!r} ({self.units[n].path.name}) has no variable {var!r} to set"
                    )

    def reset(self, parameters: dict | None = None) -> None:
        """Make the same units ready for another run with other parameter overrides.

        fmi2Reset on every unit (allowed after fmi2Error, not after fmi2Fatal) instead of
        unpacking and instantiating them again, which costs far more per unit
        (benchmarks/instantiate_cost.py; the figures are in docs/performance.md).

        Parameters
        ----------
        parameters : dict, optional
            ``{unit: {variable: value}}`` for the next run, replacing the previous overrides.

        Raises
        ------
        ValueError
            An override names an unknown unit or variable.
        UnitError
            A unit refused fmi2Reset (e.g. after fmi2Fatal).
        """
        self._set_parameters(parameters or {})
        for unit in self.units.values():
            unit.reset()
        self.buffer[:] = 0.0

    def _var(self, unit: str, var: str, causality: str):
        v = self.units[unit].variables.get(var)
        if v is None:
            raise ValueError(f"{self.ssp.name}: unit {unit!r} has no variable {var!r}")
        if v.causality != causality:
            raise ValueError(f"{self.ssp.name}: {unit}.{var} is a {v.causality}, not an {causality}")
        return v

    def _wire(self, connections):
        names = list(self.units)
        self.outputs = {n: [v for v in u.md.modelVariables if v.causality == "output"] for n, u in self.units.items()}
        self.slot, offset = {}, 0  # (unit, output name) -> buffer index
        for n in names:
            for v in self.outputs[n]:
                self.slot[(n, v.name)] = offset
                offset += 1
        self.buffer = np.zeros(offset)
        feeds = {}  # (unit, input) -> source slot
        edges = set()
        read_inputs = {n: {d.name for o in u.md.outputs for d in (o.dependencies or [])} for n, u in self.units.items()}
        for src, out, dst, inp in connections:
            self._var(src, out, "output")
            self._var(dst, inp, "input")
            if (dst, inp) in feeds:
                raise ValueError(f"{self.ssp.name}: input {dst}.{inp} is connected twice")
            feeds[(dst, inp)] = self.slot[(src, out)]
            if inp in read_inputs[dst] and src != dst:
                edges.add((src, dst))
            elif inp in read_inputs[dst]:
                raise AlgebraicLoopError(f"algebraic loop: {dst}.{out} feeds its own input {inp}")
        self.order = feedthrough_order(names, edges)
        position = {n: i for i, n in enumerate(self.order)}
        slot_owner = {s: n for (n, _), s in self.slot.items()}
        self.ports = {}
        for n in names:
            early, late = [], []
            for (dst, inp), s in feeds.items():
                if dst == n:
                    vr = self.units[n].variables[inp].valueReference
                    (early if position[slot_owner[s]] < position[n] else late).append((vr, s))
            self.ports[n] = _Port(
                [vr for vr, _ in early],
                np.array([s for _, s in early], dtype=int),
                [vr for vr, _ in late],
                np.array([s for _, s in late], dtype=int),
            )
        self.feeds = feeds

    def set_record(self, record: list[str] | None) -> None:
        """What ``run`` records: ``["unit.variable", ...]`` outputs or connected inputs (None: all
        outputs); for one FMU the plain variable names, as fmpy names them."""
        if record is None:
            record = [v.name if self.single else f"{n}.{v.name}" for n in self.units for v in self.outputs[n]]
        self.columns, slots = [], []
        for name in record:
            unit, var = (self.single, name) if self.single else name.partition(".")[::2]
            if unit not in self.units:
                raise ValueError(f"cannot record {name!r}: no unit {unit!r}")
            if (unit, var) in self.slot:
                slots.append(self.slot[(unit, var)])
            elif (unit, var) in self.feeds:
                slots.append(self.feeds[(unit, var)])
            else:
                raise ValueError(f"cannot record {name!r}: neither an output nor a connected input")
            self.columns.append(name)
        self.record_slots = np.array(slots, dtype=int)
        self._c_kernel = None  # it copies the record slots: made again for the new ones

    # -- running -----------------------------------------------------------------------------
    def _prepare_calls(self):
        if getattr(self, "_read", None) is not None:  # made once: a reset keeps every unit's instance
            return
        self._read, self._write_early, self._write_late = {}, {}, {}
        for n, u in self.units.items():
            outs = self.outputs[n]
            start = self.slot[(n, outs[0].name)] if outs else 0  # a unit's outputs are contiguous
            self._read[n] = (u.reader([v.valueReference for v in outs]) if outs else None, start, len(outs))
            port = self.ports[n]
            self._write_early[n] = u.writer(port.early_vrs) if port.early_vrs else None
            self._write_late[n] = u.writer(port.late_vrs) if port.late_vrs else None

    def exchange(self) -> None:
        """Evaluate the loop at the current communication point (Gauss-Seidel)."""
        buf = self.buffer
        for n in self.order:
            write = self._write_early[n]
            if write is not None:
                write(buf[self.ports[n].early_src])
            read, start, count = self._read[n]
            if count:
                buf[start : start + count] = read()
        for n in self.order:
            write = self._write_late[n]
            if write is not None:
                write(buf[self.ports[n].late_src])

    def sequence(self) -> list[str]:
        """The default order of ``order="sequential"``: units without feedthrough first, then
        the others in feedthrough order (a unit whose outputs read an input steps after the
        units producing it, so it sees their outputs of t + h)."""
        through = {n for n, u in self.units.items() if any(o.dependencies for o in u.md.outputs)}
        return [n for n in self.order if n not in through] + [n for n in self.order if n in through]

    def initialize(self, start_time: float = 0.0, stop_time: float | None = None) -> None:
        self._prepare_calls()
        for u in self.units.values():
            u.setup_experiment(start_time, stop_time)
            u.enter_initialization()
        for n, u in self.units.items():
            if self.parameters[n]:
                u.set(self.parameters[n])
        kernel = self._kernel()
        if kernel is not None:  # the same calls in C: a tenth of the Python loop's 30 us a run
            kernel.exchange()
        else:
            self.exchange()
        for u in self.units.values():
            u.exit_initialization()

    def run(
        self,
        stop_time: float | None = None,
        step_size: float = 1e-3,
        start_time: float = 0.0,
        progress: bool = False,
        order: str = "gauss-seidel",
        sequence: list[str] | None = None,
    ) -> np.ndarray:
        """Initialise and run at the fixed step ``step_size`` on the grid start_time + k h.

        Parameters
        ----------
        stop_time : float, optional
            End of the run (default: the SSD's DefaultExperiment stopTime).
        step_size : float
            Communication step h; (stop_time - start_time) must be a multiple of it.
        start_time : float
            Start of the run.
        progress : bool
            Show a tqdm bar.
        order : {"gauss-seidel", "jacobi", "sequential"}
            "gauss-seidel" (default) resolves feedthrough in dependency order; "jacobi" steps
            every unit on the previous exchange's values, as libcosim does; "sequential" steps
            the units one after the other in ``sequence``, each on the outputs of those before
            it, as fmu-manipulation-toolbox's container does.
        sequence : list of str, optional
            The unit order of "sequential" (default ``self.sequence()``).

        Returns
        -------
        numpy.ndarray
            Structured array (fmpy style): ``time`` and every recorded ``unit.variable``.

        Raises
        ------
        ValueError
            Bad order, sequence, or a stop time that is not a multiple of the step.
        SimulationError
            A unit failed; the message names it, the time and the FMU's log, and ``result``
            holds the points recorded before.
        """
        if order not in ORDERS:
            raise ValueError(f"order {order!r}: expected one of {', '.join(repr(o) for o in ORDERS)}")
        if sequence is None:  # the units and their dependencies do not change: found once
            if getattr(self, "_sequence", None) is None:
                self._sequence = self.sequence()
            sequence = self._sequence
        sequence = list(sequence)
        if sorted(sequence) != sorted(self.units):
            raise ValueError(f"sequence {sequence} must name every unit once ({', '.join(self.units)})")
        stop = self.description.stop_time if stop_time is None else stop_time
        if stop is None:
            raise ValueError(f"{self.ssp.name} has no DefaultExperiment stopTime: give stop_time")
        n = int(round((stop - start_time) / step_size))
        if n < 1 or abs(start_time + n * step_size - stop) > 1e-9 * max(1.0, abs(stop)):
            raise ValueError(f"stop time {stop} - start {start_time} is not a positive multiple of step {step_size}")
        data = np.empty((n + 1, 1 + len(self.columns)))
        data[:, 0] = start_time + step_size * np.arange(n + 1)
        recorded, bar = 0, None  # rows of data that hold a completed exchange
        if progress:
            from tqdm import tqdm

            bar = tqdm(
                total=n, unit="step", desc=self.description.name, leave=False, disable=None, mininterval=0.5
            )  # disable=None: off when stderr is not a terminal
        try:
            self.initialize(start_time, stop)
            if getattr(self, "_steppers", None) is None:  # made once: a reset keeps every unit's instance
                self._steppers = [u.stepper() for u in self.units.values()]
            steps = ORDERS[order](self, self._steppers, sequence)
            steps.start()
            kernel = self._kernel() if steps.uses_kernel else None
            if kernel is not None:  # the same loop in C (cosim/kernel.py)
                recorded = kernel.run(
                    data,
                    start_time,
                    step_size,
                    n,
                    chunk=1000 if bar is not None else None,
                    on_chunk=bar.update if bar is not None else None,
                )
            for k in range(n + 1 if kernel is None else 0):
                t = float(data[k, 0])  # a plain float: it appears in every message
                steps.before_record()
                data[k, 1:] = self.buffer[self.record_slots]
                recorded = k + 1
                if k == n:
                    break
                steps.advance(t, step_size)
                if bar is not None:
                    bar.update()
        except UnitError as err:
            recorded = getattr(err, "recorded", recorded)
            partial = self._result(data[:recorded])  # the failing step's start point included
            raise SimulationError(f"{self.description.name}: {err}", err.unit, err.time, partial) from None
        finally:
            if bar is not None:
                bar.close()
        return self._result(data)

    def _kernel(self):
        """The C Gauss-Seidel loop for these units, or None (then the Python loop runs)."""
        from .kernel import GaussSeidelKernel, library

        if not all(u.kernel_ok for u in self.units.values()):
            return None  # an FMI 3.0 unit: the kernel calls fmi2 functions
        if getattr(self, "_c_kernel", None) is None:  # made once: a reset keeps the instances and slots
            lib = library()
            self._c_kernel = GaussSeidelKernel(self, lib) if lib is not None else None
        return self._c_kernel

    def _result(self, data: np.ndarray) -> np.ndarray:
        dtype = [("time", np.float64)] + [(c, np.float64) for c in self.columns]
        out = np.empty(len(data), dtype=dtype)
        for i, (name, _) in enumerate(dtype):
            out[name] = data[:, i]
        return out

    def close(self) -> None:
        self._stack.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def simulate(ssp, stop_time=None, step_size=1e-3, parameters=None, record=None, progress=False) -> np.ndarray:
    """Load, run and close: the one-call form of ``Master``."""
    with Master(ssp, parameters, record) as master:
        return master.run(stop_time, step_size, progress=progress)
