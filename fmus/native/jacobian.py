"""Model Exchange from a traced unit: directional derivatives, dependencies, event indicators.

A traced section (``trace.Section``) computes its results from the variables ``v<vr>``, the
state ``x<i>``, the time ``t`` and the results of runtime calls. Its directional derivative
(forward mode) is another section: every result ``e`` becomes ``sum_s de/ds * ds`` over the
knowns ``s`` (states and inputs), differentiated by sympy, and a call ``F = A x + B u`` whose
A and B read no known becomes ``dF = A dx + B du``, the same runtime call on the seeds. The
seeds are ``dx<i>`` (printed ``dX[i]``) and ``dv<vr>`` (``dV[vr]``). Build time only (sympy).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import sympy

from varload.plants.ops import Guard

from .trace import Call, Section, View

KNOWN = re.compile(r"(v|x)(\d+)")
INDICATOR_TESTS = ("> 0", "finite > 0", ">= 0", "finite >= 0")  # a sign that can cross zero


def seed(symbol: sympy.Symbol) -> sympy.Symbol:
    """The seed of a known: ``dx3`` for ``x3``, ``dv12`` for ``v12``."""
    return sympy.Symbol(f"d{symbol.name}", real=True)


def _operands(call: Call) -> list:
    """The operands A, x, B, u of an affine call: per operand its View, or its entries."""
    p, n, q = call.shape
    given = iter(call.inputs)
    out = []
    for view, size in zip(call.views, (p * n, n, p * q, q)):
        out.append(view if view is not None else [next(given) for _ in range(size)])
    return out


def _reads_known(operand, rows: int, cols: int, derived: dict) -> bool:
    """Does a matrix operand (a View, or its entries) read a known or a result that does?"""
    if isinstance(operand, View):
        if operand.where == "V":
            names = {s.name for s in derived}
            return any(f"v{operand.start + operand.stride * i + j}" in names for i in range(rows) for j in range(cols))
        return operand.where == "state"
    return any(sympy.sympify(e).free_symbols & set(derived) for e in operand)


def directional(section: Section, knowns: set, rename) -> Section:
    """The directional derivative of ``section`` for seeds on ``knowns`` (state and input symbols).

    Guards are dropped (the section itself checks them); ``rename(target)`` names each result's
    derivative (e.g. ``V[14]`` -> ``dY[14]``). Raises NotImplementedError for a call whose
    derivative is not itself a runtime call (a matrix exponential of a known, A or B of an
    affine call reading a known).
    """
    d: dict = {s: seed(s) for s in knowns}  # symbol -> its directional derivative
    events = []
    for ev in section.events:
        if isinstance(ev, Guard):
            continue
        events.append(ev)
        if ev.kind == "affine":
            A, x, B, u = _operands(ev)
            p, n, q = ev.shape
            if _reads_known(A, p, n, d) or _reads_known(B, p, q, d):
                raise NotImplementedError("A x + B u with A or B depending on a state or input")
            k = ev.outputs[0].name.split("_")[0]
            views, inputs = [], []
            for operand, is_matrix in ((A, True), (x, False), (B, True), (u, False)):
                if is_matrix:
                    views.append(operand if isinstance(operand, View) else None)
                    inputs += [] if isinstance(operand, View) else list(operand)
                elif isinstance(operand, View):  # the seeds in the same layout
                    views.append(
                        View({"state": "dX", "V": "dV"}[operand.where], operand.start, operand.stride)
                        if operand.where in ("state", "V")
                        else None
                    )
                    if operand.where == "cache":
                        raise NotImplementedError("an affine operand in the step cache")
                else:
                    views.append(None)
                    inputs += [_total(sympy.sympify(e), d) for e in operand]
            out = [sympy.Symbol(f"d{k}_{i}", real=True) for i in range(len(ev.outputs))]
            events.append(Call("affine", inputs, out, shape=ev.shape, views=tuple(views)))
            d.update(dict(zip(ev.outputs, out)))
        elif ev.kind == "expm":
            if any(sympy.sympify(e).free_symbols & set(d) for e in ev.inputs):
                raise NotImplementedError("a matrix exponential of a state or input")
        else:
            raise NotImplementedError(f"the derivative of a {ev.kind} call")
    return Section(events=events, assignments=[(rename(t), _total(e, d)) for t, e in section.assignments])


def _total(e, d: dict):
    """sum_s de/ds * d[s] over the symbols of ``e`` that have a derivative."""
    e = sympy.sympify(e)
    return sympy.Add(*(sympy.diff(e, s) * d[s] for s in e.free_symbols if s in d))


def expanded(section: Section) -> list:
    """(target, expression) of every result with the affine calls written out as sums, so that
    its partial derivatives are plain sympy (dependencies and their kinds; not for the C)."""
    sub: dict = {}
    for ev in section.events:
        if isinstance(ev, Call) and ev.kind == "affine":
            p, n, q = ev.shape
            ops = []
            for operand, (rows, cols) in zip(_operands(ev), ((p, n), (1, n), (p, q), (1, q))):
                if isinstance(operand, View):
                    name = {"V": "v", "state": "x", "cache": "cache_"}[operand.where]
                    entries = [
                        sympy.Symbol(f"{name}{operand.start + operand.stride * i + j}", real=True)
                        for i in range(rows)
                        for j in range(cols)
                    ]
                else:
                    entries = [sympy.sympify(e).xreplace(sub) for e in operand]
                ops.append(sympy.Matrix(rows, cols, entries))
            A, x, B, u = ops
            y = A * x.T + B * u.T
            sub.update({s: y[i] for i, s in enumerate(ev.outputs)})
    return [(t, sympy.sympify(e).xreplace(sub)) for t, e in section.assignments]


@dataclass(frozen=True)
class Dependency:
    """An unknown's dependence on a known: its name (``x3``, ``v12``) and FMI's dependenciesKind."""

    known: str
    kind: str


def dependencies(expr, knowns: set, tunable: set, zero: set) -> list[Dependency]:
    """The knowns ``expr`` depends on, each with FMI's dependenciesKind: "constant", "fixed" or
    "tunable" when the partial derivative is a number or reads only such parameters (linear
    in that known), else "dependent". ``zero``: parameter symbols the unit requires to be 0."""
    expr = sympy.sympify(expr).xreplace({s: 0 for s in zero})
    out = []
    for s in sorted(expr.free_symbols & knowns, key=_order):
        partial = sympy.diff(expr, s)
        if partial == 0:
            continue
        free = partial.free_symbols
        if free & (knowns | {sympy.Symbol("t", real=True)}) or any(not KNOWN.fullmatch(f.name) for f in free):
            kind = "dependent"
        elif not free:
            kind = "constant"
        else:
            kind = "tunable" if free & tunable else "fixed"
        out.append(Dependency(s.name, kind))
    return out


def _order(s):
    m = KNOWN.fullmatch(s.name)
    return (m.group(1), int(m.group(2))) if m else ("~", s.name)


def indicators(sections: list[Section], knowns: set) -> list[Guard]:
    """The sections' guards that can change sign as the state, inputs or time move: the event
    indicators of Model Exchange (each guard once, in order)."""
    moving = knowns | {sympy.Symbol("t", real=True)}
    seen, out = set(), []
    for section in sections:
        for ev in section.events:
            if isinstance(ev, Guard) and ev.test in INDICATOR_TESTS:
                value = sympy.sympify(ev.value)
                key = (ev.test, sympy.srepr(value), ev.message)
                if value.free_symbols & moving and key not in seen:
                    seen.add(key)
                    out.append(ev)
    return out
