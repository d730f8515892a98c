"""The study's report stage: ``report.md`` from the summary the main job writes to ``metrics.json``,
for the machines studied (default the paper's; a machine file's is named with its values)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from varload.machines import MACHINES, Machine, resolve

from . import claims
from .effect import effect_lines
from .machine_report import machines_section
from .metrics import OUTPUTS


def wiring_sentence(system: str | Machine, studies: dict) -> str:
    """Which wiring tracks a machine's sinusoid (the crane's eq 36), from the numbers, and why."""
    machine = resolve(system)
    system = machine.name
    outputs = OUTPUTS[system]
    a, e = studies.get(f"{system}_additive", {}), studies.get(f"{system}_error", {})
    if any(o not in a or o not in e for o in outputs):
        return f"{system.capitalize()} wirings: not enough finished runs to compare."
    # RMS over vertices and time, not the single worst point: a sinusoid is tracked or not on average
    ra = sum(a[o]["rms_to_reference"] for o in outputs)
    re_ = sum(e[o]["rms_to_reference"] for o in outputs)
    better, worse, rb, rw = ("additive", "error", ra, re_) if ra <= re_ else ("error", "additive", re_, ra)
    return (
        f"{system.capitalize()}: the **{better}** wiring tracks the {machine.reference_omega:g} rad/s sinusoid "
        f"of eq 36 (RMS error in {' plus '.join(o.split('.')[-1] for o in outputs)} {rb:.3g} m from "
        f"t = {machine.settle:g} s, against {rw:.3g} m with the {worse} wiring; the RMS of the sinusoid "
        f"itself is {_sine_rms(machine)} m per axis). In the additive wiring the feedback keeps r's derivatives (the flat "
        "feed-forward of eq 32), so the nominal loop tracks exactly and K only corrects the mismatch; in the "
        "error wiring of eqs 8-11 the feedback sees only ybar_r = K (r - y), the loop follows M(s), and M's "
        f"{machine.model.omega_m:g} rad/s bandwidth cannot follow {machine.reference_omega:g} rad/s."
    )


def _sine_rms(machine: Machine) -> str:
    """The RMS of the sinusoid's oscillation per axis (0.71 m for eq 36's 1 m amplitude)."""
    return " / ".join(dict.fromkeys(f"{a / np.sqrt(2):.2g}" for a in machine.reference.amplitude))


TRANSPARENCY_TEXT = (
    "Transparency (nominal vertex, additive wiring): at p = p0 the plant is the nominal model, K's input "
    "r - y is identically zero, so K does nothing and cannot degrade nominal tracking. Claimed against the "
    "same loop with K disabled, over the whole horizon: in the continuous loop (monolithic solve) K's own "
    f"effect max |y with K - y without K| is at most {claims.TRANSPARENT:g} (what is left is the solver's error); "
    "in the sampled loop at this step the nominal run with K is no farther from that continuous loop than the "
    "run without K: K's input there is the sampling error, which K may lower but not add to. The error wiring "
    "has no such claim: there K's output is the whole reference the feedback sees (eqs 8-11)."
)

UNIT_KINDS = {
    "native": "native FMUs (C generated from plants/ and controllers/, build/native)",
    "python": "pythonfmu FMUs (build/fmus)",
}


def mu_cells(mu: dict | None) -> str:
    """The design table's three mu cells (peak and its frequency; upper bounds, then the vertices' lower bound)."""
    if mu is None:
        return "not computed | not computed | not computed"
    lower = mu.get("rp_vertex_lower_bound_peak")
    return f"{mu['rs_peak']:.4f} ({mu['rs_peak_omega']:.3g}) | {mu['rp_peak']:.4f} ({mu['rp_peak_omega']:.3g}) | " + (
        "" if lower is None else f"{lower:.4f} ({mu['rp_vertex_lower_bound_peak_omega']:.3g})"
    )


def mu_sentences(designs: dict) -> list[str]:
    """What the mu columns are, and every bound that could not be computed, by name and frequency."""
    lines = [
        "mu: structured singular value upper bounds (slycot ab13md) on each design's own interconnection, "
        "the cover's full complex Delta (mu_RS) plus a full performance block on the weighted outputs, each "
        "channel's divided by its gamma_k (mu_RP); `<system>_<wiring>_mu.png` shows them against frequency "
        "(docs/robustness.md)."
    ]
    for name, c in designs.items():
        failed = (c.get("mu") or {}).get("failures", [])
        if failed:
            lines.append(
                f"{name}: {len(failed)} mu bounds not computed: "
                + "; ".join(f"{f['bound']} at {f['omega']:.6g} rad/s ({f['reason']})" for f in failed)
                + "."
            )
    if len(lines) == 1:
        lines[0] += " Every bound was computed at every frequency."
    return lines


def method_cell(c: dict) -> str:
    """The design table's method cell: the method, and a reduced K's order per channel."""
    order = c.get("order")
    return c.get("method", "paper") + ("" if order is None else f", {order['order_per_channel']} states per channel")


def method_sentences(designs: dict) -> list[str]:
    """What each design beside the paper's chose and what it cost (``multimodel.tune``'s record),
    and every check a reduced K lost, by name and number."""
    lines = []
    for name, c in designs.items():
        m = c.get("method_settings")
        if m is not None and "chosen" not in m:  # minimax: a K of its own on the channels it tunes
            others = ""  # every channel tuned: no other K
            if len(m["tuned_channels"]) < len(m["objective_per_channel"]):
                kind = m.get("others", "paper")
                others = ", " + ("the paper's K" if kind == "paper" else f"the {kind} search's K") + " on the others"
            lines.append(
                f"{name}: a fixed-structure K ({m['structure']}) on {', '.join(m['tuned_channels'])}"
                + others
                + f", tuned on the vertex loops driven by {m['signals']} (controllers/prefilter/minimax.py"
                + ("" if m["rs_max"] is None else f"; RS index <= {m['rs_max']:g}")
                + f", decay >= {m['decay']:g} 1/s"
                + ("" if m["effort"] is None else f", |K e| <= {m['effort']:g} x the paper K's")
                + "): worst linear-model error over the paper K's per channel "
                + " / ".join(f"{v:.3f}" for v in m["objective_per_channel"])
                + f"; {m['candidates']} starts ({m['candidates_failed']} infeasible), "
                f"{c.get('wall_time_s', float('nan')):.1f} s."
            )
        elif m is not None:
            chosen = "; ".join(
                f"channel {k + 1}: gain {ch['gain']:g}"
                + ("" if ch["peak"] is None else f", peak (xz, xp) = {tuple(ch['peak'])}")
                for k, ch in enumerate(m["chosen"])
            )
            lines.append(
                f"{name}: the paper's cover and syntheses, each channel's performance weight chosen on the vertex loops "
                f"(controllers/prefilter/multimodel.py; RS index <= {m['rs_max']:g}, decay >= {m['decay']:g} 1/s"
                + ("" if m["effort"] is None else f", |K e| <= {m['effort']:g} x the paper K's")
                + f"): {chosen}; worst linear-model error over the paper K's per channel "
                + " / ".join(f"{v:.3f}" for v in m["objective_per_channel"])
                + f"; {m['candidates']} candidates ({m['candidates_failed']} syntheses failed), "
                f"{c.get('wall_time_s', float('nan')):.1f} s."
            )
        lost = (c.get("order") or {}).get("lost")
        by = (c.get("order") or {}).get("by")  # minimax's --order: its structure, nothing reduced
        if lost:
            lines.append(f"{name}: the {'' if by else 'reduced '}K loses {', '.join(lost)}.")
        elif by:
            lines.append(
                f"{name}: K of {c['order']['order_per_channel']} states per channel, {by}: K stable, the vertex "
                "loops' and the nominal loop's stability, RS index and mu_RS < 1."
            )
        elif c.get("order") is not None:
            lines.append(
                f"{name}: the reduced K keeps K stable, the vertex loops' and the nominal loop's stability, RS index and "
                f"mu_RS < 1 (largest absolute change of a channel's response {c['order']['max_response_change']:.3g})."
            )
    return [""] + lines if lines else []


def write_report(out: Path, summary: dict, claim_lines=(), machines: dict | None = None) -> Path:
    """``out/report.md``: the machines, the claims, the designs, the tracking table and the
    wirings' reading; ``machines``: those studied (default the paper's ``MACHINES``)."""
    machines = MACHINES if machines is None else machines
    windows = "t = " + " / ".join(f"{m.settle:g} s ({name})" for name, m in machines.items())
    lines = [
        "# varload: reproduction of Wang & Kiss (2019)",
        "",
        f"Vertices: {summary['settings']['vertices']}, communication step {summary['settings']['step']} s, "
        f"units: {UNIT_KINDS[summary['settings'].get('fmus', 'python')]}, horizons {summary['settings']['horizons']}; wall time {summary['wall_time_s']:.0f} s. "
        "Numbers: `metrics.json`; runs: one folder per study with `runs.csv` (each run's metrics, "
        "from every step) and a CSV per vertex (a sample every "
        f"{summary['settings'].get('output_interval', summary['settings']['step']):g} s).",
        "",
        f"Communication step h = {summary['settings']['step']} s; max deviation of the nominal vertex from the "
        "continuous loop (monolithic solve, LSODA rtol 1e-11, at the saved samples) at this step: "
        + ", ".join(f"{k} {v:.3g}" for k, v in summary.get("continuous_deviation", {}).items())
        + ".",
        "",
        *machines_section(machines, out / "build" / "designs"),
        "## The paper's claims, measured",
        "",
        "Default wiring of both systems: additive (ybar_r = r + K (r - y) with the flat feed-forward; "
        "SCARA r = M y_r, crane r = eq 36 as the nominal loop follows it from rest), against the loop "
        "without K (the paper's Figs. 4 and 8-12, top). Errors to the paper's reference (the steps, eq 36) "
        f"from {windows}. `claims.csv` holds the same rows. The paper's method gives the designs named "
        "by their wiring; a row whose 'where' names another design (`multimodel`, `multimodel_order4`: "
        "the weights chosen on the vertex loops; `minimax`, with `--methods ...,minimax`: a fixed-structure "
        "K tuned on the vertex loops; docs/design.md) is the same claim for that design's K, additive wiring.",
        "",
        TRANSPARENCY_TEXT,
        "",
        *claim_lines,
        "",
        "## Pre-filter designs",
        "",
        "| design | method | weights | gamma | RS index (paper) | K order | K stable (max pole) | grid covered "
        "| vertex loops stable | mu_RS peak (rad/s) | mu_RP peak (rad/s) | mu_RP vertex lower bound | design time (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s, c in summary["designs"].items():
        lines.append(
            f"| {s} | {method_cell(c)} | {c['weights']} | {c['gamma']:.0f} | "
            f"{c['rs_index']:.4f} ({MACHINES[s.split('_')[0]].paper_rs_index}) | "
            f"{c['K_order']} | {c['K_stable']} ({c['K_max_pole_real']:.2g}) | {c['all_vertices_covered']} | "
            f"{c['vertex_loops_stable']} | {mu_cells(c.get('mu'))} | {c.get('wall_time_s', float('nan')):.1f} |"
        )
    lines += ["", *mu_sentences(summary["designs"]), *method_sentences(summary["designs"])]
    lines += [
        "",
        "## Tracking over the vertices",
        "",
        "Errors in rad (SCARA joints 1, 2, 4), m (SCARA joint 3, crane). 'to ref' and 'spread' from "
        f"{windows}; 'to M' over the whole run, M(s) of eq 20 driven "
        "by the reference; offset: |r - y| at the end (a step); bias: the mean error after the window "
        "(a sinusoid).",
        "",
        "| study | output | worst to ref | RMS to ref | worst to M | RMS to M | spread | offset / bias | ok |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for label, m in summary["studies"].items():
        for out_name, e in m.items():
            if not isinstance(e, dict):
                continue
            extra = e.get("offset_at_end", e.get("bias"))
            lines.append(
                f"| {label} | {out_name} | {e['worst_to_reference']:.4g} | {e['rms_to_reference']:.4g} | "
                f"{e['worst_to_M']:.4g} | {e['rms_to_M']:.4g} | {e['spread']:.4g} | {extra:.4g} | "
                f"{m['vertices_ok']} |"
            )
        for f in m.get("failed", []):
            vertex = ", ".join(f"{k}={v}" for k, v in f.get("vertex", {}).items())
            lines.append(f"| {label} | **failed {f['key']}** ({vertex}) | {f['message'][:160]} | | | | | | |")
    if summary.get("effect"):
        lines += ["", *effect_lines(summary["effect"], summary.get("effect_floor", {}), summary["settings"]["unseen"])]
    sines = [name for name, m in machines.items() if not m.steps]
    lines += ["", *(wiring_sentence(machines[name], summary["studies"]) for name in sines), ""]
    so = {k: v["So_at_reference_frequency"] for k, v in summary["designs"].items() if "So_at_reference_frequency" in v}
    for name in (n for n in sines if f"{n}_error" in so and f"{n}_additive" in so):
        from varload.controllers.prefilter.weights import response

        e, a = so[f"{name}_error"], so[f"{name}_additive"]
        machine = machines[name]
        model = machine.model
        one_minus_m = abs(1 - response(model.transfer_function(), [e["omega"]])[0])
        jw, size, amp = f"{e['omega']:g}j", len(machine.grid().values), f"{max(machine.reference.amplitude):g} m"
        lines += [
            f"Why the crane's default is the additive wiring (a bound, from the linearised loops of the {size} "
            f"vertices): in the error wiring the tracking error is So r, and the paper's model-matching "
            f"objective T ~ M (omega_m = {model.omega_m:g} rad/s, |1 - M({jw})| = {one_minus_m:.3f}) keeps |So({jw})| between {e['min']:.3f} "
            f"and {e['max']:.3f} at the vertices, so the {amp} sinusoid of eq 36 leaves an error of about {amp} "
            f"whatever K meets that objective -- more than the loop without K. In the additive wiring "
            f"the error is So e_0 with |So({jw})| between {a['min']:.3f} and {a['max']:.3f}.",
            "",
        ]
    figures = ", ".join(f"`{stem}.png`" for m in machines.values() for stem, _ in m.paper_figures)
    lines += [
        "",
        f"The paper's figures, at five representative vertices: {figures} (SCARA Figs. 4-5, crane "
        "Figs. 8-12; top without K, bottom with K). Every vertex: `scara_joints.png`, `crane_*.png`. The "
        "paper gives no tracking numbers, only the RS indices above.",
        "",
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
