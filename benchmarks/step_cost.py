"""Cost of one macro step: our master (Gauss-Seidel and Jacobi) against OSP libcosim, ecos
(ecospy, in process) and fmpy's simulate_ssp on the same SSP files and FMUs, with the time
inside FMU calls split off for our master's Python loop; the default C
loop's own cost is in benchmarks/two_fmu_loop.py (FMUs that cost nothing). h = 1 ms for all but ecos,
which runs at 2^-10 s (its repeated-addition clock is exact there; same number of steps).

    python benchmarks/step_cost.py [build/ssp] [--steps 2000] [--out benchmarks/results/step_cost.json]
"""

import argparse
import json
import os
import time
from pathlib import Path

from varload.cosim.master import Master

SYSTEMS = ["scara_nominal", "scara_prefilter", "crane_nominal", "crane_prefilter"]
H = 1e-3


def kernel_cost(ssp: Path, steps: int) -> float:
    """us per step of the master's default loop (Gauss-Seidel in C, cosim/kernel.c)."""
    with Master(ssp, record=[]) as m:
        t0 = time.perf_counter()
        m.run(steps * H, H)
        return 1e6 * (time.perf_counter() - t0) / steps


def master_cost(ssp: Path, steps: int, order: str) -> tuple[float, float]:
    """(us per step in total, us per step inside FMU calls) of the Python loop, h = 1 ms."""
    os.environ["VARLOAD_NO_KERNEL"] = "1"  # the timing wrappers sit in the Python loop
    try:
        return _master_cost(ssp, steps, order)
    finally:
        del os.environ["VARLOAD_NO_KERNEL"]


def _master_cost(ssp: Path, steps: int, order: str) -> tuple[float, float]:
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
            u.stepper = (lambda s: lambda: timed(s()))(u.stepper)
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


def ecos_cost(ssp: Path, steps: int) -> float | None:
    try:
        from ecospy import EcosLib, EcosSimulation
    except (ImportError, OSError):
        return None
    EcosLib.set_log_level("err")
    with EcosSimulation(ssp_path=str(ssp), step_size=2.0**-10) as sim:
        sim.init(parameter_set="varload")
        t0 = time.perf_counter()
        sim.step(steps)
        cost = time.perf_counter() - t0
        sim.terminate()
    return 1e6 * cost / steps


def fmpy_ssp_cost(ssp: Path, steps: int) -> float | str:
    """fmpy's own SSP master, or the reason it cannot run the system."""
    from fmpy.ssp.simulation import simulate_ssp

    t0 = time.perf_counter()
    try:
        simulate_ssp(str(ssp), stop_time=steps * H, step_size=H)
    except Exception as err:  # noqa: BLE001 -- reported, not hidden
        return f"fails: {type(err).__name__}: {str(err)[:80]}"
    return 1e6 * (time.perf_counter() - t0) / steps


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("ssp_dir", nargs="?", default="build/ssp")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--out", default="benchmarks/results/step_cost.json")
    args = ap.parse_args()
    rows = []
    print(
        "us per step at h = 1 ms; 'C loop' is the master's default, 'Py loop' its Python loop with the time "
        "inside FMU calls split off"
    )
    print(
        f"{'system':16s} {'C loop':>7s} {'Py loop':>8s} {'in FMUs':>8s} {'Py ovh':>7s} {'Jacobi':>7s} "
        f"{'libcosim':>9s} {'ecos':>9s} {'fmpy ssp':>9s}"
    )
    for name in SYSTEMS:
        ssp = Path(args.ssp_dir) / f"{name}.ssp"
        if not ssp.is_file():
            continue
        fast = kernel_cost(ssp, args.steps)
        gs, gs_in = master_cost(ssp, args.steps, "gauss-seidel")
        jac, _ = master_cost(ssp, args.steps, "jacobi")
        lc = libcosim_cost(ssp, args.steps)
        ec = ecos_cost(ssp, args.steps)
        fm = fmpy_ssp_cost(ssp, args.steps)
        rows.append(
            {
                "system": name,
                "c_loop_us": fast,
                "gauss_seidel_us": gs,
                "inside_fmus_us": gs_in,
                "jacobi_us": jac,
                "libcosim_us": lc,
                "ecos_us": ec,
                "fmpy_simulate_ssp_us": fm,
                "h": H,
                "steps": args.steps,
            }
        )
        text = [
            f"{v:9.0f}" if isinstance(v, float) else ("      n/a" if v is None else "   failed") for v in (lc, ec, fm)
        ]
        print(
            f"{name:16s} {fast:7.0f} {gs:8.0f} {gs_in:8.0f} {100 * (gs - gs_in) / gs:6.0f}% {jac:7.0f} {' '.join(text)}"
        )
        if isinstance(fm, str):
            print(f"  fmpy simulate_ssp {fm}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
