"""The uncertainty's effect on the main job's unseen vertices, per design: each vertex's largest
distance from the nominal vertex's trajectory after the settling window (``dev``, as the
robustness map's), against the paper design's and half of it, beside each design's worst error
to the paper's reference (which a better design must not grow).

A design's nominal trajectory is its own design-grid study's vertex 0 (the nominal vertex, run
on the same horizon and samples as the unseen study). For a step reference the worst error to
the reference cannot fall below M(s)'s own error to the step after the window (``model_floor``):
the additive wiring makes the loop follow r = M y_r, not y_r. Pure over plain data:
``tests/test_effect.py`` crafts its inputs.
"""

from __future__ import annotations

import numpy as np

from varload.machines import Machine

from .metrics import model_response, outputs

HALF = 0.5  # the goal: at most this share of the paper design's dev on every output


def dev(runs, nominal, machine: Machine) -> dict[str, float]:
    """Per output: the largest |y - y_nominal| over the finished runs' samples from the settling
    window on (nan when no run finished or nothing is to compare with).

    Raises
    ------
    ValueError : a run sampled at other times than the nominal trajectory
    """
    ok = [r for _, r in runs if r is not None]
    if nominal is None or not ok:
        return {name: float("nan") for name in outputs(machine)}
    t = np.asarray(nominal["time"])
    keep = t >= machine.settle - 1e-9
    for r in ok:
        if len(r["time"]) != len(t) or not np.allclose(r["time"], t, rtol=0.0, atol=1e-9):
            raise ValueError(f"dev: a run has {len(r['time'])} samples, the nominal trajectory {len(t)}")
    return {
        name: float(max(np.abs(np.asarray(r[name])[keep] - np.asarray(nominal[name])[keep]).max() for r in ok))
        for name in outputs(machine)
    }


def model_floor(machine: Machine, t: np.ndarray) -> dict[str, float] | None:
    """Per output: M(s)'s own largest error to the paper's step reference from the settling window
    on, at the sample times ``t`` (None for a reference that is not a step: nothing floors it)."""
    if not machine.steps:
        return None
    t = np.asarray(t, float)
    target = machine.target(t)
    keep = t >= machine.settle - 1e-9
    return {
        name: float(np.abs(model_response(t, target[:, k], machine.model) - target[:, k])[keep].max())
        for k, name in enumerate(outputs(machine))
    }


def effect_rows(machine: Machine, designs: list[str], unseen: dict, nominal: dict, worst: dict) -> list[dict]:
    """One row per design and output of ``machine``.

    Parameters
    ----------
    machine : the machine studied
    designs : the design keys, "additive" (the paper's method, the reference) first
    unseen : {design key or None (without K): that unseen study's runs}
    nominal : {design key or None: the design grid's nominal run}
    worst : {design key or None: {output: worst error to the reference over the unseen vertices}}

    Returns
    -------
    list of dict
        design, output, dev without K, dev, ratio to the paper design's dev, half (ratio <= HALF),
        worst error to the reference of the paper design and of this one, grown (this one's larger
        than the paper's by more than 1e-9 relative).
    """
    devs = {key: dev(unseen[key], nominal.get(key), machine) for key in (None, *designs) if key in unseen}
    paper = devs.get("additive", {})
    rows = []
    for key in designs:
        if key not in devs:
            continue
        for name in outputs(machine):
            d, ref = devs[key][name], paper.get(name, float("nan"))
            w, w_ref = worst[key][name], worst["additive"][name]
            ratio = d / ref if ref > 0 else float("nan")
            rows.append(
                {
                    "design": key,
                    "output": name,
                    "dev_without_K": devs.get(None, {}).get(name, float("nan")),
                    "dev": d,
                    "ratio_to_paper": ratio,
                    "half": bool(ratio <= HALF),
                    "worst_to_reference_paper": w_ref,
                    "worst_to_reference": w,
                    "grown": bool(w > w_ref * (1 + 1e-9)),
                }
            )
    return rows


def tables(machines: dict, studies, loaded: dict, summaries: dict) -> tuple[dict, dict]:
    """Per machine of the main job: ``effect_rows`` of its unseen studies (``loaded``: label -> runs;
    ``summaries``: label -> ``metrics.summary``; ``studies``: the job's ``studies.Study`` list), and
    M(s)'s floor on the worst error."""
    rows, floors = {}, {}
    for m, machine in machines.items():
        keys = ["additive", *dict.fromkeys(st.design for st in studies if st.system == m and st.design)]
        keys = [k for k in keys if f"{m}_unseen_{k}" in loaded and f"{m}_{k}" in loaded]
        if "additive" not in keys:  # the paper design's unseen study is the reference of every row
            continue
        labels = {None: "nominal", **{k: k for k in keys}}
        unseen = {k: loaded[f"{m}_unseen_{v}"] for k, v in labels.items() if f"{m}_unseen_{v}" in loaded}
        nominal = {k: loaded[f"{m}_{v}"][0][1] for k, v in labels.items() if f"{m}_{v}" in loaded}
        worst = {
            k: {o: e["worst_to_reference"] for o, e in summaries[f"{m}_unseen_{v}"].items() if isinstance(e, dict)}
            for k, v in labels.items()
            if f"{m}_unseen_{v}" in summaries
        }
        rows[m] = effect_rows(machine, keys, unseen, nominal, worst)
        if nominal.get("additive") is not None:
            floors[m] = model_floor(machine, nominal["additive"]["time"])
    return rows, floors


def verdict(name: str, rows: list[dict]) -> str:
    """Which of a machine's designs meet the goal on every output (half the paper design's dev, the
    worst error not grown), and, where none does, the opt-in designs (``build.VARIANTS``) this job
    did not make for it."""
    from .build import METHODS, VARIANTS

    designs = list(dict.fromkeys(r["design"] for r in rows))
    met = [d for d in designs if all(r["half"] and not r["grown"] for r in rows if r["design"] == d)]
    text = f"{name}: every output at half without a larger worst error: {', '.join(met) or 'no design of this job'}"
    absent = [v.name for v in VARIANTS if (v.systems is None or name in v.systems) and v.name not in designs]
    if not met and absent:
        text += (
            f"; not made here: {', '.join(absent)} (`varload reproduce --methods {','.join(METHODS)}`, docs/design.md)"
        )
    return text + "."


def effect_lines(tables: dict[str, list[dict]], floors: dict[str, dict | None], vertices: int) -> list[str]:
    """The report's section: one table row per machine, design and output, and the floor of a
    step reference's worst error."""
    lines = [
        "## The uncertainty's effect on unseen vertices, per design",
        "",
        f"dev: each of the {vertices} unseen vertices' largest distance from its design's nominal vertex "
        "after the settling window (the robustness map's `dev`); the goal beyond the paper is at most "
        f"{HALF:g} of the paper design's dev on every output without a larger worst error to the reference. "
        '`metrics.json` ("effect") holds the same rows; `varload robustness` gives the same measure '
        "on thousands of vertices.",
        "",
        "| machine | design | output | dev without K | dev | / paper's | half | worst to ref (paper's) | grown |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, rows in tables.items():
        for r in rows:
            lines.append(
                f"| {name} | {r['design']} | {r['output']} | {r['dev_without_K']:.4g} | {r['dev']:.4g} | "
                f"{r['ratio_to_paper']:.2f} | {'yes' if r['half'] else 'no'} | "
                f"{r['worst_to_reference']:.4g} ({r['worst_to_reference_paper']:.4g}) | "
                f"{'**yes**' if r['grown'] else 'no'} |"
            )
    for name, rows in tables.items():
        lines += ["", verdict(name, rows)]
    for name, floor in floors.items():
        if floor:
            lines += [
                "",
                f"{name}: the worst error to the reference is floored by M(s)'s own error to the step after the "
                "window (the loop follows r = M y_r): "
                + ", ".join(f"{k} {v:.4g}" for k, v in floor.items())
                + " (at the nominal vertex K is idle, so no K lowers it there).",
            ]
    return lines + [""]
