"""The robustness map (``varload robustness``): K judged over thousands of vertices of
the uncertainty box that the design never saw, each run without and with K.

Per vertex and output (the report's metrics, computed where the run ran, ``cosim.batch.batch(metrics=)``):
``worst`` |error| to the paper's reference after the settling window, ``bias`` (mean error after
it) and ``dev``, the vertex's largest distance from the nominal vertex's trajectory (its share of
the spread). Outputs: ``robustness.csv`` (a row per vertex), ``summary.json`` and ``summary.md``
(percentiles, share of vertices K improves, the worst vertex found), ``robustness_map.png``
(worst error over the two most influential parameters, without and with K on one colour scale)
and ``robustness_cdf.png``. The map is of the paper's machine or of a machine file's
(``machines.file``: its box, window, reference and the K designed for it).
"""

from __future__ import annotations

import csv
import functools
import json
import time
from pathlib import Path

import numpy as np

from varload.cosim.batch import RunSpec, batch, read_index
from varload.machines import MACHINES, Machine, resolve
from varload.machines import file as machine_file

from .claims import write as write_table
from .metrics import OUTPUTS, RECORD, target
from .systems import WIRING_PARAMETERS
from .vertices import run_specs, sample

PERCENTILES = (50, 90, 99, 100)


def vertex_metrics(system: str | Machine, nominal: dict, result) -> dict:
    """The metrics of one run (module-level and partial-friendly: it runs on the workers)."""
    t = result["time"]
    machine = resolve(system)
    keep = t >= machine.settle - 1e-9
    tr = target(machine, t)
    out = {}
    for k, name in enumerate(OUTPUTS[machine.name]):
        e = result[name] - tr[:, k]
        short = name.split(".")[-1]
        out[f"worst_{short}"] = float(np.abs(e[keep]).max())
        out[f"bias_{short}"] = float(e[keep].mean())
        ref = np.asarray(nominal.get(name, ()))  # no nominal trajectory given: dev is nan
        out[f"dev_{short}"] = float(np.abs(result[name][keep] - ref[keep]).max()) if ref.size == t.size else np.nan
    return out


def _specs(system: str | Machine, ssp: str, names, values, wiring: dict, step: float) -> list[RunSpec]:
    machine = resolve(system)
    return run_specs(
        ssp,
        [machine.at(names, row) for row in values],
        step=step,
        wiring=wiring,
        meta=lambda p: {n: float(getattr(p, n)) for n in names},
        key="v{:05d}",
    )


def run_map(
    system: str | Machine,
    out: Path,
    *,
    n: int = 2000,
    method: str = "sobol",
    seed: int = 0,
    wiring: str = "additive",
    step: float = 1e-2,
    build: Path | None = None,
    workers: int = 2,
    scheduler=None,
    progress: bool = True,
    resume: bool = False,
    fmus: str = "native",
) -> dict:
    """Run the map into ``out``; returns the summary (also ``out/summary.json``). ``fmus``: the
    kind of unit a build made here holds (a given ``build`` keeps what it has). ``system``: a
    name (the paper's machine) or a Machine (a machine file's: its box is sampled, and a given
    ``build`` must hold designs made for it)."""
    from varload.cosim.master import Master

    from .build import check_designs, prepare_build

    if not isinstance(system, Machine) and system not in OUTPUTS:
        raise ValueError(f"system {system!r}: expected one of {sorted(OUTPUTS)}")
    machine = resolve(system)
    system = machine.name
    if wiring not in WIRING_PARAMETERS[f"{system}_prefilter"]:
        raise ValueError(f"--wiring {wiring!r}: expected one of {sorted(WIRING_PARAMETERS[f'{system}_prefilter'])}")
    start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    given = build is not None
    build = Path(build) if given else out / "build"
    ssp = {
        "without": build / "ssp" / f"{system}_nominal.ssp",
        "with": build / ("ssp" if wiring == "additive" else "error/ssp") / f"{system}_prefilter.ssp",
    }
    missing = [str(p) for p in ssp.values() if not p.is_file()]
    if missing and given:  # never built over: the folder's K is the one asked for
        raise OSError(
            f"build {build} has no {' and no '.join(missing)}: give a folder that `varload build --out DIR` "
            "or `varload reproduce` made (DIR, or DIR/<variant> for a variant's K), or no --build"
        )
    if missing:
        prepare_build(build, fmus, machines={**MACHINES, system: machine})
    # the K in the build's SSP is the design file's: it must be made for this machine
    designs = [build / "designs" / f"{stem}.json" for stem in (system, f"{system}_error")]
    check_designs([d for d in designs if d.is_file()], {system: machine})
    names, values = sample(machine, n, method, seed)
    horizon = machine.stop_time
    record = [r for r in RECORD[system] if r.startswith("plant.")]
    batches = {
        "without": (f"{system}_nominal", {}),
        "with": (f"{system}_prefilter", WIRING_PARAMETERS[f"{system}_prefilter"][wiring]),
    }
    rows = {}
    for kind, (name, wire) in batches.items():
        specs = _specs(machine, name, names, values, wire, step)
        nominal_over = _specs(machine, name, names, [[machine.nominal(nm) for nm in names]], wire, step)[0].parameters
        with Master(ssp[kind], nominal_over, record) as m:  # the nominal trajectory, for each vertex's dev
            nom = m.run(horizon, step)
        nominal = {r: np.asarray(nom[r]) for r in record}
        reduce = functools.partial(vertex_metrics, machine, nominal)
        rows[kind] = batch(
            ssp[kind],
            specs,
            out / kind,
            stop=horizon,
            step=step,
            record=record,
            metrics=(reduce,),
            workers=workers,
            scheduler=scheduler,
            progress=progress,
            resume=resume,
            save=False,
        ).to_dict("records")
    table = merge(system, names, rows["without"], rows["with"])
    write_table(table, out / "robustness.csv")
    summary = summarise(system, names, table)
    summary["settings"] = {
        "system": system,
        "machine": machine_file.summary(machine),
        "vertices": n,
        "method": method,
        "seed": seed,
        "wiring": wiring,
        "step": step,
        "horizon": horizon,
        "wall_time_s": time.perf_counter() - start,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "summary.md").write_text(markdown(summary))
    figures(system, names, table, out)
    return summary


def merge(system: str, names, without: list[dict], with_k: list[dict]) -> list[dict]:
    """One row per vertex: its parameters, the status of both runs and every metric of both."""
    by = {r["key"]: r for r in with_k}
    table = []
    for a in without:
        b = by.get(a["key"], {"status": "missing", "message": "no run with K"})
        row = {
            "key": a["key"],
            **{n: a.get(n) for n in names},
            "status_without": a["status"],
            "status_with": b["status"],
            "message": "; ".join(m for m in (a.get("message"), b.get("message")) if m),
        }
        for out in OUTPUTS[system]:
            short = out.split(".")[-1]
            for metric in ("worst", "bias", "dev"):
                for label, r in (("without", a), ("with", b)):
                    v = r.get(f"{metric}_{short}", "")
                    row[f"{metric}_{short}_{label}"] = float(v) if v not in ("", None) else np.nan
        table.append(row)
    return table


def read_table(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def summarise(system: str, names, table: list[dict]) -> dict:
    ok = [r for r in table if r["status_without"] == "ok" and r["status_with"] == "ok"]
    res = {
        "vertices": len(table),
        "finished": len(ok),
        "failed": [
            {"key": r["key"], "vertex": {n: r[n] for n in names}, "message": r["message"]} for r in table if r not in ok
        ],
        "outputs": {},
    }
    for out in OUTPUTS[system]:
        short = out.split(".")[-1]
        a = np.array([float(r[f"worst_{short}_without"]) for r in ok])
        b = np.array([float(r[f"worst_{short}_with"]) for r in ok])
        if not ok:
            continue
        worst = ok[int(np.argmax(b))]
        res["outputs"][short] = {
            "worst_without": {f"p{q}": float(np.percentile(a, q)) for q in PERCENTILES},
            "worst_with": {f"p{q}": float(np.percentile(b, q)) for q in PERCENTILES},
            "share_improved": float(np.mean(b < a)),
            "worst_vertex_with_K": {
                "key": worst["key"],
                **{n: float(worst[n]) for n in names},
                "worst_with": float(worst[f"worst_{short}_with"]),
                "worst_without": float(worst[f"worst_{short}_without"]),
            },
        }
    return res


def markdown(summary: dict) -> str:
    s = summary.get("settings", {})
    source = (s.get("machine") or {}).get("file")
    lines = [
        f"# Robustness map: {s.get('system')}, {summary['vertices']} vertices ({s.get('method')}, seed "
        f"{s.get('seed')}), {s.get('wiring')} wiring, h = {s.get('step')} s",
        "",
        *(
            [
                f"Machine file `{source['path']}` (sha256 {source['sha256']}); what differs from the paper's: "
                + ", ".join(
                    f"{k} = {v['machine']} (paper {v['paper']})" for k, v in s["machine"]["differs_from_paper"].items()
                )
                + ".",
                "",
            ]
            if source
            else []
        ),
        f"Finished {summary['finished']} of {summary['vertices']}; worst |error| to the paper's reference "
        "after the settling window, percentiles over the vertices.",
        "",
        "| output | | p50 | p90 | p99 | max | share K improves | worst vertex with K |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for out, o in summary["outputs"].items():
        wv = o["worst_vertex_with_K"]
        where = ", ".join(f"{k} = {v:.4g}" for k, v in wv.items() if k not in ("key", "worst_with", "worst_without"))
        for label in ("without", "with"):
            p = o[f"worst_{label}"]
            lines.append(
                f"| {out} | {label} K | {p['p50']:.4g} | {p['p90']:.4g} | {p['p99']:.4g} | {p['p100']:.4g} | "
                + (
                    f"{o['share_improved']:.3f} | {wv['key']} ({where}): {wv['worst_with']:.4g} |"
                    if label == "with"
                    else " | |"
                )
            )
    for f in summary["failed"]:
        lines.append(f"\nfailed {f['key']} ({f['vertex']}): {f['message'][:200]}")
    return "\n".join(lines) + "\n"


def influential(system: str, names, table: list[dict]) -> tuple[str, str]:
    """The two parameters plotted: the machine's first axis (the load mass) and, of the others,
    the one whose rank correlation with the worst error without K is largest (the other one
    when there are only two: the crane's m and M)."""
    first = MACHINES[system].axes[0]
    rest = [n for n in names if n != first]
    if len(rest) == 1:
        return first, rest[0]
    from scipy.stats import spearmanr

    ok = [r for r in table if r["status_without"] == "ok"]
    score = {}
    for n in rest:
        x = np.array([float(r[n]) for r in ok])
        score[n] = (
            sum(
                abs(spearmanr(x, [float(r[f"worst_{o.split('.')[-1]}_without"]) for r in ok])[0] or 0.0)
                for o in OUTPUTS[system]
            )
            if len(ok) > 2
            else 0.0
        )
    return first, max(score, key=lambda k: (np.nan_to_num(score[k]), k))


def figures(system: str, names, table: list[dict], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    px, py = influential(system, names, table)
    outs = [o.split(".")[-1] for o in OUTPUTS[system]]
    fig, axes = plt.subplots(len(outs), 2, figsize=(9, 3.2 * len(outs)), squeeze=False, sharex=True, sharey=True)
    for r, short in enumerate(outs):
        vals = [np.array([float(row[f"worst_{short}_{k}"]) for row in table]) for k in ("without", "with")]
        finite = np.concatenate([v[np.isfinite(v)] for v in vals])
        norm = matplotlib.colors.LogNorm(max(finite.min(), 1e-9), max(finite.max(), 2e-9)) if finite.size else None
        for c, (label, v) in enumerate(zip(("without K", "with K"), vals)):
            x = np.array([float(row[px]) for row in table])
            y = np.array([float(row[py]) for row in table])
            sc = axes[r, c].scatter(x, y, c=np.where(np.isfinite(v), v, np.nan), s=8, norm=norm, cmap="viridis")
            bad = ~np.isfinite(v)
            axes[r, c].scatter(x[bad], y[bad], marker="x", color="red", s=14, label="failed" if bad.any() else None)
            axes[r, c].set_title(f"{short}, {label}", fontsize=9)
            axes[r, c].set_xlabel(px)
            axes[r, c].set_ylabel(py)
        fig.colorbar(sc, ax=axes[r, :], label=f"worst |error| of {short}")
    fig.suptitle(f"{system}: worst tracking error after the settling window over {len(table)} vertices")
    paths = [out / "robustness_map.png"]
    fig.savefig(paths[0], dpi=90)
    plt.close(fig)
    fig, axes = plt.subplots(1, len(outs), figsize=(4.2 * len(outs), 3.4), squeeze=False)
    for c, short in enumerate(outs):
        for k, style in (("without", "C0"), ("with", "C1")):
            v = np.sort([float(row[f"worst_{short}_{k}"]) for row in table])
            v = v[np.isfinite(v)]
            axes[0, c].step(v, np.arange(1, v.size + 1) / max(len(table), 1), where="post", color=style, label=f"{k} K")
        axes[0, c].set_xscale("log")
        axes[0, c].set_xlabel(f"worst |error| of {short}")
        axes[0, c].set_ylabel("share of vertices")
        axes[0, c].grid(True, which="both", alpha=0.3)
        axes[0, c].legend(fontsize=8)
    fig.tight_layout()
    paths.append(out / "robustness_cdf.png")
    fig.savefig(paths[1], dpi=90)
    plt.close(fig)
    return paths


__all__ = ["run_map", "sample", "vertex_metrics", "summarise", "read_index"]
