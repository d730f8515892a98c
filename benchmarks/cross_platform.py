"""The native units on the other platforms against this machine's run (docs/fmus.md, "Platforms").

    varload build --out build            # every platform whose toolchain is present
    python benchmarks/cross_platform.py build

For each of the four closed loops, the nominal point and a Table corner, the full horizon at
h = 10 ms and 1 s at 1 ms (``study.hosts.closed_loop_runs``), FMI 2.0 and 3.0: the C host runs
the x86_64-windows units under Wine and the aarch64-linux units under qemu-user, and the largest
deviation from the varload master's run of the linux64 units is printed, relative to
max(1, |y|), with the wall time of the emulated runs. JSON in benchmarks/results/.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from varload.cosim.master import Master  # noqa: E402
from varload.study import hosts  # noqa: E402

SYSTEMS = ["scara_nominal", "scara_prefilter", "crane_nominal", "crane_prefilter"]


def main(build: Path) -> dict:
    table = {}
    with tempfile.TemporaryDirectory(prefix="varload_cross_bench_") as tmp:
        with hosts.wine_session(Path(tmp) / "wine") as wine_env:
            for target in ("x86_64-windows", "aarch64-linux"):
                prefix, why = hosts.runner(target)
                if prefix is None:
                    print(f"skipped {target}: {why}")
                    continue
                for version in ("2", "3"):
                    for system in SYSTEMS:
                        worst, seconds, runs = 0.0, 0.0, 0
                        for point, step, stop, params in hosts.closed_loop_runs(system):
                            with Master(build / "ssp" / f"{system}.ssp", params) as m:
                                ref = m.run(stop, step)
                            t0 = time.perf_counter()
                            code, res, err = hosts.run_system(
                                build / "ssp" / f"{system}.ssp",
                                target,
                                Path(tmp) / f"{target}{version}{system}{point}{step}",
                                stop=stop,
                                step=step,
                                parameters=params,
                                fmi=version,
                                fmi3_dir=build / "fmi3",
                                env=wine_env if target.endswith("windows") else None,
                            )
                            seconds += time.perf_counter() - t0
                            if code != 0:
                                raise SystemExit(f"{target} FMI {version} {system} {point}: exit {code}\n{err[-1500:]}")
                            for n in ref.dtype.names:
                                worst = max(
                                    worst, float(np.max(np.abs(res[n] - ref[n]) / np.maximum(1.0, np.abs(ref[n]))))
                                )
                            runs += 1
                        table[f"{target} FMI {version} {system}"] = {
                            "worst_rel": worst,
                            "seconds": seconds,
                            "runs": runs,
                        }
                        print(
                            f"{target:15s} FMI {version} {system:16s} worst |dy|/max(1,|y|) = {worst:.2g}   "
                            f"{runs} runs in {seconds:.1f} s"
                        )
    out = Path(__file__).parent / "results" / "cross_platform.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(table, indent=1))
    return table


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "build"))
