"""``varload run`` (one co-simulation of an .ssp, its CSV and plot) and ``varload linearise``
(the FMUs' directional derivatives against central differences); ``study.cli`` parses."""

from __future__ import annotations

from pathlib import Path

from varload.machines import MACHINES


def parse_assignment(text: str) -> tuple[str, str, object]:
    """``unit.variable=value`` -> (unit, variable, value); true/false, integers, floats."""
    target, sep, raw = text.partition("=")
    unit, dot, var = target.partition(".")
    if not (sep and dot and unit and var and raw):
        raise ValueError(f"--set {text!r}: expected UNIT.VARIABLE=VALUE, e.g. plant.m4=4")
    low = raw.strip().lower()
    if low in ("true", "false"):
        return unit, var, low == "true"
    try:
        return unit, var, int(raw)
    except ValueError:
        pass
    try:
        return unit, var, float(raw)
    except ValueError:
        raise ValueError(f"--set {text!r}: {raw!r} is not a number or true/false") from None


def run(args) -> int:
    from fmpy.util import write_csv

    from varload.cosim.master import Master, SimulationError

    from .systems import WIRING_PARAMETERS

    ssp = Path(args.ssp)
    if not ssp.is_file():
        raise OSError(f"{ssp}: no such file")
    params: dict = {}
    if args.wiring:
        system = ssp.stem
        if system not in WIRING_PARAMETERS:
            raise ValueError(f"--wiring applies to {', '.join(WIRING_PARAMETERS)}, not {system}")
        for unit, values in WIRING_PARAMETERS[system][args.wiring].items():
            params.setdefault(unit, {}).update(values)
    for text in args.set or []:
        unit, var, value = parse_assignment(text)
        params.setdefault(unit, {})[var] = value
    with Master(ssp, params, record=args.record) as master:
        try:
            result = master.run(args.stop, args.step, progress=not args.no_progress)
            failure = None
        except SimulationError as err:
            result, failure = err.result, err
    if args.out:
        tmp = Path(args.out).with_suffix(".csv.tmp")
        write_csv(tmp, result)
        tmp.replace(args.out)
        print(f"written: {args.out} ({len(result)} points{', up to the failure' if failure else ''})")
    if args.plot:
        plot_result(result, Path(args.plot), f"{ssp.stem}" + (f" ({args.wiring} wiring)" if args.wiring else ""))
        print(f"written: {args.plot}")
    if failure is not None:
        raise failure
    last = result[-1]
    shown = [c for c in result.dtype.names[1:] if c.startswith("plant.")][:8]
    print(f"t = {last['time']:g} s: " + ", ".join(f"{c} = {last[c]:.6g}" for c in shown))
    return 0


def plot_result(result, path: Path, title: str) -> None:
    """One panel per unit with its recorded outputs against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_unit: dict[str, list[str]] = {}
    for c in result.dtype.names[1:]:
        by_unit.setdefault(c.split(".")[0], []).append(c)
    fig, axes = plt.subplots(len(by_unit), 1, figsize=(9, 2.6 * len(by_unit)), sharex=True, squeeze=False)
    for ax, (unit, cols) in zip(axes[:, 0], by_unit.items()):
        for c in cols[:12]:
            ax.plot(result["time"], result[c], lw=0.9, label=c.split(".", 1)[1])
        ax.set_ylabel(unit)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=4, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def linearise(args) -> int:
    from .linearise import compare

    native = Path(args.native)
    if not (native / f"{MACHINES[args.machine].stem}Plant.fmu").is_file():
        raise OSError(
            f"{native}: no {MACHINES[args.machine].stem}Plant.fmu (varload build --out DIR writes DIR/native)"
        )
    machine = MACHINES[args.machine]
    vertices = list(machine.grid().params(machine.base()))[: args.vertices]
    worst = 0.0
    for wiring, y_star in MACHINES[args.machine].operating_point.items():
        d = compare(args.machine, native, vertices, y_star)
        print(
            f"{args.machine} {wiring} y* = {list(y_star)}: {len(vertices)} vertices, largest |A, B, C from the "
            f"FMUs' directional derivatives - central differences| / max(1, |entry|) = {d:.2e}"
        )
        worst = max(worst, d)
    return 0 if worst <= args.tolerance else 1
