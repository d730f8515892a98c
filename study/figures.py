"""Figures of the study, like the paper's (SCARA Figs. 4-5, crane Figs. 8-12), each machine's as
``machines.Machine.paper_figures`` and ``vertex_figures`` declare them; ``machines``: the machines
studied (default the paper's, ``MACHINES``; a machine file's colours its vertices over its box)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from varload.machines import MACHINES, Machine, resolve

from .metrics import load_runs

# the grid studies by their label's wiring part (<machine>_<wiring>)
TITLES = {
    "nominal": "without pre-filter",
    "error": "with K, error wiring (eqs 8-11)",
    "additive": "with K, additive wiring",
    "additive_noK": "r = M y_r, feed-forward, K disabled",
    "multimodel": "with the multimodel K, additive wiring",  # study.build.VARIANTS
    "multimodel_order4": "with the multimodel K at 4 states per channel, additive wiring",
    "minimax": "with the minimax K (tuned on each vertex's e_0), additive wiring",
    "minimax_order4": "with the minimax K at 4 states per channel (both channels tuned on e_0), additive wiring",
}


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


def study_figures(out: Path, labels: list[str], loaded: dict | None = None, machines: dict | None = None) -> list[Path]:
    """Every vertex of the grid studies ``labels`` (one row each), in each machine's
    ``vertex_figures``, coloured by its first axis; ``loaded``: {label: runs} already read."""
    matplotlib, plt = _mpl()
    written = []
    for system, machine in (MACHINES if machines is None else machines).items():
        studies = [lb for lb in labels if lb.startswith(f"{system}_")]
        colour = next(u for u in machine.uncertain if u.name == machine.axes[0])
        norm, cmap = matplotlib.colors.Normalize(colour.low, colour.high), plt.get_cmap(machine.colormap)
        for stem, title, quantities in machine.vertex_figures if studies else ():
            cols = len(quantities)
            fig, axes = plt.subplots(
                len(studies),
                cols,
                figsize=(3.75 * cols if cols > 1 else 9, (3.2 if cols > 1 else 2.8) * len(studies)),
                sharex=True,
                squeeze=False,
            )
            for r, label in enumerate(studies):
                runs = [(row, res) for row, res in _runs(out, label, loaded) if res is not None]
                for c, (column, ylabel, ref) in enumerate(quantities):
                    ax = axes[r, c]
                    _lines(
                        ax,
                        [(res["time"], res[column]) for _, res in runs],
                        [cmap(norm(float(row[colour.name]))) for row, _ in runs],
                    )
                    if ref and runs:
                        ax.plot(runs[0][1]["time"], runs[0][1][ref], "k--", lw=1, label="reference")
                        ax.legend(loc="upper right", fontsize=7)
                    ax.set_title(f"{ylabel.split(' (')[0]}, {TITLES[label[len(system) + 1 :]]}", fontsize=8)
                    ax.set_ylabel(ylabel)
                    ax.grid(True, alpha=0.3)
            for c in range(cols):
                axes[-1, c].set_xlabel("time (s)")
            fig.colorbar(
                matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes, label=f"{colour.name} ({colour.unit})"
            )
            fig.suptitle(title)
            written.append(out / f"{stem}.png")
            fig.savefig(written[-1], dpi=90)
            plt.close(fig)
    return written


def representative(system: str | Machine, rows: list[dict]) -> list[int]:
    """Five representative vertices: the nominal one and the four extreme corners of the
    machine's two axes (SCARA: payload low/high x friction low/high, every friction at the same
    relative bound; crane: m low/high x M low/high)."""
    machine = resolve(system)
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


def representative_figures(out: Path, loaded: dict | None = None, machines: dict | None = None) -> list[Path]:
    """The paper's figures for five representative vertices: top without K, bottom with K
    (default wiring), the same axes (SCARA Figs. 4-5, crane Figs. 8-12); ``loaded`` as above."""
    matplotlib, plt = _mpl()
    written = []
    for system, machine in (MACHINES if machines is None else machines).items():
        pair = [_runs(out, f"{system}_{kind}", loaded) for kind in ("nominal", "additive")]
        if not pair[0] or not pair[1]:
            continue
        picks = representative(machine, [row for row, _ in pair[0]])
        names = list(machine.axes)
        figs = machine.paper_figures
        for fname, qs in figs:
            fig, axes = plt.subplots(
                2, len(qs), figsize=(4.2 * len(qs) + 1, 6), sharex=True, sharey="col", squeeze=False
            )
            for r, runs in enumerate(pair):
                for i in picks:
                    row, res = runs[i]
                    if res is None:
                        continue
                    label = ", ".join(f"{n} = {float(row[n]):.3g}" for n in names)
                    for c, (col, _ylabel) in enumerate(qs):
                        axes[r, c].plot(res["time"], res[col], lw=0.9, label=label)
                for c, (_col, ylabel) in enumerate(qs):
                    axes[r, c].set_title(
                        ("without K" if r == 0 else "with K (additive wiring)") + f": {ylabel}", fontsize=9
                    )
                    axes[r, c].set_ylabel(ylabel)
                    axes[r, c].grid(True, alpha=0.3)
            for c in range(len(qs)):
                axes[1, c].set_xlabel("time (s)")
            axes[0, 0].legend(fontsize=7)
            fig.suptitle(f"{machine.label}: five representative vertices", fontsize=10)
            fig.tight_layout()
            written.append(out / f"{fname}.png")
            fig.savefig(written[-1], dpi=90)
            plt.close(fig)
    return written


def mu_figures(out: Path, designs: dict) -> list[Path]:
    """``out/<system>_<wiring>_mu.png`` per design: mu_RS and mu_RP against frequency (``designs``:
    (system, wiring) -> the design's checks, with its "mu" and "mu_curve")."""
    from varload.controllers.prefilter.plots import plot_mu

    return [
        plot_mu(
            c, f"{system}, {TITLES.get(wiring, wiring + ' wiring')} ({c['weights']})", out / f"{system}_{wiring}_mu.png"
        )
        for (system, wiring), c in designs.items()
        if "mu_curve" in c
    ]
