"""Runs per second of ``varload.batch`` against the fmpy + dask loops a user would write, on the
native crane and SCARA pre-filter systems: a table of ROWS Sobol points of the uncertainty box.

- ours, 2 local workers: ``varload.batch(build/ssp/<system>.ssp, table, workers=2, save=False)``;
- ours, 2 dask workers: the same with ``scheduler=`` a LocalCluster of 2 single-threaded processes
  (tasks sized by the runs' measured time, ``cosim.executors.guided_chunks``);
- ours, 2 started local workers: ``pool=`` a ``worker_pool(2, None)`` started (and warmed by 20 rows)
  before the timer, as the dask cluster is: what a notebook that keeps its pool sees;
- fmpy simulate_fmu + dask: one ``fmpy.simulate_fmu`` task per row on the system's container FMU
  (``build/systems/<system>.fmu``), the pattern of a plain sweep (issue text: "a hand-written
  loop over simulate_fmu");
- fmpy reuse + dask: fmpy's examples/parameter_variation.py pattern, one FMU2Slave per chunk of
  rows, reset between rows, the step loop in Python.

Every run records the same outputs at every step and computes min / max / mean / RMS / final of
each where it ran. Horizon: the machine's study horizon, h = 10 ms (the study's step). Each
system is timed in two settings, the same on every side (table columns, which the container
FMU exposes too): the units' default ``max_substep`` (1 ms: ten RK4 substeps a step) and the
study's (``max_substep = h``, one substep: what ``varload reproduce`` and the robustness map
run). Needs a build: ``varload design scara && varload design crane && varload build``.

    python benchmarks/batch_vs_fmpy.py [--build build] [--rows 1000] [--setting default|one_substep ...]
        [--repeat 3] [--out benchmarks/results/batch_vs_fmpy.json]

Each column is the best of ``--repeat`` timings (timeit's rule: the machine's noise only ever
adds time), but fmpy's ``simulate_fmu``, timed once.
"""

import argparse
import itertools
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

import varload
from varload.cosim.executors import worker_pool
from varload.cosim.metrics import Metrics
from varload.cosim.sampling import sample_box
from varload.machines import MACHINES, fmi_name
from varload.study.systems import substep_overrides

SYSTEMS = {"crane_prefilter": "crane", "scara_prefilter": "scara"}
STEP = 1e-2
SETTINGS = ("default", "one_substep")  # max_substep: the units' 1 ms, or the study's h


OURS = ("ours_local_2", "ours_dask_2", "ours_local_2_started")


def table_for(system: str, machine, rows: int, setting: str = "default") -> pd.DataFrame:
    """ROWS Sobol points of the machine's box; with ``one_substep`` also each integrating unit's
    ``max_substep = h`` (``study.systems.substep_overrides``) as a column."""
    lo, hi = machine.bounds
    names = [f"plant.{fmi_name(u.name)}" for u in machine.uncertain]
    table = pd.DataFrame(sample_box(lo, hi, rows, "sobol", 0), columns=names)
    if setting == "one_substep":
        for unit, values in substep_overrides(system, STEP).items():
            for name, value in values.items():
                table[f"{unit}.{name}"] = value
    return table


def stats(columns, values) -> dict:
    """The metrics our batch computes (``cosim.metrics.Metrics``), on a (steps, outputs) array."""
    result = np.rec.fromarrays([np.zeros(len(values)), *values.T], names=["time", *columns])
    return Metrics()(result)


def fmpy_simulate(fmu: str, start: dict, outputs, stop: float) -> dict:
    from fmpy import simulate_fmu

    r = simulate_fmu(fmu, stop_time=stop, step_size=STEP, output_interval=STEP, start_values=start, output=outputs)
    return stats(outputs, np.column_stack([r[c] for c in outputs]))


def fmpy_reuse(fmu: str, starts: list[dict], outputs, stop: float) -> list[dict]:
    """fmpy's parameter_variation.py: one instance per chunk, reset per row, Python step loop."""
    import fmpy
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(fmu)
    unzip = extract(fmu)
    refs = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier)
    slave.instantiate()
    out_vrs = [refs[c] for c in outputs]
    results = []
    for start in starts:
        slave.reset()
        slave.setupExperiment()
        slave.setReal([refs[k] for k in start], list(start.values()))
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        n = int(round(stop / STEP))
        values = [slave.getReal(out_vrs)]
        for k in range(n):  # t = k h, not t += h: the same grid as ours
            slave.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
            values.append(slave.getReal(out_vrs))
        results.append(stats(outputs, np.array(values)))
    slave.terminate()
    slave.fmi2FreeInstance(slave.component)
    fmpy.freeLibrary(slave.dll._handle)
    return results


def on_dask(client, fn, items: list, fmu: str, outputs, stop: float) -> list:
    """``fn(fmu, item, outputs, stop)`` for every item as dask tasks, their results gathered."""
    n = len(items)
    return client.gather(client.map(fn, [fmu] * n, items, [outputs] * n, [stop] * n, pure=False))


def one_process(args, ssp, fmu, table, starts, outputs, stop, kw) -> dict:
    """us a step of a run on one core: ours in one started worker, fmpy's reuse loop in this
    process (the first ``--single-rows`` rows, best of ``--repeat``): what a run costs with
    nothing else on the machine (ours includes the batch's own start and end)."""
    n, steps = args.single_rows, round(stop / STEP)
    with tempfile.TemporaryDirectory() as out, worker_pool(1, None) as pool:
        varload.batch(ssp, table.iloc[:20], Path(out) / "w", pool=pool, **kw)
        ours = min(
            timed(lambda: varload.batch(ssp, table.iloc[:n], Path(out) / f"x{r}", pool=pool, **kw))
            for r in range(args.repeat)
        )
    fmpy_reuse(fmu, starts[:5], outputs, stop)  # its first instance's costs out of the timing
    theirs = min(timed(lambda: fmpy_reuse(fmu, starts[:n], outputs, stop)) for _ in range(args.repeat))
    return {"ours_1_started": 1e6 * ours / n / steps, "fmpy_reuse_1": 1e6 * theirs / n / steps, "rows": n}


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default="build")
    ap.add_argument("--rows", type=int, default=1000)
    ap.add_argument("--chunks", type=int, default=20, help="chunks of the fmpy reuse pattern (its n_chunks)")
    ap.add_argument("--setting", nargs="+", choices=SETTINGS, default=list(SETTINGS))
    ap.add_argument(
        "--repeat", type=int, default=3, help="best of REPEAT for every column but simulate_fmu (timeit's rule)"
    )
    ap.add_argument("--single-rows", type=int, default=200, help="rows of the one-process pair (0: skip it)")
    ap.add_argument("--out", default="benchmarks/results/batch_vs_fmpy.json")
    args = ap.parse_args()
    from distributed import Client, LocalCluster

    build = Path(args.build)
    report = {"rows": args.rows, "step": STEP, "repeat": args.repeat, "systems": {}}
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        client = Client(cluster)
        for (system, name), setting in itertools.product(SYSTEMS.items(), args.setting):
            machine = MACHINES[name]
            stop = machine.stop_time
            outputs = [f"plant.{o}" for o in machine.outputs]
            table = table_for(system, machine, args.rows, setting)
            ssp, fmu = str(build / "ssp" / f"{system}.ssp"), str(build / "systems" / f"{system}.fmu")
            starts = table.to_dict("records")
            times = {}
            with tempfile.TemporaryDirectory() as out:
                kw = dict(stop=stop, step=STEP, record=outputs, save=False, progress=False)
                runs = varload.batch(ssp, table, Path(out) / "a", workers=2, **kw)  # warm-up and check
                assert (runs["status"] == "ok").all(), runs["message"].iloc[0]

                def best(fn):
                    return min(timed(lambda: fn(r)) for r in range(args.repeat))

                times["ours_local_2"] = best(lambda r: varload.batch(ssp, table, Path(out) / f"b{r}", workers=2, **kw))
                times["ours_dask_2"] = best(
                    lambda r: varload.batch(ssp, table, Path(out) / f"c{r}", scheduler=client, **kw)
                )
                with worker_pool(2, None) as pool:  # started before the timer, as the dask cluster is; never recycled
                    varload.batch(ssp, table.iloc[:20], Path(out) / "d", pool=pool, **kw)
                    times["ours_local_2_started"] = best(
                        lambda r: varload.batch(ssp, table, Path(out) / f"e{r}", pool=pool, **kw)
                    )
            chunks = [starts[i :: args.chunks] for i in range(args.chunks)]
            # simulate_fmu once: about a minute a setting, and ten times slower than the rest
            times["fmpy_simulate_dask_2"] = timed(lambda: on_dask(client, fmpy_simulate, starts, fmu, outputs, stop))
            times["fmpy_reuse_dask_2"] = best(lambda r: on_dask(client, fmpy_reuse, chunks, fmu, outputs, stop))
            rate = {k: args.rows / v for k, v in times.items()}
            entry = {"horizon_s": stop, "seconds": times, "runs_per_s": rate}
            if args.single_rows:
                entry["one_process_us_per_step"] = one_process(args, ssp, fmu, table, starts, outputs, stop, kw)
            report["systems"].setdefault(system, {})[setting] = entry
            print(f"{system}, {setting} max_substep: {args.rows} rows, {stop:g} s at h = {STEP} s")
            for k, v in rate.items():
                ratios = " / ".join(f"{rate[o] / v:5.2f}" for o in OURS)
                print(f"  {k:22s} {v:7.1f} runs/s   ours (local / dask / started) / this: {ratios}")
            if args.single_rows:
                one = entry["one_process_us_per_step"]
                print(
                    f"  one process, us a step: ours {one['ours_1_started']:.2f}, fmpy reuse {one['fmpy_reuse_1']:.2f}"
                    f" ({one['fmpy_reuse_1'] / one['ours_1_started']:.2f}x)"
                )
        client.close()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=1))
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
