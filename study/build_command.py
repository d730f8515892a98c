"""``varload build`` and ``varload export-crosscheck``: the FMUs, SSPs and container FMUs of the
designs, the other platforms' binaries, and the FMI Cross-Check layout (``study.cli`` parses)."""

from __future__ import annotations

import sys
from pathlib import Path

from varload.machines import MACHINES


def build(args) -> int:
    from varload.fmus.build import build_all
    from varload.machines.file import load_all

    machines = {**MACHINES, **load_all(args.machine)}  # a machine file's replaces the paper's of its system
    out = Path(args.out)
    if args.platforms:  # a misspelt platform stops here, not after the build
        from varload.fmus.native.platforms import parse

        parse(args.platforms)
    # default: the fitted designs varload design writes (scara.json, crane.json), not *_paper.json
    designs = (
        [Path(d) for d in args.design]
        if args.design
        else [p for p in (out / "designs" / "scara.json", out / "designs" / "crane.json") if p.is_file()]
    )
    for d in designs:
        if not d.is_file():
            raise OSError(f"design file {d} does not exist")
    from .build import check_designs, pack_systems

    check_designs(designs, machines)  # K made for another machine than the one built: refused
    native = out / "native" if args.fmus == "native" else None
    if args.platforms and native is None:
        print("note: --platforms is for the native units; --fmus python builds pythonfmu's own binaries only")
    paths = build_all(
        out / "fmus",
        designs,
        use_shim=not args.no_shim,
        native_dir=native,
        fmi3_dir=out / "fmi3" if native else None,
        machines=machines,
    )
    status = cross_build(args, [p for p in paths if p.parent in (native, out / "fmi3")]) if native else 0
    built = {p.stem for p in paths}
    for ssp in pack_systems(
        native or out / "fmus", out / "ssp", lambda spec: set(spec.components.values()) <= built, machines
    ):
        paths.append(ssp)
        if not args.no_containers:
            from .containers import build as build_container

            paths.append(build_container(ssp, out / "systems"))
    for p in paths:
        print(f"  {p}  ({p.stat().st_size // 1024} KiB)")
    if not designs:
        print(
            f"note: no pre-filter design in {out / 'designs'}: the PreFilter FMUs and the *_prefilter "
            "systems were not built (give --design FILE, e.g. from `varload design scara`)"
        )
    return status


def cross_build(args, native: list[Path]) -> int:
    """Add the other platforms' binaries to the ``native`` FMUs; 1 if a platform named
    in ``--platforms`` could not be built, else 0 (the default set skips what has no toolchain)."""
    from varload.fmus.native import platforms as pl

    named = pl.parse(args.platforms) if args.platforms else []
    wanted = named or list(pl.PLATFORMS)
    failed = pl.cross_build(native, wanted)
    for t in wanted:
        if t in failed:
            word = "failed" if t in named else "skipped"
            print(f"{word} {t}: {failed[t]}", file=sys.stderr if t in named else sys.stdout)
    built = [t for t in wanted if t not in failed]
    print(f"platforms: {', '.join(built)} ({len(native)} native FMUs)")
    return 1 if any(t in failed for t in named) else 0


def export_crosscheck(args) -> int:
    from .crosscheck import export_crosscheck as export

    build = Path(args.build)
    if not (build / "fmus").is_dir():
        raise OSError(f"{build / 'fmus'} does not exist: run `varload build --out {build}` first")
    # the native units where they were built (their FMI 3.0 twins beside them), else pythonfmu's
    units = build / "native" if (build / "native").is_dir() else build / "fmus"
    fmi3 = build / "fmi3" if (build / "fmi3").is_dir() else None
    folders, missing = export(units, build / "ssp", Path(args.dir), fmi3)
    for f in folders:
        print(f"  {f}")
    for m in missing:
        print(f"note: not exported, {m}")
    if not folders:
        raise OSError(f"nothing to export from {build}")
    return 0
