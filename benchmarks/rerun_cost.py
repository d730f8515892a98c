"""us per macro step of the native systems as a batch runs them: one instance set, fmi2Reset and
new plant parameters (Sobol points of the machine's box) before every run, h = 10 ms over the
machine's study horizon, our master's C loop, nothing recorded. The first run of an instance is
timed apart: a Reference reads its outputs back, and a pre-filter keeps its exp(M h), only from
the second run on.

    python benchmarks/rerun_cost.py BUILD [BUILD ...] [--runs 100] [--repeat 3] [--one-substep]
        [--out benchmarks/results/rerun_cost.json]

BUILD is a ``varload build`` output folder (its ``ssp/``); give two to compare the units of two
commits built from the same designs. Each figure is the best of ``--repeat`` (timeit's rule);
"fastest" is the fastest single run after fmi2Reset, the steadiest figure on a shared machine.
With two or more builds it also runs 5 of the rows on each (one instance, fmi2Reset between
them, every output recorded) and says whether all builds gave the same doubles.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from varload.cosim.master import Master
from varload.cosim.sampling import sample_box
from varload.machines import MACHINES, fmi_name
from varload.study.systems import substep_overrides

SYSTEMS = {"crane_prefilter": "crane", "scara_prefilter": "scara", "crane_nominal": "crane", "scara_nominal": "scara"}
H = 1e-2


def substeps(ssp: Path, one_substep: bool) -> dict:
    """With ``one_substep``, each integrating unit's ``max_substep = h`` (the study's setting)."""
    return substep_overrides(ssp.stem, H) if one_substep else {}


def overrides(ssp: Path, names, point, one_substep: bool) -> dict:
    """A run's parameters: the plant's point, and ``substeps``."""
    out = substeps(ssp, one_substep)
    out.setdefault("plant", {}).update(zip(names, map(float, point)))
    return out


def cost(ssp: Path, machine, runs: int, one_substep: bool = False) -> tuple[float, float, float]:
    """us per step: of an instance's first run, of the next ``runs`` runs after fmi2Reset (their
    mean), and of the fastest of them (what the units cost when the machine's noise left a run alone)."""
    lo, hi = machine.bounds
    names = [fmi_name(u.name) for u in machine.uncertain]
    points = sample_box(lo, hi, runs, "sobol", 0)
    steps = round(machine.stop_time / H)
    with Master(ssp, substeps(ssp, one_substep), record=[]) as m:
        t0 = time.perf_counter()
        m.run(machine.stop_time, H)
        first = time.perf_counter() - t0
        times = []
        for p in points:
            t0 = time.perf_counter()
            m.reset(overrides(ssp, names, p, one_substep))
            m.run(machine.stop_time, H)
            times.append(time.perf_counter() - t0)
    return 1e6 * first / steps, 1e6 * sum(times) / runs / steps, 1e6 * min(times) / steps


def outputs(ssp: Path, machine, rows: int = 5) -> list[np.ndarray]:
    """Every output at every step of ``rows`` runs on one instance (fmi2Reset between them)."""
    lo, hi = machine.bounds
    names = [fmi_name(u.name) for u in machine.uncertain]
    with Master(ssp, record=None) as m:
        runs = []
        for p in sample_box(lo, hi, rows, "sobol", 0):
            m.reset({"plant": dict(zip(names, map(float, p)))})
            r = m.run(machine.stop_time, H)
            runs.append(np.array(r.tolist()))
        return runs


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("builds", nargs="+")
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--one-substep", action="store_true", help="max_substep = h (the study's setting)")
    ap.add_argument("--out", default="benchmarks/results/rerun_cost.json")
    args = ap.parse_args()
    rows = []
    setting = "one RK4 substep" if args.one_substep else "max_substep 1 ms"
    print(f"us per step at h = {H} s, {setting} (first run / runs after fmi2Reset: mean, fastest)")
    for system, name in SYSTEMS.items():
        line = f"{system:16s}"
        for build in args.builds:
            ssp = Path(build) / "ssp" / f"{system}.ssp"
            first, rerun, fastest = (
                min(v)
                for v in zip(*(cost(ssp, MACHINES[name], args.runs, args.one_substep) for _ in range(args.repeat)))
            )
            rows.append(
                {
                    "build": build,
                    "system": system,
                    "first_us": first,
                    "rerun_us": rerun,
                    "fastest_rerun_us": fastest,
                    "h": H,
                    "one_substep": args.one_substep,
                }
            )
            line += f"  {build}: {first:5.2f} / {rerun:5.2f}, {fastest:5.2f}"
        if len(args.builds) > 1:
            runs = [outputs(Path(b) / "ssp" / f"{system}.ssp", MACHINES[name]) for b in args.builds]
            same = all(
                np.array_equal(a.view(np.uint64), b.view(np.uint64)) for r in runs[1:] for a, b in zip(runs[0], r)
            )
            rows.append({"system": system, "same_doubles": same})
            line += "  same doubles" if same else "  OUTPUTS DIFFER"
        print(line)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
