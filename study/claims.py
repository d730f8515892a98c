"""The paper's claims about K(s), checked on the study's runs: each run's metrics
from every step (``study.metrics``, in its runs.csv row), the spread from the saved samples.

Per system and output, in each system's default wiring against the loop without K:
K stable, RS index < 1 and mu_RS peak < 1 (every design), no offset of K's own (SCARA, every wiring),
transparency at the nominal point, smaller worst error and spread over the vertices, and the
share of vertices whose worst error K lowers -- on the design grid and on unseen vertices.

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
TRANSPARENT = (1.1, 1e-3)  # with K <= max(1.1 x, x + 1e-3) at p = p0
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
    """Transparency (vertex 0 is the nominal one), worst error, spread and share improved."""
    rows = []
    for out in OUTPUTS[system]:
        if out not in without or out not in with_k:
            rows.append(_row(system, out, "runs finished", 0, "all", False, where))
            continue
        a, b = without[out], with_k[out]
        if where == "design grid":
            x, y = a["worst"][0], b["worst"][0]
            lim = max(TRANSPARENT[0] * x, x + TRANSPARENT[1])
            rows.append(
                _row(
                    system,
                    out,
                    "nominal worst error with K (transparent)",
                    y,
                    f"<= {lim:.4g} (without K {x:.4g})",
                    y <= lim,
                    where,
                )
            )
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
    *,
    method: str = "LSODA",
    rtol: float = 1e-11,
    atol: float = 1e-12,
) -> np.ndarray:
    """The continuous closed loop's outputs at the nominal vertex, sampled at k dt up to ``stop``
    (shape (samples, outputs)): the monolithic loop (controllers.closed_loop) with K of
    ``design_file`` in the additive wiring (None: without K); ``system`` a name or a
    ``machines.Machine`` (a machine file's p0, start and reference). Its distance to the co-simulation
    is what the step h costs. LSODA, because K's fast poles make the SCARA loop stiff; its
    agreement with DOP853 and its cost: docs/performance.md
    (``python benchmarks/continuous_tolerance.py out/build``)."""
    import json

    from varload.controllers.linear import LinearFilter
    from varload.controllers.systems import control_for

    K = None
    if design_file is not None:
        d = json.loads(Path(design_file).read_text())
        K = LinearFilter(*(np.array(d["K"][k], dtype=float) for k in "ABCD"))
    loop = control_for(system).nominal_loop(K)
    return loop.simulate(stop, dt, rtol=rtol, atol=atol, method=method).y


def deviation(system: str, result, continuous: np.ndarray) -> float:
    """max |y(co-simulation) - y(continuous loop)| over the samples both have (``result``'s
    saved samples, ``continuous`` from ``continuous_response`` at the same interval)."""
    y = np.array([result[o] for o in OUTPUTS[system]]).T
    n = min(len(y), len(continuous))
    return float(np.abs(y[:n] - continuous[:n]).max())
