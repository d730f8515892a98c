"""Batch throughput: the 50-vertex grid of one system through
``cosim.batch.run_batch`` with 1 and 2 local worker processes, and through a dask
LocalCluster of 2 single-threaded worker processes; runs per second and the speed-up.

    python benchmarks/batch_throughput.py [build/ssp] [--system scara_nominal] [--step 1e-2]
        [--out benchmarks/results/batch_throughput.json]
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

from varload.cosim.batch import RunSpec, run_batch
from varload.machines.grid import crane_grid, scara_grid
from varload.plants.crane import CraneParams
from varload.plants.scara import ScaraParams
from varload.study.systems import SYSTEMS, vertex_parameters


def specs_for(system: str) -> list[RunSpec]:
    """The study's 50 vertices of ``system`` as batch runs."""
    scara = system.startswith("scara")
    params = (scara_grid() if scara else crane_grid()).params(ScaraParams() if scara else CraneParams())
    return [RunSpec(f"v{i:02d}", vertex_parameters(system, p), {"vertex": i}) for i, p in enumerate(params)]


def timed_batch(ssp: Path, specs, step: float, **kwargs) -> float:
    with tempfile.TemporaryDirectory(prefix="varload_bench_") as out:
        t0 = time.perf_counter()
        rows = run_batch(ssp, specs, out, stop=SYSTEMS[ssp.stem].stop_time, step=step, progress=False, **kwargs)
        wall = time.perf_counter() - t0
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        raise RuntimeError(f"{len(bad)} runs failed, e.g. {bad[0]['message']}")
    return wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("ssp_dir", nargs="?", default="build/ssp")
    ap.add_argument("--system", default="scara_nominal")
    ap.add_argument("--step", type=float, default=1e-2)
    ap.add_argument("--out", default="benchmarks/results/batch_throughput.json")
    args = ap.parse_args()
    ssp = Path(args.ssp_dir) / f"{args.system}.ssp"
    specs = specs_for(args.system)
    results = {"system": args.system, "runs": len(specs), "step": args.step}
    results["one_worker_s"] = timed_batch(ssp, specs, args.step, workers=1)
    results["two_workers_s"] = timed_batch(ssp, specs, args.step, workers=2)
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            results["dask_two_workers_s"] = timed_batch(ssp, specs, args.step, scheduler=client)
    results["speedup_two_workers"] = results["one_worker_s"] / results["two_workers_s"]
    results["dask_overhead"] = results["dask_two_workers_s"] / results["two_workers_s"] - 1.0
    n = len(specs)
    print(f"{args.system}, {n} vertices, h = {args.step} s, horizon {SYSTEMS[args.system].stop_time} s")
    print(f"{'path':22s} {'wall s':>8s} {'runs/s':>8s}")
    for key, label in (
        ("one_worker_s", "1 worker"),
        ("two_workers_s", "2 workers"),
        ("dask_two_workers_s", "dask, 2 workers"),
    ):
        print(f"{label:22s} {results[key]:8.1f} {n / results[key]:8.2f}")
    print(
        f"speed-up on 2 workers: {results['speedup_two_workers']:.2f}x; dask overhead "
        f"{100 * results['dask_overhead']:+.0f} % against local workers"
    )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
