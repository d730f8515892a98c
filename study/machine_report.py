"""What the report says about the machines studied: which machine file each came from (its
path, SHA-256 and every value that differs from the paper's) and, for a design whose
robust-stability index is not below 1, why not -- from the design file alone.

The RS index of channel k is ||W2_k T_k W1_k||_inf with T_k = G0_k K_k So_k, the complementary
sensitivity of the nominal loop (``controllers.prefilter.design.robust_stability_index``). It
is a sufficient condition: below 1, K keeps every model inside the output multiplicative cover
W1 stable. Where the cover |W1| exceeds 1 (the grid's models differ from G0 by more than 100 %)
it asks for |T| < 1/|W1| < 1, which the tracking objective (T near 1) contradicts.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from varload.machines import file as machine_file


def _siso(coefficients: dict, s: np.ndarray) -> np.ndarray:
    return np.polyval(coefficients["num"], s) / np.polyval(coefficients["den"], s)


def rs_peaks(design: dict, n_freq: int = 2000) -> list[dict]:
    """Per channel, where |W2 T W1| peaks on a log grid of ``n_freq`` points 1e-3 .. 1e3 rad/s:
    the peak (a lower bound of the channel's RS index, equal to it to the grid's resolution),
    its frequency, |W1| and |T| there, and the largest |W1| with its frequency.

    Parameters
    ----------
    design : dict
        A design file's content (``Design.to_json``): K (block-diagonal, one block per channel),
        G0 and the weights W1, W2 per channel.
    n_freq : int
        Points of the frequency grid.
    """
    omega = np.logspace(-3, 3, n_freq)
    s = 1j * omega
    A, B, C, D = (np.atleast_2d(np.asarray(design["K"][k], dtype=float)) for k in "ABCD")
    p = D.shape[0]
    if A.size:  # K(jw) = C (jw I - A)^-1 B + D: its diagonal is the channels' K_k (K is block-diagonal)
        eye = np.eye(A.shape[0])
        Kjw = np.array([C @ np.linalg.solve(w * eye - A, B) + D for w in s])
    else:
        Kjw = np.broadcast_to(D, (n_freq, p, p)).astype(complex)
    weights = design["weights"]
    out = []
    for k in range(p):
        g = _siso(design["G0"][k], s)
        loop = g * Kjw[:, k, k]
        T = np.abs(loop / (1.0 + loop))
        w1 = np.abs(_siso(weights["W1"][k], s))
        w2 = np.abs(_siso(weights["W2"][k], s)) if weights.get("W2") else np.ones(n_freq)
        rs = w2 * T * w1
        i, j = int(np.argmax(rs)), int(np.argmax(w1))
        above = omega[w1 > 1.0]
        out.append(
            {
                "channel": k + 1,
                "peak": float(rs[i]),
                "omega": float(omega[i]),
                "W1": float(w1[i]),
                "T": float(T[i]),
                "W1_max": float(w1[j]),
                "W1_max_omega": float(omega[j]),
                "W1_above_1": [float(above.min()), float(above.max())] if above.size else None,
            }
        )
    return out


def why_not_robust(design: dict, outputs) -> list[str]:
    """Sentences on each channel whose RS index is >= 1 (empty when every channel's is < 1)."""
    checks = design["checks"]
    index = checks["rs_index_per_channel"]
    lines = []
    for peak, value, output in zip(rs_peaks(design), index, outputs):
        if value < 1.0:
            continue
        text = (
            f"channel {peak['channel']} ({output}): RS index {value:.3g}; |W2 T W1| peaks at "
            f"{peak['omega']:.3g} rad/s, where the cover |W1| = {peak['W1']:.3g} and |T| = {peak['T']:.3g}"
        )
        if peak["W1_above_1"]:
            lo, hi = peak["W1_above_1"]
            text += (
                f"; the grid's models differ from G0 by more than 100 % (|W1| > 1) from {lo:.3g} to {hi:.4g} "
                f"rad/s (largest {peak['W1_max']:.3g} at {peak['W1_max_omega']:.3g} rad/s), where robust "
                "stability needs |T| < 1/|W1| < 1 and tracking wants T near 1"
            )
        else:
            text += f"; |T| exceeds 1/|W1| = {1 / peak['W1']:.3g} there (the cover stays below 1 everywhere)"
        lines.append(text + ".")
    return lines


def rs_note(design: dict) -> str:
    """What an RS index >= 1 means for the design, and what would lower it."""
    stable = design["checks"].get("vertex_loops_stable")
    return (
        "The RS index is sufficient, not necessary: >= 1 says that stability is not guaranteed for every "
        "model inside the cover. "
        + (
            "Every design-grid vertex's linearised loop with K is stable."
            if stable
            else "At least one design-grid vertex's linearised loop with K is unstable: K destabilises that "
            "vertex (see its runs with K)."
        )
        + " A smaller box, or a nominal p0 that makes the grid's relative model error smaller, lowers the "
        "cover and so the index."
    )


def machines_section(machines: dict, designs_dir: Path) -> list[str]:
    """The report's lines on the machines: each machine file with what it changes, and for each
    design in ``designs_dir`` whose RS index is >= 1 the reasons (``why_not_robust``)."""
    lines = ["## Machines", ""]
    for name, m in machines.items():
        if m.file is None:
            lines.append(f"- {name}: the paper's (no machine file).")
            continue
        info = machine_file.summary(m)
        what = m.file.given.get("description")
        changed = ", ".join(f"{k} = {v['machine']} (paper {v['paper']})" for k, v in info["differs_from_paper"].items())
        lines.append(
            f"- {name}: machine file `{m.file.path}` (sha256 `{m.file.sha256}`)"
            + (f", {what}" if what else "")
            + f"; differs from the paper's in {changed or 'nothing'}. Every value used: `metrics.json`, machines."
        )
    notes = []
    for name, m in machines.items():
        for stem, wiring in ((name, "additive"), (f"{name}_error", "error")):
            path = Path(designs_dir) / f"{stem}.json"
            if not path.is_file():
                continue
            design = json.loads(path.read_text())
            reasons = why_not_robust(design, m.outputs)
            if reasons:
                lines += ["", f"Why the {m.label} {wiring} design's RS index is not below 1:", ""]
                lines += [f"- {r}" for r in reasons]
                notes.append(rs_note(design))
    return [*lines, *(["", *dict.fromkeys(notes)] if notes else []), ""]
