"""Model Exchange units as one FMI 2.0 Model Exchange FMU, for any ME host (fmpy's CVode).

The container is the composition ``cosim.me_system.MeSystem`` does with scipy, done in C
(``me_container.c`` with ``me_container_units.c``) behind the FMI 2.0 ME interface: its
continuous states, derivatives and event indicators are its units' ones concatenated; whenever
time, states or a value change, the connections are propagated output -> input before anything
is read, in an order worked out here from the units' ModelStructure (``link_order``: a
connection after every connection that feeds, through feedthrough, the output it reads); an
algebraic loop is refused. Event mode is every unit's, with the earliest of their next time
events; a unit that fails ends the call with its status and a message naming it.

It shows every unit's parameters (start: the system's value, else the unit's), outputs, states
and derivatives as ``unit.variable``, and an input left unconnected as a container input. The
units are unzipped into ``resources/<unit>/``; the library is the same for every container,
compiled once per source into ``$VARLOAD_CACHE`` (Linux, as the units' ``linux64`` binaries it
loads). ``build_me_container(ssp, out_dir)`` makes one from a packed ``.ssp``;
``write_me_container`` from units, connections and parameters as ``MeSystem`` takes them.
"""

from __future__ import annotations

import re
import struct
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from .archive import safe_extract
from .container import unit_definitions

SOURCE = Path(__file__).with_name("me_container.c")
SOURCES = (SOURCE, SOURCE.with_name("me_container_units.c"))  # the second is #included by the first
PLAN = "container.txt"
_KIND = {"Real": "R", "Integer": "I", "Boolean": "B"}
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*$")  # a unit's folder in resources/ and its token in the plan


class MeContainerError(RuntimeError):
    """The container cannot be built: no compiler, a unit that cannot take part, an algebraic loop."""


def library() -> Path:
    """The container's shared library, compiled with ``cc`` into the cache on first use."""
    import fmpy

    from .ccache import CompileError, compiled

    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    try:
        return compiled(
            "me_container",
            SOURCES,
            ["-std=c99", "-D_GNU_SOURCE", "-O2", "-Wall", "-fvisibility=hidden", f"-I{headers}"],
            ["-ldl"],
        )
    except CompileError as err:
        raise MeContainerError(f"the Model Exchange container: {err}") from None


def _inputs(md) -> list:
    return [v for v in md.modelVariables if v.causality == "input"]


def _depends(md, unknowns, name) -> list | None:
    """The names ``name`` depends on in ``unknowns`` (md.outputs or md.derivatives); None: on all."""
    for u in unknowns:
        if u.variable.name == name:
            return None if u.dependencies is None else [d.name for d in u.dependencies]
    return None


def link_order(descriptions: dict, connections) -> list:
    """``connections`` ordered so that each comes after every connection feeding an input its
    output depends on (the units' ModelStructure); raises MeContainerError on an algebraic loop.

    ``descriptions``: unit -> fmpy ModelDescription; a connection is (from, output, to, input)."""
    feeds = {}
    for a, out, b, inp in connections:
        if (b, inp) in feeds:
            raise MeContainerError(f"input {b}.{inp} is connected twice")
        feeds[(b, inp)] = (a, out, b, inp)
    order, state = [], {}

    def visit(link, path):
        if state.get(link) == "done":
            return
        if state.get(link) == "open":
            loop = path[path.index(link) :] + [link]
            raise MeContainerError(
                "the connections close an algebraic loop through feedthrough: "
                + " -> ".join(f"{x[0]}.{x[1]}" for x in loop)
            )
        state[link] = "open"
        a, out = link[0], link[1]
        deps = _depends(descriptions[a], descriptions[a].outputs, out)
        for inp in (v.name for v in _inputs(descriptions[a])):  # in the unit's order: the same plan every build
            if (deps is None or inp in deps) and (a, inp) in feeds:
                visit(feeds[(a, inp)], path + [link])
        state[link] = "done"
        order.append(link)

    for link in connections:
        visit(tuple(link), [])
    return order


def _check_units(fmus: dict, descriptions: dict, connections) -> None:
    for name, md in descriptions.items():
        if not _NAME.match(name):
            raise MeContainerError(f"unit name {name!r}: letters, digits, '_', '-' only")
        if md.fmiVersion != "2.0" or md.modelExchange is None:
            raise MeContainerError(f"unit {name} ({fmus[name]}): not an FMI 2.0 Model Exchange FMU")
    for a, out, b, inp in connections:
        for unit, var, causality in ((a, out, "output"), (b, inp, "input")):
            if unit not in descriptions:
                raise MeContainerError(f"connection {a}.{out} -> {b}.{inp}: no unit {unit!r}")
            v = next((v for v in descriptions[unit].modelVariables if v.name == var), None)
            if v is None or v.causality != causality or v.type != "Real":
                raise MeContainerError(f"connection {a}.{out} -> {b}.{inp}: {unit}.{var} is not a Real {causality}")


def _literal(type_, value) -> str:
    if type_ == "Boolean":
        return "true" if value in (True, "true", "1", 1) else "false"
    return str(int(value)) if type_ == "Integer" else repr(float(value))


def _plan_value(type_, value) -> str:
    if type_ == "Real":
        return f"{struct.unpack('<Q', struct.pack('<d', float(value)))[0]:x}"  # its bits: no decimal point to misread
    return str(int(_literal(type_, value) == "true")) if type_ == "Boolean" else str(int(value))


class _Layout:
    """The container's variables (value reference = position), their unit variables, the plan."""

    def __init__(self, descriptions: dict, connections, parameters: dict):
        self.md, self.rows, self.index = descriptions, [], {}
        self.feeds = {(b, inp): (a, out) for a, out, b, inp in connections}
        connected = set(self.feeds)
        self.params = []
        for unit, md in descriptions.items():
            known = {v.name: v for v in md.modelVariables}
            for var in parameters.get(unit, {}):
                if var not in known or known[var].causality != "parameter" or known[var].type not in _KIND:
                    raise MeContainerError(f"unit {unit} has no Real, Integer or Boolean parameter {var!r}")
            for v in md.modelVariables:
                if v.causality == "parameter" and v.type in _KIND:
                    value = parameters.get(unit, {}).get(v.name, v.start)
                    self._add(unit, v, "parameter", v.variability, start=value)
                    if value is not None and v.name in parameters.get(unit, {}):
                        self.params.append((unit, v, value))
        for unit, md in descriptions.items():
            for v in _inputs(md):
                if (unit, v.name) not in connected:
                    self._add(unit, v, "input", "continuous", start=v.start)
        for unit, md in descriptions.items():
            for v in md.modelVariables:
                if v.causality == "output":
                    self._add(unit, v, "output", "continuous")
        self.states = []
        for unit, md in descriptions.items():
            for d in md.derivatives:
                self.states.append((unit, d.variable.derivative, d.variable))
                self._add(unit, d.variable.derivative, "local", "continuous", initial="calculated")
        self.derivatives = []
        for unit, state, der in self.states:
            self.derivatives.append(len(self.rows))
            self._add(
                unit,
                der,
                "local",
                "continuous",
                initial="calculated",
                name=f"der({unit}.{state.name})",
                derivative=self.index[(unit, state.name)] + 1,
            )

    def _add(self, unit, v, causality, variability, start=None, initial=None, name=None, derivative=None):
        self.index[(unit, v.name)] = len(self.rows)
        self.rows.append(
            {
                "name": name or f"{unit}.{v.name}",
                "unit": unit,
                "var": v,
                "causality": causality,
                "variability": variability,
                "start": start,
                "initial": initial,
                "derivative": derivative,
            }
        )

    def dependencies(self, unit, unknowns, name) -> set:
        """1-based indices of the container's states and inputs the unit variable depends on."""
        md = self.md[unit]
        states = {s.name for u, s, _ in self.states if u == unit}
        deps = _depends(md, unknowns, name)
        deps = sorted(states | {v.name for v in _inputs(md)}) if deps is None else deps
        out = set()
        for d in deps:
            if d in states or (unit, d) in self.index and self.rows[self.index[(unit, d)]]["causality"] == "input":
                out.add(self.index[(unit, d)] + 1)
            elif (unit, d) in self.feeds:
                a, o = self.feeds[(unit, d)]
                out |= self.dependencies(a, self.md[a].outputs, o)
        return out

    def plan(self, guid: str, order) -> str:
        """The plan file ``me_container.c`` reads (its format: the C source's header)."""
        names = list(self.md)
        pos = {n: k for k, n in enumerate(names)}
        vr = {(u, v.name): v.valueReference for u, md in self.md.items() for v in md.modelVariables}
        lines = ["varload-me-container 1", f"guid {guid}", f"units {len(names)}"]
        lines += [
            f"{n} {md.modelExchange.modelIdentifier} {md.guid} {len(md.derivatives)} {md.numberOfEventIndicators or 0}"
            for n, md in self.md.items()
        ]
        lines.append(f"links {len(order)}")
        lines += [f"{pos[a]} {vr[(a, o)]} {pos[b]} {vr[(b, i)]}" for a, o, b, i in order]
        lines.append(f"vars {len(self.rows)}")
        lines += [f"{_KIND[r['var'].type]} {pos[r['unit']]} {r['var'].valueReference}" for r in self.rows]
        lines.append(f"params {len(self.params)}")
        lines += [
            f"{pos[u]} {_KIND[v.type]} {v.valueReference} {_plan_value(v.type, value)}" for u, v, value in self.params
        ]
        return "\n".join(lines) + "\n"


def model_description(
    name: str, layout: _Layout, guid: str, description: str = "", stop_time: float | None = None
) -> bytes:
    """The container's modelDescription.xml."""
    md = layout.md
    nz = sum(m.numberOfEventIndicators or 0 for m in md.values())
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": name,
            "guid": guid,
            "description": description,
            "generationTool": "varload cosim.me_container",
            "variableNamingConvention": "structured",
            "numberOfEventIndicators": str(nz),
        },
    )
    ET.SubElement(
        root,
        "ModelExchange",
        {
            "modelIdentifier": model_identifier(name),
            "needsExecutionTool": "false",
            "completedIntegratorStepNotNeeded": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "true",
            "canGetAndSetFMUstate": "false",
            "canSerializeFMUstate": "false",
            "providesDirectionalDerivative": "false",
        },
    )
    used = {r["var"].unit for r in layout.rows if r["var"].type == "Real" and r["var"].unit}
    if used:
        root.append(unit_definitions({d.name: d for m in md.values() for d in m.unitDefinitions}, used))
    if stop_time is not None:
        ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": repr(float(stop_time))})
    variables = ET.SubElement(root, "ModelVariables")
    for vr, r in enumerate(layout.rows):
        v = r["var"]
        text = f"{r['unit']}: {v.description}" if v.description else r["unit"]
        attrs = {
            "name": r["name"],
            "valueReference": str(vr),
            "description": text,
            "causality": r["causality"],
            "variability": r["variability"],
        }
        if r["initial"]:
            attrs["initial"] = r["initial"]
        node = ET.SubElement(ET.SubElement(variables, "ScalarVariable", attrs), v.type)
        if r["start"] is not None and r["causality"] in ("parameter", "input"):
            node.set("start", _literal(v.type, r["start"]))
        for key in ("unit", "min", "max", "nominal"):
            value = getattr(v, key, None)
            if value is not None and v.type == "Real" and r["derivative"] is None:
                node.set(key, value if key == "unit" else repr(float(value)))
        if r["derivative"] is not None:
            node.set("derivative", str(r["derivative"]))
    structure = ET.SubElement(root, "ModelStructure")
    outputs = ET.SubElement(structure, "Outputs")
    for k, r in enumerate(layout.rows):
        if r["causality"] == "output":
            deps = layout.dependencies(r["unit"], md[r["unit"]].outputs, r["var"].name)
            ET.SubElement(outputs, "Unknown", index=str(k + 1), dependencies=" ".join(map(str, sorted(deps))))
    ders = ET.SubElement(structure, "Derivatives")
    for k in layout.derivatives:
        r = layout.rows[k]
        deps = layout.dependencies(r["unit"], md[r["unit"]].derivatives, r["var"].name)
        ET.SubElement(ders, "Unknown", index=str(k + 1), dependencies=" ".join(map(str, sorted(deps))))
    initial = ET.SubElement(structure, "InitialUnknowns")
    for k, r in enumerate(layout.rows):
        if r["causality"] == "output" or r["initial"] == "calculated":
            ET.SubElement(initial, "Unknown", index=str(k + 1))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def model_identifier(name: str) -> str:
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return ident if re.match(r"[A-Za-z_]", ident) else f"_{ident}"


def write_me_container(
    name: str,
    fmus: dict,
    connections,
    dest: Path,
    parameters: dict | None = None,
    *,
    description: str = "",
    stop_time: float | None = None,
) -> Path:
    """Write ``dest`` (an .fmu): the units as one FMI 2.0 Model Exchange FMU.

    Parameters
    ----------
    name : str
        The container's model name (its modelIdentifier: the name with non-identifier characters as '_').
    fmus : dict
        Unit name -> path of its FMI 2.0 FMU (Model Exchange, a linux64 binary).
    connections : iterable of (str, str, str, str)
        (from unit, output, to unit, input), Real variables.
    dest : Path
        The FMU to write (replaced atomically).
    parameters : dict, optional
        ``{unit: {parameter: value}}``: set on the units at instantiation, the exposed parameters' start values.
    description : str
        The modelDescription's description.
    stop_time : float, optional
        The DefaultExperiment's stopTime.

    Returns
    -------
    Path
        ``dest``.

    Raises
    ------
    MeContainerError
        A unit that is not FMI 2.0 Model Exchange with a linux64 binary, a connection that is not
        Real output -> Real input, an input connected twice, an algebraic loop, an unknown
        parameter, or no C compiler.
    """
    from fmpy import read_model_description

    fmus = {n: Path(p) for n, p in fmus.items()}
    connections = [tuple(c) for c in connections]
    descriptions = {n: read_model_description(str(p)) for n, p in fmus.items()}
    _check_units(fmus, descriptions, connections)
    order = link_order(descriptions, connections)
    layout = _Layout(descriptions, connections, parameters or {})
    probe = layout.plan("-", order)
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "varload-me-container:" + name + probe)) + "}"
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_suffix(".fmu.tmp")
    with (
        tempfile.TemporaryDirectory(prefix="varload_me_container_") as work,
        zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z,
    ):
        z.writestr("modelDescription.xml", model_description(name, layout, guid, description, stop_time))
        z.write(library(), f"binaries/linux64/{model_identifier(name)}.so")
        z.writestr(f"resources/{PLAN}", layout.plan(guid, order))
        for unit, path in fmus.items():
            (Path(work) / unit).mkdir()
            folder = safe_extract(path, Path(work) / unit)
            binary = folder / "binaries" / "linux64" / f"{descriptions[unit].modelExchange.modelIdentifier}.so"
            if not binary.is_file():
                raise MeContainerError(f"unit {unit} ({path.name}) has no linux64 binary")
            for f in sorted(folder.rglob("*")):
                if f.is_file():
                    z.write(f, f"resources/{unit}/{f.relative_to(folder).as_posix()}")
    tmp.replace(dest)
    return dest


def build_me_container(ssp: Path, out_dir: Path, values: dict | None = None) -> Path:
    """The system of a packed ``.ssp`` as one Model Exchange FMU (``write_me_container``).

    Parameters
    ----------
    ssp : Path
        The system: its components, connections and parameter bindings.
    out_dir : Path
        Where ``<system name>.fmu`` is written.
    values : dict, optional
        ``{unit: {parameter: value}}`` over the SSP's parameter bindings.

    Returns
    -------
    Path
        The container FMU.
    """
    from .ssp import read_system

    ssp = Path(ssp)
    with tempfile.TemporaryDirectory(prefix="varload_me_ssp_") as tmp:
        folder = safe_extract(ssp, Path(tmp))
        system = read_system(ssp, folder)
        parameters = {u: dict(v) for u, v in system.parameters.items()}
        for unit, overrides in (values or {}).items():
            parameters.setdefault(unit, {}).update(overrides)
        return write_me_container(
            system.name,
            system.components,
            system.connections,
            Path(out_dir) / f"{system.name}.fmu",
            parameters,
            description=f"{system.name} as one Model Exchange FMU",
            stop_time=system.stop_time,
        )
