"""How tight the main job's continuous check must be (study.claims.continuous_response).

The report gives the nominal vertex's distance between the co-simulation and the continuous
closed loop (monolithic DOP853). This solves the four loops (SCARA and crane, without and with
K of a build's designs) with several solvers and tolerances and prints each one's cost and its
distance to DOP853 at rtol 1e-10 at the 10 ms samples: what the chosen LSODA at rtol 1e-11
costs in accuracy against the step's own deviations (1e-4 and more at h = 1 ms).

    python benchmarks/continuous_tolerance.py BUILD_DIR   # e.g. out/build (designs/*.json)
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from varload.study.claims import continuous_response

SOLVERS = (
    ("DOP853", 1e-10, 1e-11),
    ("DOP853", 1e-8, 1e-9),
    ("LSODA", 1e-10, 1e-11),
    ("LSODA", 1e-11, 1e-12),
    ("LSODA", 1e-12, 1e-13),
)  # the first is the reference
HORIZONS = {"scara": 10.0, "crane": 20.0}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("--out", default="benchmarks/results/continuous_tolerance.json")
    args = ap.parse_args()
    rows = []
    print(f"{'loop':16s} {'method':>7s} {'rtol':>7s} {'seconds':>8s} {'max |y - y(DOP853 1e-10)|':>26s}")
    for system, horizon in HORIZONS.items():
        for design in (None, Path(args.build) / "designs" / f"{system}.json"):
            base = None
            for method, rtol, atol in SOLVERS:
                start = time.perf_counter()
                y = continuous_response(system, design, horizon, 1e-2, method=method, rtol=rtol, atol=atol)
                seconds = time.perf_counter() - start
                base = y if base is None else base
                dist = float(np.abs(y - base).max())
                label = f"{system}_{'additive' if design else 'nominal'}"
                rows.append(
                    {"loop": label, "method": method, "rtol": rtol, "atol": atol, "seconds": seconds, "distance": dist}
                )
                print(f"{label:16s} {method:>7s} {rtol:7.0e} {seconds:8.2f} {dist:26.2e}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
