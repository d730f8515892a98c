"""Native against pythonfmu units: us per macro step at h = 1 ms on the four
systems, our master's C loop on both kinds, libcosim and ecos on the same native SSPs.

    python benchmarks/native_speed.py NATIVE_SSP_DIR PYTHON_SSP_DIR [--steps 20000]
        [--repeat 3] [--out benchmarks/results/native_speed.json]

e.g. `varload build --out /tmp/bn --design D` (native, the default) and
`varload build --fmus python --out /tmp/bp --design D`, then /tmp/bn/ssp /tmp/bp/ssp. The
pythonfmu systems run 10x fewer steps (they are much slower per step). Each of our master's
figures is the best of ``--repeat`` runs (timeit's rule: on a shared machine single runs vary).
"""

import argparse
import json
from pathlib import Path

from step_cost import SYSTEMS, ecos_cost, kernel_cost, libcosim_cost


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("native_dir")
    ap.add_argument("python_dir")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/native_speed.json")
    args = ap.parse_args()
    rows = []
    print("us per step at h = 1 ms")
    print(f"{'system':16s} {'native':>8s} {'pythonfmu':>10s} {'ratio':>7s} {'libcosim':>9s} {'ecos':>8s}")
    for name in SYSTEMS:
        native, python = Path(args.native_dir) / f"{name}.ssp", Path(args.python_dir) / f"{name}.ssp"
        if not (native.is_file() and python.is_file()):
            continue
        c = min(kernel_cost(native, args.steps) for _ in range(args.repeat))
        py = min(kernel_cost(python, max(200, args.steps // 10)) for _ in range(args.repeat))
        lc, ec = libcosim_cost(native, args.steps), ecos_cost(native, args.steps)
        rows.append(
            {
                "system": name,
                "native_us": c,
                "pythonfmu_us": py,
                "ratio": py / c,
                "libcosim_native_us": lc,
                "ecos_native_us": ec,
                "h": 1e-3,
                "steps": args.steps,
            }
        )
        shown = [f"{v:9.1f}" if v is not None else "      n/a" for v in (lc, ec)]
        print(f"{name:16s} {c:8.1f} {py:10.1f} {py / c:6.0f}x {' '.join(shown)}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
