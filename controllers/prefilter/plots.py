"""Figures of a design: the cover against the data, T against M per channel, and mu_RS, mu_RP
against frequency (``plot_mu``, from the design's ``checks``)."""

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
    if "mu_curve" in d.checks:
        title = f"{d.system}, {d.checks['wiring']} wiring ({d.checks['weights']})"
        out.append(plot_mu(d.checks, title, folder / f"{d.system}_{d.checks['wiring']}_mu.png"))
    return out


def plot_mu(checks: dict, title: str, path: Path) -> Path:
    """mu_RS, mu_RP (upper bounds), the vertices' lower bound on mu_RP and the nominal
    performance against frequency, from a design's ``checks`` ("mu", "mu_curve"; JSON's None is
    a frequency whose bound could not be computed, marked on the axis). Returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve, mu = checks["mu_curve"], checks["mu"]

    def values(key):
        return np.array([np.nan if v is None else v for v in curve[key] or []], float)

    w = values("omega")
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    ax.semilogx(
        w, values("mu_RS"), "b", lw=1.4, label=f"mu_RS (peak {mu['rs_peak']:.3f} at {mu['rs_peak_omega']:.3g} rad/s)"
    )
    ax.semilogx(
        w, values("mu_RP"), "r", lw=1.4, label=f"mu_RP (peak {mu['rp_peak']:.3f} at {mu['rp_peak_omega']:.3g} rad/s)"
    )
    if curve.get("mu_RP_vertex_lower_bound"):
        ax.semilogx(w, values("mu_RP_vertex_lower_bound"), "r:", lw=1, label="mu_RP lower bound, the vertices' loops")
    ax.semilogx(w, values("nominal_performance"), "g--", lw=1, label="nominal performance sigma(N22)")
    if "rs_index" in checks:
        ax.axhline(checks["rs_index"], color="b", ls=":", lw=0.8, label=f"RS index {checks['rs_index']:.3f}")
    ax.axhline(1.0, color="k", lw=0.8)
    for f in mu.get("failures", []):
        ax.axvline(f["omega"], color="m", lw=0.8)
    if mu.get("failures"):
        ax.plot([], [], color="m", lw=0.8, label=f"bound not computed ({len(mu['failures'])})")
    ax.set_xlabel("frequency (rad/s)")
    ax.set_ylabel("structured singular value (z rows / gamma_k)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
