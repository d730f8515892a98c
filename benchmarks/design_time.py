"""Wall time of the pre-filter design per system and cover (the budget: < 5 s on 2 cores).

python benchmarks/design_time.py [--repeat 3] [--out benchmarks/results/design_time.json]
"""

import argparse
import json
import time
from pathlib import Path

from varload.controllers.prefilter.design import design


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/design_time.json")
    args = ap.parse_args()
    rows = []
    print(f"{'system':8s} {'wiring':9s} {'weights':8s} {'best s':>8s} {'gamma':>9s} {'RS':>7s} {'K order':>8s} stable")
    for system in ("scara", "crane"):
        for wiring, paper in (("additive", False), ("error", False), ("error", True)):
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                d = design(system, wiring=wiring, paper_weights=paper)
                times.append(time.perf_counter() - t0)
            c = d.checks
            rows.append(
                {
                    "system": system,
                    "wiring": wiring,
                    "weights": "paper" if paper else "fitted",
                    "seconds": min(times),
                    "gamma": c["gamma"],
                    "rs_index": c["rs_index"],
                    "K_order": c["K_order"],
                    "K_stable": c["K_stable"],
                }
            )
            print(
                f"{system:8s} {wiring:9s} {rows[-1]['weights']:8s} {min(times):8.2f} {c['gamma']:9.1f} "
                f"{c['rs_index']:7.4f} {c['K_order']:8d} {c['K_stable']}"
            )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
