"""The Model Exchange interface of a native unit: its extra variables and its ModelStructure.

A unit with a hidden state of n entries gets, after its co-simulation variables (value
references unchanged), the n continuous states ``x[i]`` (``zeta[i]``, ``xK[i]``: the
attribute's name), their derivatives ``der(x[i])`` and one ``event_indicator[k]`` per guard
of its derivatives and outputs that moves with the state, inputs or time (a singularity the
co-simulation step refuses; ``jacobian.indicators``). The outputs' and derivatives'
dependencies on states and inputs, with their kinds, are the nonzero partial derivatives of
the traced expressions (``jacobian.dependencies``); the same modelDescription serves
``<ModelExchange>`` and ``<CoSimulation>``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import sympy

from varload.plants.ops import Guard

from . import jacobian


@dataclass
class Layout:
    """Where Model Exchange puts things: value references, names, the traced dependencies."""

    first_state: int  # vr of x[1]; derivatives follow the states, indicators the derivatives
    n_states: int
    state_names: list
    nominals: list
    indicators: list  # Guards
    knowns: set  # the state and input symbols
    inputs: list  # vrs of the inputs
    outputs: list  # vrs of the outputs
    derivative_deps: list = field(default_factory=list)  # per state: [Dependency]
    output_deps: dict = field(default_factory=dict)  # output vr -> [Dependency]
    start_deps: list = field(default_factory=list)  # per state: parameter vrs its start value reads
    derivative_initial: list = field(default_factory=list)  # per state: the vrs der(x) reads at initialisation

    @property
    def first_derivative(self) -> int:
        return self.first_state + self.n_states

    @property
    def first_indicator(self) -> int:
        return self.first_derivative + self.n_states

    @property
    def n_variables(self) -> int:
        return self.first_indicator + len(self.indicators)


def layout(traced, variables, slave) -> Layout:
    """The Layout of a traced unit whose co-simulation variables are ``variables``
    ((vr, name, type, causality, variability, start), vr order)."""
    n = len(variables)
    inputs = [vr for vr, _, _, caus, _, _ in variables if caus == "input"]
    outputs = [vr for vr, _, _, caus, _, _ in variables if caus == "output"]
    states = {sympy.Symbol(f"x{i}", real=True) for i in range(traced.n_states)}
    knowns = states | {sympy.Symbol(f"v{vr}", real=True) for vr in inputs}
    attr = slave.hidden_state[0] if slave.hidden_state else "x"
    nominals = list(getattr(slave, "state_nominals", [1.0] * traced.n_states))
    sections = [traced.outputs[key] for key in traced.outputs if key[1]]
    if traced.derivatives is not None:
        sections.insert(0, traced.derivatives)
    found = jacobian.indicators(sections, knowns)
    for guard in found:
        extra = {s.name for s in sympy.sympify(guard.value).free_symbols} - {"t"}
        if any(not jacobian.KNOWN.fullmatch(name) for name in extra):
            raise NotImplementedError(f"an event indicator reads a runtime call's result: {guard.message}")
    me = Layout(
        n,
        traced.n_states,
        [f"{attr}[{i + 1}]" for i in range(traced.n_states)],
        nominals,
        found,
        knowns,
        inputs,
        outputs,
    )
    tunable = {
        sympy.Symbol(f"v{vr}", real=True)
        for vr, _, _, caus, var, _ in variables
        if caus == "parameter" and var == "tunable"
    }
    zero = set()
    for section in traced.configure.values():  # parameters the unit requires to be 0 (the pre-filter's D)
        zero |= {
            sympy.sympify(g.value)
            for g in section.events
            if isinstance(g, Guard) and g.test == "== 0" and isinstance(g.value, sympy.Symbol)
        }
    me.start_deps = [
        sorted(int(s.name[1:]) for s in sympy.sympify(e).free_symbols if s.name[0] == "v")
        for _, e in traced.start.assignments
    ]
    if traced.derivatives is not None:
        exprs = [e.xreplace({s: 0 for s in zero}) for _, e in jacobian.expanded(traced.derivatives)]
        me.derivative_deps = [jacobian.dependencies(e, knowns, tunable, zero) for e in exprs]
        for e in exprs:  # at initialisation a state is what its start parameters make it
            reads = set()
            for s in e.free_symbols:
                if match := jacobian.KNOWN.fullmatch(s.name):
                    number = int(match.group(2))
                    reads |= set(me.start_deps[number]) if match.group(1) == "x" else {number}
            me.derivative_initial.append(sorted(reads))
    for key, section in traced.outputs.items():
        if key[1]:
            for target, e in jacobian.expanded(section):
                vr = int(target[2:-1])
                merged = {d.known: d for d in me.output_deps.get(vr, [])}
                for d in jacobian.dependencies(e, knowns, tunable, zero):  # another kind: the union
                    old = merged.get(d.known)
                    merged[d.known] = (
                        d if old is None or old.kind == d.kind else jacobian.Dependency(d.known, "dependent")
                    )
                me.output_deps[vr] = sorted(merged.values(), key=lambda d: jacobian._order(sympy.Symbol(d.known)))
    return me


def _known_index(name: str, me: Layout) -> int:
    """The 1-based ScalarVariable index of a known (``x3`` -> state 3, ``v12`` -> vr 12)."""
    kind, number = name[0], int(name[1:])
    return (me.first_state + number if kind == "x" else number) + 1


def edit_description(root: ET.Element, me: Layout, identifier: str, sources: list[str]) -> None:
    """Add the states, derivatives and indicators, ``<ModelExchange>`` and the ModelStructure."""
    variables = root.find("ModelVariables")
    for i, name in enumerate(me.state_names):
        sv = ET.SubElement(
            variables,
            "ScalarVariable",
            name=name,
            valueReference=str(me.first_state + i),
            description=f"continuous state {i + 1} (Model Exchange; set from the start parameters)",
            causality="local",
            variability="continuous",
            initial="calculated",
        )
        ET.SubElement(sv, "Real", nominal=repr(float(me.nominals[i])))
    for i, name in enumerate(me.state_names):
        sv = ET.SubElement(
            variables,
            "ScalarVariable",
            name=f"der({name})",
            valueReference=str(me.first_derivative + i),
            description=f"time derivative of {name}",
            causality="local",
            variability="continuous",
            initial="calculated",
        )
        ET.SubElement(sv, "Real", derivative=str(me.first_state + i + 1))
    for k, guard in enumerate(me.indicators):
        sv = ET.SubElement(
            variables,
            "ScalarVariable",
            name=f"event_indicator[{k + 1}]",
            valueReference=str(me.first_indicator + k),
            description="event indicator: crosses zero where the model ends ("
            + guard.message.format(*["..."] * len(guard.args))
            + ")",
            causality="local",
            variability="continuous",
            initial="calculated",
        )
        ET.SubElement(sv, "Real")
    cs = root.find("CoSimulation")
    cs.set("providesDirectionalDerivative", "true")
    mex = ET.Element(
        "ModelExchange",
        modelIdentifier=identifier,
        needsExecutionTool="false",
        completedIntegratorStepNotNeeded="false",
        canBeInstantiatedOnlyOncePerProcess="false",
        canNotUseMemoryManagementFunctions="true",
        canGetAndSetFMUstate="true",
        canSerializeFMUstate="true",
        providesDirectionalDerivative="true",
    )
    files = ET.SubElement(mex, "SourceFiles")
    for name in sources:
        ET.SubElement(files, "File", name=name)
    root.insert(list(root).index(cs), mex)  # FMI 2.0: ModelExchange before CoSimulation
    root.set("numberOfEventIndicators", str(len(me.indicators)))
    _structure(root, me)


def _unknown(parent, index: int, deps: list) -> None:
    ET.SubElement(
        parent,
        "Unknown",
        index=str(index),
        dependencies=" ".join(str(i) for i, _ in deps),
        dependenciesKind=" ".join(kind for _, kind in deps),
    )


def _structure(root: ET.Element, me: Layout) -> None:
    structure = root.find("ModelStructure")
    old_init = {u.get("index"): u.get("dependencies") for u in structure.findall("InitialUnknowns/Unknown")}
    for child in list(structure):
        structure.remove(child)
    if me.outputs:
        outputs = ET.SubElement(structure, "Outputs")
        for vr in me.outputs:
            _unknown(outputs, vr + 1, [(_known_index(d.known, me), d.kind) for d in me.output_deps.get(vr, [])])
    if me.n_states:
        derivatives = ET.SubElement(structure, "Derivatives")
        for i, deps in enumerate(me.derivative_deps):
            _unknown(derivatives, me.first_derivative + i + 1, [(_known_index(d.known, me), d.kind) for d in deps])
    initial = ET.SubElement(structure, "InitialUnknowns")
    start = [set(vrs) for vrs in me.start_deps]
    for vr in me.outputs:  # as the co-simulation unit declared them (fmus/dependencies.py, exact)
        ET.SubElement(initial, "Unknown", index=str(vr + 1), dependencies=old_init.get(str(vr + 1), ""))
    for i in range(me.n_states):
        ET.SubElement(
            initial,
            "Unknown",
            index=str(me.first_state + i + 1),
            dependencies=" ".join(str(v + 1) for v in sorted(start[i])),
        )
    for i, reads in enumerate(me.derivative_initial):
        ET.SubElement(
            initial, "Unknown", index=str(me.first_derivative + i + 1), dependencies=" ".join(str(v + 1) for v in reads)
        )
