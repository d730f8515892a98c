"""Co-simulation vs the continuous monolithic loop over the full horizons.

    python benchmarks/convergence.py [build/ssp] [--out benchmarks/results/convergence.json]

For each system without pre-filter, at the nominal point and at Table corners, the largest
deviation of the co-simulated outputs from solve_ivp (rtol 1e-12) at h = 10 ms (the study's
step, one RK4 substep), 1 ms and 0.1 ms.
Needs ``varload build`` first. Takes a few minutes (0.1 ms runs).
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from varload.controllers.closed_loop import crane_loop, scara_loop
from varload.cosim.master import Master
from varload.study.metrics import OUTPUTS

SCARA_OUT, CRANE_OUT = OUTPUTS["scara"], OUTPUTS["crane"]
from varload.plants.crane import CraneParams
from varload.plants.scara import ScaraParams
from varload.study.systems import SYSTEMS, substep_overrides, vertex_parameters

CASES = [
    ("scara_nominal", ScaraParams(), scara_loop, SCARA_OUT),
    ("scara_nominal", ScaraParams(m4=2.0, Fv1=0.8, Fv3=0.02), scara_loop, SCARA_OUT),
    ("crane_nominal", CraneParams(), crane_loop, CRANE_OUT),
    ("crane_nominal", CraneParams(m=1.6, M=0.2), crane_loop, CRANE_OUT),
    ("crane_nominal", CraneParams(m=1.6, M=0.6), crane_loop, CRANE_OUT),
]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("ssp_dir", nargs="?", default="build/ssp")
    ap.add_argument("--out", default="benchmarks/results/convergence.json")
    args = ap.parse_args()
    rows = []
    print(f"{'system':15s} {'vertex':32s} {'h=10ms':>9s} {'h=1ms':>9s} {'h=0.1ms':>9s} {'ratio':>6s} {'s':>6s}")
    for system, p, make, names in CASES:
        T = SYSTEMS[system].stop_time
        ref = make(p).simulate(T, 1e-3, rtol=1e-12, atol=1e-12).y
        dev, t0 = {}, time.perf_counter()
        for h in (1e-2, 1e-3, 1e-4):
            over = vertex_parameters(system, p)
            if h == 1e-2:  # as varload reproduce runs it
                for unit, values in substep_overrides(system, h).items():
                    over.setdefault(unit, {}).update(values)
            with Master(Path(args.ssp_dir) / f"{system}.ssp", over, record=names) as m:
                res = m.run(T, h)
            co = np.column_stack([res[n] for n in names])
            co = co[:: int(round(1e-3 / h))] if h < 1e-3 else co
            ref_h = ref[:: int(round(h / 1e-3))] if h > 1e-3 else ref
            dev[h] = float(np.abs(co - ref_h).max())
        vertex = ", ".join(f"{k}={v:g}" for k, v in vertex_parameters(system, p)["plant"].items())
        rows.append(
            {
                "system": system,
                "vertex": vertex,
                "dev_10ms": dev[1e-2],
                "dev_1ms": dev[1e-3],
                "dev_0.1ms": dev[1e-4],
                "seconds": time.perf_counter() - t0,
            }
        )
        print(
            f"{system:15s} {vertex[:32]:32s} {dev[1e-2]:9.2e} {dev[1e-3]:9.2e} {dev[1e-4]:9.2e} "
            f"{dev[1e-3] / dev[1e-4]:6.1f} {rows[-1]['seconds']:6.1f}"
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
