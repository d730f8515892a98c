"""Wall and CPU time of the pre-filter designs of the main job, per system, wiring and method.

python benchmarks/design_time.py [--repeat 3] [--methods paper,multimodel] [--blas-threads default]
    [--out benchmarks/results/design_time.json]

Rows: the paper's method in both wirings (fitted cover; the SCARA's error wiring also with the
printed weights), the multimodel method (additive wiring only: it refuses the error wiring) and
its SCARA ``--order 4`` design, the ones ``varload reproduce`` makes. One BLAS thread per process
(``cosim.threads``, as the ``varload`` command and the study's workers run) unless
``--blas-threads default``: OpenBLAS's own thread pools, how the multimodel design was first timed.
"""

import argparse
import sys

from varload.cosim.threads import one_blas_thread

DEFAULT_THREADS = "--blas-threads=default" in sys.argv or ["--blas-threads", "default"] in [
    sys.argv[i : i + 2] for i in range(len(sys.argv))
]
if not DEFAULT_THREADS:
    one_blas_thread()  # before numpy's first import, which is when OpenBLAS reads it

import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from varload.controllers.prefilter.design import design  # noqa: E402

# (system, wiring, paper weights, method, order): the main job's designs
CASES = (
    [
        (system, wiring, paper, "paper", None)
        for system in ("scara", "crane")
        for wiring, paper in (("additive", False), ("error", False), ("error", True))
    ]
    + [("scara", "additive", False, "multimodel", None), ("scara", "additive", False, "multimodel", 4)]
    + [("crane", "additive", False, "multimodel", None)]
)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--methods", default="paper,multimodel", help="comma-separated (default both)")
    ap.add_argument("--blas-threads", choices=("one", "default"), default="one")
    ap.add_argument("--out", default="benchmarks/results/design_time.json")
    args = ap.parse_args()
    methods = args.methods.split(",")
    rows = []
    print(
        f"{'system':8s} {'wiring':9s} {'weights':8s} {'method':10s} {'order':>5s} {'best s':>8s} {'cpu s':>7s} "
        f"{'gamma':>9s} {'RS':>7s} {'K order':>8s} stable"
    )
    for system, wiring, paper, method, order in CASES:
        if method not in methods:
            continue
        times, cpu = [], []
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            d = design(system, wiring=wiring, paper_weights=paper, method=method, order=order)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        c = d.checks
        rows.append(
            {
                "system": system,
                "wiring": wiring,
                "weights": "paper" if paper else "fitted",
                "method": method,
                "order": order,
                "blas_threads": args.blas_threads,
                "seconds": min(times),
                "cpu_seconds": min(cpu),  # this process's CPU: less bent by other load than the wall time
                "gamma": c["gamma"],
                "rs_index": c["rs_index"],
                "K_order": c["K_order"],
                "K_stable": c["K_stable"],
                "candidates": len(c["method"]["candidates"]) if "method" in c else None,
            }
        )
        print(
            f"{system:8s} {wiring:9s} {rows[-1]['weights']:8s} {method:10s} {order or '-':>5} {min(times):8.2f} "
            f"{min(cpu):7.2f} {c['gamma']:9.1f} {c['rs_index']:7.4f} {c['K_order']:8d} {c['K_stable']}",
            flush=True,
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
