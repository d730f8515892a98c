"""Cost of one macro step: our master (Gauss-Seidel and Jacobi) against OSP libcosim on the same
SSP files and FMUs, with the time inside FMU calls split off (issue 8, benchmark 1, partial:
ecos and fmpy's simulate_ssp are not in it yet).

    python benchmarks/step_cost.py [build/ssp] [--steps 2000] [--out benchmarks/results/step_cost.json]
"""

import argparse
import json
import time
from pathlib import Path

from cosim.master import Master

SYSTEMS = ["scara_nominal", "scara_prefilter", "crane_nominal", "crane_prefilter"]
H = 1e-3


def master_cost(ssp: Path, steps: int, order: str) -> tuple[float, float]:
    """(us per step in total, us per step inside FMU calls), h = 1 ms."""
    with Master(ssp, record=[]) as m:
        inside = [0.0]
        # time every FMU call the step loop makes by wrapping the prepared functions
        def timed(fn):
            def call(*args):
                t0 = time.perf_counter()
                try:
                    return fn(*args)
                finally:
                    inside[0] += time.perf_counter() - t0
            return call

        original_prepare = m._prepare_calls

        def prepare():
            original_prepare()
            m._read = {n: (timed(r) if r else r, s, c) for n, (r, s, c) in m._read.items()}
            m._write_early = {n: timed(w) if w else w for n, w in m._write_early.items()}
            m._write_late = {n: timed(w) if w else w for n, w in m._write_late.items()}

        m._prepare_calls = prepare
        for u in m.units.values():
            u.stepper = (lambda s: (lambda: timed(s())))(u.stepper)
        t0 = time.perf_counter()
        m.run(steps * H, H, order=order)
        total = time.perf_counter() - t0
    return 1e6 * total / steps, 1e6 * inside[0] / steps


def libcosim_cost(ssp: Path, steps: int) -> float | None:
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    except ImportError:
        return None
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=int(H * 1e9))
    t0 = time.perf_counter()
    ex.simulate_until(int(steps * H * 1e9))
    return 1e6 * (time.perf_counter() - t0) / steps


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("ssp_dir", nargs="?", default="build/ssp")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--out", default="benchmarks/results/step_cost.json")
    args = ap.parse_args()
    rows = []
    print(f"{'system':16s} {'GS us/step':>10s} {'in FMUs':>8s} {'overhead':>8s} {'Jacobi':>8s} {'libcosim':>9s}")
    for name in SYSTEMS:
        ssp = Path(args.ssp_dir) / f"{name}.ssp"
        if not ssp.is_file():
            continue
        gs, gs_in = master_cost(ssp, args.steps, "gauss-seidel")
        jac, _ = master_cost(ssp, args.steps, "jacobi")
        lc = libcosim_cost(ssp, args.steps)
        rows.append({"system": name, "gauss_seidel_us": gs, "inside_fmus_us": gs_in, "jacobi_us": jac,
                     "libcosim_us": lc, "h": H, "steps": args.steps})
        lc_text = f"{lc:9.0f}" if lc is not None else "      n/a"
        print(f"{name:16s} {gs:10.0f} {gs_in:8.0f} {100 * (gs - gs_in) / gs:7.0f}% {jac:8.0f} {lc_text}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
