"""Figures of a design: the cover against the data, and T against M per channel."""

from __future__ import annotations

from pathlib import Path

import control as ct
import numpy as np

from .design import UNITY, Design, response_ss
from .weights import response


def plot_design(d: Design, folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    n, w = len(d.G0), d.omega
    out = []
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.4), squeeze=False)
    for k, ax in enumerate(axes[0]):
        rel = np.linalg.norm(d.E[:, :, k, :], axis=-1)  # row norms of E_i: what W1_k must bound
        ax.loglog(w, rel.T, color="0.7", lw=0.6)
        if d.d is not None:
            ax.loglog(w, d.d[:, k], "k--", lw=1, label="scaling d (data)")
        ax.loglog(w, np.abs(response(d.weights.W1[k], w)), "r", lw=1.5, label="|W1|")
        ax.set_title(f"channel {k + 1}")
        ax.set_xlabel("frequency (rad/s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("relative error |E_i| (grey), cover")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{d.system}: output multiplicative cover over {len(d.loops)} vertices ({d.checks['weights']})")
    fig.tight_layout()
    out.append(folder / f"{d.system}_cover.png")
    fig.savefig(out[-1], dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.4), squeeze=False)
    for k, ax in enumerate(axes[0]):
        L = ct.ss(d.G0[k]) * d.channels[k].K
        T = ct.feedback(L, UNITY)
        ax.loglog(w, np.abs(response(d.weights.M[k], w)), "k--", lw=1.2, label="|M| (eq 20)")
        ax.loglog(w, np.abs(response_ss(T, w)), "b", lw=1.2, label="|T| = |G0 K So|")
        ax.loglog(w, np.abs(response(d.G0[k], w)), "g:", lw=1, label="|G0| (no K)")
        ax.set_title(f"channel {k + 1}")
        ax.set_xlabel("frequency (rad/s)")
        ax.set_ylim(1e-6, 10)
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("magnitude")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{d.system}: nominal closed loop with K against the reference model")
    fig.tight_layout()
    out.append(folder / f"{d.system}_T_vs_M.png")
    fig.savefig(out[-1], dpi=100)
    plt.close(fig)
    return out
