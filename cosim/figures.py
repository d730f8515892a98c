"""Figures of the study, like the paper's: SCARA joints (Figs. 4-5), crane Figs. 8-12."""

from __future__ import annotations

from pathlib import Path


from .reproduce import load_runs

TITLES = {"scara_nominal": "without pre-filter", "scara_error": "with K, error wiring (eqs 8-11)",
          "scara_additive": "with K, additive wiring, r = M y_r", "crane_nominal": "without pre-filter",
          "crane_additive": "with K, additive wiring", "crane_error": "with K, error wiring (eqs 8-11)"}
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


def study_figures(out: Path, labels: list[str]) -> list[Path]:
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
            for row, res in load_runs(out / label):
                if res is None:
                    continue
                for j in range(4):
                    axes[r, j].plot(res["time"], res[f"plant.q[{j + 1}]"], color=cmap(norm(float(row["m4"]))), lw=0.7)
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
            runs = [(row, res) for row, res in load_runs(out / label) if res is not None]
            for row, res in runs:
                ax.plot(res["time"], res[col], color=cmap(norm(float(row["m"]))), lw=0.7)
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
