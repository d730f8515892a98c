"""The pre-filter design of section 2, end to end: grid -> set-point linearisation -> cover
(W1, W2) -> augmented plant (eqs 8-11) -> H-infinity synthesis -> checks -> design file.

Examples
--------
>>> d = design("crane", n_freq=60)
>>> d.checks["rs_index"] < 1, d.checks["all_vertices_covered"], d.K.nstates
(True, True, 22)
"""

from __future__ import annotations

import importlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import control as ct
import numpy as np
import scipy
import slycot

from varload import machines
from varload.controllers.systems import CONTROLS, control_for
from varload.machines import file as machine_file

from . import mu
from .cover import cover_index, diagonal_scaling, fit_weight, relative_error
from .linearize import state_space_response
from .synthesis import ChannelDesign, augmented_plant, gamma_lower_bound, hinf_norm, synthesize
from .weights import Weights, coefficients, integral_weight, response

SYSTEMS = tuple(CONTROLS)
# a method beside the paper's -> its module here, whose tune(paper design) returns (channels, We per
# channel, record): the paper's syntheses re-made with the weights it chooses, or (minimax) a K of its
# own with the paper's weights kept for the record (one row per method)
TUNERS = {"multimodel": "multimodel", "minimax": "minimax"}
METHODS = ("paper", *TUNERS)
WI_FACTOR = 1.0  # error wiring: wi = WI_FACTOR gamma_0 omega_m / (2 xi_m), see weights.py
UNITY = ct.ss([], [], [], [[1.0]])


def nominal_G0(system: str) -> list[ct.TransferFunction]:
    """G0 of eq 7 per channel, from the feedback's default gains."""
    return CONTROLS[system].G0()


@dataclass
class Design:
    system: str
    K: ct.StateSpace
    channels: list[ChannelDesign]
    weights: Weights
    G0: list
    omega: np.ndarray
    grid: object
    operating_point: tuple
    E: np.ndarray = field(repr=False)
    d: np.ndarray | None = field(repr=False)
    loops: list = field(repr=False)
    checks: dict = field(default_factory=dict)
    machine: machines.Machine | None = field(default=None, repr=False)  # what K is designed for

    def to_json(self) -> dict:
        w = self.weights
        return {
            "system": self.system,
            # the machine file (None: the paper's machine), its fingerprint and every value used
            "machine": machine_file.summary(self.machine or machines.MACHINES[self.system]),
            "wiring": self.checks.get("wiring"),
            "additive": self.checks.get("wiring") == "additive",  # the PreFilter FMU's default wiring
            "K": {k: np.atleast_2d(getattr(self.K, k)).tolist() for k in "ABCD"},
            "weights": {
                name: [coefficients(f) for f in getattr(w, name)] if getattr(w, name) is not None else None
                for name in ("M", "We", "Wu", "W1", "W2")
            }
            | {"rho": w.rho},
            "G0": [coefficients(g) for g in self.G0],
            "operating_point": list(self.operating_point),
            "omega": {"min": float(self.omega[0]), "max": float(self.omega[-1]), "n": int(self.omega.size)},
            "grid": self.grid.to_json(),
            "checks": self.checks,
            "versions": {
                "numpy": np.__version__,
                "scipy": scipy.__version__,
                "control": ct.__version__,
                "slycot": slycot.__version__,
            },
        }

    def save(self, path: Path) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        tmp.replace(path)
        return path


def _stable(sys) -> bool:
    return bool(sys.nstates == 0 or np.all(np.linalg.eigvals(sys.A).real < 0))


def robust_stability_index(G0, K, W1, W2) -> float:
    """||W2 G0 K So W1||_inf, So = (1 + G0 K)^-1, one SISO channel."""
    G0, K = ct.ss(G0), ct.ss(K)
    So = ct.feedback(UNITY, G0 * K)
    chain = ct.ss(W2) * G0 * K * So * ct.ss(W1) if W2 is not None else G0 * K * So * ct.ss(W1)
    return hinf_norm(chain)


def design(
    system: str,
    *,
    wiring: str = "additive",
    paper_weights: bool | None = None,
    operating_point=None,
    n_freq: int = 200,
    grid=None,
    suboptimal: float = 1.05,
    reduce_to: int | None = None,
    method: str = "paper",
    order: int | None = None,
    tuned: dict | None = None,
    settings: dict | None = None,
) -> Design:
    """Run the pipeline for ``system`` and return the checked design.

    Parameters
    ----------
    system : {"scara", "crane"} or Machine
        The plant of section 3 or 4: the paper's, or a ``machines.Machine`` (a machine file's,
        ``machines.file.load``) whose nominal p0, box, grid, reference and operating points it uses.
    wiring : {"additive", "error"}
        The pre-filter wiring K is designed for: "additive" (default, ybar_r = r + K (r - y) with
        the flat feed-forward) or "error" (the paper's eqs 8-11, ybar_r = K (r - y));
        weights.py says how the weights differ.
    paper_weights : bool, optional
        Use the printed W1, W2 (eqs 19, 34) instead of fitting the cover (default
        ``machines.Machine.paper_cover``: the printed ones for the SCARA's error wiring).
    operating_point : sequence of float, optional
        y* of the set-point linearisation (default ``machines.Machine.operating_point``).
    n_freq : int
        Points of the log frequency grid 1e-3 .. 1e3 rad/s.
    grid : Grid, optional
        The vertices (default: the 50-vertex grid of the system).
    suboptimal : float
        K is built at this factor times the smallest verified gamma.
    reduce_to : int, optional
        Balanced truncation of each channel's K to this order (its effect is in ``checks``).
    method : {"paper", "multimodel", "minimax"}
        "paper": the paper's method (the cover, one H-infinity synthesis per channel with the
        fixed weights). "multimodel": the same syntheses with each channel's performance weight
        chosen on the vertex loops themselves (``multimodel.tune``; additive wiring only); its
        record is ``checks["method"]``. "minimax": a fixed-structure K (two second-order sections
        per channel) tuned on the vertex loops for the worst case (``minimax.tune``; additive
        wiring only), the RS index over the cover recorded, not imposed.
    tuned : dict, optional
        ``checks["method"]`` of an earlier design of ``method`` with the same other arguments but
        ``order``: its choice of weights is re-synthesised without the search (the same K; the
        main job's reduced design reuses its full design's search).
    settings : dict, optional
        The method's settings (fields of ``multimodel.Settings`` or ``minimax.Settings``; the
        others at their defaults), recorded in ``checks["method"]["settings"]``.
    order : int, optional
        K itself replaced by the balanced truncation of each channel to this many states
        (``checks["order"]`` names every check the reduced K loses; the design is still
        returned: the caller reports them). With method "minimax" the order is the structure
        instead: order / 2 sections per channel, every channel tuned, nothing truncated.

    Returns
    -------
    Design
        K, the weights, per-channel syntheses and ``checks`` (gamma, RS index, K stable, cover;
        "mu" and "mu_curve": mu_RS and mu_RP over frequency, ``mu.analyse``).

    Raises
    ------
    ValueError
        Unknown system or wiring.
    ArithmeticError
        No equilibrium with output y*, or no admissible gamma below 1e12.
    """
    if not isinstance(system, machines.Machine) and system not in CONTROLS:
        raise ValueError(f"system {system!r}: expected one of {SYSTEMS}")
    if method not in METHODS:
        raise ValueError(f"method {method!r}: expected one of {METHODS}")
    if settings and method == "paper":
        raise ValueError("settings are a method's (multimodel, minimax): the paper's method has none")
    if settings:  # refused before any work
        fields = set(importlib.import_module(f".{TUNERS[method]}", __package__).Settings.__dataclass_fields__)
        if set(settings) - fields:
            raise ValueError(f"{method} settings {sorted(set(settings) - fields)}: expected some of {sorted(fields)}")
    fixed_order = method == "minimax" and order is not None  # the structure is the order: no truncation
    if fixed_order:
        settings = _minimax_order(dict(settings or {}), order)
        if tuned is not None:  # a replay must be of that structure (not the full design's K to reduce)
            _minimax_order(dict(tuned.get("settings", {})), order)
    if method != "paper" and wiring != "additive":
        raise ValueError(f"method {method!r} is for the additive wiring only (the error wiring: method 'paper')")
    if wiring not in machines.WIRINGS:
        raise ValueError(f"wiring {wiring!r}: expected one of {tuple(machines.WIRINGS)}")
    control = control_for(system)
    machine = control.machine
    if paper_weights is None:
        paper_weights = machine.paper_cover[wiring]
    start = time.perf_counter()
    y_star = tuple(machine.operating_point[wiring] if operating_point is None else operating_point)
    grid = machine.grid() if grid is None else grid
    omega = np.logspace(-3, 3, n_freq)
    G0 = control.G0()
    n = len(G0)
    loops = control.vertex_loops(grid.params(machine.base()), y_star)
    G = np.array([lp.frequency_response(omega) for lp in loops])
    G0w = np.zeros((n_freq, n, n), complex)
    for k, g in enumerate(G0):
        G0w[:, k, k] = response(g, omega)
    E = relative_error(G, G0w)
    base = control.design_weights(wiring, paper_weights)
    d = None
    if paper_weights:
        weights = base
    else:
        d = diagonal_scaling(E)
        weights = Weights(
            base.M,
            base.We,
            base.Wu,
            W1=[fit_weight(omega, d[:, k]) for k in range(n)],
            W2=None,
            Wi=None,
            rho=base.rho,
            wiring=base.wiring,
        )
    W1w = np.array([response(f, omega) for f in weights.W1]).T
    W2w = None if weights.W2 is None else np.array([response(f, omega) for f in weights.W2]).T
    cover = cover_index(E, np.abs(W1w), None if W2w is None else np.abs(W2w))

    channels, rs, lower, wi = [], [], [], []
    for k in range(n):
        W2k = None if weights.W2 is None else weights.W2[k]
        args = (G0[k], weights.W1[k], W2k, weights.M[k], weights.We[k], weights.Wu[k])
        lower.append(gamma_lower_bound(weights.W1[k], weights.M[k], weights.We[k], omega))
        ch = synthesize(augmented_plant(*args, rho=weights.rho), lower[-1], suboptimal=suboptimal)
        if wiring == "error":
            # Wi scaled to the gamma of the paper's problem: |Wi So| ~ wi 2 xi_m / omega_m <= gamma_0
            # where So ~ 1 - M, so it fixes K's near-integrator without changing the trade-off
            om, xi = _second_order_parameters(weights.M[k])
            Wi = integral_weight(WI_FACTOR * ch.gamma_opt * om / (2 * xi))
            ch = synthesize(augmented_plant(*args, Wi=Wi, rho=weights.rho), lower[-1], suboptimal=suboptimal)
            wi.append(coefficients(Wi))
        channels.append(ch)
        rs.append(robust_stability_index(G0[k], ch.K, weights.W1[k], W2k))
    method_record = None
    if method != "paper":  # the method chooses each channel's performance weight (TUNERS)
        module = importlib.import_module(f".{TUNERS[method]}", __package__)
        provisional = Design(
            machine.name, None, channels, weights, G0, omega, grid, y_star, E, d, loops, machine=machine
        )
        provisional.checks["gamma_lower_bound_per_channel"] = lower
        chosen = module.Settings(**settings) if settings else None
        channels, We, method_record = module.tune(provisional, chosen, replay=tuned)
        weights = Weights(weights.M, We, weights.Wu, weights.W1, weights.W2, weights.Wi, weights.rho, weights.wiring)
        rs = [robust_stability_index(G0[k], ch.K, weights.W1[k], None) for k, ch in enumerate(channels)]
    order_record = None
    if fixed_order:
        order_record = {
            "order_per_channel": order,
            "full_order_per_channel": [int(ch.K.nstates) for ch in channels],
            "by": f"the fixed structure ({order // 2} second-order sections per channel), not a reduction",
            "max_response_change": 0.0,
        }
    elif order is not None:
        full = [ch.K for ch in channels]
        channels = [
            ChannelDesign(_balred(ch.K, order), ch.gamma_opt, ch.gamma, ch.achieved, ch.rcond, ch.K_stable)
            for ch in channels
        ]
        rs = [
            robust_stability_index(G0[k], ch.K, weights.W1[k], None if weights.W2 is None else weights.W2[k])
            for k, ch in enumerate(channels)
        ]
        order_record = {
            "order_per_channel": order,
            "full_order_per_channel": [int(K.nstates) for K in full],
            "max_response_change": float(
                max(
                    np.max(np.abs(response_ss(ch.K, omega) - response_ss(ct.ss(K), omega)))
                    for ch, K in zip(channels, full)
                )
            ),
        }
    K = ct.append(*[ch.K for ch in channels]) if n > 1 else channels[0].K
    K = ct.ss(K.A, K.B, K.C, K.D)

    def vertex_stable(Kx):
        return [bool(_stable(ct.feedback(ct.ss(lp.A, lp.B, lp.C, 0) * Kx, np.eye(n)))) for lp in loops]

    checks = {
        "wiring": wiring,
        "operating_point": list(y_star),
        "integral_weight_per_channel": wi or None,
        "K_dc_gain_per_channel": [float(np.real(response_ss(ct.ss(ch.K), np.array([0.0]))[0])) for ch in channels],
        "K_max_pole_real": float(max(np.max(np.linalg.eigvals(ch.K.A).real) for ch in channels if ch.K.nstates)),
        "gamma_per_channel": [ch.gamma for ch in channels],
        "gamma_opt_per_channel": [ch.gamma_opt for ch in channels],
        "gamma_lower_bound_per_channel": lower,
        "closed_loop_norm_per_channel": [ch.achieved for ch in channels],
        "gamma": max(ch.gamma for ch in channels),
        "suboptimal_factor_per_channel": [ch.gamma / ch.gamma_opt for ch in channels],
        "K_order": int(K.nstates),
        "K_stable": _stable(K),
        "nominal_closed_loop_stable": all(
            _stable(ct.feedback(ct.ss(G0[k]) * ch.K, UNITY)) for k, ch in enumerate(channels)
        ),
        "rs_index_per_channel": rs,
        "rs_index": max(rs),
        "cover_index_max": float(cover.max()),
        "all_vertices_covered": bool(cover.max() <= 1.0 + 1e-9),
        "vertex_loops_stable": all(vertex_stable(K)),
        "vertices": len(loops),
        "open_loops_stable": all(lp.is_stable() for lp in loops),
        "weights": ("paper (eqs 19, 34)" if paper_weights else "fitted cover, W2 = I")
        + (", M of eq 20 + integral weight on e" if wiring == "error" else ", M = 1, We boosted"),
    }
    if machine.reference_omega is not None:
        # |So_i(j omega_r)| over the vertices' linearised loops at the reference's frequency: the error
        # wiring's tracking error is So r (1 m amplitude), the additive wiring's So e_0 (what the mismatch adds)
        w_r = np.array([machine.reference_omega])
        Kw = np.zeros((1, n, n), complex)
        for k, ch in enumerate(channels):
            Kw[:, k, k] = response_ss(ch.K, w_r)
        so = [float(np.linalg.norm(np.linalg.inv(np.eye(n) + lp.frequency_response(w_r) @ Kw)[0], 2)) for lp in loops]
        checks["So_at_reference_frequency"] = {"omega": float(w_r[0]), "min": min(so), "max": max(so)}
    if reduce_to is not None:
        red = [ct.balred(ct.ss(ch.K), min(reduce_to, ch.K.nstates)) for ch in channels]
        Kr = ct.append(*red) if n > 1 else red[0]
        checks["reduced"] = {
            "order": int(Kr.nstates),
            "rs_index": max(
                robust_stability_index(G0[k], red[k], weights.W1[k], None if weights.W2 is None else weights.W2[k])
                for k in range(n)
            ),
            "vertex_loops_stable": all(vertex_stable(ct.ss(Kr.A, Kr.B, Kr.C, Kr.D))),
            "max_response_change": float(
                max(np.max(np.abs(response_ss(red[k], omega) - response_ss(channels[k].K, omega))) for k in range(n))
            ),
        }
    if method_record is not None:
        checks["method"] = method_record
    result = Design(machine.name, K, channels, weights, G0, omega, grid, y_star, E, d, loops, checks, machine)
    checks.update(mu.analyse(mu.Problem.from_design(result), omega, G).checks())  # mu_RS, mu_RP: mu.py
    if order_record is not None:
        lost = [name for name in ("K_stable", "vertex_loops_stable", "nominal_closed_loop_stable") if not checks[name]]
        lost += [f"rs_index {checks['rs_index']:.4g} >= 1"] if checks["rs_index"] >= 1 else []
        lost += [f"mu_RS peak {checks['mu']['rs_peak']:.4g} >= 1"] if checks["mu"]["rs_peak"] >= 1 else []
        checks["order"] = order_record | {"lost": lost}
    checks["wall_time_s"] = time.perf_counter() - start
    return result


def _minimax_order(settings: dict, order: int) -> dict:
    """minimax's settings for ``order`` states per channel: order / 2 sections, every channel tuned.

    Raises
    ------
    ValueError : an odd order, or settings that say otherwise (sections, channels)
    """
    if order % 2 or order < 2:
        raise ValueError(f"--order {order} with method minimax: its K has 2 states per section, an even order >= 2")
    sections = settings.get("sections", order // 2)
    same = sections == order // 2 or (isinstance(sections, (list, tuple)) and set(sections) == {order // 2})
    if not same:
        raise ValueError(f"--order {order} with method minimax is {order // 2} sections, not sections {sections!r}")
    if settings.get("channels") is not None:
        raise ValueError(
            f"--order {order} with method minimax tunes every channel: channels {settings['channels']!r} "
            "refused (leave channels unset)"
        )
    return settings | {"sections": order // 2}


def _balred(K, order: int) -> ct.StateSpace:
    """Balanced truncation of a SISO K to ``order`` states (its minimal realisation first)."""
    K = ct.minreal(ct.ss(K), verbose=False)
    if K.nstates <= order:
        return ct.ss(K.A, K.B, K.C, K.D)
    R = ct.balred(K, order)
    return ct.ss(R.A, R.B, R.C, R.D)


def _second_order_parameters(M) -> tuple[float, float]:
    """(omega_m, xi_m) of M(s) = omega_m^2 / (s^2 + 2 xi_m omega_m s + omega_m^2), eq 20."""
    den = np.asarray(M.den[0][0], float).ravel()
    om = math.sqrt(den[2] / den[0])
    return om, den[1] / (2 * om * den[0])


def response_ss(sys, omega) -> np.ndarray:
    """SISO state-space frequency response on omega."""
    return state_space_response(sys.A, sys.B, sys.C, sys.D, omega)[:, 0, 0]
