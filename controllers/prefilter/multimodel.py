"""Multi-model selection of the H-infinity design (``varload design SYSTEM --method multimodel``).

The paper's method replaces the 50 vertex loops by an output multiplicative cover (W1, W2) and
synthesises K against the cover with fixed performance weights. What the cover throws away is
how each vertex loop actually responds. This method keeps the paper's synthesis and cover (so
every K it returns is an H-infinity design with the RS index over the cover below
``rs_max``) and chooses the performance weight of each channel by the vertex loops themselves,
in the time domain:

- **models**: the 50 set-point linearised vertex loops G_i (``design.Design.loops``, the same
  ones the cover is built from);
- **signals**: in the additive wiring the error with K is e = So_i e_0, So_i = (I + G_i K)^-1,
  e_0 the error without K, driven by the reference (a mismatch of an exactly linearising
  feedback is a linear map of the reference and its derivatives). Each channel alone is
  excited with the reference's derivatives of order 0, 1 and 2 (the Reference unit's signal,
  ``Control.additive_reference``) from t = 0, and the worst |e_ik(t)| after the settling
  window is taken over every vertex (an exact zero-order-hold simulation of each vertex loop);
- **objective** per channel: the largest ratio, over the signals, of that worst error to the
  paper K's own (0.5: half of today's K on the linear models);
- **search**: the performance weight We_k times F(s) = c (s^2 + 2 xz w s + w^2) / (s^2 + 2 xp w
  s + w^2) / peak_k(s), i.e. a gain c and, at the reference frequency w of a periodic reference
  (the crane's eq 36), the peak's damping pair (xz, xp) in place of the paper's (0.5, 0.05) (a
  sharper or a broader internal model of the reference's frequency). Without a periodic
  reference (the SCARA) F = c. A grid over those settings, one channel at a time
  (coordinate search, the other channels at their current K), each candidate synthesised
  exactly as the paper's method does (``synthesis.synthesize``);
- **constraints** checked per candidate: K stable, the RS index over the paper's cover at most
  ``rs_max`` (so the RS and mu_RS claims keep their meaning), every vertex loop with K stable
  with a decay rate of at least ``decay`` 1/s, the pre-filter's output |K e| on the vertices at
  most ``effort`` times the paper K's (``EFFORT_LIMIT``: the crane only, whose rope must stay
  taut), and no other channel's objective above max(1, its current value) + ``coupling``.

Certificates (``checks["method"]`` of the design): the objective per channel on the 50 design vertices
(an exact evaluation of the chosen K on the linear models, not a bound), the per-vertex decay
rate, every candidate tried with its outcome (a failed synthesis by name), and for a periodic
reference a frequency-wise relaxation at w: the smallest max_i |So_i,kk(j w)| any K with
|W1 T0| <= 1 at w can reach (``lower_bound_at``; causality and stability dropped).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import asdict, dataclass

import control as ct
import numpy as np
from scipy.linalg import expm

from .weights import response

# |K e| on the vertex loops at most this times the paper K's, per system: the crane's rope must stay
# taut (T_L > 0), which no linear model sees (a 32x zm weight, stable on every linear model, drove
# the rope slack at 2 of 64 unseen vertices); the SCARA's model has no such limit (no torque bound)
EFFORT_LIMIT = {"crane": 2.0}


@dataclass(frozen=True)
class Settings:
    """The method's settings (recorded in the design file)."""

    rs_max: float = 0.95  # RS index over the paper's cover, at most
    decay: float = 0.3  # 1/s: every vertex loop's slowest pole, at least this fast
    dt: float = 0.05  # s: the linear simulation's step (zero-order hold, exact)
    derivatives: int = 2  # signals: the reference's derivatives 0 .. derivatives
    signals: str = "derivatives"  # or "e0" (each vertex's own error without K) or "both" (vertex_signals)
    gains: tuple = (0.7, 1.0, 1.4, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0)  # c
    peaks: tuple = ((0.5, 0.05), (0.5, 0.02), (1.0, 0.05), (0.25, 0.05), (1.0, 0.1), (1.0, 0.2), (2.0, 0.4))  # (xz, xp)
    sweeps: int = 1
    effort: float | None = None  # |K e| over the horizon, at most this times the paper K's (None: EFFORT_LIMIT)
    coupling: float = 0.01  # another channel's objective may rise by this much (the SCARA's coupled joints)


SIGNALS = ("derivatives", "e0", "both")  # the test signals' kinds (``vertex_signals``)


def vertex_signals(control, params, t: np.ndarray, derivatives: int, kind: str = "derivatives") -> np.ndarray:
    """The vertex loops' test signals of ``kind``, channel k driving channel k: "derivatives" the
    reference's (``_signals``, (S, T, p), every vertex alike), "e0" each vertex's own error without K
    on the nonlinear loop (``vertex_error.loop_errors`` at ``params``, (V, 1, T, p)), "both" the two
    (V, S + 1, T, p).

    Raises
    ------
    ValueError : an unknown kind
    """
    if kind not in SIGNALS:
        raise ValueError(f"signals {kind!r}: expected one of {SIGNALS}")
    deriv = _signals(control, t, derivatives)
    if kind == "derivatives":
        return deriv
    from .vertex_error import loop_errors

    _, e0 = loop_errors(control, params, float(t[1] - t[0]))
    e0 = e0[:, None, : t.size]
    if kind == "e0":
        return e0
    return np.concatenate([np.broadcast_to(deriv, (len(params), *deriv.shape)), e0], axis=1)


def _signals(control, t: np.ndarray, derivatives: int) -> np.ndarray:
    """The reference's derivatives per channel: shape (derivatives + 1, len(t), p), each scaled to
    a peak of 1 (the objective is a ratio: only the shape matters)."""
    ref = control.additive_reference(control.machine, control.nominal_feedback())
    r = np.array([ref.evaluate(float(tk), derivatives) for tk in t])  # (T, d + 1, p)
    r = np.moveaxis(r, 1, 0)
    peak = np.maximum(np.abs(r).max(axis=1, keepdims=True), 1e-12)
    return r / peak


class _Evaluator:
    """The vertex loops closed by a diagonal K and their responses to the test signals: ``signals``
    (S, T, p) the same for every vertex, or (V, S, T, p) each vertex's own (``vertex_signals``)."""

    def __init__(self, loops, t, signals, settle):
        self.loops = loops
        self.t, self.signals, self.keep = t, signals, t >= settle - 1e-9
        self.dt = float(t[1] - t[0])

    def closed(self, K: ct.StateSpace, lp):
        """e0 -> e of one vertex: states [x_G, x_K]; e = e0 - C x_G, u = C_K x_K + D_K e."""
        A, B, C = lp.A, lp.B, lp.C
        Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(m, float)) for m in (K.A, K.B, K.C, K.D))
        n, nk = A.shape[0], Ak.shape[0]
        Acl = np.block([[A - B @ Dk @ C, B @ Ck], [-Bk @ C, Ak]])
        Bcl = np.vstack([B @ Dk, Bk])
        Ccl = np.hstack([-C, np.zeros((C.shape[0], nk))])
        self._u = (np.hstack([-Dk @ C, Ck]), Dk)  # u = K e = [-D_K C, C_K] z + D_K e0
        return Acl, Bcl, Ccl, n + nk

    def evaluate(self, K: ct.StateSpace, decay: float):
        """(worst |e| after the window per vertex, channel, signal, excited channel: shape
        (V, p_out, S, p_in), slowest decay rate per vertex); all vertices stepped at once.
        ``self.effort`` is then the largest |K e| over the whole horizon, same shape."""
        V, (S, T, p) = len(self.loops), self.signals.shape[-3:]
        own = self.signals.ndim == 4  # each vertex's own signals
        parts, us = [], []
        for lp in self.loops:
            parts.append(self.closed(K, lp))
            us.append(self._u)
        self.effort = np.full((V, p, S, p), np.inf)
        N = parts[0][3]
        Acl = np.array([q[0] for q in parts])
        rates = -np.linalg.eigvals(Acl).real.max(axis=1)
        out = np.full((V, p, S, p), np.inf)
        ok = rates > 0
        if not ok.any():
            return out, rates
        idx = np.flatnonzero(ok)
        big = np.zeros((idx.size, N + p, N + p))
        for j, i in enumerate(idx):
            big[j, :N, :N], big[j, :N, N:] = parts[i][0], parts[i][1]
        M = expm(big * self.dt)  # batched: one call for every vertex
        Ad, Bd = M[:, :N, :N], M[:, :N, N:]
        Cc = np.array([parts[i][2] for i in idx])
        Cu = np.array([us[i][0] for i in idx])
        Du = us[0][1]
        # every (signal, excited channel) as one column: U[j] is (p, S p), or (V, p, S p) for own signals
        U = np.zeros((idx.size, T, p, S * p) if own else (T, p, S * p))
        for s in range(S):
            for k in range(p):
                U[..., k, s * p + k] = self.signals[idx, s, :, k] if own else self.signals[s, :, k]
        BU = np.moveaxis(Bd[:, None] @ U, 1, 0) if own else Bd[None] @ U[:, None]  # (T, V, N, S p)
        U = np.moveaxis(U, 1, 0) if own else U[:, None]  # (T, V or 1, p, S p)
        X = np.zeros((Ad.shape[0], N, S * p))
        worst = np.zeros((Ad.shape[0], p, S * p))
        effort = np.zeros((Ad.shape[0], p, S * p))
        for j in range(T):
            if self.keep[j]:
                worst = np.maximum(worst, np.abs(Cc @ X + U[j]))
            effort = np.maximum(effort, np.abs(Cu @ X + Du @ U[j]))
            X = Ad @ X + BU[j]
        out[ok] = worst.reshape(-1, p, S, p)
        self.effort[ok] = effort.reshape(-1, p, S, p)
        return out, rates


def lower_bound_at(G_w: np.ndarray, G0_w: np.ndarray, W1_w: np.ndarray, k: int, n_grid: int = 240) -> float:
    """min over complex kappa with |W1 G0 kappa / (1 + G0 kappa)| <= 1 of max_i |1/(1 + g_ik kappa)|
    at one frequency, channel k alone (a relaxation: causality and stability dropped).

    ``G_w``: the vertices' diagonal entries g_ik (V,), ``G0_w`` and ``W1_w`` scalars. Searched on
    a polar grid of T0 = G0 kappa / (1 + G0 kappa) inside the RS disc |T0| <= 1/|W1|.
    """
    rmax = 1.0 / max(abs(W1_w), 1e-300)
    best = np.inf
    rr = np.linspace(0.0, rmax, n_grid)
    th = np.linspace(-np.pi, np.pi, n_grid, endpoint=False)
    T0 = (rr[:, None] * np.exp(1j * th[None, :])).ravel()
    ok = np.abs(1 - T0) > 1e-12
    T0 = T0[ok]
    kappa = T0 / (G0_w * (1 - T0))
    S = 1.0 / np.abs(1 + G_w[:, None] * kappa[None, :])
    best = float(np.min(S.max(axis=0)))
    return best


def _stable(sys) -> bool:
    return bool(sys.nstates == 0 or np.all(np.linalg.eigvals(sys.A).real < 0))


def robust_stability_index(G0, K, W1) -> float:
    """||W1 T0||_inf = ||W1 G0 K So||_inf of one channel (W2 = I): design.robust_stability_index
    (this module is imported by design.py, so it computes its own)."""
    from .synthesis import hinf_norm

    G0, K = ct.ss(G0), ct.ss(K)
    So = ct.feedback(ct.ss([], [], [], [[1.0]]), G0 * K)
    return hinf_norm(G0 * K * So * ct.ss(W1))


def _peak(omega: float, xz: float, xp: float) -> ct.TransferFunction:
    return ct.tf([1.0, 2 * xz * omega, omega**2], [1.0, 2 * xp * omega, omega**2])


def _weight(We, c: float, pk, w_r):
    """We times F (module docstring): the gain ``c`` and, for a periodic reference, the peak pair ``pk``
    in place of the paper's (0.5, 0.05)."""
    F = ct.tf([c], [1.0])
    if pk is None:
        return We * F
    return ct.minreal(We * (F * _peak(w_r, *pk) / _peak(w_r, 0.5, 0.05)), verbose=False)


def _replay(d, record: dict):
    """The channels and We of an earlier search's choice (``record["chosen"]``) on the same paper
    design ``d``, each re-synthesised as the search did (the same K), and that search's record."""
    from varload.controllers.systems import control_for

    from .synthesis import augmented_plant, synthesize

    start = time.perf_counter()
    w = d.weights
    w_r = control_for(d.machine if d.machine is not None else d.system).machine.reference_omega
    channels, We = list(d.channels), list(w.We)
    for k, ch in enumerate(record["chosen"]):
        if ch["gain"] == 1.0 and ch["peak"] in (None, [0.5, 0.05]):  # the paper's own weight: its K
            continue
        We[k] = _weight(w.We[k], ch["gain"], ch["peak"], w_r)
        P = augmented_plant(d.G0[k], w.W1[k], None, w.M[k], We[k], w.Wu[k], rho=w.rho)
        channels[k] = synthesize(P, d.checks["gamma_lower_bound_per_channel"][k])
    replayed = {"search_seconds": record["seconds"], "seconds": time.perf_counter() - start}
    return channels, We, record | replayed | {"replayed": "the choice of the search recorded here, re-synthesised"}


def tune(d, settings: Settings | None = None, replay: dict | None = None, signals: np.ndarray | None = None):
    """Choose each channel's performance weight of the paper-method design ``d`` by the vertex
    loops (module docstring) and return the new channels and the method's record.

    Parameters
    ----------
    d : design.Design
        The paper-method design (vertex loops, G0, cover W1, weights, K per channel).
    settings : Settings, optional
        The method's settings.
    replay : dict, optional
        The record of an earlier search on the same design: its choice is re-synthesised without
        the search (the same K; the main job's reduced K reuses the full one's search).
    signals : numpy.ndarray, optional
        ``vertex_signals`` of ``settings`` already computed (minimax's, for its other channels).

    Returns
    -------
    (list of synthesis.ChannelDesign, list of ct.TransferFunction, dict)
        The channels, each channel's We, and the record (settings, objective, candidates,
        constraints, the lower bound).

    Raises
    ------
    ArithmeticError
        No candidate of any channel meets the constraints (the paper's own K does not either).
    """
    from varload.controllers.systems import control_for

    from .synthesis import augmented_plant, synthesize

    if replay is not None:
        return _replay(d, replay)
    settings = settings or Settings()
    start = time.perf_counter()
    control = control_for(d.machine if d.machine is not None else d.system)  # a machine file's too
    machine = control.machine
    n = len(d.G0)
    w_r = machine.reference_omega
    w = d.weights
    t = np.arange(0.0, machine.stop_time + settings.dt / 2, settings.dt)
    if signals is None:
        signals = vertex_signals(control, d.grid.params(machine.base()), t, settings.derivatives, settings.signals)
    ev = _Evaluator(d.loops, t, signals, machine.settle)
    diag = np.arange(n)

    def score(Ks):
        Kd = ct.append(*Ks) if n > 1 else Ks[0]
        Kd = ct.ss(Kd.A, Kd.B, Kd.C, Kd.D)
        vals, rates = ev.evaluate(Kd, settings.decay)
        score.effort = ev.effort[:, diag, :, diag].max(axis=1)
        return vals[:, diag, :, diag].max(axis=1), rates  # (p, S) worst over the vertices

    current = [ch for ch in d.channels]
    current_We = list(w.We)
    paper_vals, paper_rates = score([ct.ss(ch.K) for ch in current])
    ref = np.maximum(paper_vals, 1e-12)
    paper_effort = np.maximum(score.effort, 1e-12)
    effort_limit = settings.effort if settings.effort is not None else EFFORT_LIMIT.get(d.system)
    candidates = []
    settings_per_channel = [{"gain": 1.0, "peak": [0.5, 0.05] if w_r is not None else None} for _ in range(n)]
    ratio_now = np.ones(n)
    for sweep in range(settings.sweeps):
        for k in range(n):
            options = itertools.product(settings.gains, settings.peaks if w_r is not None else [None])
            for c, pk in options:
                if c == settings_per_channel[k]["gain"] and (pk is None or list(pk) == settings_per_channel[k]["peak"]):
                    continue
                We = _weight(w.We[k], c, pk, w_r)
                entry = {"sweep": sweep, "channel": k + 1, "gain": c, "peak": None if pk is None else list(pk)}
                args = (d.G0[k], w.W1[k], None, w.M[k], We, w.Wu[k])
                try:
                    lower = d.checks["gamma_lower_bound_per_channel"][k]
                    ch = synthesize(augmented_plant(*args, rho=w.rho), lower)
                except ArithmeticError as err:
                    candidates.append(entry | {"outcome": f"synthesis failed: {err}"})
                    continue
                rs = robust_stability_index(d.G0[k], ch.K, w.W1[k])
                entry |= {"gamma": ch.gamma, "rs_index": rs, "K_stable": _stable(ch.K), "K_order": int(ch.K.nstates)}
                if not entry["K_stable"] or rs > settings.rs_max:
                    candidates.append(entry | {"outcome": "rejected: K unstable or RS index above rs_max"})
                    continue
                trial = [ct.ss(x.K) for x in current]
                trial[k] = ct.ss(ch.K)
                vals, rates = score(trial)
                ratio = (vals / ref).max(axis=1)
                entry |= {"decay_rate_min": float(rates.min()), "ratio_per_channel": ratio.tolist()}
                if not np.all(np.isfinite(vals)) or rates.min() < settings.decay:
                    candidates.append(entry | {"outcome": "rejected: a vertex loop decays slower than decay"})
                    continue
                effort = (score.effort / paper_effort).max(axis=1)
                entry["effort_ratio_per_channel"] = effort.tolist()
                if effort_limit is not None and effort.max() > effort_limit:
                    candidates.append(entry | {"outcome": "rejected: |K e| above effort x the paper K's"})
                    continue
                others = [j for j in range(n) if j != k]
                if others and ratio[others].max() > max(1.0, ratio_now[others].max()) + settings.coupling:
                    candidates.append(entry | {"outcome": "rejected: another channel gets worse than the paper K"})
                    continue
                better = ratio[k] < ratio_now[k] - 1e-9
                candidates.append(entry | {"outcome": "chosen so far" if better else "feasible, not better"})
                if better:
                    for e in candidates:
                        if e["channel"] == k + 1 and e["outcome"] == "chosen so far" and e is not candidates[-1]:
                            e["outcome"] = "feasible, superseded"
                    current[k], current_We[k], ratio_now = ch, We, ratio
                    settings_per_channel[k] = {"gain": c, "peak": None if pk is None else list(pk)}
    vals, rates = score([ct.ss(ch.K) for ch in current])
    effort = (score.effort / paper_effort).max(axis=1)
    record = {
        "method": "multimodel",
        "settings": asdict(settings) | {"effort": effort_limit},
        "models": f"{len(d.loops)} set-point linearised vertex loops",
        "objective": f"per channel: max over the signals ({settings.signals}: vertex_signals) of the worst |e| "
        "after the settling window over the vertices, divided by the paper K's",
        "objective_per_channel": (vals / ref).max(axis=1).tolist(),
        "objective_per_channel_and_signal": (vals / ref).tolist(),
        "effort_ratio_per_channel": effort.tolist(),
        "paper_K_decay_rate_min": float(paper_rates.min()),
        "decay_rate_min": float(rates.min()),
        "chosen": settings_per_channel,
        "candidates": candidates,
        "candidates_failed": [c for c in candidates if c["outcome"].startswith("synthesis failed")],
        "seconds": time.perf_counter() - start,
    }
    if w_r is not None:
        wr = np.array([w_r])
        Gr = np.array([lp.frequency_response(wr)[0] for lp in d.loops])
        Kw = np.diag([response_ss(ct.ss(ch.K), wr)[0] for ch in current])
        record["So_at_reference_frequency"] = {
            "omega": float(w_r),
            "lower_bound_any_K_per_channel": [
                lower_bound_at(Gr[:, k, k], response(d.G0[k], wr)[0], response(w.W1[k], wr)[0], k) for k in range(n)
            ],
            "achieved_per_channel": [
                float(max(np.abs(np.linalg.inv(np.eye(n) + g @ Kw)[k, k]) for g in Gr)) for k in range(n)
            ],
        }
    return current, current_We, record


def response_ss(sys, omega) -> np.ndarray:
    """SISO frequency response of a state-space system on ``omega``."""
    from .linearize import state_space_response

    return state_space_response(sys.A, sys.B, sys.C, sys.D, omega)[:, 0, 0]
