"""The mu analysis of the four designs against independent computations, and what it costs.

python benchmarks/mu_check.py [--repeat 3] [--out benchmarks/results/mu_check.json]

Per design (each system, each wiring): the peaks of mu_RS and mu_RP (slycot ab13md, as the design
stores them) with their frequencies, the RS index; at the mu_RP peak and at 0.1, 1, 10 rad/s
ab13md's mu_RP bound against the minimum over d of sigma_max(diag(d I, I) N diag(I / d, I)) found
by scipy (exact for the two full complex blocks) and against the vertices' lower bound
max_i min(p_i, 1 / r_i) from the 50 vertex loops; the design's wall time with the analysis and
the analysis's own seconds (best of ``--repeat``).
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from scipy.optimize import minimize_scalar

from varload.controllers.prefilter import mu
from varload.controllers.prefilter.design import design


def d_scaling(Z, p):
    def sigma(t):
        D = np.r_[np.full(p, np.exp(t)), np.ones(Z.shape[0] - p)]
        return np.linalg.svd(D[:, None] * Z / D[None, :], compute_uv=False)[0]

    grid = np.linspace(-25, 25, 201)
    t0 = grid[np.argmin([sigma(t) for t in grid])]
    return minimize_scalar(sigma, bounds=(t0 - 0.5, t0 + 0.5), method="bounded", options={"xatol": 1e-10}).fun


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/mu_check.json")
    args = ap.parse_args()
    rows = []
    for system in ("scara", "crane"):
        for wiring in ("additive", "error"):
            runs = [design(system, wiring=wiring) for _ in range(args.repeat)]
            d = runs[-1]
            c, m = d.checks, d.checks["mu"]
            problem = mu.Problem.from_design(d)
            omega = np.array([m["rp_peak_omega"], 0.1, 1.0, 10.0])
            N = mu.interconnection_response(problem, omega)
            G = np.array([lp.frequency_response(omega) for lp in d.loops])
            lower = mu.vertex_lower_bound(problem, G, omega)[0]
            points = [
                {
                    "omega": float(w),
                    "ab13md": mu.mu_upper_bound(N[f], problem.structure()["blocks_rp"])[0],
                    "scipy_d_scaling": float(d_scaling(N[f], problem.n)),
                    "vertex_lower_bound": float(lower[f]),
                }
                for f, w in enumerate(omega)
            ]
            row = {
                "system": system,
                "wiring": wiring,
                "rs_index": c["rs_index"],
                **{k: m[k] for k in m if k.endswith(("peak", "peak_omega"))},
                "failures": len(m["failures"]),
                "points": points,
                "design_seconds": min(r.checks["wall_time_s"] for r in runs),
                "mu_seconds": min(r.checks["mu"]["seconds"] for r in runs),
            }
            rows.append(row)
            print(
                f"{system} {wiring}: mu_RS {m['rs_peak']:.4f} at {m['rs_peak_omega']:.4g} rad/s (RS index "
                f"{c['rs_index']:.4f}), mu_RP {m['rp_peak']:.4f} at {m['rp_peak_omega']:.4g} rad/s, vertices' lower "
                f"bound {m['rp_vertex_lower_bound_peak']:.4f} at {m['rp_vertex_lower_bound_peak_omega']:.4g} rad/s; "
                f"design {row['design_seconds']:.2f} s of which mu {row['mu_seconds']:.2f} s"
            )
            for pt in points:
                print(
                    f"  w = {pt['omega']:8.4g}: ab13md {pt['ab13md']:.6f}, scipy D-scaling {pt['scipy_d_scaling']:.6f}, "
                    f"vertices' lower bound {pt['vertex_lower_bound']:.6f}"
                )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
