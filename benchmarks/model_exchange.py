"""The cost of Model Exchange per native unit (docs/fmus.md, "Model Exchange").

    varload build --out build
    python benchmarks/model_exchange.py build

In C, through the FMI 2.0 ME interface (benchmarks/me_cost/me_cost.c, no Python between the
calls): one derivative evaluation (fmi2SetContinuousStates + fmi2GetDerivatives at a new state)
and one full Jacobian d(derivatives, outputs)/d(states, inputs) (one
fmi2GetDirectionalDerivative per known). Beside it, in Python, one call of the unit's own
``derivatives()`` (the maths the C is generated from). JSON in benchmarks/results/.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import timeit
import zipfile
from pathlib import Path

from fmpy import read_model_description

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from varload.fmus.base import slave_class  # noqa: E402
from varload.fmus.build import unit_module  # noqa: E402
from varload.fmus.native.fmi2 import runtime_file  # noqa: E402

UNITS = ["ScaraPlant", "CranePlant", "ScaraFeedback", "CraneFeedback", "ScaraPreFilter", "CranePreFilter"]
HARNESS = Path(__file__).resolve().parent / "me_cost" / "me_cost.c"


def _python_cost(fmu: Path, model: str, tmp: Path) -> float | None:
    """Seconds per call of the Python unit's derivatives() at its start state (None: no state)."""
    with zipfile.ZipFile(fmu) as z:
        if "resources/unit_config.json" in z.namelist():
            (tmp / "unit_config.json").write_bytes(z.read("resources/unit_config.json"))
    slave = slave_class(f"{unit_module(model)}.py")(instance_name="cost", resources=str(tmp))
    slave.configure()
    slave.start()
    if not slave.hidden_state:
        return None
    n, total = 2000, timeit.timeit(slave.derivatives, number=2000)
    return total / n


def main(build: Path) -> dict:
    cc = shutil.which("cc") or shutil.which("gcc")
    table = {}
    with tempfile.TemporaryDirectory(prefix="varload_me_cost_") as tmp:
        tmp = Path(tmp)
        for name in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
            shutil.copyfile(runtime_file(name), tmp / name)
        exe = tmp / "me_cost"
        subprocess.run([cc, "-O2", f"-I{tmp}", "-o", str(exe), str(HARNESS), "-ldl"], check=True)
        for model in UNITS:
            fmu = build / "native" / f"{model}.fmu"
            if not fmu.is_file():
                print(f"skipped {model}: {fmu} missing (varload build --out {build}; the pre-filters need a design)")
                continue
            md = read_model_description(str(fmu))
            folder = tmp / model
            zipfile.ZipFile(fmu).extractall(folder)
            vr = {v.name: v.valueReference for v in md.modelVariables}
            states = [d.variable.derivative.name for d in md.derivatives]
            inputs = [v.name for v in md.modelVariables if v.causality == "input"]
            outputs = [v.name for v in md.modelVariables if v.causality == "output"]
            knowns = [vr[n] for n in states + inputs]
            unknowns = [d.variable.valueReference for d in md.derivatives] + [vr[n] for n in outputs]
            lib = folder / "binaries" / "linux64" / f"{md.modelExchange.modelIdentifier}.so"
            done = subprocess.run(
                [
                    str(exe),
                    str(lib),
                    md.guid,
                    str(len(states)),
                    str(len(knowns)),
                    str(len(unknowns)),
                    *map(str, knowns + unknowns),
                ],
                capture_output=True,
                text=True,
                check=True,
            )
            derivative, jacobian = map(float, done.stdout.split()[:2])
            py_dir = tmp / f"py_{model}"
            py_dir.mkdir()
            python = _python_cost(fmu, model, py_dir)
            table[model] = {
                "states": len(states),
                "inputs": len(inputs),
                "outputs": len(outputs),
                "derivative_s": derivative if states else None,
                "jacobian_s": jacobian,
                "python_derivatives_s": python,
            }
    print("| unit | states | inputs | outputs | one derivative (C) | one Jacobian (C) | derivatives() in Python |")
    print("|---|---|---|---|---|---|---|")
    for model, r in table.items():
        us = lambda s: "-" if s is None else f"{s * 1e6:.2f} us"  # noqa: E731
        print(
            f"| {model} | {r['states']} | {r['inputs']} | {r['outputs']} | {us(r['derivative_s'])} | "
            f"{us(r['jacobian_s'])} | {us(r['python_derivatives_s'])} |"
        )
    out = Path(__file__).resolve().parent / "results" / "model_exchange.json"
    out.write_text(json.dumps(table, indent=1) + "\n")
    return table


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "build"))
