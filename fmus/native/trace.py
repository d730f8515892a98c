"""Run a pythonfmu unit's own hooks on sympy symbols and record what they compute.

Every FMI variable of the unit becomes a symbol ``v<vr>``, its hidden state ``x<i>``, the time
``t``. Inside ``ops.trace()`` the unit's ``configure``, ``start``, ``compute_outputs`` and
``step`` run unchanged on those symbols: the guards they pass through are recorded, and the
four calls that have a C counterpart in the runtime (``substeps``, ``rk4``,
``controllers.linear.matrix_exponential`` and ``controllers.linear.affine``) are recorded as
``Call`` events instead of being evaluated. The result, one ``Section`` per hook, is what ``codegen`` prints as C.
"""

from __future__ import annotations

import contextlib
import itertools
import re
from dataclasses import dataclass, field

import numpy as np
import sympy

from varload.controllers import linear
from varload.plants import ops


@dataclass(frozen=True)
class View:
    """An operand of ``affine`` the C reads in place: ``where`` ("V", "cache" or "state") from
    ``start``, rows ``stride`` apart (a matrix; 1 for a vector)."""

    where: str
    start: int
    stride: int


@dataclass
class Call:
    """A call of the C runtime: ``kind`` is "substeps", "rk4", "expm" or "affine"."""

    kind: str
    inputs: list
    outputs: list
    rhs: Section | None = None  # rk4: the traced x' = f(x) on the stage symbols s<i>
    cached: bool = False  # expm of parameters and h only: computed once per h
    offset: int = 0  # cached: where its result starts in m->cache
    shape: tuple = ()  # affine: (p, n, m) of y = A x + B u
    views: tuple = ()  # affine: per operand A, x, B, u a View, or None (its entries are in inputs)
    transposed: tuple = ()  # affine on a cached expm: A' and B' in its transposed copy (Views, rows = columns)


@dataclass
class Section:
    """What one hook does, in order: guards and calls (``events``), then its results."""

    events: list = field(default_factory=list)
    assignments: list = field(default_factory=list)  # (target, expression)


@dataclass
class Traced:
    """A unit traced: its sections, and how many states and cached doubles it needs."""

    configure: dict  # enumeration value (or None) -> Section
    start: Section
    outputs: dict  # (enumeration value, initialized) -> Section
    step: Section | None
    n_states: int
    enumeration: tuple | None  # (vr, name, {value: text}) of an enumerated parameter, if any
    cache_size: int = 0
    derivatives: Section | None = None  # Model Exchange: x' at the state x<i>, inputs and t (with the step's guards)
    event_times: dict = field(default_factory=dict)  # enumeration value (or None) -> [time expressions]


def _symbols(slave, variables) -> dict:
    """Give every declared variable of ``slave`` its symbol; return vr -> Declared."""
    by_vr = {}
    arrays = {}
    for vr, d in variables:
        by_vr[vr] = d
        sym = sympy.Symbol(f"v{vr}", real=True)
        if d.index is None:
            setattr(slave, d.attr, sym)
        else:
            arr = arrays.setdefault(d.attr, np.empty(np.asarray(getattr(slave, d.attr)).shape, dtype=object))
            arr[d.index] = sym if d.causality != "output" else None
    for attr, arr in arrays.items():
        setattr(slave, attr, arr)
    return by_vr


class _Recorder:
    """The patched runtime calls; appends ``Call`` events to the active ``ops.trace`` list."""

    def __init__(self, parameters: set):
        self.parameters = parameters  # symbols that stay fixed between steps (parameters, h)
        self.count = itertools.count()
        self.cache_size = 0
        self.cached_at = {}  # name of a cached expm's output symbol -> its index in m->cache
        self.cached_expms = []  # (offset, n) of each cached n x n expm; its transpose follows it

    def substeps(self, h, max_substep):
        n = sympy.Symbol("n_sub", integer=True)
        ops._recording.append(Call("substeps", [h, max_substep], [n]))
        return n

    def rk4(self, f, x, h, n):
        stage = np.array([sympy.Symbol(f"s{i}", real=True) for i in range(len(x))], dtype=object)
        rhs = Section()
        with ops.trace() as events:
            dx = f(stage)
        rhs.events = events
        rhs.assignments = [(f"dx[{i}]", sympy.sympify(e)) for i, e in enumerate(dx)]
        out = [sympy.Symbol(f"xn{i}", real=True) for i in range(len(x))]
        ops._recording.append(Call("rk4", [*map(sympy.sympify, x), h, n], out, rhs=rhs))
        return np.array(out, dtype=object)

    def expm(self, M):
        M = np.asarray(M, dtype=object)
        k = next(self.count)
        inputs = [sympy.sympify(v) for v in M.reshape(-1)]
        free = set().union(*(e.free_symbols for e in inputs))
        cached = free <= self.parameters
        out = [sympy.Symbol(f"E{k}_{i}", real=True) for i in range(M.size)]
        call = Call("expm", inputs, out, cached=cached)
        if cached:  # its entries, then its transpose (what an affine product reads column by column)
            call.offset = self.cache_size
            self.cache_size += 2 * M.size
            self.cached_at.update({s.name: call.offset + i for i, s in enumerate(out)})
            self.cached_expms.append((call.offset, M.shape[0]))
        ops._recording.append(call)
        return np.array(out, dtype=object).reshape(M.shape)

    def _place(self, e):
        """(where, index) of a symbol the C holds in place (a variable, the state, a cached
        matrix exponential's entry), else None."""
        name = getattr(e, "name", None)
        if name is None:
            return None
        if name in self.cached_at:
            return "cache", self.cached_at[name]
        for where, pattern in PLACES:
            if match := pattern.fullmatch(name):
                return where, int(match.group(1))
        return None

    def _view(self, operand) -> View | None:
        """How the C reads ``operand`` in place (one place, each row consecutive, rows a fixed
        stride apart), or None when its entries must be computed into a temporary."""
        M = np.atleast_2d(operand)
        places = [self._place(e) for e in M.flat]
        if M.size == 0 or None in places or len({w for w, _ in places}) != 1:
            return None
        at = np.array([i for _, i in places]).reshape(M.shape)
        start = int(at[0, 0])
        stride = int(at[1, 0]) - start if M.shape[0] > 1 else M.shape[1]
        expected = start + stride * np.arange(M.shape[0])[:, None] + np.arange(M.shape[1])[None, :]
        return View(places[0][0], start, stride) if np.array_equal(at, expected) else None

    def affine(self, A, x, B, u):
        A, B = (np.asarray(M, dtype=object) for M in (A, B))
        x, u = (np.asarray(v, dtype=object).reshape(-1) for v in (x, u))
        k = next(self.count)
        views = tuple(self._view(op) for op in (A, x, B, u))
        inputs = [sympy.sympify(e) for op, view in zip((A, x, B, u), views) if view is None for e in op.reshape(-1)]
        out = [sympy.Symbol(f"F{k}_{i}", real=True) for i in range(A.shape[0])]
        call = Call("affine", inputs, out, shape=(A.shape[0], A.shape[1], B.shape[1]), views=views)
        call.transposed = self._transposed(views[0], views[2])
        ops._recording.append(call)
        return np.array(out, dtype=object)

    def _transposed(self, A: View | None, B: View | None) -> tuple:
        """(A', B') as Views into the transposed copy of the cached expm that A and B are blocks of
        (A'[j * n + i] = A[i][j]), or () when they are not both blocks of one."""
        for offset, n in self.cached_expms:
            inside = [v for v in (A, B) if v and v.where == "cache" and v.stride == n and 0 <= v.start - offset < n * n]
            if len(inside) == 2:
                r0, c0 = divmod(A.start - offset, n)
                r1, c1 = divmod(B.start - offset, n)
                return View("cache", offset + n * n + c0 * n + r0, n), View("cache", offset + n * n + c1 * n + r1, n)
        return ()


PLACES = (("V", re.compile(r"v(\d+)")), ("state", re.compile(r"x(\d+)")))  # symbol -> where the C holds it


@contextlib.contextmanager
def _patched(module, recorder: _Recorder):
    saved = {name: getattr(module, name) for name in ("rk4", "substeps") if hasattr(module, name)}
    saved_linear = linear.matrix_exponential, linear.affine
    for name in saved:
        setattr(module, name, getattr(recorder, name))
    linear.matrix_exponential, linear.affine = recorder.expm, recorder.affine
    try:
        yield
    finally:
        for name, fn in saved.items():
            setattr(module, name, fn)
        linear.matrix_exponential, linear.affine = saved_linear


def _section(run, outputs=None) -> Section:
    with ops.trace() as events:
        run()
    section = Section(events=events)
    if outputs is not None:
        section.assignments = outputs()
    return section


def trace_unit(slave, variables, module) -> Traced:
    """Trace ``slave`` (a constructed VarloadSlave) whose variables are ``[(vr, Declared)]``.

    ``module`` is the unit's module (its ``rk4``/``substeps`` names are patched while tracing).
    An enumerated parameter (``slave.enumerations = {"kind": {0: "step", ...}}``) is traced
    once per value: the C switches on it.
    """
    by_vr = _symbols(slave, variables)
    if len(slave.hidden_state) > 1:
        raise ValueError(
            f"{type(slave).__name__}: the native runtime holds one hidden state array, not {slave.hidden_state}"
        )
    state_attr = slave.hidden_state[0] if slave.hidden_state else None
    n_states = len(getattr(slave, state_attr)) if state_attr else 0
    state = np.array([sympy.Symbol(f"x{i}", real=True) for i in range(n_states)], dtype=object)
    fixed = {sympy.Symbol(f"v{vr}", real=True) for vr, d in by_vr.items() if d.causality == "parameter"}
    recorder = _Recorder(fixed | {sympy.Symbol("h", real=True)})
    outputs = [(vr, d) for vr, d in by_vr.items() if d.causality == "output"]

    def read_outputs():
        return [(f"V[{vr}]", sympy.sympify(getattr(slave, d.attr)[d.index])) for vr, d in outputs]

    enumerations = getattr(slave, "enumerations", {})
    enum = None
    values = [None]
    if enumerations:
        ((name, labels),) = enumerations.items()
        enum_vr = next(vr for vr, d in by_vr.items() if d.name == name)
        enum, values = (enum_vr, name, labels), list(labels)
    configure, outs, times = {}, {}, {}
    start = step = derivatives = None
    with _patched(module, recorder):
        for value in values:
            if enum is not None:
                setattr(slave, enum[1], value)
            slave.time = sympy.Symbol("t", real=True)
            configure[value] = _section(slave.configure)
            times[value] = [sympy.sympify(b) for b in slave.event_times()]
            for initialized in (True, False):
                slave.initialized = initialized
                if state_attr:
                    setattr(slave, state_attr, state.copy())
                for _, d in outputs:
                    getattr(slave, d.attr)[d.index] = None
                outs[(value, initialized)] = _section(slave.compute_outputs, read_outputs)
            if start is None:
                start = _section(
                    slave.start,
                    lambda: (
                        [(f"m->s.x[{i}]", sympy.sympify(v)) for i, v in enumerate(getattr(slave, state_attr))]
                        if state_attr
                        else []
                    ),
                )
                if state_attr:
                    setattr(slave, state_attr, state.copy())
                    slave.initialized = True
                    derivatives = _derivatives(slave, n_states)
                    setattr(slave, state_attr, state.copy())
                    step = _section(
                        lambda: slave.step(sympy.Symbol("t", real=True), sympy.Symbol("h", real=True)),
                        lambda: [(f"x_new[{i}]", sympy.sympify(v)) for i, v in enumerate(getattr(slave, state_attr))],
                    )
    return Traced(configure, start, outs, step, n_states, enum, recorder.cache_size, derivatives, times)


def _derivatives(slave, n_states: int) -> Section:
    """``slave.derivatives()`` at the state symbols: its guards, calls and ``dx[i]`` results."""
    result = []
    with ops.trace() as events:
        result = list(slave.derivatives())
    if len(result) != n_states:
        raise ValueError(f"{type(slave).__name__}.derivatives() gave {len(result)} values for {n_states} states")
    return Section(events=events, assignments=[(f"dx[{i}]", sympy.sympify(e)) for i, e in enumerate(result)])
