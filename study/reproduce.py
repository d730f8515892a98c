"""The main job (``varload reproduce``): the paper's study by batch co-simulation.

design both pre-filters -> build FMUs and SSPs -> run every vertex with and without the
pre-filter (crane: both wirings; SCARA: both wirings) -> metrics, figures, ``report.md``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import json
import multiprocessing
import shutil
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.prefilter.grid import crane_grid, scara_grid
from fmus.build import FMU_KINDS

from cosim.batch import RunSpec, run_batch, worker_pool
from cosim.results import samples_every
from cosim.ssp import pack
from machines import MACHINES

from . import claims
from .metrics import load_runs, per_vertex, summary as metrics_summary, vertex_metrics
from .figures import representative_figures, study_figures
from .systems import SOURCE_DIR, SYSTEMS, WIRINGS, substep_overrides, vertex_parameters

SCARA_OUT = [f"plant.{o}" for o in MACHINES["scara"].outputs]
CRANE_OUT = [f"plant.{o}" for o in MACHINES["crane"].outputs]
RECORD = {"scara": SCARA_OUT + [f"reference.y[{i}]" for i in range(1, 5)],
          "crane": CRANE_OUT + ["plant.theta", "feedback.F", "feedback.T", "reference.y[1]", "reference.y[2]"]}
PAPER_RS = {"scara": 0.5025, "crane": 0.2021}


@dataclass(frozen=True)
class Study:
    label: str  # folder of the batch
    system: str  # scara | crane
    ssp: str  # SSP system name
    wiring: str | None  # the pre-filter wiring, and so the design (build/<wiring>/ssp for "error")
    vertices: str = "grid"  # grid | unseen | nominal (one run, long horizon)
    extra: tuple = ()  # further (unit, variable, value) overrides


STUDIES = [Study("scara_nominal", "scara", "scara_nominal", None),
           Study("scara_additive", "scara", "scara_prefilter", "additive"),
           Study("scara_additive_noK", "scara", "scara_prefilter", "additive", extra=(("prefilter", "enabled", False),)),
           Study("scara_error", "scara", "scara_prefilter", "error"),
           Study("crane_nominal", "crane", "crane_nominal", None),
           Study("crane_additive", "crane", "crane_prefilter", "additive"),
           Study("crane_error", "crane", "crane_prefilter", "error"),
           Study("scara_unseen_nominal", "scara", "scara_nominal", None, "unseen"),
           Study("scara_unseen_additive", "scara", "scara_prefilter", "additive", "unseen"),
           Study("crane_unseen_nominal", "crane", "crane_nominal", None, "unseen"),
           Study("crane_unseen_additive", "crane", "crane_prefilter", "additive", "unseen"),
           Study("scara_additive_60s", "scara", "scara_prefilter", "additive", "nominal"),
           Study("scara_error_60s", "scara", "scara_prefilter", "error", "nominal")]
LONG_HORIZON = 60.0  # s: the nominal SCARA runs that show K leaves no offset of its own
UNSEEN_SEED = 14  # the unseen vertices: a Sobol set with its own seed, none on the design grid


def _grid_vertices(system: str, n: int, which: str = "grid"):
    """(names, parameter objects) of the design grid's first n vertices, n unseen ones, or the nominal one."""
    from scipy.stats import qmc

    from plants import crane, scara
    from plants.crane import CraneParams
    from plants.scara import ScaraParams

    grid = scara_grid() if system == "scara" else crane_grid()
    base = ScaraParams() if system == "scara" else CraneParams()
    if which == "grid":
        return grid.names, grid.params(base)[:n]
    if which == "nominal":
        return grid.names, grid.params(base)[:1]
    box = scara.UNCERTAIN if system == "scara" else crane.UNCERTAIN
    lo, hi = np.array([u.low for u in box]), np.array([u.high for u in box])
    m = max(int(np.ceil(np.log2(n))), 0)  # a power-of-2 prefix keeps the Sobol set balanced
    pts = qmc.scale(qmc.Sobol(d=len(box), seed=UNSEEN_SEED).random_base2(m)[:n], lo, hi)
    return grid.names, [base.with_values(**dict(zip(grid.names, row))) for row in pts]


def design_into(system: str, wiring: str, path: Path) -> dict:
    """Design K for ``system`` and ``wiring`` into the file ``path``; return the design's checks
    (module-level: it runs in the main job's worker processes)."""
    from controllers.prefilter.design import design  # python-control: 1 s of imports, not in every process

    d = design(system, wiring=wiring)
    d.save(path)
    return d.checks


def prepare_build(build: Path, fmus: str = "native", ready=None, pool=None) -> tuple[dict, dict]:
    """Design K for each system and wiring, build the FMUs and pack the SSPs under ``build``.

    Returns ({(system, wiring): design checks}, {wiring or None: folder of its .ssp files}); the
    additive (default) design is ``designs/<system>.json`` and its systems ``ssp/``, the error
    wiring's ``designs/<system>_error.json`` and ``error/ssp/``. ``fmus`` ("native" or "python")
    is the kind of unit the SSPs hold (the pythonfmu units are built either way: the native ones
    are generated from them). ``ready(wiring, ssp_dirs)``, if given, is called as soon as the
    systems of a wiring are packed: None (without K) before any design, then "additive" and
    "error" (the main job starts their runs while the next design is made). ``pool``: a
    ``cosim.batch.worker_pool`` that makes the four designs while the units without K are built.
    """
    if fmus not in FMU_KINDS:
        raise ValueError(f"fmus = {fmus!r}: expected one of {FMU_KINDS}")
    from fmus.build import build_all

    designs, ssp_dirs = {}, {None: build / "ssp", "additive": build / "ssp", "error": build / "error" / "ssp"}
    files = {(system, wiring): build / "designs" / (f"{system}.json" if wiring == "additive" else  # the default
                                                    f"{system}_{wiring}.json")            # wiring keeps scara.json
             for wiring in ("additive", "error") for system in ("scara", "crane")}
    # the four designs in the pool while the units without K are built here, or one by one below
    designed = {key: _later(pool, design_into, *key, path) for key, path in files.items()} if pool else {}
    native = build / "native" if fmus == "native" else None
    build_all(build / "fmus", [], native_dir=native)  # every unit but K
    for spec in SYSTEMS.values():
        if not spec.name.endswith("_prefilter"):
            pack(spec, native or build / "fmus", ssp_dirs[None], sources=SOURCE_DIR)
    if ready is not None:
        ready(None, ssp_dirs)
    for wiring in ("additive", "error"):
        for system in ("scara", "crane"):
            key = (system, wiring)
            designs[key] = designed[key]() if key in designed else design_into(system, wiring, files[key])
        root = build if wiring == "additive" else build / wiring
        native = root / "native" if fmus == "native" else None
        if wiring != "additive":  # only K differs: the other units are the additive build's
            for kind in ("fmus", "native") if native else ("fmus",):
                (root / kind).mkdir(parents=True, exist_ok=True)
                for fmu in (build / kind).glob("*.fmu"):
                    if not fmu.stem.endswith("PreFilter"):
                        shutil.copy2(fmu, root / kind / fmu.name)
        build_all(root / "fmus", [files[s, wiring] for s in ("scara", "crane")], native_dir=native,
                  prefilters_only=True)
        for spec in SYSTEMS.values():
            if spec.name.endswith("_prefilter"):
                pack(spec, native or root / "fmus", ssp_dirs[wiring], sources=SOURCE_DIR)
        if ready is not None:
            ready(wiring, ssp_dirs)
    return designs, ssp_dirs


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


def run_study(out: Path, *, n_vertices: int = 50, n_unseen: int = 20, step: float = 1e-2, horizons=None,
              long_runs: bool = True, workers: int = 2, scheduler: str | None = None, progress: bool = True,
              resume: bool = False, fmus: str = "native", interval: float | None = None) -> dict:
    """The whole study into ``out``; returns the summary written to ``out/metrics.json``.

    ``interval``: seconds between the samples saved per vertex (default ``output_interval``);
    the metrics see every step wherever it is.
    """
    t_start = time.perf_counter()
    horizons = horizons or {"scara": SYSTEMS["scara_nominal"].stop_time, "crane": SYSTEMS["crane_nominal"].stop_time}
    # a bad interval fails here, before any work
    interval = output_interval(step, [*horizons.values(), *([LONG_HORIZON] if long_runs else [])], interval)
    local = scheduler is None and workers > 1
    build = out / "build"
    results = {}  # label -> (vertex names, index rows, runs)

    stopping = threading.Event()  # set when the main thread fails: the studies' batches stop waiting

    def run_all(studies, ssp_dirs, pool):
        for st in studies:
            if stopping.is_set():
                return
            count = {"grid": n_vertices, "unseen": n_unseen, "nominal": 1}[st.vertices]
            if count == 0 or (st.vertices == "nominal" and not long_runs):
                continue
            names, specs = _study_specs(st, count, step, interval)
            stop = LONG_HORIZON if st.vertices == "nominal" else horizons[st.system]
            rows = run_batch(ssp_dirs[st.wiring] / f"{st.ssp}.ssp", specs, out / st.label, stop=stop, step=step,
                             record=RECORD[st.system], workers=workers, scheduler=scheduler, progress=progress,
                             resume=resume, reduce=functools.partial(vertex_metrics, st.system),
                             output_interval=interval, pool=pool, cancel=stopping)
            if stopping.is_set():
                return
            results[st.label] = names, rows, load_runs(out / st.label)

    with (worker_pool(workers) if local else contextlib.nullcontext()) as pool:
        # one thread per study, each mostly waiting: the pool's queue never runs dry between batches
        runner = concurrent.futures.ThreadPoolExecutor(len(STUDIES))
        started = []  # each study's batch, started once its wiring's systems exist
        later = []  # dask or one worker: the runs after the build, in this thread

        def ready(wiring, ssp_dirs):
            for job in started:  # a study that failed stops the build as well
                if job.done():
                    job.result()
            if wiring == "additive":
                for s in ("scara", "crane"):
                    continuous[f"{s}_additive"] = _later(pool, claims.continuous_response, s,
                                                         build / "designs" / f"{s}.json", horizons[s], interval)
            studies = [st for st in STUDIES if st.wiring == wiring]
            if pool is not None:  # local workers: the runs go on while the main thread designs and builds
                started.extend(runner.submit(run_all, [st], dict(ssp_dirs), pool) for st in studies)
            else:
                later.append((studies, dict(ssp_dirs)))

        try:
            # the continuous loops without K need no design: they run while the designs are made
            continuous = {f"{s}_nominal": _later(pool, claims.continuous_response, s, None, horizons[s], interval)
                          for s in ("scara", "crane")}
            designs, _ = prepare_build(build, fmus, ready, pool)
            for studies, ssp_dirs in later:
                run_all(studies, ssp_dirs, pool)
            for job in started:
                job.result()  # an error of a study's runs surfaces here
        except BaseException:  # a failed design, build or study, Ctrl-C: every batch stops (its finished runs
            stopping.set()      # are in its index.csv), then the pool's workers are ended
            runner.shutdown(wait=True, cancel_futures=True)
            raise
        finally:
            runner.shutdown(wait=True)
        # what the communication step costs, at the nominal vertex
        deviation = {label: claims.deviation(label.split("_")[0], results[label][2][0][1], job())
                     for label, job in continuous.items()
                     if label in results and results[label][2][0][1] is not None}
        summary = {"settings": {"vertices": n_vertices, "unseen": n_unseen, "step": step, "output_interval": interval,
                                "horizons": horizons, "workers": workers, "fmus": fmus},
                   "designs": {f"{s}_{w}": _design_summary(c) for (s, w), c in designs.items()}, "studies": {},
                   "continuous_deviation": deviation}
        data, loaded = {}, {}
        for st in STUDIES:  # in the table's order, whichever finished first
            if st.label not in results:
                continue
            names, rows, runs = results[st.label]
            loaded[st.label] = runs
            data[st.label] = per_vertex(runs, st.system)
            summary["studies"][st.label] = metrics_summary(st.system, runs)
            summary["studies"][st.label]["failed"] = [{"key": r["key"], "message": r["message"],
                                                       "vertex": {n: r.get(n) for n in names}}
                                                      for r in rows if r["status"] != "ok"]
        rows, info = _claim_rows(designs, data, horizons)
        claims.write(rows + info, out / "claims.csv")
        summary["claims"] = {"total": len(rows), "failed": [r for r in rows if not r["pass"]]}
        summary["wall_time_s"] = time.perf_counter() - t_start
        (out / "metrics.json").write_text(json.dumps(summary, indent=1) + "\n")
        write_report(out, summary, claims.markdown(rows) + (
            ["", "How much of the SCARA's gain is K's own, not M's reference shaping (the same additive "
             "loop with K disabled as the baseline; information, not a claim of the paper):", ""]
            + claims.markdown(info, verdicts=("met", "not met")) if info else []))
        # the figures: the paper's five vertices in a worker (from the saved files), every vertex here
        pictures = (_later(pool, representative_figures, out) if pool is not None
                    else functools.partial(representative_figures, out, loaded))
        study_figures(out, [s.label for s in STUDIES if s.vertices == "grid" and s.label in loaded], loaded)
        pictures()
    return summary


LATER_TIMEOUT = 900.0  # s: a job in the pool (the continuous check, figures) that gives no result by then failed


def _later(pool, fn, *args):
    """fn(*args) in ``pool`` now, or here when asked (no pool): a callable that returns the value."""
    if pool is None:
        return functools.partial(fn, *args)
    pending = pool.apply_async(fn, args)

    def get():
        try:
            return pending.get(LATER_TIMEOUT)
        except multiprocessing.TimeoutError:
            raise RuntimeError(f"{fn.__name__} gave no result in {LATER_TIMEOUT:g} s (did its worker process "
                               "die?)") from None

    return get


def _design_summary(c: dict) -> dict:
    keys = ("wiring", "gamma", "rs_index", "K_order", "K_stable", "K_max_pole_real", "all_vertices_covered",
            "vertex_loops_stable", "weights", "So_at_reference_frequency")
    return {k: c[k] for k in keys if k in c}


def _study_specs(st: Study, count: int, step: float, interval: float) -> tuple[list[str], list[RunSpec]]:
    """The vertex names and one RunSpec per vertex of a study."""
    names, params = _grid_vertices(st.system, count, st.vertices)
    wiring = WIRINGS[st.ssp][st.wiring] if st.wiring else {}
    specs = []
    for i, p in enumerate(params):
        over = {u: dict(v) for u, v in wiring.items()}
        for unit, var, value in st.extra:
            over.setdefault(unit, {})[var] = value
        # one RK4 substep per communication step: the sampled controller, not RK4, limits accuracy
        for unit, values in substep_overrides(st.ssp, step).items():
            over.setdefault(unit, {}).update(values)
        for u, v in vertex_parameters(st.ssp, p).items():
            over.setdefault(u, {}).update(v)
        # the step and the files' interval too: --resume redoes a run made with others
        meta = {**{n: getattr(p, n) for n in names}, "step": step, "output_interval": interval}
        specs.append(RunSpec(f"v{i:03d}", over, meta))
    return names, specs


def _claim_rows(designs: dict, data: dict, horizons: dict) -> tuple[list[dict], list[dict]]:
    """(the paper's claims, the information rows on K's own share) from the studies' data."""
    rows = []
    for system in ("scara", "crane"):
        for wiring in ("additive", "error"):
            rows += claims.design_rows(system, wiring, designs[system, wiring])
        if system == "scara":
            for label in ("scara_additive", "scara_error", "scara_additive_60s", "scara_error_60s"):
                h = LONG_HORIZON if label.endswith("60s") else horizons["scara"]
                if label in data and h >= 10.0:  # the claim is about 10 s (9 s after the step) and 60 s
                    rows += claims.offset_rows(system, label, data[label], h)
        rows += claims.check(system, data[f"{system}_nominal"], data[f"{system}_additive"], where="design grid")
        if f"{system}_unseen_additive" in data:
            rows += claims.check(system, data[f"{system}_unseen_nominal"], data[f"{system}_unseen_additive"],
                                 where="unseen vertices")
    info = []  # K's own share in the SCARA: the same M-filtered reference and wiring, K disabled
    if "scara_additive_noK" in data:
        info = claims.check("scara", data["scara_additive_noK"], data["scara_additive"],
                            where="K alone: vs r = M y_r with K disabled (information)")
    return rows, info


def crane_wiring_sentence(studies: dict) -> str:
    """Which crane wiring tracks the 2 rad/s sinusoid, from the numbers, and why."""
    a, e = studies.get("crane_additive", {}), studies.get("crane_error", {})
    if "plant.xm" not in a or "plant.xm" not in e:
        return "Crane wirings: not enough finished runs to compare."
    # RMS over vertices and time, not the single worst point: a sinusoid is tracked or not on average
    ra = sum(a[o]["rms_to_reference"] for o in CRANE_OUT)
    re_ = sum(e[o]["rms_to_reference"] for o in CRANE_OUT)
    better, worse, rb, rw = ("additive", "error", ra, re_) if ra <= re_ else ("error", "additive", re_, ra)
    return (f"Crane: the **{better}** wiring tracks the 2 rad/s sinusoid of eq 36 (RMS error in xm plus zm "
            f"{rb:.3g} m from t = 5 s, against {rw:.3g} m with the {worse} wiring; the RMS of the sinusoid "
            "itself is 0.71 m per axis). In the additive wiring the feedback keeps r's derivatives (the flat "
            "feed-forward of eq 32), so the nominal loop tracks exactly and K only corrects the mismatch; in the "
            "error wiring of eqs 8-11 the feedback sees only ybar_r = K (r - y), the loop follows M(s), and M's "
            "0.5 rad/s bandwidth cannot follow 2 rad/s.")


UNIT_KINDS = {"native": "native FMUs (C generated from plants/ and controllers/, build/native)",
              "python": "pythonfmu FMUs (build/fmus)"}


def write_report(out: Path, summary: dict, claim_lines=()) -> Path:
    lines = ["# varload: reproduction of Wang & Kiss (2019)", "",
             f"Vertices: {summary['settings']['vertices']}, communication step {summary['settings']['step']} s, "
             f"units: {UNIT_KINDS[summary['settings'].get('fmus', 'python')]}, horizons {summary['settings']['horizons']}; wall time {summary['wall_time_s']:.0f} s. "
             "Numbers: `metrics.json`; runs: one folder per study with `index.csv` (each run's metrics, "
             "from every step) and a CSV per vertex (a sample every "
             f"{summary['settings'].get('output_interval', summary['settings']['step']):g} s).", "",
             f"Communication step h = {summary['settings']['step']} s; max deviation of the nominal vertex from the "
             "continuous loop (monolithic solve, LSODA rtol 1e-11, at the saved samples) at this step: "
             + ", ".join(f"{k} {v:.3g}" for k, v in summary.get("continuous_deviation", {}).items()) + ".", "",
             "## The paper's claims, measured", "",
             "Default wiring of both systems: additive (ybar_r = r + K (r - y) with the flat feed-forward; "
             "SCARA r = M y_r, crane r = eq 36 as the nominal loop follows it from rest), against the loop "
             "without K (the paper's Figs. 4 and 8-12, top). Errors to the paper's reference (the steps, eq 36) "
             "from t = 3 s (SCARA) / 5 s (crane). `claims.csv` holds the same rows.", "", *claim_lines, "",
             "## Pre-filter designs", "",
             "| design | weights | gamma | RS index (paper) | K order | K stable (max pole) | grid covered | vertex loops stable |",
             "|---|---|---|---|---|---|---|---|"]
    for s, c in summary["designs"].items():
        lines.append(f"| {s} | {c['weights']} | {c['gamma']:.0f} | {c['rs_index']:.4f} ({PAPER_RS[s.split('_')[0]]}) | "
                     f"{c['K_order']} | {c['K_stable']} ({c['K_max_pole_real']:.2g}) | {c['all_vertices_covered']} | "
                     f"{c['vertex_loops_stable']} |")
    lines += ["", "## Tracking over the vertices", "",
              "Errors in rad (SCARA joints 1, 2, 4), m (SCARA joint 3, crane). 'to ref' and 'spread' from "
              "t = 3 s (SCARA, step at 1 s) / 5 s (crane); 'to M' over the whole run, M(s) of eq 20 driven "
              "by the reference; offset: SCARA |r - q| at the end; bias: crane mean error from 5 s.", "",
              "| study | output | worst to ref | RMS to ref | worst to M | RMS to M | spread | offset / bias | ok |",
              "|---|---|---|---|---|---|---|---|---|"]
    for label, m in summary["studies"].items():
        for out_name, e in m.items():
            if not isinstance(e, dict):
                continue
            extra = e.get("offset_at_end", e.get("bias"))
            lines.append(f"| {label} | {out_name} | {e['worst_to_reference']:.4g} | {e['rms_to_reference']:.4g} | "
                         f"{e['worst_to_M']:.4g} | {e['rms_to_M']:.4g} | {e['spread']:.4g} | {extra:.4g} | "
                         f"{m['vertices_ok']} |")
        for f in m.get("failed", []):
            vertex = ", ".join(f"{k}={v}" for k, v in f.get("vertex", {}).items())
            lines.append(f"| {label} | **failed {f['key']}** ({vertex}) | {f['message'][:160]} | | | | | | |")
    lines += ["", crane_wiring_sentence(summary["studies"]), ""]
    so = {k: v["So_at_reference_frequency"] for k, v in summary["designs"].items() if "So_at_reference_frequency" in v}
    if "crane_error" in so and "crane_additive" in so:
        from controllers.prefilter.weights import response

        e, a = so["crane_error"], so["crane_additive"]
        crane_m = MACHINES["crane"].model
        one_minus_m = abs(1 - response(crane_m.transfer_function(), [e["omega"]])[0])
        lines += [f"Why the crane's default is the additive wiring (a bound, from the linearised loops of the 50 "
                  f"vertices): in the error wiring the tracking error is So r, and the paper's model-matching "
                  f"objective T ~ M (omega_m = {crane_m.omega_m:g} rad/s, |1 - M(2j)| = {one_minus_m:.3f}) keeps |So(2j)| between {e['min']:.3f} "
                  f"and {e['max']:.3f} at the vertices, so the 1 m sinusoid of eq 36 leaves an error of about 1 m "
                  f"whatever K meets that objective -- more than the loop without K. In the additive wiring "
                  f"the error is So e_0 with |So(2j)| between {a['min']:.3f} and {a['max']:.3f}.", ""]
    lines += ["", "Paper figures: SCARA Figs. 4-5 (`scara_joints.png`), crane Figs. 8-12 "
              "(`crane_zm.png`, `crane_xm.png`, `crane_theta.png`, `crane_F.png`, `crane_T.png`); the paper "
              "gives no tracking numbers, only the RS indices above.", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
