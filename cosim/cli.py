"""The ``varload`` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from plants import ParameterError, SingularityError


def _reproduce(args) -> int:
    from .study import reproduce_monolithic

    summary = reproduce_monolithic(Path(args.out), plots=not args.no_plots)
    s, c = summary["scara"], summary["crane"]
    fmt = lambda xs: "  ".join(f"{x:8.4f}" for x in xs)  # noqa: E731
    print(f"SCARA, {s['vertices']} vertices (nominal + Table 1 corners), no pre-filter; joints 1..4:")
    print(f"  worst |q - q_nominal|          {fmt(s['worst_deviation_from_nominal'])}")
    print(f"  spread of q at t = 3 s         {fmt(s['spread_at_3s'])}")
    print(f"  worst offset at t = 10 s       {fmt(s['worst_final_offset'])}")
    print(f"crane, {c['vertices']} vertices (nominal + Table 2 corners), no pre-filter; xm, zm from t = {c['from_t']} s:")
    print(f"  worst |r - y|                  {fmt(c['worst_error'])}")
    print(f"  worst mean bias                {fmt(c['worst_mean_bias'])}")
    print(f"  spread across vertices         {fmt(c['spread'])}")
    print(f"written: {args.out}/summary.json" + ("" if args.no_plots else ", scara_no_prefilter.png, crane_no_prefilter.png"))
    print("note: monolithic closed loops only; pre-filter design, FMUs and co-simulation are not built yet.")
    return 0


def _build(args) -> int:
    from fmus.build import build_all

    out = Path(args.out)
    designs = [Path(d) for d in args.design] if args.design else sorted((out / "designs").glob("*.json"))
    for d in designs:
        if not d.is_file():
            raise OSError(f"design file {d} does not exist")
    from .ssp import pack
    from .systems import SYSTEMS

    paths = build_all(out / "fmus", designs, use_shim=not args.no_shim)
    built = {p.stem for p in paths}
    for name, spec in SYSTEMS.items():
        if set(spec.components.values()) <= built:
            paths.append(pack(spec, out / "fmus", out / "ssp"))
    for p in paths:
        print(f"  {p}  ({p.stat().st_size // 1024} KiB)")
    if not designs:
        print(f"note: no pre-filter design in {out / 'designs'}: the PreFilter FMUs and the *_prefilter "
              "systems were not built (give --design FILE; the design pipeline is issue 5)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="varload", description=__doc__)
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("reproduce", help="run the study (currently: monolithic loops, no pre-filter)")
    rep.add_argument("--out", default="out", help="output folder (default: out)")
    rep.add_argument("--no-plots", action="store_true", help="skip the figures")
    rep.set_defaults(func=_reproduce)
    bld = sub.add_parser("build", help="build the FMUs into OUT/fmus")
    bld.add_argument("--out", default="build", help="build folder (default: build)")
    bld.add_argument("--design", action="append", metavar="FILE",
                     help="pre-filter design JSON (repeatable; default: OUT/designs/*.json)")
    bld.add_argument("--no-shim", action="store_true",
                     help="ship pythonfmu's binary unchanged (no C compiler needed; errors become "
                          "fmi2Fatal/fmi2Discard and are silent with logging off)")
    bld.set_defaults(func=_build)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ParameterError, SingularityError, ValueError, OSError) as err:
        if args.debug:
            raise
        print(f"varload: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
