"""What no LTI pre-filter can beat on the crane's linear vertex models, against what minimax reaches.

python benchmarks/crane_bound.py [--design OUT/crane_minimax.json] [--vertices 6] [--vertex m M]
                                 [--out benchmarks/results/crane_bound.json]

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
  worst ``--vertices`` (an LP of 401 taps takes 10-200 s; a subset's max is still a bound, and a
  vertex HiGHS fails on is named in ``youla_failures``). It is weak: each vertex alone can be
  followed almost exactly within the effort limit (about 1e-7 of the paper K's worst);
- **(b) frequency-wise at the reference frequency w_r**: min over complex kappa of
  max_i |1 / (1 + g_i kappa)| with |kappa / (1 + g_i kappa)| within the effort limit times the
  paper K's largest at w_r (a polar grid), over the paper K's max_i |So_i(j w_r)|: the steady
  2 rad/s part any K can reach with that effort;
- **(c) the RS-limited bound**: the same at w_r with |W1 T0| <= 1 instead of the effort
  (``multimodel.lower_bound_at``): what the cover leaves to any K that keeps the RS claim.

And zm's start-up transient (``transient``): at one vertex, the continuous nonlinear loop's dev
on the window's first second and after it, against the linear prediction So e_0 from the
set-point linearisation and from linearisations along the reference's path.
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import control as ct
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


def _predict(control, K, p, operating_points, switch, t, e0, dt):
    """e = So e0 at parameters p, So of the loop linearised at ``operating_points[s]`` on the s-th
    interval between the times ``switch`` (the state kept at a switch), zero-order hold at dt."""
    from scipy.linalg import expm

    n = e0.shape[1]
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(getattr(K, m), float)) for m in "ABCD")
    loops = [control.vertex_loops([p], tuple(y))[0] for y in operating_points]
    steps = []
    for lp in loops:
        N = lp.A.shape[0] + Ak.shape[0]
        big = np.zeros((N + n, N + n))
        big[:N, :N] = np.block([[lp.A - lp.B @ Dk @ lp.C, lp.B @ Ck], [-Bk @ lp.C, Ak]])
        big[:N, N:] = np.vstack([lp.B @ Dk, Bk])
        M = expm(big * dt)
        steps.append((M[:N, :N], M[:N, N:], np.hstack([-lp.C, np.zeros((n, Ak.shape[0]))])))
    out, z = np.zeros_like(e0), np.zeros(steps[0][0].shape[0])
    for j, tj in enumerate(t):
        Ad, Bd, Cc = steps[int(np.searchsorted(switch, tj, side="right"))]
        out[j] = Cc @ z + e0[j]
        z = Ad @ z + Bd @ e0[j]
    return out


def transient(K, vertex, points, dt=0.01):
    """zm's (and xm's) dev at one vertex with K on the continuous nonlinear loop, split at the
    first second of the window, against two linear predictions of it.

    dev = |y_vertex - y_nominal| = |e_nominal - e_vertex|. The predictions take the error without K,
    e0 (the nonlinear loop, K absent), and map it by So = (1 + G K)^-1 of the linearised loops (the
    vertex's and the nominal's): **set-point** (G at the design's y*), and **path** (G switched, the
    state kept, between linearisations at the reference's value at the times ``points``).

    Returns
    -------
    dict
        Per output: the measured and both predicted max dev on [settle, settle + 1) and after it.
    """
    from varload.controllers.prefilter.vertex_error import loop_errors
    from varload.controllers.systems import control_for

    control = control_for("crane")
    machine = control.machine
    ref = control.additive_reference(machine, control.nominal_feedback())
    params = {"vertex": vertex, "nominal": machine.base()}
    t, e0 = loop_errors(control, list(params.values()), dt)  # without K, then with it
    e0, eK = dict(zip(params, e0)), dict(zip(params, loop_errors(control, list(params.values()), dt, K)[1]))
    r_path = np.array([ref.evaluate(float(tp), 0)[0] for tp in points])

    keep1 = (t >= machine.settle - 1e-9) & (t < machine.settle + 1.0)
    keep2 = t >= machine.settle + 1.0
    result = {"points_s": list(points), "operating_points": r_path.tolist()}
    preds = {}
    y_star = machine.operating_point["additive"]
    for label, ops_, switch in (
        ("set-point", [y_star], np.array([])),
        ("path", list(r_path), 0.5 * (np.asarray(points)[1:] + np.asarray(points)[:-1])),
    ):
        per = {}
        for name, p in params.items():
            per[name] = _predict(control, K, p, ops_, switch, t, e0[name], dt)
        preds[label] = np.abs(per["nominal"] - per["vertex"])
    dev = np.abs(eK["nominal"] - eK["vertex"])
    for k, out_name in enumerate(machine.outputs):
        result[out_name] = {
            "measured_first_second": float(dev[keep1, k].max()),
            "measured_after": float(dev[keep2, k].max()),
        } | {
            f"{label}_{part}": float(v[mask, k].max())
            for label, v in preds.items()
            for part, mask in (("first_second", keep1), ("after", keep2))
        }
    return result


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--design", help="a minimax design file, to set its objective beside the bounds")
    ap.add_argument("--out", default="benchmarks/results/crane_bound.json")
    ap.add_argument(
        "--vertex",
        type=float,
        nargs=2,
        default=(1.593, 0.2085),
        metavar=("m", "M"),
        help="the transient's vertex (default the paper K's worst of 400 Sobol vertices, v00247)",
    )
    ap.add_argument("--path-step", type=float, default=0.25, help="s between the path's linearisations")
    ap.add_argument("--no-lp", action="store_true", help="skip the Youla LP (a)")
    ap.add_argument("--vertices", type=int, default=3, help="the LP on the paper K's worst N vertices (default 3)")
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
        per_vertex, failures = {}, []
        for i in [] if args.no_lp else ranked:
            lp = ev.loops[i]
            Ad, Bd, Cd, Dd, _ = cont2discrete((lp.A, lp.B, lp.C, np.zeros((1, 1))), ev.dt, method="zoh")
            y = np.array([dlsim((Ad, Bd, Cd, Dd, ev.dt), sj)[1][:, 0] for sj in s])
            u_limit = None if prob.effort_limit is None else prob.effort_limit * prob.ref_effort
            try:
                per_vertex[int(i)] = youla_lp(s, y, ev.keep, prob.ref, u_limit)[0]
            except ArithmeticError as err:  # HiGHS fails on some vertices: named, the others still bound
                failures.append({"vertex": int(i), "reason": str(err)})
        g = np.array([lp.frequency_response(w_r)[0, 0, 0] for lp in ev.loops])
        kp = mm.response_ss(prob.paper_K, w_r)[0]
        entry = {
            "output": name,
            "youla_bound_per_vertex": per_vertex,
            "youla_bound": max(per_vertex.values(), default=None),
            "youla_failures": failures,
            "frequency_bound_at_w_r": frequency_bound(g, kp, prob.effort_limit or np.inf),
            "rs_limited_So_at_w_r": mm.lower_bound_at(
                g, response(d.G0[k], w_r)[0], response(d.weights.W1[k], w_r)[0], k
            ),
            "paper_So_at_w_r": float(np.max(1 / np.abs(1 + g * kp))),
        }
        out["channels"].append(entry)
    Ks = {"paper": d.K}
    if args.design:
        dj = json.loads(Path(args.design).read_text())
        out["minimax_objective_per_channel"] = dj["checks"]["method"]["objective_per_channel"]
        Ks["minimax"] = ct.ss(*(np.array(dj["K"][m], dtype=float) for m in "ABCD"))
    from varload.plants.crane import CraneParams

    m_v, M_v = args.vertex
    points = np.arange(0.0, control.machine.stop_time + 1e-9, args.path_step)
    out["transient"] = {"vertex": {"m": m_v, "M": M_v}}
    for name, K in Ks.items():
        out["transient"][name] = transient(K, CraneParams(m=m_v, M=M_v), points)
    out["seconds"] = time.perf_counter() - start
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    for c in out["channels"]:
        lp = "skipped" if c["youla_bound"] is None else f"{c['youla_bound']:.3f} of the paper K's worst"
        print(
            f"{c['output']}: (a) Youla LP bound {lp} (over the paper K's {args.vertices} worst vertices); (b) at w_r "
            f"with the effort limit {c['frequency_bound_at_w_r']:.3f} of the paper K's |So|; (c) RS-limited "
            f"|So(j w_r)| >= {c['rs_limited_So_at_w_r']:.4f} (paper K {c['paper_So_at_w_r']:.4f})"
        )
    for name in Ks:
        for o in control.machine.outputs:
            r = out["transient"][name][o]
            print(
                f"{name} K, {o} dev at m = {m_v}, M = {M_v}: first second of the window {r['measured_first_second']:.4f} "
                f"(set-point prediction {r['set-point_first_second']:.4f}, path {r['path_first_second']:.4f}), after it "
                f"{r['measured_after']:.4f} (set-point {r['set-point_after']:.4f}, path {r['path_after']:.4f})"
            )
    print(f"written: {args.out} ({out['seconds']:.0f} s)")


if __name__ == "__main__":
    main()
