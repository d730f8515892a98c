"""What it costs to get a fresh unit: per FMU, unpack +
instantiate + initialise + free through ``cosim.unit.Unit`` (what one batch run pays per
unit), instantiate + free of an already unpacked FMU, and fmi2Reset + initialise of a live
instance (the reuse a batch could do instead).

    python benchmarks/instantiate_cost.py [build/fmus] [--repeat 40] [--out benchmarks/results/instantiate_cost.json]
"""

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from varload.cosim.unit import Unit

MODELS = [
    "ScaraPlant",
    "ScaraFeedback",
    "ScaraReference",
    "ScaraPreFilter",
    "CranePlant",
    "CraneFeedback",
    "CraneReference",
    "CranePreFilter",
]


def per_call_ms(fn, repeat: int) -> float:
    fn()  # warm: the first instance imports the model's modules
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return 1e3 * (time.perf_counter() - t0) / repeat


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("fmu_dir", nargs="?", default="build/fmus")
    ap.add_argument("--repeat", type=int, default=40)
    ap.add_argument("--out", default="benchmarks/results/instantiate_cost.json")
    args = ap.parse_args()
    rows = []
    print(f"{'FMU':16s} {'unpack+inst+init+free':>22s} {'inst+free (unpacked)':>21s} {'reset+init':>11s}  (ms)")
    for model in MODELS:
        path = Path(args.fmu_dir) / f"{model}.fmu"
        if not path.is_file():
            continue

        def full():
            with Unit(path, "bench", logging_on=False) as u:
                u.initialize()

        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        from varload.cosim.archive import safe_extract

        folder = tempfile.mkdtemp(prefix="varload_bench_")
        safe_extract(path, folder)
        md = read_model_description(folder)

        def bare():
            fmu = FMU2Slave(
                guid=md.guid,
                unzipDirectory=folder,
                modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="bench",
            )
            fmu.instantiate(loggingOn=False)
            fmu.freeInstance()

        with Unit(path, "reuse", logging_on=False) as live:
            live.initialize()

            def reset():
                live._fmu.reset()
                live.initialize()

            r = {
                "fmu": model,
                "full_ms": per_call_ms(full, args.repeat),
                "bare_ms": per_call_ms(bare, args.repeat),
                "reset_ms": per_call_ms(reset, args.repeat),
            }
        shutil.rmtree(folder, ignore_errors=True)
        rows.append(r)
        print(f"{model:16s} {r['full_ms']:22.1f} {r['bare_ms']:21.1f} {r['reset_ms']:11.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
