"""Each closed loop as one FMU: fmu-manipulation-toolbox's container around our unit FMUs.

The container is built from the packed ``.ssp`` itself -- its components, connections and
parameter bindings -- so the SSP stays the one source of truth for the wiring; the caller's
``exposed`` only chooses which parameters and outputs the container shows (the study's choice
is ``study.containers``). The container steps its units
one after the other in the order given (``-sequential``), each on the outputs just computed
by the units before it; the master's ``order="sequential"`` does the same, in the same
order (``Master.sequence``).

What the builder (2.0) leaves out and ``patch_model_description`` adds: the unit of every
exposed variable and the UnitDefinitions, copied from the unit FMU that owns it, and the
owning unit in the description where the same name exists in two units (plant.m4 is the true
load, feedback.m4 the feedback's nominal value).
"""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .archive import safe_extract
from .master import Master

STEP_SIZE = 1e-2  # the container's communication step of its units (the study's h)


def _json_value(value):
    """Python values as the container's start values (integers stay integers)."""
    if isinstance(value, bool) or isinstance(value, int):
        return value
    return float(value)


def description(ssp: Path, exposed: dict, step_size: float = STEP_SIZE) -> tuple[dict, dict, dict]:
    """The container's JSON description (fmucontainer's format), the variables it exposes as
    ``{container name: (unit, variable)}`` and the FMU file of each unit.

    ``exposed``: ``{"parameters": [(unit, variable), ...], "outputs": [...]}`` to show."""
    with Master(ssp) as master:
        sequence = master.sequence()
        files = {n: master.units[n].path.name for n in master.units}
        links = [[files[a], out, files[b], inp] for a, out, b, inp in master.description.connections]
        starts = [
            [files[n], var, _json_value(v)]
            for n, values in master.description.parameters.items()
            for var, v in values.items()
        ]
        chosen = {k: list(v) for k, v in exposed.items()}
        for unit, var in chosen["parameters"] + chosen["outputs"]:
            if unit not in master.units or var not in master.units[unit].variables:
                raise ValueError(f"{ssp.name}: cannot expose {unit}.{var}: no such variable")
    names = {f"{u}.{v}": (u, v) for u, v in chosen["parameters"] + chosen["outputs"]}
    desc = {
        "name": f"{ssp.stem}.fmu",
        "step_size": step_size,
        "sequential": True,
        "mt": False,
        "auto_link": False,
        "auto_input": False,
        "auto_output": False,
        "auto_parameter": False,
        "auto_local": False,
        "fmu": [files[n] for n in sequence],
        "link": links,
        "start": starts,
        "input": [[f"{u}.{v}", files[u], v] for u, v in chosen["parameters"]],
        "output": [[files[u], v, f"{u}.{v}"] for u, v in chosen["outputs"]],
    }
    return desc, names, files


def unit_definitions(units: dict, used) -> ET.Element:
    """The ``<UnitDefinitions>`` of a container: each unit name in ``used``, with the SI base
    unit, factor and offset that the unit FMUs' own definitions (``units``: name -> fmpy's
    Unit) give it."""
    root = ET.Element("UnitDefinitions")
    for name in sorted(used):
        unit = ET.SubElement(root, "Unit", name=name)
        base = units[name].baseUnit if name in units else None
        if base is not None:
            attrs = {
                k: str(getattr(base, k)) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad") if getattr(base, k, 0)
            }
            for k, default in (("factor", 1.0), ("offset", 0.0)):
                if getattr(base, k, default) not in (None, default):
                    attrs[k] = repr(float(getattr(base, k)))
            ET.SubElement(unit, "BaseUnit", attrs)
    return root


def patch_model_description(fmu: Path, names: dict, unit_fmus: dict[str, Path]) -> None:
    """Copy description and unit of every exposed variable from the unit FMU that owns it."""
    from fmpy import read_model_description

    owners = {u: read_model_description(str(p)) for u, p in unit_fmus.items()}
    by_name = {u: {v.name: v for v in md.modelVariables} for u, md in owners.items()}
    units = {d.name: d for md in owners.values() for d in md.unitDefinitions}
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        members = {i.filename: z.read(i) for i in z.infolist()}
    used = set()
    for node in root.find("ModelVariables"):
        target = names.get(node.get("name"))
        if target is None:
            continue
        var = by_name[target[0]][target[1]]
        if var.description and not var.description.startswith(f"{target[0]}:"):
            node.set("description", f"{target[0]}: {var.description}")  # plant.m4 vs feedback.m4
        real = node.find("Real")
        if real is not None and var.unit:
            real.set("unit", var.unit)
            used.add(var.unit)
    if used:
        old = root.find("UnitDefinitions")
        if old is not None:
            root.remove(old)
        defs = unit_definitions(units, used)
        children = list(root)
        after = next(i for i, c in enumerate(children) if c.tag in ("CoSimulation", "ModelExchange"))
        root.insert(after + 1, defs)
    members["modelDescription.xml"] = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    tmp.replace(fmu)


def build_container(ssp: Path, out_dir: Path, exposed: dict, step_size: float = STEP_SIZE) -> Path:
    """Write ``out_dir/<system>.fmu``: the closed loop of ``ssp`` as one co-simulation FMU that
    shows the ``exposed`` parameters and outputs (see ``description``)."""
    from fmu_manipulation_toolbox.assembly import Assembly

    ssp, out_dir = Path(ssp), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    desc, names, unit_files = description(ssp, exposed, step_size)
    with tempfile.TemporaryDirectory(prefix="varload_container_") as tmp:
        work = Path(tmp)
        safe_extract(ssp, work / "ssp")
        for fmu_name in unit_files.values():
            shutil.copy2(work / "ssp" / "resources" / fmu_name, work / fmu_name)
        (work / "container.json").write_text(json.dumps(desc, indent=1))
        quiet = logging.getLogger("fmu_manipulation_toolbox")
        level, quiet.level = quiet.level, logging.WARNING
        try:
            Assembly("container.json", fmu_directory=work).make_fmu()
        finally:
            quiet.setLevel(level)
        built = work / desc["name"]
        patch_model_description(built, names, {n: work / f for n, f in unit_files.items()})
        dest = out_dir / desc["name"]
        shutil.copy2(built, dest)
    return dest
