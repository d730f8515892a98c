"""SSP 1.0 files: write the sources of ``ssp/``, pack ``.ssp`` archives, read them back.

Rules for third-party hosts (docs/fmus.md, "Using the FMUs in other tools"): parameter bindings on the components, all with
the one ParameterSet name ``varload``; no system-level connectors; a component declares only
connectors that are connected. Reading uses fmpy's SSP reader (with schema validation).

OpenModelica's OMSimulator (command line, OMEdit) takes the master algorithm only from its
vendor annotation on the system (``oms:FixedStepMaster``) and warns unless DefaultExperiment
carries its ``oms:SimulationInformation``: both are written, inside ``ssc:Annotation``, which
SSP 1.0 leaves open to vendors, so the files stay schema-valid and other hosts ignore them.

The study's systems (``study.systems``) are written to ``ssp/`` by ``python -m varload.study.systems``.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

PARAMETER_SET = "varload"  # the one ParameterSet name shared by every component (third-party hosts)


@dataclass(frozen=True)
class SystemSpec:
    """A co-simulation system as plain data: what the SSD and the .ssv files are written from.

    Parameters
    ----------
    name : str
        System (and .ssp) name.
    description : str
        The SSD's description.
    components : dict
        Instance name -> FMU model name (the FMU is ``resources/<model>.fmu``).
    connections : tuple
        ``(from unit, output, to unit, input)`` per connection.
    parameters : dict
        The parameter set per unit, ``{unit: {variable: value}}``.
    stop_time : float
        DefaultExperiment stopTime.
    step_size : float
        The fixed communication step hosts should use (OMSimulator's FixedStepMaster).
    """

    name: str
    description: str
    components: dict[str, str]
    connections: tuple[tuple[str, str, str, str], ...]
    parameters: dict[str, dict[str, float | int | bool]]
    stop_time: float
    step_size: float = 1e-3


NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)
FMU_TYPE = "application/x-fmu-sharedlibrary"
SSV_TYPE = "application/x-ssp-parameter-set"


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _xml(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _literal(value) -> tuple[str, str]:
    if isinstance(value, bool):
        return "Boolean", "true" if value else "false"
    if isinstance(value, int):
        return "Integer", str(value)
    return "Real", repr(float(value))


def parameter_set_xml(values: dict) -> bytes:
    """An .ssv ParameterSet named ``varload`` with the given {variable: value}."""
    root = ET.Element(_q("ssv", "ParameterSet"), {"version": "1.0", "name": PARAMETER_SET})
    params = ET.SubElement(root, _q("ssv", "Parameters"))
    for name, value in values.items():
        p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": name})
        kind, text = _literal(value)
        ET.SubElement(p, _q("ssv", kind), {"value": text})
    return _xml(root)


def _openmodelica(parent: ET.Element, information: dict, master: dict | None = None) -> None:
    """ssd:Annotations / ssc:Annotation type="org.openmodelica" / oms:Annotations / oms:SimulationInformation."""
    annotations = ET.SubElement(parent, _q("ssd", "Annotations"))
    annotation = ET.SubElement(annotations, _q("ssc", "Annotation"), {"type": "org.openmodelica"})
    info = ET.SubElement(
        ET.SubElement(annotation, _q("oms", "Annotations")), _q("oms", "SimulationInformation"), information
    )
    if master is not None:
        ET.SubElement(info, _q("oms", "FixedStepMaster"), master)


def ssd_xml(spec: SystemSpec) -> bytes:
    """SystemStructure.ssd of a system (components reference resources/<Model>.fmu)."""
    root = ET.Element(_q("ssd", "SystemStructureDescription"), {"version": "1.0", "name": spec.name})
    system = ET.SubElement(root, _q("ssd", "System"), {"name": spec.name, "description": spec.description})
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for comp, model in spec.components.items():
        c = ET.SubElement(
            elements, _q("ssd", "Component"), {"name": comp, "type": FMU_TYPE, "source": f"resources/{model}.fmu"}
        )
        connectors = ET.SubElement(c, _q("ssd", "Connectors"))
        for kind, names in (
            ("input", [e[3] for e in spec.connections if e[2] == comp]),
            ("output", [e[1] for e in spec.connections if e[0] == comp]),
        ):
            for name in dict.fromkeys(names):
                conn = ET.SubElement(connectors, _q("ssd", "Connector"), {"name": name, "kind": kind})
                ET.SubElement(conn, _q("ssc", "Real"))
        if spec.parameters.get(comp):
            bindings = ET.SubElement(c, _q("ssd", "ParameterBindings"))
            ET.SubElement(
                bindings, _q("ssd", "ParameterBinding"), {"type": SSV_TYPE, "source": f"resources/{comp}.ssv"}
            )
    connections = ET.SubElement(system, _q("ssd", "Connections"))
    for src, out, dst, inp in spec.connections:
        ET.SubElement(
            connections,
            _q("ssd", "Connection"),
            {"startElement": src, "startConnector": out, "endElement": dst, "endConnector": inp},
        )
    _openmodelica(
        system,
        {},
        {
            "description": "oms-ma",
            "stepSize": repr(spec.step_size),
            "absoluteTolerance": "0.0001",
            "relativeTolerance": "0.0001",
        },
    )
    experiment = ET.SubElement(
        root, _q("ssd", "DefaultExperiment"), {"startTime": "0.0", "stopTime": repr(spec.stop_time)}
    )
    _openmodelica(experiment, {"resultFile": f"{spec.name}_res.csv", "loggingInterval": "0.0", "bufferSize": "1"})
    return _xml(root)


def source_files(spec: SystemSpec) -> dict[str, bytes]:
    """The archive members of a system except its FMUs: the .ssd and one .ssv per unit."""
    files = {"SystemStructure.ssd": ssd_xml(spec)}
    for comp, values in spec.parameters.items():
        if values:
            files[f"resources/{comp}.ssv"] = parameter_set_xml(values)
    return files


def pack(spec: SystemSpec, fmu_dir: Path, out_dir: Path, sources: Path | None = None) -> Path:
    """``out_dir/<name>.ssp`` with the built FMUs, from the files in ``sources/<name>/`` (e.g. the
    study's committed ``ssp/``) or, with ``sources=None``, generated from ``spec`` in memory."""
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{spec.name}.ssp"
    tmp = target.with_suffix(".ssp.tmp")
    if sources is None:
        members = source_files(spec)
    else:
        folder = sources / spec.name
        members = {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}
        if "SystemStructure.ssd" not in members:
            raise FileNotFoundError(f"{folder} has no SystemStructure.ssd")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for member, data in members.items():
            zf.writestr(member, data)
        for model in dict.fromkeys(spec.components.values()):
            fmu = fmu_dir / f"{model}.fmu"
            if not fmu.is_file():
                raise FileNotFoundError(f"{spec.name}.ssp needs {fmu}: build the FMUs first (varload build)")
            zf.write(fmu, f"resources/{model}.fmu")
    tmp.replace(target)
    return target


@dataclass(frozen=True)
class SystemDescription:
    """What the master needs from an .ssp, read once (paths point into an extracted folder)."""

    name: str
    components: dict[str, Path]
    connections: tuple[tuple[str, str, str, str], ...]
    parameters: dict[str, dict[str, object]]
    stop_time: float | None
    step_size: float | None = None  # the SSD's fixed-step master annotation, or the FMU's default


def _value(parameter):
    if parameter.type == "Real":
        return float(parameter.value)
    if parameter.type == "Integer":
        return int(parameter.value)
    if parameter.type == "Boolean":
        return parameter.value in ("true", "1")
    raise ValueError(f"parameter {parameter.name}: type {parameter.type} is not supported")


def read_system(ssp: Path, extracted: Path) -> SystemDescription:
    """Read ``ssp`` (validated against the SSP 1.0 schema) whose members are in ``extracted``."""
    from fmpy.ssp.ssd import Component, read_ssd

    ssd = read_ssd(str(ssp), validate=True)
    system = ssd.system
    components, parameters = {}, {}
    for element in system.elements:
        if not isinstance(element, Component):
            raise ValueError(
                f"{ssp.name}: element {element.name!r} is not an FMU component (nested "
                "systems and signal dictionaries are not supported)"
            )
        path = extracted / element.source
        if not path.is_file():
            raise FileNotFoundError(f"{ssp.name}: component {element.name!r} refers to missing {element.source}")
        components[element.name] = path
        values = {}
        for binding in element.parameterBindings:
            for pset in binding.parameterValues:
                values.update({p.name: _value(p) for p in pset.parameters})
        parameters[element.name] = values
    connections = []
    for c in system.connections:
        if c.startElement is None or c.endElement is None:
            raise ValueError(
                f"{ssp.name}: connection {c.startConnector} -> {c.endConnector} touches the "
                "system's own connectors, which are not supported"
            )
        for unit in (c.startElement, c.endElement):
            if unit not in components:
                raise ValueError(f"{ssp.name}: connection refers to unknown component {unit!r}")
        connections.append((c.startElement, c.startConnector, c.endElement, c.endConnector))
    # fmpy's reader skips DefaultExperiment: read it here
    root = ET.parse(extracted / "SystemStructure.ssd").getroot()
    exp = root.find("ssd:DefaultExperiment", NS)
    stop = None if exp is None or exp.get("stopTime") is None else float(exp.get("stopTime"))
    step = None  # OMSimulator's annotation is the one SSP tools write for a fixed step
    for master in root.iter(f"{{{NS['oms']}}}FixedStepMaster"):
        step = float(master.get("stepSize")) if master.get("stepSize") else None
    return SystemDescription(system.name, components, tuple(connections), parameters, stop, step)


def single_system(fmu: Path) -> SystemDescription:
    """One FMU as a system of one unit (named by its co-simulation model identifier), no
    connections, the FMU's own DefaultExperiment stop time."""
    from fmpy import read_model_description

    try:
        md = read_model_description(str(fmu))
    except Exception as err:  # fmpy's reader raises plain Exception (schema, XML syntax, not a zip)
        raise ValueError(f"{fmu.name} has no valid modelDescription.xml: {err}") from None
    if md.coSimulation is None:
        raise ValueError(f"{fmu.name} is not a co-simulation FMU (the master steps co-simulation units)")
    exp = md.defaultExperiment
    stop = None if exp is None or exp.stopTime is None else float(exp.stopTime)
    step = None if exp is None or exp.stepSize is None else float(exp.stepSize)
    name = md.coSimulation.modelIdentifier
    return SystemDescription(fmu.stem, {name: fmu}, (), {name: {}}, stop, step)
