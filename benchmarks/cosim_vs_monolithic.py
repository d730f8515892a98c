"""Co-simulation against the monolithic solve of the same closed loop at equal accuracy.

The closed loop the co-simulation computes is the sampled-data loop: the controller's output
held over each communication step h = 10 ms. Its tight reference is the monolithic solve of
that loop (``ClosedLoop.simulate_sampled``, DOP853 per sample interval, rtol 1e-12). Both
sides are then made as cheap as they can be while staying within 1e-4 of it: the monolithic
solve by loosening rtol, the co-simulation by raising the plants' RK4 substep (and the crane
feedback's). The time of the cheapest setting of each that meets 1e-4 is compared. (Against
the *continuous* loop the co-simulation is first order in h: see benchmarks/convergence.py.)

    python benchmarks/cosim_vs_monolithic.py [build/ssp] [--out benchmarks/results/cosim_vs_monolithic.json]
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from varload.controllers.closed_loop import crane_loop, scara_loop
from varload.cosim.master import Master
from varload.study.metrics import OUTPUTS

SCARA_OUT, CRANE_OUT = OUTPUTS["scara"], OUTPUTS["crane"]
from varload.study.systems import SYSTEMS, substep_overrides

H = 1e-2
TOL = 1e-4
CASES = [("scara_nominal", scara_loop, SCARA_OUT), ("crane_nominal", crane_loop, CRANE_OUT)]
RTOLS = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7]
SUBSTEPS = [1e-2, 5e-3, 2e-3, 1e-3]


def best_of(fn, repeat=3):
    """(smallest wall time of ``repeat`` calls, the last result)."""
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("ssp_dir", nargs="?", default="build/ssp")
    ap.add_argument("--out", default="benchmarks/results/cosim_vs_monolithic.json")
    args = ap.parse_args()
    report = []
    for system, make, names in CASES:
        loop, T = make(), SYSTEMS[system].stop_time
        ref = loop.simulate_sampled(T, H, rtol=1e-12, atol=1e-12).y
        mono = []
        for rtol in RTOLS:
            wall, res = best_of(lambda: loop.simulate_sampled(T, H, rtol=rtol, atol=rtol * 1e-2))
            mono.append({"rtol": rtol, "s": wall, "error": float(np.abs(res.y - ref).max())})
        cos = []
        for sub in SUBSTEPS:
            units = substep_overrides(system, sub)

            def run():
                with Master(Path(args.ssp_dir) / f"{system}.ssp", units, record=names) as m:
                    return m.run(T, H)

            wall, res = best_of(run)
            y = np.column_stack([res[n] for n in names])
            cos.append({"max_substep": sub, "s": wall, "error": float(np.abs(y - ref).max())})
        ok_m = min((r for r in mono if r["error"] < TOL), key=lambda r: r["s"], default=None)
        ok_c = min((r for r in cos if r["error"] < TOL), key=lambda r: r["s"], default=None)
        ratio = ok_c["s"] / ok_m["s"] if ok_m and ok_c else None
        report.append(
            {
                "system": system,
                "horizon_s": T,
                "h": H,
                "tol": TOL,
                "monolithic": mono,
                "cosimulation": cos,
                "best_monolithic": ok_m,
                "best_cosimulation": ok_c,
                "ratio": ratio,
            }
        )
        print(f"{system}: {T} s at h = {H} s, error bound {TOL} against simulate_sampled(rtol=1e-12)")
        for r in mono:
            print(f"  monolithic rtol {r['rtol']:.0e}: {r['s']:6.3f} s, error {r['error']:.1e}")
        for r in cos:
            print(f"  co-sim max_substep {r['max_substep']:.0e}: {r['s']:6.3f} s, error {r['error']:.1e}")
        if ratio is not None:
            print(
                f"  cheapest within {TOL}: co-simulation {ok_c['s']:.3f} s / monolithic {ok_m['s']:.3f} s "
                f"= {ratio:.2f}x"
            )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
