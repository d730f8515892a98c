"""Direct multi-model design of a fixed-structure K (``varload design SYSTEM --method minimax``).

The paper's method and ``multimodel`` judge K through the cover: the RS index over it bounds
how much gain K may have. The cover is only a sufficient condition. This method drops it and
tunes a low-order K on the vertex loops themselves, as MATLAB's systune does on a multi-model
problem:

- **models and signals**: those of ``multimodel`` (its ``_Evaluator`` and ``vertex_signals``,
  reused): the 50 set-point linearised vertex loops G_i, each channel excited alone by the
  reference's derivatives of order 0 .. ``derivatives`` (peak 1), or (``signals`` "e0", "both")
  by each vertex's own error without K on the nonlinear loop, e = So_i e_0 simulated exactly
  with a zero-order hold at ``dt``. The crane's vertex loops are diagonal (the off-diagonal
  responses are below 1e-20), so each channel is a SISO problem of its own; only the
  ``channels`` named are tuned, the others keep the paper's K or (``others``) multimodel's;
- **structure**: per channel ``sections`` second-order sections in parallel plus a feed-through,
  D + sum_j (c0_j w_j^2 + c1_j w_j s) / (s^2 + 2 z_j w_j s + w_j^2), with w_j = exp(.) and
  z_j = exp(.), so every K of the search is stable (2 ``sections`` states per channel);
- **objective**: the minimax, over the vertices and signals, of the worst |e| after the settling
  window divided by the paper K's worst for that signal (0.5: half of today's K on the linear
  models), solved in epigraph form (min t, t >= f_j) by SLSQP (``epigraph``);
- **constraints**: every vertex loop decays at ``decay`` 1/s or faster, and |K e| over the horizon
  at most ``effort`` times the paper K's (``multimodel.EFFORT_LIMIT``: the crane's rope stays
  taut); optionally the RS index over the paper's cover at most ``rs_max`` (None: not imposed);
- **starts**: a static gain (sections at rest), the paper K fitted by the structure (its
  balanced truncation's poles paired into sections, then a least-squares fit on log K(jw)), and
  for a later channel the previous channel's result; the best feasible run is kept, every start
  recorded with its active-set rounds and its smallest constraint margin;
- **active set**: only the worst vertices are simulated (6, then 4 more per round while any
  other is worse, ``rounds`` at most); the decay constraint is on every vertex (``decay_rates``).

The result is an exact evaluation of the chosen K on the linear models, not a bound:
``benchmarks/crane_bound.py`` computes lower bounds for any LTI K on them. Measured on the crane
(docs/design.md): with the reference's derivatives, xm's dev on 400 unseen vertices 0.156
against the paper K's 0.256 and zm's worse (0.72 against 0.12); driven by each vertex's e_0
(``study.build.MINIMAX_CRANE``: xm's 4-state K, zm multimodel's within 1.9x effort), 0.066 and
0.054 (half of the paper K's on both).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import control as ct
import numpy as np

from . import multimodel as mm
from .fixed_structure import epigraph, fit, structured  # noqa: F401 (minimax.structured etc.: the method's API)
from .linearize import LinearLoop
from .weights import response

FEASIBLE = 1e-3  # a constraint may end this far below 0: 1e-3 1/s of decay, 1e-3 of the effort ratio


@dataclass(frozen=True)
class Settings:
    """The method's settings (recorded in the design file)."""

    # second-order sections per channel: 2 sections = 4 states (the crane: 8 in all); a tuple gives each
    # channel its own count (the crane's (1, 3): xm 2 states, zm 6)
    sections: int | tuple = 2
    decay: float = 0.3  # 1/s: every vertex loop's slowest pole, at least this fast (multimodel's)
    dt: float = 0.05  # s: the linear simulation's step (multimodel's)
    derivatives: int = 2  # signals: the reference's derivatives 0 .. derivatives
    # "derivatives", "e0" (each vertex's own error without K on the nonlinear loop) or "both":
    # multimodel.vertex_signals
    signals: str = "derivatives"
    channels: tuple | None = None  # the outputs whose K is tuned (None: every one); the others keep `others`' K
    # the K of the channels not tuned: "paper", or "multimodel" (multimodel.tune with the same signals)
    others: str = "paper"
    others_effort: float | None = None  # the multimodel search's |K e| limit (None: ``effort``'s)
    effort: float | None = None  # |K e| at most this times the paper K's (None: multimodel.EFFORT_LIMIT)
    rs_max: float | None = None  # RS index over the paper's cover at most this (None: not imposed)
    maxiter: int = 25  # SLSQP iterations per start and active-set round
    active: int = 6  # vertices simulated in the first active set (the worst under the start)
    rounds: int = 4  # active-set rounds at most


class ChannelProblem:
    """Channel k of a design: its SISO vertex loops, the paper K's worst error and effort per signal,
    and the objective and constraints of a candidate K."""

    UNSTABLE = 1e3  # the objective of a vertex loop that is not stable (finite, for SLSQP)
    # 1/s of decay and 0.01 of RS index: the search keeps this much more, as SLSQP ends a little outside
    margin = 0.01

    def __init__(self, d, k: int, settings: Settings, control, signals: np.ndarray | None = None):
        machine = control.machine
        self.settings, self.k = settings, k
        self.sections = channel_sections(settings, k)
        t = problem_times(control, settings)
        if signals is None:  # every channel's (tune computes them once for all)
            signals = mm.vertex_signals(
                control, d.grid.params(machine.base()), t, settings.derivatives, settings.signals
            )
        loops = [LinearLoop(lp.A, lp.B[:, [k]], lp.C[[k]], lp.z_eq, lp.ybar_eq) for lp in d.loops]
        self.all_signals = signals[..., [k]]
        self.ev = mm._Evaluator(loops, t, self.all_signals, machine.settle)
        self.all_loops = loops
        self.ABC = [np.array([getattr(lp, m) for lp in loops]) for m in "ABC"]  # (V, n, .) for decay_rates
        # the RS constraint on a grid 6x the design's (200 points missed the peak by 2.5 %): G0 and W1 fixed
        self.omega = np.logspace(np.log10(d.omega[0]), np.log10(d.omega[-1]), 6 * d.omega.size)
        self.G0w, self.W1w = response(d.G0[k], self.omega), response(d.weights.W1[k], self.omega)
        self.paper_K = ct.ss(d.channels[k].K)
        worst, effort, rates = self.evaluate(self.paper_K)
        self.paper_rate = float(rates.min())
        self.ref, self.ref_effort = np.maximum(worst.max(axis=0), 1e-12), np.maximum(effort, 1e-12)
        limit = settings.effort if settings.effort is not None else mm.EFFORT_LIMIT.get(d.system)
        self.effort_limit = limit

    def restrict(self, vertices) -> None:
        """Simulate these vertex indices only (an active set; None: every vertex)."""
        self.ev.loops = self.all_loops if vertices is None else [self.all_loops[i] for i in vertices]
        if self.all_signals.ndim == 4:  # each vertex's own signals go with its loop
            self.ev.signals = self.all_signals if vertices is None else self.all_signals[list(vertices)]

    def decay_rates(self, K) -> np.ndarray:
        """-max Re(pole) of every vertex loop with K (all of them, whatever the active set): the
        evaluator's closed loop [[A - B D_K C, B C_K], [-B_K C, A_K]], batched over the vertices."""
        A, B, C = self.ABC
        Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(m, float)) for m in (K.A, K.B, K.C, K.D))
        if not all(np.isfinite(m).all() for m in (Ak, Bk, Ck, Dk)):
            return np.full(A.shape[0], -self.UNSTABLE)
        V, nk = A.shape[0], Ak.shape[0]
        top = np.concatenate([A - B @ Dk @ C, np.broadcast_to(B @ Ck, (V, A.shape[1], nk))], axis=2)
        bottom = np.concatenate([-Bk[None] @ C, np.broadcast_to(Ak, (V, nk, nk))], axis=2)
        return -np.linalg.eigvals(np.concatenate([top, bottom], axis=1)).real.max(axis=1)

    def evaluate(self, K):
        """(worst |e| after the window per vertex and signal (V, S), largest |K e| per signal over the
        vertices (S,), slowest decay rate per vertex (V,))."""
        if not all(np.isfinite(np.asarray(m, float)).all() for m in (K.A, K.B, K.C, K.D)):
            V, S = len(self.ev.loops), self.ev.signals.shape[-3]  # a step of SLSQP overflowed exp(.)
            return np.full((V, S), np.inf), np.full(S, np.inf), np.full(V, -self.UNSTABLE)
        vals, rates = self.ev.evaluate(K, self.settings.decay)
        return vals[:, 0, :, 0], self.ev.effort[:, 0, :, 0].max(axis=0), rates

    def rs_index(self, K) -> float:
        """max over the design's frequencies of |W1 T0|, T0 = G0 K / (1 + G0 K)."""
        if not all(np.isfinite(np.asarray(m, float)).all() for m in (K.A, K.B, K.C, K.D)):
            return self.UNSTABLE  # a step of SLSQP overflowed exp(.)
        L = self.G0w * mm.response_ss(ct.ss(K), self.omega)
        return float(np.max(np.abs(self.W1w * L / (1 + L))))

    def objectives(self, x):
        worst, _, _ = self.evaluate(structured(x, self.sections))
        return np.where(np.isfinite(worst), worst / self.ref, self.UNSTABLE).ravel()

    def constraints(self, x):
        K = structured(x, self.sections)
        _, effort, _ = self.evaluate(K)
        g = [self.decay_rates(K) - self.settings.decay - self.margin]
        if self.effort_limit is not None:
            g.append(np.where(np.isfinite(effort), self.effort_limit - effort / self.ref_effort, -self.UNSTABLE))
        if self.settings.rs_max is not None:
            g.append([self.settings.rs_max - self.margin - self.rs_index(K)])  # the margin as for the decay
        return np.concatenate([np.ravel(v) for v in g])

    def starts(self, w_r: float | None) -> dict:
        """Named starting points: a static gain (its sections at rest: zero numerators, poles at the
        reference frequency damped to the decay margin, and at 1 rad/s), and the paper K fitted by
        the structure on 0.1-30 rad/s and on 0.001-30 rad/s (they lose the decay margin: SLSQP has
        to restore it)."""
        s, st = self.sections, self.settings
        x = np.zeros(1 + 4 * s)
        x[0] = 1.0
        for j in range(s):
            w = w_r if (j == 0 and w_r is not None) else 1.0
            x[1 + 4 * j : 3 + 4 * j] = np.log(w), np.log(max(1.5 * st.decay / w, 0.05) if j == 0 else 1.0)
        return {
            "static gain 1": x,
            "paper K fitted on 0.1-30 rad/s": fit(self.paper_K, s, np.logspace(-1, 1.5, 150)),
            # down to 1e-3 rad/s: the paper K's low-frequency gain, which a constant part of e_0 needs (zm)
            "paper K fitted on 0.001-30 rad/s": fit(self.paper_K, s, np.logspace(-3, 1.5, 250)),
        }

    def solve(self, x0: np.ndarray) -> tuple[np.ndarray, float, list]:
        """``epigraph`` with the simulated vertices an active set (a cutting-plane loop; the decay
        constraint always on every vertex): the ``active`` worst under x0 first, then each round
        adds the 4 worst others while any is worse than the active set's value, or runs again while
        the value still falls by 1e-3 or more. Returns x, its objective on every vertex and the rounds."""
        st = self.settings
        self.restrict(None)
        V = len(self.all_loops)
        per_vertex = self.objectives(x0).reshape(V, -1).max(axis=1)
        active, rounds, x, last = set(np.argsort(-per_vertex)[: st.active].tolist()), [], x0, np.inf
        for _ in range(st.rounds):
            self.restrict(sorted(active))
            x, value = epigraph(self.objectives, self.constraints, x, st.maxiter)
            self.restrict(None)
            per_vertex = self.objectives(x).reshape(V, -1).max(axis=1)
            rounds.append({"active": len(active), "on_active": value, "on_all": float(per_vertex.max())})
            worse = [int(i) for i in np.argsort(-per_vertex) if i not in active and per_vertex[i] > value + 1e-3]
            # done when no other vertex is worse and SLSQP has stopped improving (it may end at maxiter
            # still descending: a crane xm run stopped at 0.47 where one more round reached 0.25)
            if not worse and value > last - 1e-3:
                break
            last = np.inf if worse else value  # a grown active set's value is not comparable
            active |= set(worse[:4])
        return x, float(per_vertex.max()), rounds


def problem_times(control, settings: Settings) -> np.ndarray:
    """The linear simulation's times: 0 .. the machine's stop time every ``settings.dt``."""
    return np.arange(0.0, control.machine.stop_time + settings.dt / 2, settings.dt)


def tuned_channels(settings: Settings, outputs) -> list[int]:
    """The indices of the outputs ``settings.channels`` names (None: every one).

    Raises
    ------
    ValueError : a name that is not one of ``outputs``
    """
    if settings.channels is None:
        return list(range(len(outputs)))
    unknown = [c for c in settings.channels if c not in outputs]
    if unknown or not settings.channels:
        raise ValueError(f"minimax: channels {list(settings.channels)}: expected some of {list(outputs)}")
    return [k for k, name in enumerate(outputs) if name in settings.channels]


def channel_sections(settings: Settings, k: int) -> int:
    """Channel k's number of second-order sections (``settings.sections``, an int or one per channel)."""
    return settings.sections if isinstance(settings.sections, int) else int(settings.sections[k])


def _structure(sections) -> str:
    if isinstance(sections, int):
        return f"{sections} second-order sections + D per channel ({2 * sections} states)"
    counts, states = " / ".join(str(s) for s in sections), " + ".join(str(2 * s) for s in sections)
    return f"{counts} second-order sections + D per channel ({states} states)"


def _channels(d, parameters, base=None) -> list:
    """The design's channels with K of the ``structured`` ``parameters`` per channel (1 + 4 s of them
    for s sections; None: the channel of ``base`` kept, default the paper's), the paper's gamma kept
    for the mu analysis' scaling."""
    from .synthesis import ChannelDesign, augmented_plant, closed_loop, hinf_norm

    out, w = [], d.weights
    for k, (ch, x) in enumerate(zip(d.channels if base is None else base, parameters)):
        if x is None:
            out.append(ch)
            continue
        x = np.asarray(x, float)
        if x.ndim != 1 or x.size < 5 or (x.size - 1) % 4:
            raise ValueError(f"minimax: channel {k + 1}'s {x.size} parameters are not 1 + 4 per section")
        K = structured(x, (x.size - 1) // 4)
        P = augmented_plant(d.G0[k], w.W1[k], None, w.M[k], w.We[k], w.Wu[k], rho=w.rho)
        out.append(ChannelDesign(K, ch.gamma_opt, ch.gamma, hinf_norm(closed_loop(P, K)), ch.rcond, True))
    return out


def tune(d, settings: Settings | None = None, replay: dict | None = None):
    """Tune a ``settings.sections``-section K per channel of the paper-method design ``d`` on its
    vertex loops (module docstring) and return the channels and the method's record.

    Parameters
    ----------
    d : design.Design
        The paper-method design (vertex loops, G0, cover W1, K per channel).
    settings : Settings or dict, optional
        The method's settings (a dict: Settings' fields).
    replay : dict, optional
        The record of an earlier search on the same design: its K are re-made from the recorded
        parameters without the search (the same K; the main job's later designs reuse it).

    Returns
    -------
    (list of synthesis.ChannelDesign, list, dict)
        The channels (K replaced, the paper's gamma kept for the mu analysis' scaling), the
        paper's performance weights We (kept: ``design.TUNERS``' contract) and the record (settings,
        objective per channel and signal, decay, effort, RS index, every start).

    Raises
    ------
    ArithmeticError
        No start of a channel ends feasible (decay, effort, RS), named in the message.
    ValueError
        ``settings.channels`` names no output, or ``settings.signals`` no kind.
    """
    from varload.controllers.systems import control_for

    start = time.perf_counter()
    if replay is not None:
        params = [c["parameters"] for c in replay["channels"]]
        base, We = _others(d, params, None if replay.get("others") is None else mm._replay(d, replay["others"])[:2])
        replayed = {"search_seconds": replay["seconds"], "seconds": time.perf_counter() - start}
        record = replay | replayed | {"replayed": "the recorded parameters, without the search"}
        return _channels(d, params, base), We, record
    settings = Settings(**settings) if isinstance(settings, dict) else settings or Settings()
    if settings.others not in ("paper", "multimodel"):
        raise ValueError(f"minimax: others {settings.others!r}: expected 'paper' or 'multimodel'")
    control = control_for(d.machine if d.machine is not None else d.system)
    machine = control.machine
    tuned = tuned_channels(settings, machine.outputs)
    sections = settings.sections
    counts = [sections] * len(d.channels) if isinstance(sections, int) else sections
    counts = list(counts) if isinstance(counts, (list, tuple)) else []  # a float, a string: refused below
    if len(counts) != len(d.channels) or not all(type(c) is int and c >= 1 for c in counts):  # bool refused
        raise ValueError(f"minimax: sections {settings.sections!r}: expected an int >= 1 or one per channel")
    signals = mm.vertex_signals(
        control, d.grid.params(machine.base()), problem_times(control, settings), settings.derivatives, settings.signals
    )
    signal_seconds = time.perf_counter() - start
    others = None  # the multimodel search for the channels not tuned, on the same signals
    if settings.others == "multimodel" and len(tuned) < len(d.channels):
        same = mm.Settings().dt == settings.dt and mm.Settings().derivatives == settings.derivatives
        chans, We_mm, others = mm.tune(
            d,
            mm.Settings(signals=settings.signals, effort=settings.others_effort or settings.effort),
            signals=signals if same else None,
        )
    per_channel, previous = [], None
    for k in range(len(d.channels)):
        prob = ChannelProblem(d, k, settings, control, signals)
        if k not in tuned:  # the paper's (or multimodel's) K kept: its own numbers, for the record
            per_channel.append(_summary(prob, prob.paper_K if others is None else ct.ss(chans[k].K), None, []))
            continue
        runs, best = [], None
        starts = prob.starts(machine.reference_omega)
        same_size = previous is not None and len(per_channel[previous]["parameters"]) == 1 + 4 * prob.sections
        if same_size:  # the channels' loops are alike (G0 of eq 7 with their own gains): the last result
            starts[f"channel {previous + 1}'s result"] = np.asarray(per_channel[previous]["parameters"])
        for name, x0 in starts.items():
            x, value, rounds = prob.solve(x0)
            prob.margin = 0.0  # judged on the constraints themselves
            margin = float(prob.constraints(x).min())
            prob.margin = ChannelProblem.margin
            feasible = margin >= -FEASIBLE
            runs.append({"start": name, "start_objective": float(np.max(prob.objectives(x0))), "objective": value})
            runs[-1] |= {"channel": k + 1, "feasible": feasible, "smallest_margin": margin, "rounds": rounds}
            runs[-1]["outcome"] = (
                "feasible" if feasible else "infeasible: a vertex decays too slowly, |K e| too large or RS above rs_max"
            )
            if feasible and (best is None or value < best[1]):
                best = (x, value)
        if best is None:
            raise ArithmeticError(f"minimax: channel {k + 1}: no start ends feasible (decay, effort, RS): {runs}")
        per_channel.append(_summary(prob, structured(best[0], prob.sections), best[0], runs))
        previous = k
    params = [c["parameters"] for c in per_channel]
    base, We = _others(d, params, None if others is None else (chans, We_mm))
    channels = _channels(d, params, base)
    kinds = {"derivatives": "the reference's derivatives", "e0": "each vertex's own error without K", "both": "both"}
    record = {
        "method": "minimax",
        "settings": asdict(settings) | {"effort": per_channel and prob.effort_limit},
        "models": f"{len(d.loops)} set-point linearised vertex loops, each channel alone",
        "structure": _structure(settings.sections),
        "tuned_channels": [machine.outputs[k] for k in tuned],
        "objective": f"per channel: max over the vertices and the signals ({kinds[settings.signals]}) of the worst "
        "|e| after the settling window, divided by the paper K's worst over the vertices for that signal",
        "objective_per_channel": [c["objective"] for c in per_channel],
        "decay_rate_min": min(c["decay_rate_min"] for c in per_channel),
        "paper_K_decay_rate_min": min(c["paper_K_decay_rate_min"] for c in per_channel),
        "candidates": [r for c in per_channel for r in c["starts"]],
        "candidates_failed": [r for c in per_channel for r in c["starts"] if not r["feasible"]],
        "channels": per_channel,
        "signal_seconds": signal_seconds,
        "others": others,  # the multimodel record of the channels not tuned (None: the paper's K)
        "seconds": time.perf_counter() - start,
    }
    return channels, We, record


def _others(d, parameters, multimodel_result) -> tuple[list, list]:
    """The channels the untuned ones (parameters None) come from and each channel's We: the paper's
    (a tuned K is not an H-infinity synthesis: the paper's We kept for the record), or for an
    untuned channel the multimodel search's (channels, We) if given."""
    if multimodel_result is None:
        return list(d.channels), list(d.weights.We)
    chans, We_mm = multimodel_result
    keep = [x is None for x in parameters]
    return [c if k else p for c, p, k in zip(chans, d.channels, keep)], [
        w if k else p for w, p, k in zip(We_mm, d.weights.We, keep)
    ]


def _summary(prob: ChannelProblem, K, parameters, runs) -> dict:
    """One channel's record: K's objective per signal, effort, decay and RS index against the paper K's."""
    prob.restrict(None)
    worst, effort, rates = prob.evaluate(K)
    return {
        "tuned": parameters is not None,
        "objective": float(np.max(worst / prob.ref)),
        "objective_per_signal": (worst / prob.ref).max(axis=0).tolist(),
        "paper_K_worst_per_signal": prob.ref.tolist(),
        "effort_ratio": float(np.max(effort / prob.ref_effort)),
        "decay_rate_min": float(rates.min()),
        "paper_K_decay_rate_min": prob.paper_rate,
        "rs_index": prob.rs_index(K),
        "parameters": None if parameters is None else np.asarray(parameters).tolist(),
        "starts": runs,
    }
