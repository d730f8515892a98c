"""The four closed loops with every native unit as Model Exchange in one ODE (cosim/me_system.py)
against the monolithic Python loop (docs/fmus.md, "Model Exchange").

    varload build --out build
    python benchmarks/me_loops.py build

Per system (Table corner, 3 s SCARA / 5 s crane): the largest |plant output - monolithic| and the
wall time, for DOP853 (rtol 1e-10) and BDF with the exact Jacobian (rtol 1e-9) through the FMUs,
against the Python loop with DOP853 and LSODA (rtol 1e-10). JSON in benchmarks/results/.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from conformance.test_libcosim import OUTPUTS  # noqa: E402
from test_me_system import me_run  # noqa: E402

from varload.study.systems import SYSTEMS, machine_of  # noqa: E402


def main(build: Path) -> dict:
    from conformance import test_omsimulator_me as oms

    table = {}
    for name in sorted(SYSTEMS):
        row = {}
        for method in ("DOP853", "LSODA"):
            t0 = time.perf_counter()
            loop_result = _monolithic(oms, name, build, method)
            row[f"python_{method}_s"] = time.perf_counter() - t0
            if method == "DOP853":
                ref = loop_result
        for label, options in (
            ("fmu_DOP853", {}),
            ("fmu_BDF_jacobian", {"method": "BDF", "rtol": 1e-9, "jacobian": True}),
        ):
            res, seconds, n = me_run(name, build / "native", **options)
            y = np.column_stack([res[f"plant.{o}"] for o in OUTPUTS[machine_of(name)]])
            row[f"{label}_s"], row[f"{label}_evaluations"] = seconds, n
            row[f"{label}_max_error"] = float(np.abs(y - ref.y).max())
        table[name] = row
        print(name, {k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in row.items()})
    (Path(__file__).resolve().parent / "results" / "me_loops.json").write_text(json.dumps(table, indent=1) + "\n")
    return table


def _monolithic(oms, name, build, method):
    """The monolithic loop as the tests build it, with the design in build/designs if there."""
    from varload.controllers import closed_loop

    simulate = closed_loop.ClosedLoop.simulate
    closed_loop.ClosedLoop.simulate = lambda self, t, dt, **k: simulate(self, t, dt, method=method)
    try:
        return oms.monolithic(name, build / "designs")  # the designs the build's pre-filters came from
    finally:
        closed_loop.ClosedLoop.simulate = simulate


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "build"))
