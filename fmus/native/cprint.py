"""The C printer of the generated model.c (sympy's C99 printer, the trace's symbols named as the
runtime holds them) and what the RK4 stage function computes once a step instead of at every
stage (``Hoist``). Both keep the C bit for bit what the unhoisted C computes
(``tests/test_native_once.py``).
"""

from __future__ import annotations

import sympy
from sympy.printing.c import C99CodePrinter

from .trace import Call, Section


class Printer(C99CodePrinter):
    """C99 with the trace's symbols named as the runtime holds them; with ``hoist``, every
    subexpression it finds invariant is printed as the slot that holds its value."""

    def __init__(self, names: dict, hoist: Hoist | None = None):
        # no M_PI / M_SQRT2 (not C99: -std=c99 would not build them) and no declarations of pi
        # or E before the expression: a constant is printed inline, as its double
        super().__init__({"precision": 17, "inline": True})
        self.math_macros = {}
        self.names = names
        self.hoist = hoist

    def _print(self, expr, **kwargs):
        # looked up before the printer takes a node apart, so a slot holds exactly what the
        # node's own C would compute: the C stays bit for bit the same
        if self.hoist is not None and isinstance(expr, sympy.Expr) and not expr.is_Atom and self.hoist.invariant(expr):
            return self.hoist.slot(expr)
        return super()._print(expr, **kwargs)

    def _print_Pow(self, expr):
        # sympy prints b**-1.0 (a Float exponent, kept as a factor) as 1.0/b unparenthesised:
        # in x*1.0/b C would divide x*1.0, not multiply by 1/b as Python does (and a slot would)
        text = super()._print_Pow(expr)
        return f"({text})" if text.startswith("1.0/") and not expr.exp.is_Rational else text

    def _print_Min(self, expr):
        # fmin/fmax may return either zero of fmin(-0, +0), and GCC swaps their operands by
        # context: no bit-stable C for them here, so a unit that needs them must add one
        raise NotImplementedError(f"codegen: no bit-stable C for {expr.func.__name__}: {expr}")

    _print_Max = _print_Min

    def _print_Symbol(self, expr):
        name = expr.name
        if name in self.names:
            return self.names[name]
        if name[0] == "v" and name[1:].isdigit():
            return f"V[{name[1:]}]"
        return name


class Hoist:
    """What the RK4 stage function (``model_rhs``) computes that is the same at every stage of
    a step: subexpressions free of the stage state (parameters, inputs held over the step).
    ``model_rhs`` reads them from ``m->rhs_ctx``; the step computes them once, before ``vl_rk4``
    (the crane feedback's sin and cos of the held rope angle: 40 calls a step, now one). They
    are computed before the stage function's guards: with the floating-point exceptions masked,
    as C starts, a value a guard would have refused is an inf or NaN nobody reads."""

    def __init__(self, stage: set, section: Section):
        # the stage symbols, the outputs of the stage's own calls, then every temporary that
        # depends on them
        self.variant = set(stage).union(*(ev.outputs for ev in section.events if isinstance(ev, Call)))
        self.temps: list = []  # invariant temporaries (symbol, value), in the order cse made them
        self.nodes: dict = {}  # invariant subexpression -> its slot in rhs_ctx

    def split(self, temps: list) -> list:
        """The temporaries that vary from stage to stage; the others are kept as invariant."""
        varying = []
        for s, value in temps:
            if value.free_symbols & self.variant:
                self.variant.add(s)
                varying.append((s, value))
            else:
                self.temps.append((s, value))
        return varying

    def invariant(self, expr) -> bool:
        return not (expr.free_symbols & self.variant)

    def slot(self, expr) -> str:
        k = self.nodes.setdefault(expr, len(self.temps) + len(self.nodes))
        return f"m->rhs_ctx[{k}]"

    def names(self) -> dict:
        """How ``model_rhs`` names the invariant temporaries."""
        return {s.name: f"m->rhs_ctx[{k}]" for k, (s, _) in enumerate(self.temps)}

    def setup(self) -> list[str]:
        """The step's C that fills ``rhs_ctx`` (inside braces: its temporaries are the stage
        function's, renamed so they cannot meet the step's own)."""
        if not self.temps and not self.nodes:
            return []
        renamed = {s.name: f"r{s.name[1:]}" for s, _ in self.temps}
        printer = Printer(renamed)
        lines = [f"double rhs_ctx[{len(self.temps) + len(self.nodes)}];", "{"]
        for k, (s, value) in enumerate(self.temps):
            lines += [
                f"    const double {renamed[s.name]} = {printer.doprint(value)};",
                f"    rhs_ctx[{k}] = {renamed[s.name]};",
            ]
        lines += [f"    rhs_ctx[{k}] = {printer.doprint(e)};" for e, k in self.nodes.items()]
        return [*lines, "}", "m->rhs_ctx = rhs_ctx; /* alive until the step returns */"]
