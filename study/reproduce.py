"""The main job (``varload reproduce``): the paper's study by batch co-simulation.

Four designs by the paper's method (each machine in both wirings) and, beside them, the other
methods' (``study.build.VARIANTS``: the multimodel K, additive wiring; ``methods``) -> the FMUs
and SSPs (``study.build``) -> every
vertex of each study (``study.studies``: the design grid, unseen vertices, long nominal runs) with and
without the pre-filter (``study.vertices``, ``cosim.batch``) -> metrics (``study.metrics``), the
paper's claims (``study.claims``), figures and ``report.md`` (``study.report``). ``run_study``
takes the machines to study (default the paper's two; ``varload reproduce --machine FILE``: a
machine file's, ``machines.file``).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import json
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from varload.cosim.batch import RunSpec, batch, worker_pool
from varload.cosim.results import samples_every
from varload.machines import MACHINES, Machine
from varload.machines import file as machine_file

from . import claims, effect
from .build import DEFAULT_METHODS, default_variants, later, prepare_build, variants_for
from .claim_table import LONG_HORIZON, claim_rows
from .figures import mu_figures, representative_figures, study_figures
from .metrics import RECORD, load_runs, per_vertex, vertex_metrics
from .metrics import summary as metrics_summary
from .report import write_report
from .studies import STUDIES, Study, _studies, fingerprint, study_specs  # noqa: F401 (Study, _studies: the tests')

OUTPUT_INTERVAL = 1e-2  # s between the samples saved per vertex, at most (the figures' resolution)


def output_interval(step: float, horizons, interval: float | None = None) -> float:
    """The saved samples' interval: ``interval`` (checked), or the longest k ``step`` not above
    OUTPUT_INTERVAL that divides every horizon (the step itself when none does).

    Raises
    ------
    ValueError : an ``interval`` that is not a multiple of the step or does not divide a horizon

    Examples
    --------
    >>> output_interval(1e-3, [10.0, 20.0, 60.0]), output_interval(8e-4, [10.0, 20.0, 60.0])
    (0.01, 0.008)
    """

    def divides(k: int) -> bool:
        return all(abs(h / (k * step) - round(h / (k * step))) <= 1e-9 * h / (k * step) for h in horizons)

    if interval is not None:
        k = samples_every(step, interval)
        if not divides(k):
            raise ValueError(f"output interval {interval} s does not divide the horizons {sorted(horizons)} s")
        return interval
    k = next((k for k in range(int(np.floor(OUTPUT_INTERVAL / step + 1e-9)), 1, -1) if divides(k)), 1)
    return k * step


@dataclass(frozen=True)
class Settings:
    """What ``run_study`` was asked for, with the horizons and the output interval resolved."""

    n_vertices: int
    n_unseen: int
    step: float
    horizons: dict  # machine -> s
    long_runs: bool
    interval: float  # s between the saved samples
    workers: int
    scheduler: str | None
    progress: bool
    resume: bool
    fmus: str
    machines: dict | None = None  # system -> the Machine studied (None: MACHINES)

    def count(self, st: Study) -> int:
        """How many runs a study makes here (0: skipped)."""
        if st.vertices == "nominal":
            return 1 if self.long_runs else 0
        return self.n_vertices if st.vertices == "grid" else self.n_unseen

    def stop(self, st: Study) -> float:
        return LONG_HORIZON if st.vertices == "nominal" else self.horizons[st.system]


def run_one_study(st: Study, ssp_dirs: dict, out: Path, s: Settings, pool=None, cancel=None):
    """One study's batch into ``out/<label>``: (vertex names, index rows, saved runs), or None
    when it is skipped or ``cancel`` was set while it ran."""
    count = s.count(st)
    if count == 0 or (cancel is not None and cancel.is_set()):
        return None
    machine = (s.machines or MACHINES)[st.system]
    names, specs = study_specs(st, count, s.step, s.interval, machine)
    # what --resume compares besides the vertex: the packed systems' bytes change with every build
    # (generation time, GUID), so the study names what its runs depend on instead: K, horizon, machine
    depends = fingerprint(st, out / "build" / "designs", s.stop(st), s.fmus, machine)
    specs = [RunSpec(x.key, x.parameters, {**x.meta, "settings": depends}) for x in specs]
    rows = batch(
        ssp_dirs[st.key] / f"{st.ssp}.ssp",
        specs,
        out / st.label,
        stop=s.stop(st),
        step=s.step,
        record=RECORD[st.system],
        metrics=(functools.partial(vertex_metrics, machine),),
        workers=s.workers,
        scheduler=s.scheduler,
        progress=s.progress,
        resume=s.resume,
        output_interval=s.interval,
        pool=pool,
        cancel=cancel,
    ).to_dict("records")
    if cancel is not None and cancel.is_set():
        return None
    return names, rows, load_runs(out / st.label)


def run_study(
    out: Path,
    *,
    n_vertices: int = 50,
    n_unseen: int = 20,
    step: float = 1e-2,
    horizons=None,
    long_runs: bool = True,
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
    resume: bool = False,
    fmus: str = "native",
    interval: float | None = None,
    machines: dict[str, Machine] | None = None,
    methods=DEFAULT_METHODS,
) -> dict:
    """The whole study into ``out``; returns the summary written to ``out/metrics.json``.

    ``methods``: the design methods whose K are studied (some of ``build.METHODS``, default
    ``build.DEFAULT_METHODS``: the paper's designs and, beside them, each ``build.VARIANTS`` of the
    others; minimax is opt-in).

    ``machines``: {system: Machine} to study (default the paper's ``MACHINES``; a machine file's
    machine, ``machines.file.load``, studies the user's: its designs, units, vertices and claims).
    ``interval``: seconds between the samples saved per vertex (default ``output_interval``);
    the metrics see every step wherever it is. With local workers, each wiring's studies start
    as soon as its systems are packed (while the next design is made), each as a future of its
    own; with dask or one worker they run after the build, in this thread.
    """
    t_start = time.perf_counter()
    machines = MACHINES if machines is None else machines
    variants = variants_for(methods)  # an unknown method fails here, before any work
    default = machines is MACHINES and variants == default_variants()
    studies_of = STUDIES if default else _studies(machines, variants)
    horizons = horizons or {name: m.stop_time for name, m in machines.items()}
    # a bad interval fails here, before any work
    interval = output_interval(step, [*horizons.values(), *([LONG_HORIZON] if long_runs else [])], interval)
    s = Settings(
        n_vertices, n_unseen, step, horizons, long_runs, interval, workers, scheduler, progress, resume, fmus, machines
    )
    build = out / "build"
    stopping = threading.Event()  # set when the main thread fails: the studies' batches stop waiting
    with worker_pool(workers) if scheduler is None and workers > 1 else contextlib.nullcontext() as pool:
        # one thread per study, each mostly waiting: the pool's queue never runs dry between batches
        runner = concurrent.futures.ThreadPoolExecutor(len(studies_of))
        studies: dict[str, object] = {}  # label -> future of run_one_study (or its value, run here)
        deferred = []  # dask or one worker: (study, ssp_dirs) run after the build, in this thread
        # the continuous loops at the nominal vertex (what the step costs): without K (and the additive
        # wiring's with K disabled, K's transparency) at once, with K per design
        continuous = {
            f"{m}_{label}": later(pool, claims.continuous_response, machine, None, horizons[m], interval, enabled)
            for m, machine in machines.items()
            for label, enabled in (("nominal", True), ("additive_noK", False))
        }

        def ready(key, ssp_dirs):  # prepare_build: the systems of ``key`` (a wiring or a variant) are packed
            for job in studies.values():  # a study that failed stops the build as well
                if job.done():
                    job.result()
            if key == "additive" or key in {v.name for v in variants}:  # K's transparency: its continuous loop
                continuous.update(
                    {
                        f"{m}_{key}": later(
                            pool,
                            claims.continuous_response,
                            machine,
                            design,
                            horizons[m],
                            interval,
                        )
                        for m, machine in machines.items()
                        if (
                            design := build / "designs" / (f"{m}.json" if key == "additive" else f"{m}_{key}.json")
                        ).is_file()
                    }
                )
            for st in (st for st in studies_of if st.key == key):
                if pool is not None:  # local workers: the runs go on while the main thread designs and builds
                    studies[st.label] = runner.submit(run_one_study, st, dict(ssp_dirs), out, s, pool, stopping)
                else:
                    deferred.append((st, dict(ssp_dirs)))

        try:
            designs, _ = prepare_build(build, fmus, ready, pool, machines, variants)
            results = {st.label: run_one_study(st, dirs, out, s, pool, stopping) for st, dirs in deferred}
            results.update({label: job.result() for label, job in studies.items()})  # an error surfaces here
        except BaseException:  # a failed design, build or study, Ctrl-C: every batch stops (its finished runs
            stopping.set()  # are in its runs.csv), then the pool's workers are ended
            runner.shutdown(wait=True, cancel_futures=True)
            raise
        finally:
            runner.shutdown(wait=True)
        results = {label: r for label, r in results.items() if r is not None}
        summary, data, loaded = _summarise(s, designs, results, continuous, studies_of)
        rows, info, robust = claim_rows(designs, data, horizons, machines, variants, summary["transparency"])
        claims.write(rows + info + robust, out / "claims.csv")
        summary["claims"] = {"total": len(rows), "failed": [r for r in rows if not r["pass"]]}
        summary["wall_time_s"] = time.perf_counter() - t_start
        (out / "metrics.json").write_text(json.dumps(summary, indent=1) + "\n")
        write_report(
            out,
            summary,
            claims.markdown(rows)
            + (
                [
                    "",
                    "How much of the SCARA's gain is K's own, not M's reference shaping (the same additive "
                    "loop with K disabled as the baseline; information, not a claim of the paper):",
                    "",
                ]
                + claims.markdown(info, verdicts=("met", "not met"))
                if info
                else []
            )
            + [
                "",
                "Robust performance of each design (structured singular value over the cover, "
                "docs/robustness.md; information, not a claim of the paper): mu_RP < 1 means every plant "
                "of the cover keeps each channel's weighted outputs below the gamma_k its K was built for; "
                "the vertices' own loops give a lower bound on mu_RP (>= 1: a grid vertex itself reaches "
                "gamma_k).",
                "",
            ]
            + claims.markdown(robust, verdicts=("met", "not met")),
            machines,
        )
        mu_figures(out, designs)
        # the figures: the paper's five vertices in a worker (from the saved files), every vertex here
        pictures = (
            later(pool, representative_figures, out, None, machines)
            if pool is not None
            else functools.partial(representative_figures, out, loaded, machines)
        )
        grids = [st.label for st in studies_of if st.vertices == "grid" and st.label in loaded]
        study_figures(out, grids, loaded, machines)
        pictures()
    return summary


def _summarise(s: Settings, designs: dict, results: dict, continuous: dict, studies=STUDIES) -> tuple[dict, dict, dict]:
    """(the summary without its claims, each study's per-vertex data for the claims, each study's
    saved runs), the studies in ``studies``' order whichever finished first."""
    machines = s.machines or MACHINES
    system_of = {st.label: st.system for st in studies}
    nominal_run = {label: r[2][0][1] for label, r in results.items()}  # vertex 0 is the nominal one
    solved = {label: job() for label, job in continuous.items()}
    # what the communication step costs, at the nominal vertex
    deviation = {
        label: claims.deviation(system_of[label], nominal_run[label], y)
        for label, y in solved.items()
        if nominal_run.get(label) is not None
    }
    # K transparent at p0 (claims.transparency_rows) against the additive loop with K disabled: the SCARA's
    # study of it, or the loop without K where the wiring has none (the crane: the same continuous trajectory)
    # (keyed by the system for its additive design, by <system>_<variant> for a variant's)
    transparency = {
        (m if key == "additive" else f"{m}_{key}"): claims.nominal_distances(
            m,
            nominal_run.get(f"{m}_additive_noK", nominal_run.get(f"{m}_nominal")),
            nominal_run.get(f"{m}_{key}"),
            solved[f"{m}_additive_noK"],
            solved[f"{m}_{key}"],
        )
        for m in machines
        for key in dict.fromkeys(("additive", *(st.design for st in studies if st.system == m and st.design)))
        if f"{m}_{key}" in solved
    }
    summary = {
        "settings": {
            "vertices": s.n_vertices,
            "unseen": s.n_unseen,
            "step": s.step,
            "output_interval": s.interval,
            "horizons": s.horizons,
            "workers": s.workers,
            "fmus": s.fmus,
        },
        # each machine studied: its file (None: the paper's), fingerprint and every value used
        "machines": {name: machine_file.summary(m) for name, m in machines.items()},
        "designs": {f"{m}_{w}": _design_summary(c) for (m, w), c in designs.items()},
        "studies": {},
        "continuous_deviation": deviation,
        "transparency": transparency,
    }
    data, loaded = {}, {}
    for st in studies:
        if st.label not in results:
            continue
        names, rows, runs = results[st.label]
        loaded[st.label] = runs
        data[st.label] = per_vertex(runs, machines[st.system])
        summary["studies"][st.label] = metrics_summary(machines[st.system], runs)
        summary["studies"][st.label]["failed"] = [
            {"key": r["key"], "message": r["message"], "vertex": {n: r.get(n) for n in names}}
            for r in rows
            if r["status"] != "ok"
        ]
    summary["effect"], summary["effect_floor"] = effect.tables(machines, studies, loaded, summary["studies"])
    return summary, data, loaded


def _design_summary(c: dict) -> dict:
    keys = (
        "wiring",
        "gamma",
        "rs_index",
        "K_order",
        "K_stable",
        "K_max_pole_real",
        "all_vertices_covered",
        "vertex_loops_stable",
        "weights",
        "So_at_reference_frequency",
        "mu",  # the peaks and failures; the curves (mu_curve) stay in the design file
        "wall_time_s",
    )
    summary = {k: c[k] for k in keys if k in c}
    m = c.get("method")  # the multimodel or minimax record; its candidates stay in the design file
    summary["method"] = "paper" if m is None else m["method"]
    if m is not None:
        summary["method_settings"] = {
            "rs_max": m["settings"]["rs_max"],
            "decay": m["settings"]["decay"],
            "effort": m["settings"]["effort"],
            "signals": m["settings"].get("signals", "derivatives"),
            "others": m["settings"].get("others", "paper"),  # minimax: where its untuned channels come from
            "candidates": len(m["candidates"]),
            "candidates_failed": len(m["candidates_failed"]),
            "objective_per_channel": m["objective_per_channel"],
        } | {key: m[key] for key in ("chosen", "tuned_channels", "structure") if key in m}  # multimodel's, minimax's
    if "order" in c:  # --order N: the reduced K and every check it loses, by name
        summary["order"] = c["order"]
    return summary
