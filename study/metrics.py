"""The main job's tracking metrics: per run where the run ran, then over the vertices.

``vertex_metrics`` is the batch's ``reduce``: it sees every step of a run (whatever the output
interval of the saved files) and puts its numbers in the run's ``runs.csv`` row. ``summary``
combines the rows of one study; only the spread across vertices needs the trajectories
themselves, and takes them from the saved samples.

Errors are taken against the paper's reference itself (``machines.Machine.target``: the SCARA's steps,
eq 36 for the crane) from the settling window on (``machines.Machine.settle``), and against
M(s)'s response to it (eq 20) over the whole run. ``system`` is a machine's name (the paper's)
or a ``machines.Machine`` (a machine file's: its reference and window).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from varload.cosim.batch import read_index
from varload.cosim.results import read_csv
from varload.machines import MACHINES, Machine, ReferenceModel, resolve

OUTPUTS = {name: [f"plant.{o}" for o in m.outputs] for name, m in MACHINES.items()}  # the tracked outputs' columns
# what the study records: the tracked outputs, then what the figures show
RECORD = {name: OUTPUTS[name] + list(m.record) for name, m in MACHINES.items()}
SETTLE = {name: m.settle for name, m in MACHINES.items()}  # s: after the SCARA step / the crane's start-up


def target(system: str | Machine, t: np.ndarray) -> np.ndarray:
    """The paper's reference of ``system`` at the sample times, shape (len(t), outputs)."""
    return resolve(system).target(t)


def outputs(system: str | Machine) -> list[str]:
    """The tracked outputs' columns of ``system``."""
    return OUTPUTS[resolve(system).name]


METRICS = ("worst", "ms", "bias", "end", "worst_M", "ms_M")  # per output, in each run's index row


def column(metric: str, output: str) -> str:
    """The runs.csv column of one run's metric, e.g. ``worst(plant.q[1])``."""
    return f"{metric}({output})"


def model_response(t: np.ndarray, r: np.ndarray, model: ReferenceModel) -> np.ndarray:
    """M(s) (eq 20) driven by the sampled reference r (held between samples), from rest at r(0)."""
    A, B = model.companion()
    from scipy.linalg import expm

    out = np.empty(len(r))
    x0, x1 = float(r[0]), 0.0
    out[0] = x0
    cache = {}
    steps, rs = np.round(np.diff(t), 12).tolist(), np.asarray(r, dtype=float).tolist()
    for k, h in enumerate(steps, start=1):
        if h not in cache:
            E = expm(np.block([[A, B[:, None]], [np.zeros((1, 3))]]) * h)
            cache[h] = tuple(float(v) for v in (E[0, 0], E[0, 1], E[1, 0], E[1, 1], E[0, 2], E[1, 2]))
        p00, p01, p10, p11, g0, g1 = cache[h]
        # x = Phi x + Gam r in floats (a 2x2 in numpy costs 10x more per step; the same sums)
        x0, x1 = p00 * x0 + p01 * x1 + g0 * rs[k - 1], p10 * x0 + p11 * x1 + g1 * rs[k - 1]
        out[k] = x0
    return out


_TARGETS: dict = {}  # (system, time grid) -> (reference, M's response): the same for every vertex


def _targets(system: str | Machine, t: np.ndarray):
    machine = resolve(system)
    key = (machine.name, machine.reference, machine.model, t.size, float(t[0]), float(t[-1]))
    if key not in _TARGETS:
        ref = machine.target(t)
        model = machine.model
        if len(_TARGETS) >= 8:  # a study has a handful of grids (systems x horizons x steps)
            _TARGETS.clear()
        _TARGETS[key] = ref, np.column_stack([model_response(t, ref[:, k], model) for k in range(ref.shape[1])])
    return _TARGETS[key]


def vertex_metrics(system: str | Machine, result) -> dict:
    """One run's metrics per output (module-level: it runs on the workers as ``reduce``).

    worst, ms, bias: max |e|, mean e^2 and mean e from the settling window on, e = y - the paper's
    reference; end: |e| at the last step; worst_M, ms_M: max |y - M y_r| and its mean square over
    the whole run.
    """
    t = np.asarray(result["time"])
    keep = t >= resolve(system).settle - 1e-9
    ref, m_resp = _targets(system, t)
    out = {}
    for k, name in enumerate(outputs(system)):
        y = np.asarray(result[name])
        e, e_m = (y - ref[:, k]), y - m_resp[:, k]
        values = (
            np.abs(e[keep]).max(),
            np.mean(e[keep] ** 2),
            e[keep].mean(),
            abs(e[-1]),
            np.abs(e_m).max(),
            np.mean(e_m**2),
        )
        out.update({column(m, name): float(v) for m, v in zip(METRICS, values)})
    return out


def load_runs(folder: Path) -> list[tuple[dict, np.ndarray | None]]:
    """(index row, saved samples or None for a failed run) for every run of a batch folder."""
    return [(row, read_csv(folder / row["file"]) if row["status"] == "ok" else None) for row in read_index(folder)]


def value(row: dict, metric: str, output: str) -> float:
    """One run's metric from its index row (inf for a failed run).

    Raises
    ------
    ValueError : an ok row without the column (an index written before the metrics were kept)
    """
    if row.get("status") != "ok":
        return np.inf
    try:
        return float(row[column(metric, output)])
    except (KeyError, ValueError):  # no such column, or '' in a row written before it existed
        raise ValueError(
            f"run {row.get('key')}: its index row has no {column(metric, output)} (written by an "
            "older varload?): run the study again without --resume"
        ) from None


def per_run(rows: list[dict], system: str | Machine, metric: str) -> dict[str, np.ndarray]:
    """{output: that metric of every run}, in the rows' order; a failed run counts as inf."""
    return {name: np.array([value(r, metric, name) for r in rows]) for name in outputs(system)}


def spread(runs, system: str | Machine, at: float | None = None) -> dict[str, float]:
    """Per output: the largest spread across the finished runs' saved samples from the settling
    window on (or at the sample nearest ``at``)."""
    ok = [r for _, r in runs if r is not None]
    if len(ok) < 2:
        return {name: 0.0 for name in outputs(system)}
    t = ok[0]["time"]
    pick = [int(np.argmin(np.abs(t - at)))] if at is not None else t >= resolve(system).settle - 1e-9
    return {name: float(np.ptp(np.array([r[name][pick] for r in ok]), axis=0).max()) for name in outputs(system)}


def summary(system: str | Machine, runs) -> dict:
    """Per output over the finished runs of one study: worst and RMS error to the reference and
    to M, spread, and the SCARA's offset at the end / the crane's bias; ``vertices_ok``."""
    rows = [row for row, res in runs if row.get("status") == "ok"]
    if not rows:
        return {"vertices_ok": 0}
    res = {}
    machine = resolve(system)
    # a step settles: its spread at the window's start and its end offset; a sinusoid moves on: its bias
    spreads, at_settle = spread(runs, system), spread(runs, system, at=machine.settle) if machine.steps else {}
    for name in outputs(system):
        get = {m: np.array([value(r, m, name) for r in rows]) for m in METRICS}
        entry = {
            "worst_to_reference": float(get["worst"].max()),
            "rms_to_reference": float(np.sqrt(get["ms"].mean())),  # equal lengths: the RMS of all samples
            "worst_to_M": float(get["worst_M"].max()),
            "rms_to_M": float(np.sqrt(get["ms_M"].mean())),
            "spread": spreads[name],
        }
        if machine.steps:
            entry[f"spread_at_{machine.settle:g}s"] = at_settle[name]
            entry["offset_at_end"] = float(get["end"].max())
        else:
            entry["bias"] = float(np.abs(get["bias"]).max())
        res[name] = entry
    res["vertices_ok"] = len(rows)
    return res


def per_vertex(runs, system: str | Machine) -> dict:
    """What the claims need of one study (``claims.check``, ``claims.offset_rows``): per output
    the worst error after the window and the end error of every run (inf for a failed run), and
    the spread across the vertices; ``keys`` and the number ``failed``.

    ``runs``: (index row, saved samples or None) as ``load_runs`` gives them.
    """
    rows = [row for row, _ in runs]
    res = {"keys": [row["key"] for row in rows], "failed": sum(row.get("status") != "ok" for row in rows)}
    if res["failed"] == len(rows):
        return res
    worst, end, spreads = per_run(rows, system, "worst"), per_run(rows, system, "end"), spread(runs, system)
    for name in outputs(system):
        res[name] = {"worst": worst[name], "end": end[name], "spread": spreads[name]}
    return res
