"""Scale of the robustness map: ``varload robustness`` over N vertices x 2
runs per system on this machine's 2 cores, with the units BUILD's systems hold (native by
default; pythonfmu with a build made by `--fmus python`).

    python benchmarks/robustness_scale.py BUILD [--vertices 200] [--step 1e-2]
        [--out benchmarks/results/robustness_scale.json]

BUILD is a folder with ssp/ (e.g. out/build after `varload reproduce`). The result gives the
wall time, runs per second, and the extrapolation to 10,000 vertices.
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

from varload.study.robustness import run_map


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("--vertices", type=int, default=200)
    ap.add_argument("--step", type=float, default=1e-2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/robustness_scale.json")
    args = ap.parse_args()
    rows = []
    print(f"{'system':8s} {'vertices':>8s} {'runs':>6s} {'wall s':>8s} {'runs/s':>8s} {'10k vertices, min':>18s}")
    for system in ("scara", "crane"):
        with tempfile.TemporaryDirectory(prefix="varload_robust_") as out:
            t0 = time.perf_counter()
            s = run_map(
                system,
                Path(out),
                n=args.vertices,
                step=args.step,
                build=Path(args.build),
                workers=args.workers,
                progress=False,
            )
            wall = time.perf_counter() - t0
        runs = 2 * args.vertices
        rows.append(
            {
                "system": system,
                "vertices": args.vertices,
                "runs": runs,
                "wall_s": wall,
                "runs_per_s": runs / wall,
                "minutes_for_10000": 20000 / (runs / wall) / 60,
                "finished": s["finished"],
                "workers": args.workers,
                "step": args.step,
            }
        )
        r = rows[-1]
        print(
            f"{system:8s} {args.vertices:8d} {runs:6d} {wall:8.1f} {r['runs_per_s']:8.2f} {r['minutes_for_10000']:18.1f}"
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
