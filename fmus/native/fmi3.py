"""The FMI 3.0 co-simulation twin of a native FMI 2.0 unit (fmus/native/fmi2.py's output).

Same generated model.c and runtime, the FMI 3 wrapper (runtime/fmi3_api.c) instead of the FMI 2
one, and the modelDescription translated: Real/Integer/Boolean become Float64/Int32/Boolean with
the same names, value references, causality, variability, units and start values; the FMI 2
index-based ModelStructure becomes value references; the guid is the instantiation token. FMI 3
wants exactly one independent variable: ``time``, value reference n (after the model's 0 .. n-1),
as fmi3_api.c serves it.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .fmi2 import CFLAGS, NativeBuildError, runtime_file

PLATFORM = "x86_64-linux"
FMI2_ONLY = ("fmi2_api.c", "fmi2_me.c", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
FMI3_SOURCES = ("fmi3_api.c", "fmi3_me.c")
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
ROOT_ATTRIBUTES = (
    "modelName",
    "instantiationToken",
    "description",
    "author",
    "version",
    "copyright",
    "license",
    "generationTool",
    "generationDateAndTime",
    "variableNamingConvention",
)
VARIABLE_ATTRIBUTES = (
    "name",
    "valueReference",
    "description",
    "causality",
    "variability",
    "initial",
    "canHandleMultipleSetPerTimeInstant",
)
# what <Real>, <Integer> and <Boolean> may carry over unchanged (declaredType would need the
# TypeDefinitions translated too, derivative the index -> value reference of ModelStructure)
TYPE_ATTRIBUTES = (
    "quantity",
    "unit",
    "displayUnit",
    "relativeQuantity",
    "min",
    "max",
    "nominal",
    "unbounded",
    "start",
    "reinit",
)
TIME = "time"
INDICATOR = "event_indicator["  # fmus/native/model_exchange.py names them so


def _translate(root: ET.Element) -> tuple[ET.Element, str, list[str]]:
    """(FMI 3 modelDescription root, modelIdentifier, C source files) from the FMI 2 root."""
    if root.get("fmiVersion") != "2.0" or root.find("CoSimulation") is None:
        raise NativeBuildError("not an FMI 2.0 co-simulation modelDescription")
    cs2 = root.find("CoSimulation")
    identifier = cs2.get("modelIdentifier")
    md = ET.Element("fmiModelDescription", fmiVersion="3.0")
    fmi3 = {
        "instantiationToken": root.get("guid"),
        "generationTool": "varload native FMI 3.0 "
        f"(fmus/native/fmi3.py) from {root.get('generationTool', 'an FMI 2.0 unit')}",
    }
    for name in ROOT_ATTRIBUTES:
        if fmi3.get(name, root.get(name)) is not None:
            md.set(name, fmi3.get(name, root.get(name)))
    me2 = root.find("ModelExchange")
    if me2 is not None:
        ET.SubElement(
            md,
            "ModelExchange",
            modelIdentifier=identifier,
            needsCompletedIntegratorStep="true",
            canGetAndSetFMUState="true",
            canSerializeFMUState="true",
            providesDirectionalDerivatives=me2.get("providesDirectionalDerivative", "false"),
        )
    ET.SubElement(
        md,
        "CoSimulation",
        modelIdentifier=identifier,
        canGetAndSetFMUState="true",
        canSerializeFMUState="true",
        canHandleVariableCommunicationStepSize="true",
        providesIntermediateUpdate="false",
        canReturnEarlyAfterIntermediateUpdate="false",
        hasEventMode="false",
        providesDirectionalDerivatives=cs2.get("providesDirectionalDerivative", "false"),
    )
    if root.find("TypeDefinitions") is not None:
        raise NativeBuildError(f"{identifier}: TypeDefinitions are not translated to FMI 3")
    units = root.find("UnitDefinitions")
    if units is not None:  # <Unit name><BaseUnit kg m s .../><DisplayUnit .../></Unit>: the same in FMI 3
        md.append(units)
    categories = root.find("LogCategories")
    if categories is not None:
        for category in categories:
            if category.get("description"):
                category.set("description", category.get("description").replace("fmi2", "fmi3"))
        md.append(categories)
    if root.find("DefaultExperiment") is not None:
        md.append(root.find("DefaultExperiment"))

    scalars = list(root.find("ModelVariables"))
    vrs = [int(sv.get("valueReference")) for sv in scalars]
    if sorted(vrs) != list(range(len(vrs))):
        raise NativeBuildError(f"{identifier}: value references must be 0 .. n-1, as fmi3_api.c assumes")
    if any(sv.get("name") == TIME for sv in scalars):
        raise NativeBuildError(f"{identifier}: a variable is named {TIME!r}, FMI 3's independent variable")
    variables = ET.SubElement(md, "ModelVariables")
    ET.SubElement(
        variables,
        "Float64",
        name=TIME,
        valueReference=str(len(vrs)),
        description="simulation time",
        causality="independent",
        variability="continuous",
    )
    for sv in scalars:
        kind = next(iter(sv))
        if kind.tag not in TYPES or set(kind.attrib) - set(TYPE_ATTRIBUTES) - {"derivative"}:
            raise NativeBuildError(
                f"{identifier}: variable {sv.get('name')}: <{kind.tag} "
                f"{' '.join(sorted(kind.attrib))}> has no FMI 3 translation here"
            )
        var = ET.SubElement(variables, TYPES[kind.tag])
        for name in VARIABLE_ATTRIBUTES:
            if sv.get(name) is not None:
                var.set(name, sv.get(name))
        for name in TYPE_ATTRIBUTES:
            if kind.get(name) is not None:
                var.set(name, kind.get(name))
        if kind.get("derivative") is not None:  # FMI 2: the state's 1-based index; FMI 3: its value reference
            var.set("derivative", str(vrs[int(kind.get("derivative")) - 1]))

    def refs(indices: str | None) -> str | None:  # FMI 2: 1-based indices; FMI 3: value references
        return None if indices is None else " ".join(str(vrs[int(i) - 1]) for i in indices.split())

    structure = ET.SubElement(md, "ModelStructure")
    for fmi2_list, fmi3_tag in (
        ("Outputs", "Output"),
        ("Derivatives", "ContinuousStateDerivative"),
        ("InitialUnknowns", "InitialUnknown"),
    ):
        for unknown in root.findall(f"ModelStructure/{fmi2_list}/Unknown"):
            element = ET.SubElement(structure, fmi3_tag, valueReference=refs(unknown.get("index")))
            if unknown.get("dependencies") is not None:
                element.set("dependencies", refs(unknown.get("dependencies")))
            if unknown.get("dependenciesKind") is not None:
                element.set("dependenciesKind", unknown.get("dependenciesKind"))
    for sv in scalars:  # FMI 3 lists the event indicators (FMI 2 counts them: numberOfEventIndicators)
        if sv.get("name").startswith(INDICATOR):
            ET.SubElement(structure, "EventIndicator", valueReference=sv.get("valueReference"))

    files = [f.get("name") for f in cs2.findall("SourceFiles/File") if f.get("name") not in FMI2_ONLY]
    return md, identifier, files + list(FMI3_SOURCES)


def _xml(root: ET.Element) -> bytes:
    ET.indent(root, "\t")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def _build_description(identifier: str, sources: list[str]) -> bytes:
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(root, "BuildConfiguration", modelIdentifier=identifier)
    files = ET.SubElement(config, "SourceFileSet", language="C99")
    for name in sources:
        ET.SubElement(files, "SourceFile", name=name)
    return _xml(root)


def _compile(sources: Path, files: list[str], output: Path) -> None:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise NativeBuildError(
            "no C compiler (cc/gcc) on PATH: the FMI 3 units are compiled at build time (apt-get install -y gcc)"
        )
    cmd = [cc, *CFLAGS, f"-I{sources}", "-o", str(output), *(str(sources / f) for f in files), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise NativeBuildError(f"compiling {output.name} failed: {' '.join(cmd)}\n{done.stderr[-4000:]}")


def to_fmi3(native_fmu2: Path, out_dir: Path) -> Path:
    """Write ``out_dir/<identifier>.fmu``, the FMI 3.0 co-simulation twin of a native FMI 2.0 unit.

    The generated C (sources/model.c, model_config.h) and the runtime come from ``native_fmu2``;
    runtime/fmi3_api.c and the FMI 3 headers replace the FMI 2 wrapper; the library is compiled
    with the flags of fmus/native/fmi2.py into binaries/x86_64-linux/. The modelDescription keeps
    every variable (name, value reference, causality, variability, unit, description, start)
    and adds the independent variable ``time`` (value reference n); sources/buildDescription.xml
    lists the C files.

    Parameters
    ----------
    native_fmu2 : Path
        A native FMI 2.0 unit written by ``fmus.native.fmi2.build_native`` (it has sources/).
    out_dir : Path
        Where the FMI 3.0 FMU goes (created if missing).

    Returns
    -------
    Path
        The FMI 3.0 FMU.

    Raises
    ------
    NativeBuildError
        When ``native_fmu2`` is not such a unit (no sources, a construct without an FMI 3
        translation here) or the C compiler fails.
    """
    native_fmu2, out_dir = Path(native_fmu2), Path(out_dir)
    with zipfile.ZipFile(native_fmu2) as z:
        names = z.namelist()
        md, identifier, files = _translate(ET.fromstring(z.read("modelDescription.xml")))
        with tempfile.TemporaryDirectory(prefix="varload_fmi3_") as tmp:
            sources = Path(tmp) / "sources"
            sources.mkdir()
            for name in names:
                if name.startswith("sources/") and not name.endswith("/") and Path(name).name not in FMI2_ONLY:
                    (sources / Path(name).name).write_bytes(z.read(name))
            for name in (*FMI3_SOURCES, *FMI3_HEADERS):
                shutil.copyfile(runtime_file(name), sources / name)
            missing = [f for f in files if not (sources / f).is_file()]
            if missing:
                raise NativeBuildError(f"{native_fmu2}: sources/ lacks {', '.join(missing)}")
            lib = Path(tmp) / f"{identifier}.so"
            _compile(sources, files, lib)
            out_dir.mkdir(parents=True, exist_ok=True)
            fmu = out_dir / f"{identifier}.fmu"
            with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as dst:
                dst.writestr("modelDescription.xml", _xml(md))
                dst.write(lib, f"binaries/{PLATFORM}/{identifier}.so")
                for f in sorted(sources.iterdir()):
                    dst.write(f, f"sources/{f.name}")
                dst.writestr("sources/buildDescription.xml", _build_description(identifier, files))
                for name in names:  # resources/unit_config.json: what the unit was built from
                    if name.startswith("resources/") and not name.endswith("/"):
                        dst.writestr(name, z.read(name))
                if "documentation/index.html" in names:  # the FMI 2 unit's page, told of FMI 3.0
                    from ..documentation import index_html

                    dst.writestr("documentation/index.html", index_html(md, "3.0"))
    return fmu


if __name__ == "__main__":  # python -m varload.fmus.native.fmi3 NATIVE_FMU2... OUT
    import sys

    for path in sys.argv[1:-1]:
        print(to_fmi3(Path(path), Path(sys.argv[-1])))
