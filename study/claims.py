"""The paper's claims about K(s), checked on the study's runs: each run's metrics
from every step (``study.metrics``, in its runs.csv row), the spread from the saved samples.

Per system and output, in each system's default wiring against the loop without K:
K stable, RS index < 1 and mu_RS peak < 1 (every design), no offset of K's own (SCARA, every wiring),
transparency at the nominal point (K does nothing in the continuous loop, and adds nothing to the
sampled loop's own sampling error: ``transparency_rows``), smaller worst error and spread over the
vertices, and the share of vertices whose worst error K lowers -- on the design grid and on unseen
vertices.

``performance_rows`` are information, not claims of the paper: each design's robust performance
(mu_RP, ``controllers.prefilter.mu``) and the vertices' own lower bound on it.

Every function here is pure over plain data (a design's ``checks``, ``metrics.per_vertex``'s
dicts): ``tests/test_claims_logic.py`` puts each limit between two crafted inputs.

The tracking error is taken against the paper's reference itself (SCARA: the step of section
3.2; crane: eq 36), from the settling window on, whatever reference signal a wiring feeds.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .metrics import OUTPUTS

OFFSET_LIMIT = 1e-3  # rad or m: |q_i(end) - step_i| with K
IMPROVED_SHARE = 0.9
# rad or m: K's own effect at p0 in the continuous loop, whole horizon. K's input r - y is zero
# there, so what is left is the solver's error: 4.6e-10 at most (`varload reproduce`, crane xm),
# 2000x below; a K started from a state of 1e-3 moves y by more than 1e-5 (tests/test_claims_logic.py)
TRANSPARENT = 1e-6
MU_LIMIT = 1.0  # mu_RS (robust stability over the cover), mu_RP (robust performance at gamma_k)


def _row(system, output, claim, value, limit, passed, where=""):
    return {
        "system": system,
        "output": output,
        "claim": claim,
        "value": f"{value:.6g}",
        "limit": limit,
        "pass": bool(passed),
        "where": where,
    }


def check(system: str, without: dict, with_k: dict, *, where: str) -> list[dict]:
    """Worst error, spread and share improved (transparency at p0: ``transparency_rows``)."""
    rows = []
    for out in OUTPUTS[system]:
        if out not in without or out not in with_k:
            rows.append(_row(system, out, "runs finished", 0, "all", False, where))
            continue
        a, b = without[out], with_k[out]
        rows.append(
            _row(
                system,
                out,
                "worst error over the vertices with K",
                b["worst"].max(),
                f"< {a['worst'].max():.4g} (without K)",
                b["worst"].max() < a["worst"].max(),
                where,
            )
        )
        rows.append(
            _row(
                system,
                out,
                "spread over the vertices with K",
                b["spread"],
                f"< {a['spread']:.4g} (without K)",
                b["spread"] < a["spread"],
                where,
            )
        )
        share = float(np.mean(b["worst"] < a["worst"]))
        rows.append(
            _row(
                system,
                out,
                "share of vertices whose worst error K lowers",
                share,
                f">= {IMPROVED_SHARE}",
                share >= IMPROVED_SHARE,
                where,
            )
        )
    return rows


def design_rows(system: str, label: str, checks: dict) -> list[dict]:
    return [
        _row(
            system,
            "all",
            f"K stable ({label} design)",
            float(checks["K_max_pole_real"]),
            "< 0 (largest pole real part)",
            checks["K_stable"],
            label,
        ),
        _row(
            system,
            "all",
            f"RS index ||W2 G0 K So W1|| ({label} design)",
            checks["rs_index"],
            "< 1",
            checks["rs_index"] < 1,
            label,
        ),
        _mu_row(
            system,
            label,
            checks.get("mu"),
            "rs",
            "mu_RS",
            f"mu_RS peak, the cover's full complex block ({label} design)",
            "stable for every plant of the cover",
        ),
    ]


def _mu_row(system, label, mu, key, bound, claim, meaning):
    """A mu peak against MU_LIMIT; failed when the analysis is missing or a frequency of the bound
    could not be computed (named in the limit)."""
    if mu is None:
        return _row(system, "all", claim, float("nan"), f"< {MU_LIMIT:g} (mu not computed)", False, label)
    peak, where = float(mu[f"{key}_peak"]), float(mu[f"{key}_peak_omega"])
    failed = [f for f in mu.get("failures", []) if f["bound"] == bound]
    limit = f"< {MU_LIMIT:g}: {meaning} (peak at {where:.4g} rad/s, {mu['frequencies']} frequencies"
    if failed:
        limit += f"; not computed at {len(failed)}: " + ", ".join(f"{f['omega']:.4g} rad/s" for f in failed)
    return _row(system, "all", claim, peak, limit + ")", peak < MU_LIMIT and not failed, label)


def performance_rows(system: str, label: str, checks: dict) -> list[dict]:
    """Information rows on a design's robust performance: the mu_RP peak (the cover's block and
    the performance block, each channel's outputs divided by its gamma_k) and the vertices' own
    lower bound on it, each against 1 (met: every plant of the cover / every vertex keeps each
    channel's weighted performance below its gamma_k)."""
    mu = checks.get("mu")
    rows = [
        _mu_row(
            system,
            label,
            mu,
            "rp",
            "mu_RP",
            f"mu_RP peak, cover block + performance block / gamma_k ({label} design)",
            "||z_k|| < gamma_k ||y_r|| for every plant of the cover",
        )
    ]
    if mu is not None and "rp_vertex_lower_bound_peak" in mu:
        peak = float(mu["rp_vertex_lower_bound_peak"])
        rows.append(
            _row(
                system,
                "all",
                f"mu_RP lower bound from the vertices' own loops ({label} design)",
                peak,
                f"< {MU_LIMIT:g}: no vertex misses gamma_k (peak at {mu['rp_vertex_lower_bound_peak_omega']:.4g} rad/s)",
                peak < MU_LIMIT,
                label,
            )
        )
    return rows


def offset_rows(system: str, label: str, data: dict, horizon: float) -> list[dict]:
    rows = []
    for out in OUTPUTS[system]:
        if out in data:
            v = float(data[out]["end"].max())
            rows.append(
                _row(
                    system,
                    out,
                    f"own offset |q(end) - step| with K at {horizon:g} s",
                    v,
                    f"<= {OFFSET_LIMIT}",
                    v <= OFFSET_LIMIT,
                    label,
                )
            )
    return rows


def write(rows: list[dict], path: Path) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


def markdown(rows: list[dict], verdicts=("pass", "**FAIL**")) -> list[str]:
    """The rows as a markdown table; ``verdicts``: the words for a met and an unmet limit."""
    lines = ["| system | output | claim | where | measured | limit | pass |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['system']} | {r['output']} | {r['claim']} | {r['where']} | {r['value']} | {r['limit']} | "
            f"{verdicts[0] if r['pass'] else verdicts[1]} |"
        )
    return lines


def continuous_response(
    system,
    design_file: Path | None,
    stop: float,
    dt: float,
    k_enabled: bool = True,
    *,
    method: str = "LSODA",
    rtol: float = 1e-11,
    atol: float = 1e-12,
) -> np.ndarray:
    """The continuous closed loop's outputs at the nominal vertex, sampled at k dt up to ``stop``
    (shape (samples, outputs)): the monolithic loop (controllers.closed_loop) with K of
    ``design_file`` in the additive wiring (None: without K; ``k_enabled`` False: that wiring's
    reference with K disabled, no design read); ``system`` a name or a ``machines.Machine`` (a
    machine file's p0, start and reference). Its distance to the co-simulation is what the step h
    costs. LSODA, because K's fast poles make the SCARA loop stiff; its agreement with DOP853 and
    its cost: docs/performance.md
    (``python benchmarks/continuous_tolerance.py out/build``)."""
    import json

    from varload.controllers.linear import LinearFilter
    from varload.controllers.systems import control_for

    K = None
    if design_file is not None and k_enabled:
        d = json.loads(Path(design_file).read_text())
        K = LinearFilter(*(np.array(d["K"][k], dtype=float) for k in "ABCD"))
    loop = control_for(system).nominal_loop(K, additive=design_file is not None or not k_enabled)
    return loop.simulate(stop, dt, rtol=rtol, atol=atol, method=method).y


def deviations(system: str, result, continuous: np.ndarray) -> dict[str, float]:
    """Per output, max |y(co-simulation) - y(continuous loop)| over the samples both have
    (``result``'s saved samples, or another ``continuous_response``; ``continuous`` from
    ``continuous_response`` at the same interval)."""
    y = result if result.dtype.names is None else np.array([result[o] for o in OUTPUTS[system]]).T
    n = min(len(y), len(continuous))
    return {o: float(d) for o, d in zip(OUTPUTS[system], np.abs(y[:n] - continuous[:n]).max(axis=0))}


def deviation(system: str, result, continuous: np.ndarray) -> float:
    """The largest of ``deviations`` over the outputs."""
    return max(deviations(system, result, continuous).values())


def nominal_distances(system: str, sampled_without, sampled_with, continuous_without, continuous_with) -> dict:
    """What ``transparency_rows`` reads, at the nominal vertex: {"effect": K's own effect in the
    continuous loop, "without" / "with": each sampled loop's distance from the continuous loop
    without K}, each {output: max over the whole horizon}; a sampled run that failed (None) leaves
    its entry empty.

    "Without K" is the additive wiring's loop with K disabled, on the same reference (SCARA: M y_r,
    which the plain step's loop does not follow, T0 != M): ``continuous_response(..., k_enabled=False)``
    and, sampled, the study of it or a loop whose continuous trajectory is the same (the crane's
    without K: its additive reference is what that loop does from rest)."""
    return {
        "effect": deviations(system, continuous_with, continuous_without),
        **{
            key: {} if run is None else deviations(system, run, continuous_without)
            for key, run in (("without", sampled_without), ("with", sampled_with))
        },
    }


def transparency_rows(system: str, nominal: dict, where: str = "nominal vertex") -> list[dict]:
    """K transparent at p0 (additive wiring), per output, from ``nominal_distances``.

    What the paper means: at p = p0 the plant is the nominal model, K's input r - y is
    identically zero, so K does nothing and cannot degrade nominal tracking. Claimed as

    - the continuous loop: K's own effect, max over the whole horizon of |y with K - y without K|,
      at most ``TRANSPARENT`` (the solver's tolerance, not K);
    - the sampled loop (the co-simulation at step h): its distance from the continuous loop
      without K is with K at most what it is without K. There K's input is the sampling error,
      and K may only lower it; comparing the two sampled loops' errors to the paper's reference
      instead set K against how the sampling error happens to fall on the start-up transient.

    A K with an output of its own at p0 (an initial state, an offset) fails the first; a K that
    amplifies the sampling error fails the second. The error wiring has no such claim: there K's
    output is the whole reference the feedback sees (eqs 8-11).
    """
    rows = []
    for out in OUTPUTS[system]:
        if not all(out in nominal.get(k, {}) for k in ("effect", "without", "with")):
            rows.append(_row(system, out, "runs finished (nominal vertex)", 0, "all", False, where))
            continue
        effect, a, b = nominal["effect"][out], nominal["without"][out], nominal["with"][out]
        rows.append(
            _row(
                system,
                out,
                "K's own effect at p0, continuous loop (transparent)",
                effect,
                f"<= {TRANSPARENT:g} (max |y with K - y without K| over the horizon)",
                effect <= TRANSPARENT,
                where,
            )
        )
        rows.append(
            _row(
                system,
                out,
                "nominal distance from the continuous loop with K, sampled loop",
                b,
                f"<= {a:.4g} (without K: the sampling error)",
                b <= a,
                where,
            )
        )
    return rows
