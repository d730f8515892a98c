"""The ``varload`` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from varload.cosim.threads import one_blas_thread

one_blas_thread()  # before numpy's first import: a multimodel design ran 5-9x slower with OpenBLAS's threads

from varload.fmus import FMU_KINDS  # noqa: E402
from varload.machines import DEFAULT_WIRING, MACHINES, WIRINGS  # noqa: E402
from varload.plants import ParameterError, SingularityError  # noqa: E402

from .build_command import build as _build  # noqa: E402
from .build_command import export_crosscheck as _export_crosscheck  # noqa: E402
from .run_command import linearise as _linearise  # noqa: E402
from .run_command import parse_assignment as parse_assignment  # noqa: E402
from .run_command import run as _run  # noqa: E402
from .vertices import METHODS  # noqa: E402


def _number(kind, test, words):
    """An argparse type: ``kind(text)`` that passes ``test``, else a one-line error saying ``words``."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        if not test(value):
            raise argparse.ArgumentTypeError(f"{text}: must be {words}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


# every command's numeric options, checked the same way before anything runs
POSITIVE = _number(float, lambda v: v > 0 and v != float("inf"), "> 0 and finite")  # steps, times, tolerances
COUNT = _number(int, lambda v: v >= 1, ">= 1")  # vertices, workers, orders
SEED = _number(int, lambda v: v >= 0, ">= 0")


def _methods(text: str) -> tuple[str, ...]:
    """An argparse type: comma-separated design methods of ``study.build.METHODS``, the paper's always among them."""
    from .build import METHODS

    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    unknown = [n for n in names if n not in METHODS]
    if unknown or "paper" not in names:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected comma-separated methods of {','.join(METHODS)}, paper among them"
        )
    return names


def _setting(text: str) -> tuple[str, object]:
    """An argparse type: KEY=VALUE of a design method's settings; VALUE a Python literal (a number, a
    tuple such as ('zm',)) or else a string (e0)."""
    import ast

    key, sep, value = text.partition("=")
    if not sep or not key.strip().isidentifier():
        raise argparse.ArgumentTypeError(f"{text!r}: expected KEY=VALUE (e.g. signals=e0, rs_max=0.95)")
    try:
        return key.strip(), ast.literal_eval(value.strip())
    except (ValueError, SyntaxError):
        return key.strip(), value.strip()


def _reproduce(args) -> int:
    from varload.machines.file import load_all

    from .reproduce import run_study

    machines = load_all(args.machine) or None  # the machine files' machines, checked before any work
    quick = args.quick
    n = args.vertices if args.vertices is not None else (5 if quick else 50)
    step = args.step if args.step is not None else 1e-2
    horizons = {name: m.quick_stop_time for name, m in (machines or MACHINES).items()} if quick else None
    summary = run_study(
        Path(args.out),
        n_vertices=n,
        n_unseen=3 if quick else 20,
        long_runs=not quick,
        step=step,
        horizons=horizons,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
        resume=args.resume,
        fmus=args.fmus,
        interval=args.output_interval,
        machines=machines,
        methods=args.methods,
    )
    print((Path(args.out) / "report.md").read_text())
    print(f"written: {args.out}/report.md, metrics.json, figures; {summary['wall_time_s']:.0f} s")
    return 0


def _design(args) -> int:
    from varload.controllers.prefilter.design import design
    from varload.controllers.prefilter.plots import plot_design
    from varload.machines.file import load

    from .machine_report import rs_note, why_not_robust

    machine = load(args.machine, args.system) if args.machine else args.system  # checked before the design
    d = design(
        machine,
        wiring=args.wiring,
        paper_weights=args.paper_weights,
        reduce_to=args.reduce,
        method=args.method,
        order=args.order,
        settings=dict(args.setting or ()) or None,
    )
    suffix = ("_error" if args.wiring == "error" else "") + ("_paper" if args.paper_weights else "")
    suffix += ("" if args.method == "paper" else f"_{args.method}") + (
        "" if args.order is None else f"_order{args.order}"
    )
    path = d.save(Path(args.out) / f"{args.system}{suffix}.json")
    c = d.checks
    print(f"{d.machine.label} pre-filter ({c['weights']}), {c['vertices']} vertices, {c['wall_time_s']:.2f} s")
    print(f"  {'channel':>8s} {'gamma_lb':>10s} {'gamma_opt':>10s} {'gamma':>10s} {'RS index':>9s}")
    for k in range(len(c["gamma_per_channel"])):
        print(
            f"  {k + 1:8d} {c['gamma_lower_bound_per_channel'][k]:10.1f} {c['gamma_opt_per_channel'][k]:10.1f} "
            f"{c['gamma_per_channel'][k]:10.1f} {c['rs_index_per_channel'][k]:9.4f}"
        )
    print(
        f"  gamma = {c['gamma']:.1f}, RS index ||W2 G0 K So W1|| = {c['rs_index']:.4f} "
        f"(paper: {MACHINES[args.system].paper_rs_index}), K order {c['K_order']}, "
        f"K stable: {c['K_stable']}"
    )
    print(
        f"  cover index max {c['cover_index_max']:.4f} (all vertices covered: {c['all_vertices_covered']}), "
        f"every vertex loop with K stable: {c['vertex_loops_stable']}"
    )
    reasons = why_not_robust(d.to_json(), d.machine.outputs)
    for line in [*reasons, rs_note(d.to_json())] if reasons else []:
        print(f"  RS index >= 1: {line}")
    from varload.controllers.prefilter.mu import describe

    for line in describe(c):
        print(f"  {line}")
    if "reduced" in c:
        r = c["reduced"]
        print(
            f"  reduced to order {r['order']}: RS index {r['rs_index']:.4f}, vertex loops stable: "
            f"{r['vertex_loops_stable']}, largest change of K(jw) {r['max_response_change']:.3g}"
        )
    if "method" in c:
        m = c["method"]
        print(
            f"  method {m['method']}: objective per channel (worst error after the window over the vertices' "
            f"linear loops / the paper K's) {', '.join(f'{v:.3f}' for v in m['objective_per_channel'])}; "
            f"slowest vertex loop {m['decay_rate_min']:.3f} 1/s (paper K {m['paper_K_decay_rate_min']:.3f}); "
            f"{len(m['candidates'])} candidates, {m['seconds']:.1f} s"
        )
        for f in m["candidates_failed"]:
            what = f"gain {f['gain']:g}" if "gain" in f else f["start"]  # multimodel's gains, minimax's starts
            print(f"  method {m['method']}: channel {f['channel']} candidate {what}: {f['outcome']}")
    if "order" in c:
        o = c["order"]
        what = (
            f"K of {o['order_per_channel']} states per channel, {o['by']}"
            if "by" in o
            else f"K reduced to {o['order_per_channel']} states per channel (from {o['full_order_per_channel']})"
        )
        print(f"  {what}: " + ("keeps every design check" if not o["lost"] else "LOSES " + "; ".join(o["lost"])))
    print(f"written: {path}")
    if not args.no_plots:
        for p in plot_design(d, Path(args.out)):
            print(f"written: {p}")
    return 0


def _robustness(args) -> int:
    from varload.machines.file import load

    from .robustness import run_map

    step = args.step if args.step is not None else 1e-2
    s = run_map(
        load(args.machine, args.system) if args.machine else args.system,
        Path(args.out),
        n=args.vertices,
        method=args.method,
        seed=args.seed,
        wiring=args.wiring,
        step=step,
        build=Path(args.build) if args.build else None,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
        resume=args.resume,
        fmus=args.fmus,
    )
    print((Path(args.out) / "summary.md").read_text())
    print(
        f"written: {args.out}/robustness.csv, summary.json, summary.md, robustness_map.png, robustness_cdf.png; "
        f"{s['settings']['wall_time_s']:.0f} s"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .build import DEFAULT_METHODS

    parser = argparse.ArgumentParser(prog="varload", description=__doc__)
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("reproduce", help="the whole study: design, build, batch co-simulation, report")
    rep.add_argument("--out", default="out", help="output folder (default: out)")
    rep.add_argument("--vertices", type=COUNT, help="vertices per system (default 50; --quick: 5)")
    rep.add_argument("--step", type=POSITIVE, help="communication step in s (default 1e-2)")
    rep.add_argument(
        "--output-interval",
        type=POSITIVE,
        metavar="S",
        help="seconds between the samples saved per vertex, a multiple of --step (default: the "
        "largest multiple not above 10 ms; the metrics use every step)",
    )
    rep.add_argument("--quick", action="store_true", help="nominal + 4 corners, short horizons (4 s, 8 s)")
    rep.add_argument("--workers", type=COUNT, default=2, help="local worker processes (default 2)")
    rep.add_argument("--scheduler", metavar="ADDRESS", help="dask.distributed scheduler instead of local workers")
    rep.add_argument("--no-progress", action="store_true")
    rep.add_argument(
        "--resume",
        action="store_true",
        help="keep the runs OUT already has with the same vertex, step, K, horizon, units and machine; do the others",
    )
    rep.add_argument(
        "--fmus",
        choices=FMU_KINDS,
        default="native",
        help="the units the systems hold: native (generated C, default) or python (pythonfmu)",
    )
    rep.add_argument(
        "--machine",
        action="append",
        metavar="FILE",
        help="study this machine file's machine instead of the paper's two (repeatable, one per system; docs/machines.md)",
    )
    rep.add_argument(
        "--methods",
        type=_methods,
        default=DEFAULT_METHODS,
        metavar="LIST",
        help="design methods whose K are studied and reported (default paper,multimodel: the paper's four "
        "designs and, beside them, the multimodel K of each machine and the SCARA's at 4 states per channel; "
        "paper alone is the paper's study only; minimax adds the crane's minimax K and its 8-state one, opt-in: "
        "their searches take minutes)",
    )
    rep.set_defaults(func=_reproduce)
    rob = sub.add_parser("robustness", help="K over many unseen vertices of the uncertainty box (a robustness map)")
    rob.add_argument("system", choices=list(MACHINES))
    rob.add_argument("--vertices", type=COUNT, default=2000, help="vertices (default 2000)")
    rob.add_argument("--method", choices=METHODS, default="sobol", help="sampling (default sobol)")
    rob.add_argument("--seed", type=SEED, default=0, help="seed of the sampling (default 0)")
    rob.add_argument("--wiring", choices=list(WIRINGS), default=DEFAULT_WIRING, help="wiring with K (default additive)")
    rob.add_argument("--step", type=POSITIVE, help="communication step in s (default 1e-2)")
    rob.add_argument("--out", default="out/robustness", help="output folder (default out/robustness)")
    rob.add_argument(
        "--build",
        metavar="DIR",
        help="folder with ssp/ (and error/ssp/) from varload build / reproduce (out/build/multimodel: that K); refused when it lacks them; default OUT/build, made when missing",
    )
    rob.add_argument("--workers", type=COUNT, default=2, help="local worker processes (default 2)")
    rob.add_argument("--scheduler", metavar="ADDRESS", help="dask.distributed scheduler instead of local workers")
    rob.add_argument("--no-progress", action="store_true")
    rob.add_argument("--resume", action="store_true", help="keep the runs OUT already has, do the missing ones")
    rob.add_argument(
        "--fmus",
        choices=FMU_KINDS,
        default="native",
        help="units of the build made in OUT/build when --build is not given: native (default) or python",
    )
    rob.add_argument(
        "--machine", metavar="FILE", help="map this machine file's box with the K designed for it (docs/machines.md)"
    )
    rob.set_defaults(func=_robustness)
    bld = sub.add_parser(
        "build", help="build the FMUs into OUT/fmus and OUT/native, the systems into OUT/ssp and OUT/systems"
    )
    bld.add_argument("--out", default="build", help="build folder (default: build)")
    bld.add_argument(
        "--design",
        action="append",
        metavar="FILE",
        help="pre-filter design JSON (repeatable; default: OUT/designs/*.json)",
    )
    bld.add_argument(
        "--no-shim",
        action="store_true",
        help="ship pythonfmu's binary unchanged (no C compiler needed; errors become "
        "fmi2Fatal/fmi2Discard and are silent with logging off)",
    )
    bld.add_argument(
        "--platforms",
        metavar="LIST",
        help="native binaries to build, comma-separated: x86_64-linux, aarch64-linux, x86_64-windows, "
        "x86_64-darwin, aarch64-darwin (or win64, linux64, darwin64, all); default: every platform "
        "whose toolchain is present, the others skipped with a line saying what to install",
    )
    bld.add_argument(
        "--no-containers",
        action="store_true",
        help="skip OUT/systems/<system>.fmu (each closed loop as one container FMU)",
    )
    bld.add_argument(
        "--fmus",
        choices=FMU_KINDS,
        default="native",
        help="the units OUT/ssp and OUT/systems hold: native (OUT/native/*.fmu, generated C, "
        "and their FMI 3.0 twins in OUT/fmi3; default) or python (OUT/fmus/*.fmu, "
        "pythonfmu; built either way)",
    )
    bld.add_argument(
        "--machine",
        action="append",
        metavar="FILE",
        help="build this machine file's plant, feedback, reference and systems instead of the paper's "
        "(repeatable, one per system; a --design must be made for it; docs/machines.md)",
    )
    bld.set_defaults(func=_build)
    des = sub.add_parser("design", help="design the H-infinity pre-filter (writes OUT/<system>.json)")
    des.add_argument("system", choices=list(MACHINES))
    des.add_argument(
        "--wiring",
        choices=list(WIRINGS),
        default=DEFAULT_WIRING,
        help="the wiring K is designed for (default additive; error: the paper's eqs 8-11)",
    )
    des.add_argument(
        "--paper-weights",
        action="store_true",
        default=None,
        help="use the printed W1, W2 (eqs 19, 34; default: only for the SCARA's error wiring)",
    )
    des.add_argument("--reduce", type=COUNT, metavar="ORDER", help="also report balanced truncation per channel")
    des.add_argument(
        "--method",
        choices=["paper", "multimodel", "minimax"],
        default="paper",
        help="paper (default: the cover + H-infinity per channel, the paper's weights), multimodel (the same "
        "syntheses, each channel's performance weight chosen on the 50 vertex loops) or minimax (a K of two "
        "second-order sections per channel tuned for the worst vertex loop); additive wiring; "
        "writes OUT/<system>_METHOD.json",
    )
    des.add_argument(
        "--order",
        type=COUNT,
        metavar="N",
        help="K itself reduced to N states per channel (balanced truncation; the checks it loses are printed; "
        "with --method minimax the structure itself: N/2 sections per channel, every channel tuned; "
        "writes OUT/<system>..._orderN.json)",
    )
    des.add_argument(
        "--setting",
        action="append",
        type=_setting,
        metavar="KEY=VALUE",
        help="a setting of the method (repeatable; minimax.Settings / multimodel.Settings, e.g. signals=e0 "
        "channels=\"('xm',)\" rs_max=0.95; recorded in the design file)",
    )
    des.add_argument("--out", default="build/designs", help="folder (default build/designs)")
    des.add_argument("--no-plots", action="store_true")
    des.add_argument(
        "--machine", metavar="FILE", help="design for this machine file's machine (its p0, box, grid; docs/machines.md)"
    )
    des.set_defaults(func=_design)
    cc = sub.add_parser("export-crosscheck", help="the FMUs in the FMI Cross-Check layout under DIR")
    cc.add_argument(
        "dir",
        help="output folder (gets fmus/2.0/cs/linux64/varload/<version>/<Model>/ and, with "
        "the FMI 3.0 units of a native build, fmus/3.0/cs/x86_64-linux/...)",
    )
    cc.add_argument("--build", default="build", help="folder of `varload build` (its fmus/ and ssp/; default build)")
    cc.set_defaults(func=_export_crosscheck)
    lin = sub.add_parser(
        "linearise",
        help="the design's set-point linearisation from the native units' exact "
        "Jacobians (Model Exchange), against the central differences the design uses",
    )
    lin.add_argument("machine", choices=list(MACHINES))
    lin.add_argument("--native", default="build/native", help="folder of the native FMUs (default: build/native)")
    lin.add_argument("--vertices", type=COUNT, default=50, help="first N vertices of the design grid (default: 50)")
    lin.add_argument("--tolerance", type=POSITIVE, default=1e-9, help="exit 1 above this difference (default: 1e-9)")
    lin.set_defaults(func=_linearise)
    run = sub.add_parser("run", help="co-simulate an .ssp with the varload master")
    run.add_argument("ssp", help="system, e.g. build/ssp/scara_nominal.ssp")
    run.add_argument("--stop", type=POSITIVE, default=None, help="stop time in s (default: the SSP's)")
    run.add_argument("--step", type=POSITIVE, default=1e-3, help="communication step in s (default 1e-3)")
    run.add_argument("--set", action="append", metavar="UNIT.VAR=VALUE", help="parameter override (repeatable)")
    run.add_argument("--wiring", choices=list(WIRINGS), help="pre-filter wiring (the *_prefilter systems)")
    run.add_argument("--record", nargs="+", metavar="UNIT.VAR", help="variables to record (default: all outputs)")
    run.add_argument("--out", help="CSV file (fmpy's format)")
    run.add_argument("--plot", help="PNG file with the recorded signals")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)
    from .batch_command import add_parser as add_batch

    add_batch(sub, POSITIVE, COUNT)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ParameterError, SingularityError, ValueError, OSError, KeyError, RuntimeError) as err:
        if args.debug:
            raise
        from varload.cosim.master import SimulationError

        text = str(err.args[0] if isinstance(err, KeyError) else err)
        print("varload: error: " + "; ".join(p.strip() for p in text.splitlines() if p.strip()), file=sys.stderr)
        return 1 if isinstance(err, SimulationError) else 2  # 1: a unit failed, 2: bad input


def entry() -> None:
    """The ``varload`` console script."""
    sys.exit(main())


if __name__ == "__main__":
    entry()
