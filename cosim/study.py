"""The monolithic study: both closed loops over the corners of the uncertainty box, no pre-filter.

This is what ``varload reproduce`` runs until the pre-filter design (issue 5) and the
co-simulation batch (issues 4, 6) exist: the paper's Fig. 4 (SCARA) and the top halves of
Figs. 8-12 (crane), computed by the monolithic ODE of ``controllers.closed_loop``.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.closed_loop import LoopResult, crane_loop, scara_loop
from plants import crane as crane_model
from plants import scara as scara_model
from plants.crane import CraneParams
from plants.scara import ScaraParams


def box_vertices(uncertain, params_type):
    """The nominal point followed by every corner of the box (2^N of them)."""
    names = [u.name for u in uncertain]
    out = [params_type()]
    for values in itertools.product(*[(u.low, u.high) for u in uncertain]):
        out.append(params_type(**dict(zip(names, values))))
    return out


@dataclass(frozen=True)
class Run:
    params: object
    result: LoopResult


def run_scara(t_final: float = 10.0, dt: float = 0.01) -> list[Run]:
    return [Run(p, scara_loop(p).simulate(t_final, dt)) for p in box_vertices(scara_model.UNCERTAIN, ScaraParams)]


def run_crane(t_final: float = 20.0, dt: float = 0.01) -> list[Run]:
    return [Run(p, crane_loop(p).simulate(t_final, dt)) for p in box_vertices(crane_model.UNCERTAIN, CraneParams)]


def sample_at(res: LoopResult, t: float) -> int:
    return int(np.argmin(np.abs(res.t - t)))


def scara_metrics(runs: list[Run]) -> dict:
    """Per joint: worst deviation from the nominal run (runs[0]), spread across vertices at
    t = 3 s, worst offset from the step at the end."""
    t3 = [r.result.y[sample_at(r.result, 3.0)] for r in runs]
    nominal = runs[0].result.y
    worst = np.max([np.abs(r.result.y - nominal).max(axis=0) for r in runs], axis=0)
    end_err = np.array([r.result.r[-1] - r.result.y[-1] for r in runs])
    return {
        "vertices": len(runs),
        "worst_deviation_from_nominal": worst.tolist(),
        "spread_at_3s": np.ptp(np.array(t3), axis=0).tolist(),
        "worst_final_offset": np.abs(end_err).max(axis=0).tolist(),
    }


def crane_metrics(runs: list[Run], settle: float = 5.0) -> dict:
    """Per axis (xm, zm), after the start-up transient: worst |r - y|, mean bias, spread."""
    keep = runs[0].result.t >= settle
    err = np.array([r.result.r[keep] - r.result.y[keep] for r in runs])  # (vertex, time, axis)
    return {
        "vertices": len(runs),
        "from_t": settle,
        "worst_error": np.abs(err).max(axis=(0, 1)).tolist(),
        "worst_mean_bias": np.abs(err.mean(axis=1)).max(axis=0).tolist(),
        "spread": np.ptp(np.array([r.result.y[keep] for r in runs]), axis=0).max(axis=0).tolist(),
    }


def plot_scara(runs: list[Run], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    cmap = plt.get_cmap("viridis")
    m4s = [r.params.m4 for r in runs]
    norm = matplotlib.colors.Normalize(min(m4s), max(m4s))
    units = ["rad", "rad", "m", "rad"]
    for i, ax in enumerate(axes.flat):
        for r in runs:
            ax.plot(r.result.t, r.result.y[:, i], color=cmap(norm(r.params.m4)), lw=0.8)
        ax.plot(runs[0].result.t, runs[0].result.r[:, i], "k--", lw=1, label="reference")
        ax.set_ylabel(f"q{i + 1} ({units[i]})")
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    axes[0, 0].legend(loc="lower right")
    fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes, label="payload m4 (kg)")
    fig.suptitle(f"SCARA, no pre-filter: joint trajectories at {len(runs)} vertices (cf. paper Fig. 4)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_crane(runs: list[Run], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(5, 1, figsize=(9, 11), sharex=True)
    cmap = plt.get_cmap("viridis")
    ms = [r.params.m for r in runs]
    norm = matplotlib.colors.Normalize(min(ms), max(ms))
    panels = [("zm (m)", lambda res: res.y[:, 1], lambda res: res.r[:, 1]),
              ("xm (m)", lambda res: res.y[:, 0], lambda res: res.r[:, 0]),
              ("rope angle theta (rad)", lambda res: res.x[:, 2], None),
              ("F (N)", lambda res: res.u[:, 0], None),
              ("T (N)", lambda res: res.u[:, 1], None)]
    for ax, (label, get, ref) in zip(axes, panels):
        for r in runs:
            ax.plot(r.result.t, get(r.result), color=cmap(norm(r.params.m)), lw=0.8)
        if ref is not None:
            ax.plot(runs[0].result.t, ref(runs[0].result), "k--", lw=1, label="reference")
            ax.legend(loc="upper right")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes, label="load mass m (kg)")
    fig.suptitle(f"Crane, no pre-filter, sinusoid of eq 36: {len(runs)} vertices (cf. Figs. 8-12, top)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def reproduce_monolithic(out: Path, plots: bool = True) -> dict:
    """Run both studies, write figures and ``summary.json`` into ``out``; return the summary."""
    out.mkdir(parents=True, exist_ok=True)
    scara_runs, crane_runs = run_scara(), run_crane()
    summary = {"scara": scara_metrics(scara_runs), "crane": crane_metrics(crane_runs)}
    if plots:
        plot_scara(scara_runs, out / "scara_no_prefilter.png")
        plot_crane(crane_runs, out / "crane_no_prefilter.png")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
