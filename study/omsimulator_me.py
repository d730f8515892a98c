"""The four closed loops in OpenModelica's OMSimulator with every unit as Model Exchange.

OMSimulator picks an FMU's interface from the system it sits in, not from the FMU: a weakly
coupled system (the ``oms:FixedStepMaster`` our SSDs carry) instantiates co-simulation, a
strongly coupled one ("sc", ``oms:VariableStepSolver``) Model Exchange, all of its FMUs' states
in one CVODE (BDF, dense Newton). ``me_ssp`` rewrites a .ssp into that kind, readable by both
of its importers:

- the command line's (C++, what OMEdit uses): the ``oms:VariableStepSolver`` child of the
  system's ``oms:SimulationInformation``; it refuses annotations on components;
- the Python API's: the ``name``/``method``/``tolerance`` attributes of the same element, a
  solver its components are put on with ``SSP.setSolver`` (``run``; one solver: an sc root).

Each component also says ``implementation="ModelExchange"`` (SSP 1.0's attribute for it).
CVODE's absolute tolerance is OMSimulator's: ``rtol`` times each state's nominal (1 here).
``max_step`` is CVODE's largest step and OMSimulator's output interval.

``python -m varload.study.omsimulator_me SSP STOP OUT [--rtol R] [--max-step H]`` runs one through the
Python API (a process per run: the API holds one global model); OMSimulator's
``lib/x86_64-linux-gnu`` must be on PYTHONPATH.
"""

from __future__ import annotations

import argparse
import zipfile
from pathlib import Path

from lxml import etree as ET

from varload.cosim.ssp import NS, parameter_set_xml

SOLVER = "cvode"  # the name of the one solver (Python API) and the method (both importers)
SSD = "SystemStructure.ssd"


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def me_ssd(data: bytes, *, rtol: float, max_step: float, initial_step: float = 1e-6, min_step: float = 1e-12) -> bytes:
    """SystemStructure.ssd ``data`` with its system strongly coupled (CVODE) and its FMUs
    declared Model Exchange."""
    root = ET.fromstring(data)
    system = root.find(_q("ssd", "System"))
    info = system.find(
        f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}/{_q('oms', 'Annotations')}/"
        f"{_q('oms', 'SimulationInformation')}"
    )
    if info is None:
        raise ValueError("the system has no org.openmodelica SimulationInformation annotation")
    for child in list(info):  # the FixedStepMaster: a weakly coupled (co-simulation) system
        info.remove(child)
    info.attrib.clear()
    info.attrib.update({"name": SOLVER, "method": SOLVER, "tolerance": repr(rtol)})
    ET.SubElement(
        info,
        _q("oms", "VariableStepSolver"),
        {
            "description": SOLVER,
            "relativeTolerance": repr(rtol),
            "minimumStepSize": repr(min_step),
            "maximumStepSize": repr(max_step),
            "initialStepSize": repr(initial_step),
        },
    )
    for component in system.iterfind(f"{_q('ssd', 'Elements')}/{_q('ssd', 'Component')}"):
        component.set("implementation", "ModelExchange")
    return ET.tostring(root, xml_declaration=True, encoding="UTF-8")


def me_ssp(ssp: Path, dest: Path, *, rtol: float, max_step: float, values: dict | None = None) -> Path:
    """``ssp`` as ``dest`` with ``me_ssd``'s system, and the parameter sets of the units in
    ``values`` ({unit: {name: value}}) rewritten with them."""
    values = values or {}
    with zipfile.ZipFile(ssp) as src, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == SSD:
                data = me_ssd(data, rtol=rtol, max_step=max_step)
            elif item.filename.endswith(".ssv") and Path(item.filename).stem in values:
                data = parameter_set_xml(values[Path(item.filename).stem])
            dst.writestr(item, data)
    return Path(dest)


def run(ssp: Path, stop: float, out: Path, *, rtol: float, max_step: float) -> None:
    """Simulate an ``me_ssp`` file with OMSimulator's Python API to ``stop``, the CSV in ``out``."""
    from OMSimulator import SSP, CRef

    model = SSP(str(ssp))
    system = model.activeVariant.system
    for component in list(system.elements):
        model.setSolver(CRef(str(system.name), str(component)), SOLVER)
    instance = model.instantiate()
    instance.setResultFile(str(out))
    instance.setStopTime(stop)
    instance.setTolerance(rtol)
    # a solver's stepSize would reach the sc root as a fixed step (minimum = maximum): CVODE then
    # cannot shorten its step after the reference's time event and stops with |h| = hmin
    instance.setVariableStepSize(1e-6, 1e-12, max_step)
    instance.initialize()
    instance.simulate()
    instance.terminate()
    instance.delete()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m varload.study.omsimulator_me", description=run.__doc__)
    parser.add_argument("ssp", type=Path)
    parser.add_argument("stop", type=float)
    parser.add_argument("out", type=Path)
    parser.add_argument("--rtol", type=float, default=1e-10)
    parser.add_argument("--max-step", type=float, default=1e-3)
    a = parser.parse_args(argv)
    run(a.ssp, a.stop, a.out, rtol=a.rtol, max_step=a.max_step)


if __name__ == "__main__":
    main()
