"""Print a traced unit (``trace.Traced``) as the C of its model.c, with sympy's C99 printer.

Each hook becomes one C function. Common subexpressions are shared (``sympy.cse``) and each
temporary is computed just before the first guard, call or result that needs it, so the C
checks its guards in the order the Python raised them.
"""

from __future__ import annotations

import re

import sympy

from varload.plants.ops import Guard

from .cprint import Hoist, Printer
from .trace import Call, Section, Traced

TESTS = {
    "> 0": "{v} > 0.0",
    ">= 0": "{v} >= 0.0",
    "finite > 0": "isfinite({v}) && {v} > 0.0",
    "finite >= 0": "isfinite({v}) && {v} >= 0.0",
    "finite": "isfinite({v})",
    "== 0": "{v} == 0.0",
}


def _c_string(text: str) -> str:
    return text.replace("\\", "\\\\").replace('"', '\\"').replace("%", "%%").replace("\n", " ")


class _Emitter:
    def __init__(self, section: Section, names: dict, indent: str = "    ", hoist: Hoist | None = None):
        self.section, self.names, self.indent = section, dict(names), indent
        self.hoist = hoist
        exprs = []
        for ev in section.events:
            if isinstance(ev, Guard):
                exprs += [sympy.sympify(ev.value), *map(sympy.sympify, ev.args)]
            else:
                exprs += list(ev.inputs)
        exprs += [e for _, e in section.assignments]
        self.temps, reduced = sympy.cse(exprs, symbols=sympy.numbered_symbols("c"), order="none")
        if hoist is not None:
            self.temps = hoist.split(self.temps)
            self.names.update(hoist.names())
        self.reduced = iter(reduced)
        self.pending = dict(self.temps)
        self.order = {s: i for i, (s, _) in enumerate(self.temps)}
        self.lines: list[str] = []
        self.earlier: list = []  # the uncached matrix exponentials of this section so far

    def expr(self) -> str:
        """C of the next reduced expression (cse keeps the order they were collected in), its
        temporaries emitted first."""
        e = next(self.reduced)
        self._need(e)
        return Printer(self.names, self.hoist).doprint(e)

    def _need(self, e):
        for s in sorted(e.free_symbols & set(self.pending), key=self.order.get):
            if s in self.pending:
                value = self.pending.pop(s)
                self._need(value)
                self.lines.append(f"{self.indent}const double {s} = {Printer(self.names, self.hoist).doprint(value)};")

    def _runs(self):
        """The events, with runs of one check over consecutive variables (a matrix's entries,
        ``LinearFilter``) folded into ("loop", first vr, last vr, guard)."""
        events, out = self.section.events, []
        i = 0
        while i < len(events):
            ev, j = events[i], i + 1
            vr = _vr(ev)
            if vr is not None:
                while (
                    j < len(events)
                    and _vr(events[j]) == vr + (j - i)
                    and (events[j].test, events[j].message) == (ev.test, ev.message)
                ):
                    j += 1
            out.append(("loop", vr, vr + j - i - 1, ev) if j - i > 1 else ev)
            i = j
        return out

    def emit(self, call_code) -> list[str]:
        for ev in self._runs():
            if isinstance(ev, tuple):
                _, first, last, guard = ev
                for _ in range(last - first + 1):
                    next(self.reduced)
                cond = TESTS[guard.test].format(v="V[k]")
                self.lines.append(
                    f"{self.indent}for (int k = {first}; k <= {last}; k++) if (!({cond})) "
                    f'return vl_error(m, "{_c_string(guard.message)}");'
                )
            elif isinstance(ev, Guard):
                value = self.expr()
                args = [self.expr() for _ in ev.args]
                cond = TESTS[ev.test].format(v=f"({value})")
                fmt = _c_string(ev.message).replace("{}", "%s")
                bufs = "".join(f" char b{i}[32];" for i in range(len(args)))
                reprs = "".join(f", vl_repr({a}, b{i})" for i, a in enumerate(args))
                self.lines.append(f'{self.indent}if (!({cond})) {{{bufs} return vl_error(m, "{fmt}"{reprs}); }}')
            else:
                inputs = [self.expr() for _ in ev.inputs]
                self.lines += [self.indent + line for line in call_code(ev, inputs, self.names, self.earlier)]
        for target, _ in self.section.assignments:
            self.lines.append(f"{self.indent}{target} = {self.expr()};")
        return self.lines


_SCALED = re.compile(r"^(h\*)?V\[(\d+)\]$")


def _fill(array: str, values: list[str]) -> list[str]:
    """``array[i] = values[i]``, with runs of zeros and of h*V[k], k consecutive, as loops (the
    pre-filter's [[A, B], [0, 0]] h has thousands of entries)."""
    lines, i = [], 0
    while i < len(values):
        j, m = i + 1, _SCALED.match(values[i])
        if values[i] in ("0", "0.0"):
            while j < len(values) and values[j] in ("0", "0.0"):
                j += 1
            body = "0.0"
        elif m:
            while (
                j < len(values)
                and (mj := _SCALED.match(values[j]))
                and mj.group(1) == m.group(1)
                and int(mj.group(2)) == int(m.group(2)) + j - i
            ):
                j += 1
            body = f"{m.group(1) or ''}V[{m.group(2)} + k]"
        if j - i > 2:
            lines.append(f"for (int k = 0; k < {j - i}; k++) {array}[{i} + k] = {body};")
        else:
            lines += [f"{array}[{q}] = {values[q]};" for q in range(i, j)]
        i = j
    return lines


def _vr(ev):
    """The value reference a guard without arguments checks directly, else None."""
    if isinstance(ev, Guard) and not ev.args and isinstance(ev.value, sympy.Symbol):
        name = ev.value.name
        if name[0] == "v" and name[1:].isdigit():
            return int(name[1:])
    return None


def _call_code(ev: Call, inputs: list[str], names: dict, earlier: list) -> list[str]:
    """C for one runtime call; records the names its outputs have in C (and in ``earlier``, the
    section's uncached exponentials so far, as (name, size))."""
    if ev.kind == "substeps":
        names[ev.outputs[0].name] = "n_sub"
        return [f"int n_sub; if (vl_substeps(m, {inputs[0]}, {inputs[1]}, &n_sub)) return 1;"]
    if ev.kind == "rk4":
        nx = len(ev.outputs)
        for i, s in enumerate(ev.outputs):
            names[s.name] = f"xn[{i}]"
        fill = " ".join(f"xn[{i}] = {v};" for i, v in enumerate(inputs[:nx]))
        return [f"double xn[{nx}]; {fill}", f"if (vl_rk4(m, model_rhs, {nx}, xn, {inputs[nx]}, n_sub)) return 1;"]
    if ev.kind == "expm":
        size = len(ev.outputs)
        n = int(round(size**0.5))
        k = ev.outputs[0].name.split("_")[0]
        fill = ["    " + line for line in _fill(f"{k}_in", inputs)]
        if ev.cached:
            for i, s in enumerate(ev.outputs):
                names[s.name] = f"m->cache[{ev.offset + i}]"
            fail = 'return vl_error(m, "the matrix exponential for h = %s s overflows", vl_repr(h, hb));'
            return [
                "if (!(m->cache_h == h)) {",
                f"    double {k}_in[{size}]; char hb[32];",
                *fill,
                "    m->cache_h = NAN; /* a failed expm leaves the cache half written */",
                f"    if (vl_expm({n}, {k}_in, m->cache + {ev.offset})) {fail}",
                f"    vl_transpose({n}, m->cache + {ev.offset}, m->cache + {ev.offset + size});",
                "    m->cache_h = h;",
                "}",
            ]
        for i, s in enumerate(ev.outputs):
            names[s.name] = f"{k}[{i}]"
        compute = f'if (vl_expm({n}, {k}_in, {k})) return vl_error(m, "matrix exponential failed");'
        same = [j for j, other in earlier if other == size]
        earlier.append((k, size))
        if same:  # the same matrix as the exponential before (the crane's two channels' poles): a copy
            compute = f"if (!memcmp({k}_in, {same[-1]}_in, sizeof {k}_in)) memcpy({k}, {same[-1]}, sizeof {k}); else {compute}"
        return [f"double {k}_in[{size}], {k}[{size}];", *fill, compute]
    if ev.kind == "affine":  # y = A x + B u, each operand in place (a View) or in a temporary
        p, n, q = ev.shape
        k = ev.outputs[0].name.split("_")[0]
        values, lines, args = iter(inputs), [f"double {k}[{max(p, 1)}];"], []
        for label, view, rows, cols in zip("AxBu", ev.views, (p, 1, p, 1), (n, n, q, q)):
            if view is not None:
                base = {"V": "V", "cache": "m->cache", "state": "m->s.x", "dX": "dX", "dV": "dV"}[view.where]
                args.append((f"{base} + {view.start}", view.stride))
                continue
            name = f"{k}_{label}"
            lines.append(f"double {name}[{max(rows * cols, 1)}];")
            lines += _fill(name, [next(values) for _ in range(rows * cols)])
            args.append((name, cols))
        (A, lda), (x, _), (B, ldb), (u, _) = args
        for i, s in enumerate(ev.outputs):
            names[s.name] = f"{k}[{i}]"
        if ev.transposed:  # the cached exponential's transpose: its columns are contiguous
            (At, At_ld), (Bt, Bt_ld) = ((f"m->cache + {v.start}", v.stride) for v in ev.transposed)
            return [*lines, f"vl_affine_t({p}, {n}, {q}, {At}, {At_ld}, {x}, {Bt}, {Bt_ld}, {u}, {k});"]
        return [*lines, f"vl_affine({p}, {n}, {q}, {A}, {lda}, {x}, {B}, {ldb}, {u}, {k});"]
    raise ValueError(f"unknown runtime call {ev.kind!r}")


def _body(section: Section, names: dict, indent="    ") -> list[str]:
    return _Emitter(section, names, indent).emit(_call_code)


def _without_guards(section: Section) -> Section:
    return Section(events=[ev for ev in section.events if not isinstance(ev, Guard)], assignments=section.assignments)


def me_functions(traced: Traced, me) -> list[str]:
    """The Model Exchange hooks of model.c (``model_exchange.Layout`` ``me``): derivatives (with
    or without the domain's guards), event indicators, time events and directional derivatives."""
    from . import jacobian  # sympy's diff: build time only

    ns = traced.n_states
    state = {f"x{i}": f"m->s.x[{i}]" for i in range(ns)}
    seeds = {
        jacobian.seed(k).name: (f"dX[{k.name[1:]}]" if k.name[0] == "x" else f"dV[{k.name[1:]}]") for k in me.knowns
    }

    def to_v(target):  # dx[i] -> V[vr of der(x[i])]
        return f"V[{me.first_derivative + int(target[3:-1])}]"

    out = ["int vl_model_derivatives(VlInstance *m, int check) {", "    const double t = m->s.time; (void) t;"]
    if traced.derivatives is not None:
        renamed = Section(traced.derivatives.events, [(to_v(t), e) for t, e in traced.derivatives.assignments])
        out += [
            "    if (check) {",
            *_body(renamed, state, "        "),
            "    } else {",
            *_body(_without_guards(renamed), state, "        "),
            "    }",
        ]
    else:
        out += ["    (void) check;"]
    out += ["    return 0;", "}", ""]
    values = Section(
        assignments=[(f"V[{me.first_indicator + k}]", sympy.sympify(g.value)) for k, g in enumerate(me.indicators)]
    )
    out += [
        "int vl_model_indicators(VlInstance *m) {",
        "    const double t = m->s.time; (void) t;",
        *_body(values, state),
        "    return 0;",
        "}",
        "",
    ]

    def switch(body_of) -> list[str]:  # per value of the enumerated parameter (the reference's kind)
        if traced.enumeration is None:
            return body_of(None, "    ")
        vr = traced.enumeration[0]
        lines = [f"    switch ((int) V[{vr}]) {{"]
        for value in traced.enumeration[2]:
            lines += [f"    case {value}: {{", *body_of(value, "        "), "        break;", "    }"]
        return lines + ["    default: return 0;", "    }"]

    def times(value, ind):
        found = traced.event_times.get(value, [])
        return [
            *(f"{ind}times[{k}] = {Printer({}).doprint(e)};" for k, e in enumerate(found)),
            f"{ind}return {len(found)};",
        ]

    out += [
        "int vl_model_event_times(VlInstance *m, double *times) {",
        "    (void) m; (void) times;",
        *switch(times),
        "    return 0;",
        "}",
        "",
    ]

    def directional(value, ind):
        d = jacobian.directional(traced.outputs[(value, True)], me.knowns, lambda t: "dY" + t[1:])
        return [f"{ind}{{", *_body(d, {**state, **seeds}, ind + "    "), f"{ind}}}"]

    out += [
        "int vl_model_directional(VlInstance *m, const double *dX, const double *dV, double *dY) {",
        "    const double t = m->s.time; (void) t; (void) dX; (void) dV; (void) dY;",
    ]
    if traced.derivatives is not None:
        d = jacobian.directional(traced.derivatives, me.knowns, lambda t: f"dY[{me.first_derivative + int(t[3:-1])}]")
        out += ["    {", *_body(d, {**state, **seeds}, "        "), "    }"]
    out += [*switch(directional), "    return 0;", "}", ""]
    nominals = ", ".join(repr(float(v)) for v in me.nominals) or "0.0"
    out += [f"const double vl_nominals[{max(ns, 1)}] = {{{nominals}}};", ""]
    return out


def model_c(traced: Traced, header: str, me=None, hoist: bool = True) -> str:
    """The whole model.c of a traced unit (``header``: the variable table and includes; ``me``:
    its ``model_exchange.Layout``, for the Model Exchange hooks; ``hoist``: compute the RK4
    stage function's invariant values once a step, ``Hoist``; the same numbers either way)."""
    ns = traced.n_states
    state = {f"x{i}": f"m->s.x[{i}]" for i in range(ns)}
    out = [header]

    def switch(sections: dict, body_of) -> list[str]:
        if traced.enumeration is None:
            return body_of(sections[None])
        vr, name, labels = traced.enumeration
        lines = [f"    switch ((int) V[{vr}]) {{"]
        for value in labels:
            lines += [f"    case {value}: {{", *body_of(sections[value], "        "), "        break;", "    }"]
        lines += [
            f'    default: {{ char b[32]; return vl_error(m, "parameter {name} = %s: expected one of '
            f'{_c_string(repr(labels))}", vl_repr(V[{vr}], b)); }}',
            "    }",
        ]
        return lines

    out += ["int vl_model_configure(VlInstance *m) {"]
    if traced.cache_size:
        out += [
            f"    if (!m->cache && !(m->cache = malloc({traced.cache_size} * sizeof(double))))",
            '        return vl_error(m, "out of memory for the step cache");',
        ]
    out += switch(traced.configure, lambda s, ind="    ": _body(s, {}, ind))
    out += ["    return 0;", "}", ""]
    out += ["int vl_model_start(VlInstance *m) {", "    (void) m;", *_body(traced.start, {}), "    return 0;", "}", ""]

    def outputs_of(value):
        def body(_, ind="    "):
            init = _body(traced.outputs[(value, True)], state, ind + "    ")
            start = _body(traced.outputs[(value, False)], {}, ind + "    ")
            return [f"{ind}if (m->s.initialized) {{", *init, f"{ind}}} else {{", *start, f"{ind}}}"]

        return body

    out += ["int vl_model_outputs(VlInstance *m) {", "    const double t = m->s.time; (void) t;"]
    if traced.enumeration is None:
        out += outputs_of(None)(None)
    else:
        out += switch({v: v for v in traced.enumeration[2]}, lambda v, ind="    ": outputs_of(v)(None, ind))
    out += ["    return 0;", "}", ""]

    if traced.step is not None:
        rk4 = [ev for ev in traced.step.events if isinstance(ev, Call) and ev.kind == "rk4"]
        setup = []
        if rk4:
            stage = {f"s{i}": f"x[{i}]" for i in range(ns)}
            stage_symbols = {sympy.Symbol(name, real=True) for name in stage}
            invariants = Hoist(stage_symbols, rk4[0].rhs) if hoist else None
            out += [
                "static int model_rhs(VlInstance *m, const double *x, double *dx) {",
                *_Emitter(rk4[0].rhs, stage, hoist=invariants).emit(_call_code),
                "    return 0;",
                "}",
                "",
            ]
            setup = invariants.setup() if hoist else []

        if len(rk4) > 1:  # model_rhs is the first call's stage function (one rhs_ctx a step)
            raise ValueError(f"codegen: {len(rk4)} RK4 calls in one step; the C runtime takes one")

        def step_call(ev, inputs, names, earlier):  # rhs_ctx filled just before vl_rk4 needs it
            return [*(setup if ev.kind == "rk4" else []), *_call_code(ev, inputs, names, earlier)]

        out += [
            "int vl_model_step(VlInstance *m, double t, double h) {",
            "    (void) t;",
            f"    double x_new[{ns}];",
            *_Emitter(traced.step, state).emit(step_call),
            "    memcpy(m->s.x, x_new, sizeof x_new);",
            "    return 0;",
            "}",
            "",
        ]
    else:
        out += [
            "int vl_model_step(VlInstance *m, double t, double h) {",
            "    (void) m; (void) t; (void) h;",
            "    return 0;",
            "}",
            "",
        ]
    out += ["void vl_model_free(VlInstance *m) {", "    free(m->cache);", "    m->cache = NULL;", "}", ""]
    if me is not None:
        out += me_functions(traced, me)
    return "\n".join(out)
