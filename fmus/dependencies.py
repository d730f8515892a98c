"""The exact InitialUnknowns dependencies of a unit: what each output's initial value reads.

The unit's own ``configure`` and ``compute_outputs`` (before initialisation: from the start
parameters) run on symbols (``fmus.native.trace``, the trace the native build prints as C): the
free symbols of each traced output are the variables it depends on. A runtime call's results
(a matrix exponential, ``A x + B u``) depend on all of its operands; an enumerated parameter
(the reference's kind) on which the C switches is a dependency of every output. Build time
only (sympy).
"""

from __future__ import annotations

import re
import sys

import sympy

VARIABLE = re.compile(r"v(\d+)")


def _results(call, by_name: dict, cached: dict) -> list[set[int]]:
    """Per result of a runtime call, the value references it depends on: y_i = (A x + B u)_i
    reads row i of A and B and all of x and u; every entry of a matrix exponential all of its
    operand."""
    if call.kind != "affine":
        deps = set().union(*(_free(e, by_name) for e in call.inputs))
        return [deps] * len(call.outputs)
    p, n, q = call.shape
    given = iter(call.inputs)  # the operands without a view, entry by entry, in the order A, x, B, u
    rows = []  # per operand: its entries' dependencies, row by row
    for view, (nrows, ncols) in zip(call.views, ((p, n), (1, n), (p, q), (1, q))):
        entries = []
        for i in range(nrows):
            row = []
            for j in range(ncols):
                if view is None:
                    row.append(_free(next(given), by_name))
                elif view.where == "V":
                    row.append({view.start + view.stride * i + j})
                elif view.where == "cache":
                    row.append(cached[view.start + view.stride * i + j])
                else:  # the hidden state: set by start() from parameters, not traced here
                    raise ValueError("an initial output reads the hidden state")
            entries.append(set().union(*row))
        rows.append(entries)
    (A, x, B, u) = rows
    return [A[i] | x[0] | B[i] | u[0] for i in range(p)]


def _free(expr, by_name: dict) -> set[int]:
    deps = set()
    for s in sympy.sympify(expr).free_symbols:
        if match := VARIABLE.fullmatch(s.name):
            deps.add(int(match.group(1)))
        elif s.name in by_name:
            deps |= by_name[s.name]
        elif s.name != "t":  # time is the independent variable, not a known of the modelDescription
            raise ValueError(f"an initial output reads {s.name}, which is not a variable")
    return deps


def initial_dependencies(cls, resources: str | None) -> dict[str, set[str]]:
    """{output name: names of the parameters and inputs its initial value depends on}.

    Parameters
    ----------
    cls : type
        The VarloadSlave subclass (a fresh instance of it is traced).
    resources : str or None
        Its resources folder (the sized units read unit_config.json there).
    """
    from .native.trace import Call, trace_unit

    slave = cls(instance_name="dependencies", resources=resources)
    names = {vr: var.name for vr, var in slave.vars.items()}
    declared = [(vr, slave.declared[names[vr]]) for vr in sorted(names)]
    traced = trace_unit(slave, declared, sys.modules[cls.__module__])
    enum = {traced.enumeration[0]} if traced.enumeration else set()
    out: dict[str, set[int]] = {}
    for value, configure in traced.configure.items():
        by_name: dict[str, set[int]] = {}
        cached: dict[int, set[int]] = {}
        section = traced.outputs[(value, False)]
        for ev in [*configure.events, *section.events]:
            if isinstance(ev, Call):
                results = _results(ev, by_name, cached)
                by_name.update({s.name: deps for s, deps in zip(ev.outputs, results)})
                if ev.cached:
                    cached.update({ev.offset + i: deps for i, deps in enumerate(results)})
        for target, expr in section.assignments:
            vr = int(target[2:-1])  # "V[<vr>]"
            out.setdefault(names[vr], set()).update(_free(expr, by_name) | enum)
    return {name: {names[vr] for vr in deps} for name, deps in out.items()}
