"""``varload batch SYSTEM --parameters TABLE``: the user's own batch over any .ssp or .fmu.

A thin layer over ``varload.batch`` (``cosim.batch.batch``), which does the work for the
command line and for notebooks alike; here only the options are parsed and the outcome printed.
"""

from __future__ import annotations

import time
from pathlib import Path

from varload.cosim.orders import ORDERS


def add_parser(sub, POSITIVE, COUNT) -> None:
    """The ``batch`` subcommand (``POSITIVE``, ``COUNT``: the CLI's checked number types)."""
    bat = sub.add_parser(
        "batch",
        help="run an .ssp or .fmu once per row of a parameter table (CSV) or sampling spec (TOML / YAML)",
        description="Run SYSTEM (an .ssp or a co-simulation .fmu, FMI 2.0 / 3.0) once per row of TABLE; "
        "write OUT/runs.csv and OUT/runs.parquet (one row per run: key, parameters, status, message, "
        "seconds, metrics) and each run's result as OUT/<key>.csv.",
    )
    bat.add_argument("system", help="an .ssp (e.g. build/ssp/crane_prefilter.ssp) or one .fmu")
    bat.add_argument(
        "--parameters",
        required=True,
        metavar="TABLE",
        help="CSV with one run per row (columns unit.variable, for an FMU variable; optional key), "
        "or a TOML / YAML sampling spec (method, n, seed, [variables] name = [min, max])",
    )
    bat.add_argument("--stop", type=POSITIVE, help="stop time in s (default: the system's default experiment)")
    bat.add_argument("--step", type=POSITIVE, help="communication step in s (default: the system's)")
    bat.add_argument("--record", nargs="+", metavar="COLUMN", help="columns to record (default: every output)")
    bat.add_argument(
        "--metrics",
        action="append",
        metavar="SPEC",
        help="stats (min/max/mean/rms/final of every recorded column; the default), MODULE:FUNCTION "
        "(your result -> dict, run in the worker), or none; repeatable",
    )
    bat.add_argument(
        "--track", action="append", metavar="Y=REF", help="worst and RMS of Y - REF after --settle (repeatable)"
    )
    bat.add_argument("--settle", type=float, default=0.0, metavar="S", help="start of the --track window (default 0)")
    bat.add_argument("--workers", type=COUNT, default=2, help="local worker processes (default 2; 1: this process)")
    bat.add_argument("--scheduler", metavar="ADDRESS", help="dask.distributed scheduler instead of local workers")
    bat.add_argument("--resume", action="store_true", help="run only the rows OUT/runs.csv lacks, failed or changed")
    bat.add_argument("--out", metavar="DIR", help="results folder (default: batch/<system name>)")
    bat.add_argument(
        "--output-interval", type=POSITIVE, metavar="S", help="seconds between saved samples (default: every step)"
    )
    bat.add_argument(
        "--order",
        choices=list(ORDERS),
        default="gauss-seidel",
        help="the master's step order (default gauss-seidel; sequential: as a container FMU of the same system)",
    )
    bat.add_argument("--no-save", action="store_true", help="metrics only: no per-run CSV")
    bat.add_argument("--no-progress", action="store_true")
    bat.set_defaults(func=run)


def run(args) -> int:
    from varload.cosim.batch import batch

    system = Path(args.system)
    out = Path(args.out) if args.out else Path("batch") / system.stem
    start = time.perf_counter()
    try:
        frame = batch(
            system,
            Path(args.parameters),
            out,
            stop=args.stop,
            step=args.step,
            record=args.record,
            metrics=tuple(args.metrics) if args.metrics else ("stats",),
            track=tuple(args.track or ()),
            settle=args.settle,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume,
            save=not args.no_save,
            output_interval=args.output_interval,
            order=args.order,
            progress=not args.no_progress,
        )
    except KeyboardInterrupt:
        print(f"interrupted: the finished runs are in {out / 'runs.csv'}; run again with --resume to finish")
        return 130
    seconds = time.perf_counter() - start
    failed = frame[frame["status"] != "ok"]
    print(f"{len(frame)} runs, {len(frame) - len(failed)} ok, {len(failed)} failed; {seconds:.1f} s")
    for _, row in failed.head(5).iterrows():
        print(f"  failed {row['key']}: {row['message']}")
    if len(failed) > 5:
        print(f"  ... and {len(failed) - 5} more (runs.csv has every message)")
    print(f"written: {out / 'runs.csv'}, {out / 'runs.parquet'}" + ("" if args.no_save else f", {out}/<key>.csv"))
    return 1 if len(failed) else 0
