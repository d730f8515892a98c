"""A system run by the stand-alone C host (``host/varload_host.c``) instead of this process.

The host is the master's own Gauss-Seidel loop (``kernel.c``) with an FMU loader around it, for
running a system where no Python is: under Wine with the Windows binaries, under qemu-user with
the aarch64 ones, or on a user's machine. ``plan`` turns a ``Master`` (an SSP read, its
parameter bindings and overrides applied, its feedthrough order worked out) into the host's
plan file; the host then does what ``Master.run`` does: setupExperiment and
enterInitializationMode, the parameters, one exchange, exitInitializationMode, and the step
loop on t0 + k h. It needs nothing of this package at run time.
"""

from __future__ import annotations

from pathlib import Path

SOURCE = Path(__file__).parent / "host" / "varload_host.c"
KERNEL = Path(__file__).with_name("kernel.c")
_KIND = {"Real": "R", "Integer": "I", "Boolean": "B"}


def _number(value) -> str:
    return float(value).hex()  # exact, and read by strtod whatever the locale's decimal point


def plan(master, *, stop: float, step: float, start: float = 0.0, libraries: dict | None = None, fmi: str = "2") -> str:
    """The plan file text that makes ``varload_host`` run ``master``'s system.

    Parameters
    ----------
    master : cosim.master.Master
        The system, its parameters (``master.parameters``) and what it records (``set_record``).
    stop, step, start : float
        The run, as in ``Master.run``: (stop - start) must be a multiple of ``step``.
    libraries : dict, optional
        ``{unit: (library path, instantiation token, resource URI)}`` as the host must see them
        (e.g. a Windows path under Wine, an FMI 3 twin); default: each unit's linux64 library.
    fmi : {"2", "3"}
        The FMI version of every library (an FMI 3 twin has the FMI 2 unit's value references).

    Returns
    -------
    str
        The plan; the host reads it whitespace-separated, so no path or name may hold a space.
    """
    n = round((stop - start) / step)
    if n < 1 or abs(n * step - (stop - start)) > 1e-9 * max(1.0, abs(stop)):
        raise ValueError(f"(stop - start) = {stop - start} is not a multiple of the step {step}")
    libraries = libraries or {}
    if fmi not in ("2", "3") or (fmi == "3" and set(libraries) != set(master.order)):
        raise ValueError(f"fmi={fmi!r}: 2, or 3 with an FMI 3 library for every unit")
    if any(" " in str(part) for lib in libraries.values() for part in lib):
        raise ValueError("a library path, token or URI holds a space, which the plan cannot carry")
    rows = [
        f"varload-plan 1 {fmi} {_number(start)} {_number(step)} {n} {_number(stop)} "
        f"{len(master.order)} {len(master.buffer)} {len(master.record_slots)}"
    ]
    for name in master.order:
        unit, port, outs = master.units[name], master.ports[name], master.outputs[name]
        if name in libraries:
            library, token, uri = libraries[name]
        else:
            library = Path(unit._dir) / "binaries" / "linux64" / f"{unit.md.coSimulation.modelIdentifier}.so"
            token, uri = unit.md.guid, (Path(unit._dir) / "resources").as_uri()
        values = master.parameters[name]
        rows.append(f"{name} {library} {token} {uri}")
        rows.append(
            f"{len(values)} "
            + " ".join(
                f"{unit.variables[v].valueReference} {_KIND[unit.variables[v].type]} {_number(x)}"
                for v, x in values.items()
            )
        )
        for vrs, src in ((port.early_vrs, port.early_src), (port.late_vrs, port.late_src)):
            rows.append(f"{len(vrs)} " + " ".join(f"{vr} {int(s)}" for vr, s in zip(vrs, src)))
        first = master.slot[(name, outs[0].name)] if outs else 0
        rows.append(f"{len(outs)} {first} " + " ".join(str(v.valueReference) for v in outs))
    for slot, column in zip(master.record_slots, master.columns):
        rows.append(f"{int(slot)} {column}")
    return "\n".join(rows) + "\n"
