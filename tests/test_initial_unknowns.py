"""The InitialUnknowns are exact (fmus/dependencies.py traces them): perturbing a parameter or
input that an output's InitialUnknown does not list leaves that output's initial value
bit-identical, in the pythonfmu and in the native units; the plants' lists are what eqs 13 and
24 give, not every parameter."""

import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from test_fuzz import MODELS, Extracted


def initial_unknowns(fmu) -> dict[str, set[str]]:
    """{output: names its InitialUnknown lists} from the FMU's modelDescription (FMI 2 indices)."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    names = [sv.get("name") for sv in root.find("ModelVariables")]
    return {
        names[int(u.get("index")) - 1]: {names[int(i) - 1] for i in u.get("dependencies", "").split()}
        for u in root.findall("ModelStructure/InitialUnknowns/Unknown")
    }


def perturbed(var):
    """A valid value other than the start value (every bound here is a bound at 0 or +-pi/2)."""
    if var.type == "Boolean":
        return var.start != "true"
    if var.type == "Integer":
        return (int(var.start) + 1) % 4  # reference.kind: another kind
    start = float(var.start)
    return start * 1.125 if start else 0.125


def initial_outputs(unit: Extracted, change=None):
    """The outputs read in initialisation mode, after setting ``change = (variable, value)``;
    None when the unit refuses that value."""
    fmu, _ = unit.instance()
    outputs = [v.valueReference for v in unit.md.modelVariables if v.causality == "output"]
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        if change is not None:
            var, value = change
            {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean}[var.type](
                [var.valueReference], [value]
            )
        return np.array(fmu.getReal(outputs))
    except FMICallException:
        return None
    finally:  # still in initialisation mode, where FMI 2.0.4 allows fmi2FreeInstance but not fmi2Terminate
        fmu.freeInstance()


@pytest.mark.parametrize("model", MODELS)
def test_unlisted_variable_does_not_move_the_initial_output(fmu_dir, native_dir, model):
    for folder in (fmu_dir, native_dir):
        unit = Extracted(folder / f"{model}.fmu")
        listed = initial_unknowns(folder / f"{model}.fmu")
        outputs = [v.name for v in unit.md.modelVariables if v.causality == "output"]
        base = initial_outputs(unit)
        moved = 0
        for var in unit.md.modelVariables:
            if var.causality not in ("parameter", "input"):
                continue
            after = initial_outputs(unit, (var, perturbed(var)))
            if after is None:  # only D[i,j] outside the design's pattern must stay 0
                assert model.endswith("PreFilter") and var.name.startswith("D["), var.name
                continue
            for name, a, b in zip(outputs, base, after):
                if var.name not in listed[name]:
                    assert a == b, f"{folder.name}/{model}: {var.name} moves {name} ({a!r} -> {b!r}) unlisted"
                moved += a != b
        assert moved > 0  # the perturbations reach the outputs at all


def test_plant_initial_outputs_depend_on_their_start_values_only(fmu_dir):
    scara = initial_unknowns(fmu_dir / "ScaraPlant.fmu")
    assert all(scara[f"q[{i}]"] == {f"q0[{i}]"} and scara[f"qd[{i}]"] == {f"qd0[{i}]"} for i in range(1, 5))
    crane = initial_unknowns(fmu_dir / "CranePlant.fmu")
    assert crane["xm"] == {"R0", "rho", "L0", "theta0"} and crane["zm"] == {"L0", "theta0"}  # eq 24
    assert crane["Ld"] == {"Ld0"}
    # the feedback's zeta outputs start at their parameters; tau[3] of the slide reads joint 3 only
    assert initial_unknowns(fmu_dir / "CraneFeedback.fmu")["zeta1"] == {"zeta1_0"}
    tau3 = initial_unknowns(fmu_dir / "ScaraFeedback.fmu")["tau[3]"]
    assert {"m3", "m4", "g", "Fv[3]", "q[3]", "qd[3]"} <= tau3 and not any("[1]" in n or "[2]" in n for n in tau3)
