"""What no LTI pre-filter can beat on the crane's linear vertex models, against what minimax reaches.

python benchmarks/crane_bound.py [--design OUT/crane_minimax.json] [--out benchmarks/results/crane_bound.json]

The objective is minimax's (controllers/prefilter/minimax.py): per channel, the worst |e| after the
settling window over the 50 set-point linearised vertex loops and the reference's derivatives
0..2, over the paper K's worst. Three lower bounds, each a relaxation:

- **(a) per-vertex Youla bound**: each vertex loop G_i is stable, so every K that stabilises it is
  K = Q (1 - G_i Q)^-1 with Q stable, and e = (1 - G_i Q) e_0 and u = K e = Q e_0 are affine in Q.
  On the finite horizon a causal Q acts through its first T taps only, so an FIR Q of T taps
  (discrete time, the zero-order hold at dt) loses nothing: min over Q of the worst |e| after the
  window, with |u| within minimax's effort limit, is an LP (``youla_lp``, scipy HiGHS). Each vertex
  may have its own Q, and stability and decay are dropped, so max over i is a valid lower bound
  for any single discrete-time LTI K at dt on the linear models; it is taken over the paper K's
  worst ``--vertices`` (an LP of 401 taps takes 10-40 s; a subset's max is still a bound);
- **(b) frequency-wise at the reference frequency w_r**: min over complex kappa of
  max_i |1 / (1 + g_i kappa)| with |kappa / (1 + g_i kappa)| within the effort limit times the
  paper K's largest at w_r (a polar grid), over the paper K's max_i |So_i(j w_r)|: the steady
  2 rad/s part any K can reach with that effort;
- **(c) the RS-limited bound**: the same at w_r with |W1 T0| <= 1 instead of the effort
  (``multimodel.lower_bound_at``): what the cover leaves to any K that keeps the RS claim.
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from scipy.optimize import linprog
from scipy.signal import cont2discrete, dlsim


def youla_lp(s, y, keep, scale, u_limit=None):
    """min over FIR q (T taps) of max_j max_{t in keep} |s_j(t) - (q * y_j)(t)| / scale_j with
    |(q * s_j)(t)| <= u_limit_j for every t.

    Parameters
    ----------
    s, y : numpy.ndarray
        (S, T): the signals e_0 and G's sampled response to them (y_j = G s_j).
    keep : numpy.ndarray
        (T,) bool: the samples after the settling window.
    scale : numpy.ndarray
        (S,): each signal's error is divided by this (the paper K's worst).
    u_limit : numpy.ndarray, optional
        (S,): the bound on |u| = |q * s_j| over the whole horizon (None: no bound).

    Returns
    -------
    (float, numpy.ndarray)
        The LP's optimum and q.
    """
    S, T = s.shape

    def toeplitz(v):  # (q * v)(t) = sum_l q_l v(t - l) as a (T, T) matrix acting on q
        M = np.zeros((T, T))
        for lag in range(T):
            M[lag:, lag] = v[: T - lag]
        return M

    rows, rhs = [], []
    for j in range(S):
        Y = toeplitz(y[j])[keep] / scale[j]
        e0 = s[j][keep] / scale[j]
        one = np.ones((Y.shape[0], 1))
        rows += [np.hstack([-Y, -one]), np.hstack([Y, -one])]  # +-(e0 - Y q) <= t
        rhs += [-e0, e0]
        if u_limit is not None:
            U = toeplitz(s[j])
            zero = np.zeros((T, 1))
            rows += [np.hstack([U, zero]), np.hstack([-U, zero])]
            rhs += [np.full(T, u_limit[j]), np.full(T, u_limit[j])]
    c = np.r_[np.zeros(T), 1.0]
    res = linprog(c, A_ub=np.vstack(rows), b_ub=np.concatenate(rhs), bounds=[(None, None)] * (T + 1), method="highs")
    if res.status != 0:
        raise ArithmeticError(f"youla_lp: {res.message}")
    return float(res.fun), res.x[:T]


def frequency_bound(g, kappa_paper, u_factor, n_grid=400):
    """(b): min over kappa of max_i |1 / (1 + g_i kappa)| with max_i |kappa / (1 + g_i kappa)| at most
    u_factor times the paper K's, over the paper K's max_i |1 / (1 + g_i kappa_paper)| (polar grid)."""
    So_p = 1 / np.abs(1 + g * kappa_paper)
    u_max = u_factor * np.max(np.abs(kappa_paper) * So_p)
    r = np.logspace(-3, 4, n_grid)
    th = np.linspace(-np.pi, np.pi, n_grid, endpoint=False)
    kappa = (r[:, None] * np.exp(1j * th[None, :])).ravel()
    S = 1 / np.abs(1 + g[:, None] * kappa[None, :])
    ok = (np.abs(kappa)[None, :] * S).max(axis=0) <= u_max
    return float(S.max(axis=0)[ok].min() / So_p.max())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--design", help="a minimax design file, to set its objective beside the bounds")
    ap.add_argument("--out", default="benchmarks/results/crane_bound.json")
    ap.add_argument("--vertices", type=int, default=6, help="the LP on the paper K's worst N vertices (default 6)")
    args = ap.parse_args()
    from varload.controllers.prefilter import multimodel as mm
    from varload.controllers.prefilter.design import design
    from varload.controllers.prefilter.minimax import ChannelProblem, Settings
    from varload.controllers.prefilter.weights import response
    from varload.controllers.systems import control_for

    start = time.perf_counter()
    d = design("crane")
    control = control_for("crane")
    settings = Settings()
    w_r = np.array([control.machine.reference_omega])
    out = {"objective": "worst |e| after the window over the vertices and derivatives / the paper K's", "channels": []}
    for k, name in enumerate(control.machine.outputs):
        prob = ChannelProblem(d, k, settings, control)
        ev = prob.ev
        s = ev.signals[:, :, 0]
        worst, _, _ = prob.evaluate(prob.paper_K)
        ranked = np.argsort(-(worst / prob.ref).max(axis=1))[: args.vertices]  # a subset: max over it still bounds
        per_vertex = {}
        for i in ranked:
            lp = ev.loops[i]
            Ad, Bd, Cd, Dd, _ = cont2discrete((lp.A, lp.B, lp.C, np.zeros((1, 1))), ev.dt, method="zoh")
            y = np.array([dlsim((Ad, Bd, Cd, Dd, ev.dt), sj)[1][:, 0] for sj in s])
            u_limit = None if prob.effort_limit is None else prob.effort_limit * prob.ref_effort
            per_vertex[int(i)] = youla_lp(s, y, ev.keep, prob.ref, u_limit)[0]
        g = np.array([lp.frequency_response(w_r)[0, 0, 0] for lp in ev.loops])
        kp = mm.response_ss(prob.paper_K, w_r)[0]
        entry = {
            "output": name,
            "youla_bound_per_vertex": per_vertex,
            "youla_bound": max(per_vertex.values()),
            "frequency_bound_at_w_r": frequency_bound(g, kp, prob.effort_limit or np.inf),
            "rs_limited_So_at_w_r": mm.lower_bound_at(
                g, response(d.G0[k], w_r)[0], response(d.weights.W1[k], w_r)[0], k
            ),
            "paper_So_at_w_r": float(np.max(1 / np.abs(1 + g * kp))),
        }
        out["channels"].append(entry)
    if args.design:
        rec = json.loads(Path(args.design).read_text())["checks"]["method"]
        out["minimax_objective_per_channel"] = rec["objective_per_channel"]
    out["seconds"] = time.perf_counter() - start
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    for c in out["channels"]:
        print(
            f"{c['output']}: (a) Youla LP bound {c['youla_bound']:.3f} of the paper K's worst (vertex "
            f"{max(c['youla_bound_per_vertex'], key=c['youla_bound_per_vertex'].get)} of {args.vertices}); (b) at w_r with the effort limit {c['frequency_bound_at_w_r']:.3f} "
            f"of the paper K's |So|; (c) RS-limited |So(j w_r)| >= {c['rs_limited_So_at_w_r']:.4f} "
            f"(paper K {c['paper_So_at_w_r']:.4f})"
        )
    print(f"written: {args.out} ({out['seconds']:.0f} s)")


if __name__ == "__main__":
    main()
