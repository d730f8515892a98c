"""Structured singular value (mu) analysis of a design: robust stability and robust performance.

The M-Delta form of a design comes from its own augmented plant (eqs 8-11,
``synthesis.augmented_plant`` with the design's weights and rho = 1: rho scales the synthesis
only). Closing K around it, N = F_l(P, K) maps [u_Delta, y_r] to [y_Delta, z]::

    [ y_Delta ]   [ N11  N12 ] [ u_Delta ]
    [    z    ] = [ N21  N22 ] [   y_r   ]

with u_Delta = Delta y_Delta the cover's uncertainty, G = (I + W1 Delta W2) G0, and z the weighted
outputs of the design's problem, per channel [e_m, e_u] (and e_i = Wi e where the error wiring
has Wi), each channel's rows divided by the gamma_k its K was synthesised for. All weights and K
are diagonal, so N is assembled from one SISO closed loop per channel (``channel_interconnection``).

The blocks (``structure``):

- Delta, the cover's: one full complex p x p block. The cover bounds sigma_max(W1^-1 E_i W2^-1)
  for the vertices' full relative errors E_i (the SCARA's are block triangular), so a diagonal
  Delta (one scalar per channel) would not contain the grid models. N11 = -W2 T W1 is diagonal,
  so for it the full and the diagonal structure give the same mu: mu_RS = max_k |W2 T_k W1| per
  frequency, the RS index ||W2 G0 K So W1|| as its peak.
- Delta_P, the performance block: one full complex p x (n_z p) block from z back to y_r (N is
  padded with zero columns to a square matrix, which leaves mu unchanged).

mu_RS is mu_Delta(N11), mu_RP the mu of N with diag(Delta, Delta_P). Both upper bounds come from
slycot's ``ab13md`` (Fan, Tits & Doyle 1991: the D, G scaling bound, exact for these two full
complex blocks). mu_RP < 1 at every frequency: for every plant of the cover the loop stays
stable and each channel's weighted performance stays below its gamma_k (the nominal level,
``nominal`` = sigma_max(N22) < 1). The cover is complex and dynamic, so both blocks are complex:
a real parameter block would need the plants' parameters, which the cover has replaced.

A vertex i of the grid is the plant with Delta_i = W1^-1 E_i W2^-1, radius r_i = sigma_max(Delta_i)
<= 1 where the cover holds; with p_i = sigma_max of its weighted performance map (its own loop,
from G_i(jw) directly), diag(Delta_i, Delta_P) of size max(r_i, 1 / p_i) makes I - N Delta
singular, so ``vertex_lower_bound`` max_i min(p_i, 1 / r_i) is a lower bound on mu_RP.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import control as ct
import numpy as np
import slycot

from .linearize import state_space_response
from .synthesis import augmented_plant, closed_loop
from .weights import response

COMPLEX = 2  # ab13md's itype of a complex block
REFINE_POINTS = 33  # the peak's neighbourhood on a finer log grid


def channel_interconnection(G0, K, W1, W2, M, We, Wu, Wi=None) -> ct.StateSpace:
    """N of one channel: the augmented plant (rho = 1) closed by K.

    Parameters
    ----------
    G0, W1, M, We, Wu : control.TransferFunction
        The channel's nominal loop and weights (eqs 8-11).
    K : control.StateSpace
        The channel's pre-filter.
    W2 : control.TransferFunction or None
        None: identity.
    Wi : control.TransferFunction, optional
        The error wiring's integral weight (an extra performance row e_i).

    Returns
    -------
    control.StateSpace
        Inputs [u_Delta, y_r], outputs [y_Delta, e_m, e_u] (+ e_i).
    """
    P = augmented_plant(G0, W1, W2, M, We, Wu, Wi=Wi, rho=1.0)
    return closed_loop(P, ct.ss(K))


@dataclass(frozen=True)
class Problem:
    """What the analysis needs of a design, per channel (lists of SISO systems)."""

    G0: list
    K: list
    W1: list
    W2: list | None
    M: list
    We: list
    Wu: list
    Wi: list | None
    gamma: list  # each channel's performance rows are divided by its gamma

    @property
    def n(self) -> int:
        return len(self.G0)

    @property
    def n_z(self) -> int:
        return 2 if self.Wi is None else 3

    @classmethod
    def from_design(cls, d) -> Problem:
        """The problem of a ``design.Design`` (its weights, K per channel, gamma per channel; Wi
        rebuilt from ``checks["integral_weight_per_channel"]``)."""
        w, c = d.weights, d.checks
        wi = c.get("integral_weight_per_channel")
        return cls(
            G0=list(d.G0),
            K=[ch.K for ch in d.channels],
            W1=list(w.W1),
            W2=None if w.W2 is None else list(w.W2),
            M=list(w.M),
            We=list(w.We),
            Wu=list(w.Wu),
            Wi=None if not wi else [ct.tf(f["num"], f["den"]) for f in wi],
            gamma=[float(g) for g in c["gamma_per_channel"]],
        )

    def structure(self) -> dict:
        p = self.n
        return {
            "uncertainty": f"one full complex {p}x{p} block (the cover's output multiplicative Delta)",
            "performance": f"one full complex {p}x{self.n_z * p} block from z to y_r, channel k's rows / gamma_k",
            "z": ["e_m", "e_u"] + (["e_i"] if self.Wi is not None else []),
            "blocks_rs": [p],
            "blocks_rp": [p, self.n_z * p],
        }


def channel_loops(problem: Problem) -> list[ct.StateSpace]:
    """``channel_interconnection`` of every channel of ``problem``."""
    return [
        channel_interconnection(
            problem.G0[k],
            problem.K[k],
            problem.W1[k],
            None if problem.W2 is None else problem.W2[k],
            problem.M[k],
            problem.We[k],
            problem.Wu[k],
            None if problem.Wi is None else problem.Wi[k],
        )
        for k in range(problem.n)
    ]


def interconnection_response(problem: Problem, omega, loops=None) -> np.ndarray:
    """N(jw) for every w, padded square: shape (len(omega), p + n_z p, p + n_z p).

    Rows [y_Delta_1..p, z of channel 1, ..., z of channel p] (z rows divided by gamma_k), columns
    [u_Delta_1..p, y_r_1..p, zero padding]. ``loops``: ``channel_loops(problem)`` if known.
    """
    omega = np.asarray(omega, float)
    p, nz = problem.n, problem.n_z
    size = p + nz * p
    N = np.zeros((len(omega), size, size), complex)
    loops = channel_loops(problem) if loops is None else loops
    for k, cl in enumerate(loops):
        R = state_space_response(cl.A, cl.B, cl.C, cl.D, omega)  # (F, 1 + nz, 2)
        rows = [k] + [p + nz * k + j for j in range(nz)]
        scale = np.r_[1.0, np.full(nz, 1.0 / problem.gamma[k])]
        for col, dst in ((0, k), (1, p + k)):
            N[:, rows, dst] = R[:, :, col] * scale
    return N


def mu_upper_bound(Z, blocks, x=None) -> tuple[float, np.ndarray]:
    """The structured singular value's upper bound of ``Z`` for full complex ``blocks`` (sizes).

    Parameters
    ----------
    Z : (n, n) array_like
        The complex matrix.
    blocks : sequence of int
        The sizes of the full complex blocks of Delta along its diagonal (sum n).
    x : ndarray, optional
        ab13md's warm start: the second value this function returned for a nearby Z.

    Returns
    -------
    bound : float
        slycot ``ab13md``'s bound (sigma_max(Z) for one block).
    x : ndarray
        The warm start for the next call.

    Raises
    ------
    ArithmeticError
        Z is not finite, or ab13md fails (its message; ``slycot.exceptions.SlycotArithmeticError``
        is an ArithmeticError) or returns a non-finite bound.
    """
    Z = np.asarray(Z, complex)
    if not np.all(np.isfinite(Z)):
        raise ArithmeticError("N(jw) is not finite")
    blocks = np.asarray(blocks, int)
    bound, _, _, x = slycot.ab13md(np.asfortranarray(Z), blocks, np.full(len(blocks), COMPLEX, int), x)
    bound = float(bound)
    if not np.isfinite(bound) or bound < 0:
        raise ArithmeticError(f"ab13md returned {bound}")
    return bound, x


def bounds(N: np.ndarray, blocks, omega, name: str) -> tuple[np.ndarray, list[dict]]:
    """``mu_upper_bound`` of each N(jw) (nan where it cannot be computed) and the failures, each
    ``{"bound": name, "omega": w, "reason": ...}``."""
    values = np.full(len(omega), np.nan)
    failures = []
    x = None  # each call starts from the last one's scalings (the next frequency's N is close)
    for i, w in enumerate(omega):
        try:
            try:
                values[i], x = mu_upper_bound(N[i], blocks, x)
            except ArithmeticError:
                if x is None:
                    raise
                values[i], x = mu_upper_bound(N[i], blocks)  # once more, cold
        except (ArithmeticError, ValueError) as err:
            failures.append({"bound": name, "omega": float(w), "reason": str(err) or type(err).__name__})
            x = None
    return values, failures


def vertex_lower_bound(problem: Problem, G: np.ndarray, omega) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The vertices' lower bound on mu_RP, from their own loops.

    ``G``: the vertices' responses G_i(jw), shape (vertices, len(omega), p, p). Returns (max_i
    min(p_i, 1 / r_i), p_i, r_i), the last two of shape (vertices, len(omega)): p_i the largest
    singular value of vertex i's weighted map y_r -> z (rows / gamma_k), r_i = sigma_max(W1^-1 E_i
    W2^-1) its radius in the cover.
    """
    omega = np.asarray(omega, float)
    eye = np.eye(problem.n)

    def diag(fs):  # the diagonal responses as (F, p): products with them are row scalings
        return np.array([response(f, omega) for f in fs]).T

    def sigma_max(X):  # largest singular value of each matrix, from the p x p Gram matrix
        return np.sqrt(np.maximum(np.linalg.eigvalsh(np.conj(np.swapaxes(X, -1, -2)) @ X)[..., -1], 0.0))

    Kw = np.array(
        [
            state_space_response(*(ct.ss(Kk).A, ct.ss(Kk).B, ct.ss(Kk).C, ct.ss(Kk).D), omega)[:, 0, 0]
            for Kk in problem.K
        ]
    ).T
    G0w, W1w, Mw, Wew, Wuw = (diag(f) for f in (problem.G0, problem.W1, problem.M, problem.We, problem.Wu))
    W2w = diag(problem.W2) if problem.W2 is not None else np.ones_like(Kw)
    g = 1.0 / np.asarray(problem.gamma)
    KG = Kw[None, :, :, None] * G
    U = np.linalg.solve(eye + KG, np.broadcast_to(eye * Kw[:, :, None], G.shape))  # ybar = U y_r
    Y = G @ U  # y = Y y_r
    rows = [(g * Wew)[None, :, :, None] * (Y - eye * Mw[:, :, None]), (g * Wuw)[None, :, :, None] * U]
    if problem.Wi is not None:
        rows.append((g * diag(problem.Wi))[None, :, :, None] * (eye - Y))
    perf = sigma_max(np.concatenate(rows, axis=-2))
    E = (G - eye * G0w[:, :, None]) / G0w[None, :, None, :]  # (G_i - G0) G0^-1, G0 diagonal
    radius = sigma_max(E / W1w[None, :, :, None] / W2w[None, :, None, :])
    with np.errstate(divide="ignore"):
        lower = np.max(np.minimum(perf, 1.0 / radius), axis=0)
    return lower, perf, radius


@dataclass
class MuAnalysis:
    """mu_RS, mu_RP (upper bounds), the nominal performance and the vertices' lower bound on
    mu_RP, on ``omega`` (nan where a bound could not be computed: ``failures``)."""

    omega: np.ndarray
    mu_rs: np.ndarray
    mu_rp: np.ndarray
    nominal: np.ndarray
    vertex_lower: np.ndarray | None
    structure: dict
    failures: list = field(default_factory=list)
    peaks: dict = field(default_factory=dict)
    seconds: float = 0.0

    def checks(self) -> dict:
        """The design's ``checks["mu"]`` (peaks, structure, failures) and ``checks["mu_curve"]``."""
        summary = {**self.peaks, "structure": self.structure, "failures": self.failures, "seconds": self.seconds}
        summary["frequencies"] = int(self.omega.size)

        def listed(a):
            return None if a is None else [None if not np.isfinite(x) else float(x) for x in a]

        curve = {
            "omega": listed(self.omega),
            "mu_RS": listed(self.mu_rs),
            "mu_RP": listed(self.mu_rp),
            "nominal_performance": listed(self.nominal),
            "mu_RP_vertex_lower_bound": listed(self.vertex_lower),
        }
        return {"mu": summary, "mu_curve": curve}


def _peak(omega, values) -> tuple[float, float]:
    if not np.any(np.isfinite(values)):
        return float("nan"), float("nan")
    i = int(np.nanargmax(values))
    return float(values[i]), float(omega[i])


def analyse(problem: Problem, omega, G=None, *, refine: bool = True) -> MuAnalysis:
    """mu_RS and mu_RP of ``problem`` over ``omega``, their peaks refined on a finer grid.

    Parameters
    ----------
    problem : Problem
        The design's per-channel systems (``Problem.from_design``).
    omega : array_like
        Frequencies (rad/s).
    G : ndarray, optional
        The vertices' responses on ``omega``, shape (vertices, len(omega), p, p): adds the
        vertices' lower bound on mu_RP.
    refine : bool
        Also evaluate each bound on ``REFINE_POINTS`` log-spaced frequencies between the grid
        neighbours of its peak (the peaks and their frequencies then come from both).

    Returns
    -------
    MuAnalysis
        The curves on ``omega``; ``peaks``: ``rs_peak``, ``rs_peak_omega``, ``rp_peak``,
        ``rp_peak_omega``, ``nominal_peak``, ``nominal_peak_omega`` and, with ``G``,
        ``rp_vertex_lower_bound_peak`` (and its omega) and ``rp_lower_above_upper`` (frequencies
        where the vertices' bound exceeds the upper bound by more than 1e-6: 0 if both are right).
    """
    start = time.perf_counter()
    omega = np.asarray(omega, float)
    s = problem.structure()
    p = problem.n
    loops = channel_loops(problem)
    N = interconnection_response(problem, omega, loops)
    rs, fail_rs = bounds(N[:, :p, :p], s["blocks_rs"], omega, "mu_RS")
    rp, fail_rp = bounds(N, s["blocks_rp"], omega, "mu_RP")
    nominal = np.linalg.svd(N[:, p:, p:], compute_uv=False)[:, 0]
    peaks = {}
    for key, values, sub, blocks in (("rs", rs, slice(0, p), s["blocks_rs"]), ("rp", rp, slice(None), s["blocks_rp"])):
        w_all, v_all = omega, values
        if refine and np.any(np.isfinite(values)):
            i = int(np.nanargmax(values))
            fine = np.logspace(
                np.log10(omega[max(i - 1, 0)]), np.log10(omega[min(i + 1, len(omega) - 1)]), REFINE_POINTS
            )
            Nf = interconnection_response(problem, fine, loops)
            vf, _ = bounds(Nf[:, sub, sub], blocks, fine, "")
            w_all, v_all = np.r_[omega, fine], np.r_[values, vf]
        peaks[f"{key}_peak"], peaks[f"{key}_peak_omega"] = _peak(w_all, v_all)
    peaks["nominal_peak"], peaks["nominal_peak_omega"] = _peak(omega, nominal)
    lower = None
    if G is not None:
        lower, _, _ = vertex_lower_bound(problem, G, omega)
        peaks["rp_vertex_lower_bound_peak"], peaks["rp_vertex_lower_bound_peak_omega"] = _peak(omega, lower)
        ok = np.isfinite(rp)
        peaks["rp_lower_above_upper"] = int(np.sum(lower[ok] > rp[ok] * (1 + 1e-6)))
    return MuAnalysis(omega, rs, rp, nominal, lower, s, fail_rs + fail_rp, peaks, seconds=time.perf_counter() - start)


def analyse_design(d, *, refine: bool = True) -> MuAnalysis:
    """``analyse`` of a ``design.Design`` on its frequency grid, with its vertices' lower bound.

    Parameters
    ----------
    d : design.Design
        The design (its weights, K per channel, gamma per channel, vertex loops, omega).
    refine : bool
        See ``analyse``.

    Returns
    -------
    MuAnalysis
        See ``analyse``.
    """
    G = np.array([lp.frequency_response(d.omega) for lp in d.loops]) if d.loops else None
    return analyse(Problem.from_design(d), d.omega, G, refine=refine)


def describe(checks: dict) -> list[str]:
    """Lines for ``varload design``: the peaks with their frequencies and verdicts against 1, then
    every bound that could not be computed, by name and frequency.

    Parameters
    ----------
    checks : dict
        A design's checks (its "mu" entry; "rs_index" when present).

    Returns
    -------
    list of str
        mu_RS's line, mu_RP's line, then one line per bound with frequencies it could not be
        computed at.
    """
    mu = checks.get("mu")
    if mu is None:
        return ["mu: not computed"]

    def verdict(x, met, unmet):
        return f"< 1: {met}" if x < 1 else f">= 1: {unmet}" if x >= 1 else "not computed"

    rs = f"mu_RS peak {mu['rs_peak']:.4f} at {mu['rs_peak_omega']:.4g} rad/s ("
    rs += verdict(mu["rs_peak"], "stable for every plant of the cover", "robust stability not guaranteed")
    rs += f"; RS index {checks['rs_index']:.4f})" if "rs_index" in checks else ")"
    rp = f"mu_RP peak {mu['rp_peak']:.4f} at {mu['rp_peak_omega']:.4g} rad/s ("
    rp += verdict(mu["rp_peak"], "robust performance at gamma_k", "robust performance at gamma_k not guaranteed") + ")"
    if "rp_vertex_lower_bound_peak" in mu:
        lb = mu["rp_vertex_lower_bound_peak"]
        rp += f", the vertices' lower bound {lb:.4f} at {mu['rp_vertex_lower_bound_peak_omega']:.4g} rad/s ("
        rp += verdict(lb, "every vertex within gamma_k", "a vertex misses gamma_k") + ")"
    rp += f", nominal {mu['nominal_peak']:.4f}; {mu['frequencies']} frequencies, {mu['seconds']:.2f} s"
    lines = [rs, rp]
    for name in ("mu_RS", "mu_RP"):
        failed = [f for f in mu.get("failures", []) if f["bound"] == name]
        if failed:
            lines.append(
                f"{name} bound not computed at {len(failed)} of {mu['frequencies']} frequencies: "
                + ", ".join(f"{f['omega']:.6g} rad/s ({f['reason']})" for f in failed)
            )
    return lines
