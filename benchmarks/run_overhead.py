"""What a batch run costs besides its units' steps, on the native pre-filter systems: per run in
one process (one master kept over fmi2Reset, as a batch worker keeps it), the reset, the
initialisation and the steps apart, then the metrics; and the parent's rewrite of ``runs.csv``
for 1,000 and 10,000 rows. Each figure is the best of ``--repeat`` (timeit's rule).

    python benchmarks/run_overhead.py [--build build] [--runs 200] [--repeat 3] [--one-substep]
        [--out benchmarks/results/run_overhead.json]

Needs a build: ``varload design scara && varload design crane && varload build``.
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

from rerun_cost import H, overrides, substeps  # benchmarks/ is the script's folder, on sys.path

from varload.cosim import engine, kernel
from varload.cosim.master import Master
from varload.cosim.metrics import Metrics
from varload.cosim.sampling import sample_box
from varload.machines import MACHINES, fmi_name

SYSTEMS = {"crane_prefilter": "crane", "scara_prefilter": "scara"}


def per_run(ssp: Path, machine, runs: int, one_substep: bool) -> dict:
    """ms a run: reset, initialisation (its exchange included), the kernel's steps, metrics."""
    lo, hi = machine.bounds
    names = [fmi_name(u.name) for u in machine.uncertain]
    fixed = substeps(ssp, one_substep)
    metrics = Metrics()
    spent = dict.fromkeys(("reset", "initialize", "steps", "rest of the run", "metrics"), 0.0)
    steps_run, initialize = kernel.GaussSeidelKernel.run, Master.initialize

    def timing(fn, key):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - t0

        return timed

    kernel.GaussSeidelKernel.run, Master.initialize = timing(steps_run, "steps"), timing(initialize, "initialize")
    try:
        with Master(ssp, fixed, record=[f"plant.{o}" for o in machine.outputs]) as m:
            m.run(machine.stop_time, H)  # the first run fills what a reset keeps
            for k in spent:
                spent[k] = 0.0
            for p in sample_box(lo, hi, runs, "sobol", 0):
                t0 = time.perf_counter()
                m.reset(overrides(ssp, names, p, one_substep))
                t1 = time.perf_counter()
                result = m.run(machine.stop_time, H)
                t2 = time.perf_counter()
                metrics(result)
                t3 = time.perf_counter()
                spent["reset"] += t1 - t0
                spent["rest of the run"] += t2 - t1
                spent["metrics"] += t3 - t2
    finally:
        kernel.GaussSeidelKernel.run, Master.initialize = steps_run, initialize
    spent["rest of the run"] -= spent["steps"] + spent["initialize"]
    return {k: 1e3 * v / runs for k, v in spent.items()}


def index_rewrite(rows: int, columns: int = 30) -> float:
    """s to rewrite runs.csv of ``rows`` rows of floats (``cosim.engine._write_index``)."""
    data = [
        {"key": f"run{i:05d}", "status": "ok", **{f"m{j}": 0.1 * i + j / 7 for j in range(columns)}}
        for i in range(rows)
    ]
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        engine._write_index(Path(out), data)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default="build")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--one-substep", action="store_true", help="max_substep = h (the study's setting)")
    ap.add_argument("--out", default="benchmarks/results/run_overhead.json")
    args = ap.parse_args()
    report = {"h": H, "one_substep": args.one_substep, "runs": args.runs, "systems": {}}
    for system, name in SYSTEMS.items():
        ssp = Path(args.build) / "ssp" / f"{system}.ssp"
        tries = [per_run(ssp, MACHINES[name], args.runs, args.one_substep) for _ in range(args.repeat)]
        best = {k: min(t[k] for t in tries) for k in tries[0]}
        report["systems"][system] = best
        print(f"{system}: ms a run " + ", ".join(f"{k} {v:.3f}" for k, v in best.items()))
    for rows in (1000, 10000):
        seconds = min(index_rewrite(rows) for _ in range(args.repeat))
        report[f"index_rewrite_{rows}_s"] = seconds
        print(f"runs.csv of {rows} rows x 32 columns: rewritten in {seconds:.3f} s")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
