"""Figures of the study, like the paper's: SCARA joints (Figs. 4-5), crane Figs. 8-12."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from machines import MACHINES

from .metrics import load_runs

TITLES = {"scara_nominal": "without pre-filter", "scara_error": "with K, error wiring (eqs 8-11)",
          "scara_additive": "with K, additive wiring, r = M y_r", "crane_nominal": "without pre-filter",
          "crane_additive": "with K, additive wiring", "crane_error": "with K, error wiring (eqs 8-11)",
          "scara_additive_noK": "r = M y_r, feed-forward, K disabled"}
CRANE_QUANTITIES = [("zm", "plant.zm", "vertical load position zm (m)", "reference.y[2]"),
                    ("xm", "plant.xm", "horizontal load position xm (m)", "reference.y[1]"),
                    ("theta", "plant.theta", "rope angle theta (rad)", None),
                    ("F", "feedback.F", "cart force F (N)", None),
                    ("T", "feedback.T", "winch force T (N)", None)]


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return matplotlib, plt


def _runs(out: Path, label: str, loaded: dict | None):
    """The study's (row, samples) pairs: from ``loaded`` (the study's memory) or its folder."""
    if loaded is not None and label in loaded:
        return loaded[label]
    return load_runs(out / label) if (out / label).is_dir() else []


def _lines(ax, curves, colors, lw=0.7):
    """Every vertex's curve as one LineCollection (one artist, not 50 Line2D: a third of the
    figures' time went to ``plot``'s per-line work)."""
    from matplotlib.collections import LineCollection

    if curves:
        ax.add_collection(LineCollection([np.column_stack(c) for c in curves], colors=colors, linewidths=lw))
        ax.autoscale_view()


def study_figures(out: Path, labels: list[str], loaded: dict | None = None) -> list[Path]:
    """Every vertex of the grid studies ``labels``; ``loaded``: {label: runs} already read."""
    matplotlib, plt = _mpl()
    written = []
    scara = [lb for lb in labels if lb.startswith("scara")]
    crane = [lb for lb in labels if lb.startswith("crane")]
    if scara:
        fig, axes = plt.subplots(len(scara), 4, figsize=(15, 3.2 * len(scara)), sharex=True, squeeze=False)
        norm = matplotlib.colors.Normalize(2.0, 4.0)
        cmap = plt.get_cmap("viridis")
        units = ["rad", "rad", "m", "rad"]
        for r, label in enumerate(scara):
            runs = [(row, res) for row, res in _runs(out, label, loaded) if res is not None]
            for j in range(4):
                _lines(axes[r, j], [(res["time"], res[f"plant.q[{j + 1}]"]) for _, res in runs],
                       [cmap(norm(float(row["m4"]))) for row, _ in runs])
            for j in range(4):
                axes[r, j].set_title(f"q{j + 1}, {TITLES[label]}", fontsize=8)
                axes[r, j].set_ylabel(f"q{j + 1} ({units[j]})")
                axes[r, j].grid(True, alpha=0.3)
        for j in range(4):
            axes[-1, j].set_xlabel("time (s)")
        fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes, label="payload m4 (kg)")
        fig.suptitle("SCARA joint trajectories at every vertex (paper Figs. 4 and 5)")
        written.append(out / "scara_joints.png")
        fig.savefig(written[-1], dpi=90)
        plt.close(fig)
    norm = matplotlib.colors.Normalize(1.0, 1.6)
    cmap = plt.get_cmap("plasma")
    for short, col, ylabel, ref in CRANE_QUANTITIES if crane else []:
        fig, axes = plt.subplots(len(crane), 1, figsize=(9, 2.8 * len(crane)), sharex=True, squeeze=False)
        for r, label in enumerate(crane):
            ax = axes[r, 0]
            runs = [(row, res) for row, res in _runs(out, label, loaded) if res is not None]
            _lines(ax, [(res["time"], res[col]) for _, res in runs], [cmap(norm(float(row["m"]))) for row, _ in runs])
            if ref and runs:
                ax.plot(runs[0][1]["time"], runs[0][1][ref], "k--", lw=1, label="reference")
                ax.legend(loc="upper right", fontsize=7)
            ax.set_title(f"crane, {TITLES[label]}", fontsize=9)
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
        axes[-1, 0].set_xlabel("time (s)")
        fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes, label="load mass m (kg)")
        fig.suptitle(f"Crane {ylabel.split(' (')[0]} at every vertex (paper Figs. 8-12)")
        written.append(out / f"crane_{short}.png")
        fig.savefig(written[-1], dpi=90)
        plt.close(fig)
    return written


def representative(system: str, rows: list[dict]) -> list[int]:
    """Five representative vertices: the nominal one and the four extreme corners of the
    machine's two axes (SCARA: payload low/high x friction low/high, every friction at the same
    relative bound; crane: m low/high x M low/high)."""
    machine = MACHINES[system]
    names = list(machine.axes)
    vals = np.array([[float(r[n]) for n in names] for r in rows])
    picks = [0]
    for a in (vals[:, 0].min(), vals[:, 0].max()):
        for b in (vals[:, 1].min(), vals[:, 1].max()):
            hit = np.flatnonzero((vals[:, 0] == a) & (vals[:, 1] == b))
            if machine.same_bound and hit.size:  # all of same_bound at the same relative bound as axes[1]
                fr = np.array([[float(rows[i][n]) for n in machine.same_bound] for i in hit])
                nominal = np.array([machine.nominal(n) for n in machine.same_bound])
                same = [h for h, f in zip(hit, fr) if np.ptp(f / nominal) < 1e-9]
                hit = np.array(same or hit)
            if hit.size and int(hit[0]) not in picks:
                picks.append(int(hit[0]))
    return picks


def representative_figures(out: Path, loaded: dict | None = None) -> list[Path]:
    """The paper's figures for five representative vertices: top without K, bottom with K
    (default wiring), the same axes (SCARA Figs. 4-5, crane Figs. 8-12); ``loaded`` as above."""
    matplotlib, plt = _mpl()
    written = []
    for system, machine in MACHINES.items():
        pair = [_runs(out, f"{system}_{kind}", loaded) for kind in ("nominal", "additive")]
        if not pair[0] or not pair[1]:
            continue
        picks = representative(system, [row for row, _ in pair[0]])
        names = list(machine.axes)
        figs = machine.paper_figures
        for fname, qs in figs:
            fig, axes = plt.subplots(2, len(qs), figsize=(4.2 * len(qs) + 1, 6), sharex=True, sharey="col",
                                     squeeze=False)
            for r, runs in enumerate(pair):
                for i in picks:
                    row, res = runs[i]
                    if res is None:
                        continue
                    label = ", ".join(f"{n} = {float(row[n]):.3g}" for n in names)
                    for c, (col, ylabel) in enumerate(qs):
                        axes[r, c].plot(res["time"], res[col], lw=0.9, label=label)
                for c, (col, ylabel) in enumerate(qs):
                    axes[r, c].set_title(("without K" if r == 0 else "with K (additive wiring)") + f": {ylabel}",
                                         fontsize=9)
                    axes[r, c].set_ylabel(ylabel)
                    axes[r, c].grid(True, alpha=0.3)
            for c in range(len(qs)):
                axes[1, c].set_xlabel("time (s)")
            axes[0, 0].legend(fontsize=7)
            fig.suptitle(f"{system}: five representative vertices", fontsize=10)
            fig.tight_layout()
            written.append(out / f"{fname}.png")
            fig.savefig(written[-1], dpi=90)
            plt.close(fig)
    return written
