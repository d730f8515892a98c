"""The user's own machine: a TOML machine file read into a new ``Machine`` (docs/machines.md).

Every key is optional and defaults to the paper's value (``MACHINES[system]``); the file changes
the nominal parameters, the ranges of the uncertain ones, the design grid's size, the reference,
the design's operating points and the claims' windows::

    system = "crane"                  # which machine (the command's SYSTEM argument may give it)
    description = "2 m gantry, 0.5-3 kg loads"
    settle = 5.0                      # s: the claims' errors from t = settle on
    stop_time = 20.0                  # s: the study's horizon (quick_stop_time: --quick's)
    [nominal]                         # any parameter of the parameters class (Table 1 / 2)
    m = 1.5
    [uncertain]                       # the machine's uncertain parameters: [min, max] or {min =, max =}
    m = [0.5, 3.0]
    [grid]                            # the grid maker's keywords (SCARA: n, seed; crane: n_m, n_M)
    n_m = 11
    [reference]                       # the reference's fields (SCARA: amplitude, t_step; crane: eq 36's)
    offset = [0.0, 3.0]
    [operating_point]                 # per wiring: y* of the design's set-point linearisation
    additive = [0.0, 3.0]

Every problem of a file is found before anything is designed and reported at once, each with its
key and value (``MachineFileError``). The set of uncertain parameters is the machine's own (the
units' tunable parameters and the grid follow it): a file changes their ranges, not which they are.
A file that changes the grid, p0 or an operating point has every wiring's cover fitted: the
printed W1, W2 of eq 19 cover the paper's grid only.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from varload.plants import ParameterError
from varload.plants.common import UncertainParameter

from . import MACHINES, Machine

TOP_LEVEL = ("system", "description", "settle", "stop_time", "quick_stop_time")
TABLES = ("nominal", "uncertain", "grid", "reference", "operating_point")
WINDOWS = ("settle", "quick_stop_time", "stop_time")  # s, in this order: settle < quick_stop_time <= stop_time
COVER_INPUTS = ("nominal", "uncertain", "grid", "operating_point")  # what the design's cover W1 depends on


class MachineFileError(ValueError):
    """A machine file that cannot be used: ``problems`` lists each bad key with its value."""

    def __init__(self, path, problems: list[str]):
        self.path, self.problems = str(path), list(problems)
        n = len(self.problems)
        super().__init__(f"machine file {path}: {n} problem{'s' if n > 1 else ''}:\n  " + "\n  ".join(self.problems))


@dataclass(frozen=True)
class MachineFile:
    """Where a machine came from: the file (as given), its SHA-256 and its own keys."""

    path: str
    sha256: str
    given: dict  # the file's parsed TOML

    def to_json(self) -> dict:
        return {"path": self.path, "sha256": self.sha256, "given": self.given}


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _finite(key: str, value, problems: list[str]) -> float | None:
    """``value`` as a float, or None after noting why not (a bool, a string, inf, nan)."""
    if not _number(value):
        problems.append(f"{key} = {value!r}: must be a number")
        return None
    if not math.isfinite(value):
        problems.append(f"{key} = {value!r}: must be finite")
        return None
    return float(value)


def _physical(params: type, name: str, value: float, key: str, problems: list[str]) -> bool:
    """Whether the parameters class takes ``name = value`` (its own check: masses > 0, ...)."""
    try:
        params().with_values(**{name: value})
    except ParameterError as err:
        problems.append(f"{key} = {value!r}: {err}")
        return False
    return True


def _table(data: dict, name: str, problems: list[str]) -> dict:
    value = data.get(name, {})
    if not isinstance(value, dict):
        problems.append(f"{name} = {value!r}: must be a table ([{name}])")
        return {}
    return value


def _nominal(base: Machine, table: dict, problems: list[str]) -> dict[str, float]:
    names = [f.name for f in dataclasses.fields(base.params)]
    out = {}
    for key, value in table.items():
        if key not in names:
            problems.append(
                f"nominal.{key} = {value!r}: {base.name} has no parameter {key!r} (one of {', '.join(names)})"
            )
            continue
        v = _finite(f"nominal.{key}", value, problems)
        if v is not None and _physical(base.params, key, v, f"nominal.{key}", problems):
            out[key] = v
    return out


def _range(key: str, value, problems: list[str]) -> tuple[float, float] | None:
    """[min, max] or {min =, max =} as two finite numbers with min < max."""
    if isinstance(value, dict):
        extra = sorted(set(value) - {"min", "max"})
        if extra or set(value) != {"min", "max"}:
            problems.append(f"{key} = {value!r}: a range is {{min = ..., max = ...}} (unexpected or missing keys)")
            return None
        value = [value["min"], value["max"]]
    if not isinstance(value, list) or len(value) != 2:
        problems.append(f"{key} = {value!r}: a range is [min, max] or {{min = ..., max = ...}}")
        return None
    lo, hi = (_finite(f"{key}.{end}", v, problems) for end, v in zip(("min", "max"), value))
    if lo is None or hi is None:
        return None
    if lo > hi:
        problems.append(f"{key} = [{lo!r}, {hi!r}]: min = {lo!r} > max = {hi!r}")
        return None
    if lo == hi:
        problems.append(f"{key} = [{lo!r}, {hi!r}]: an uncertain parameter needs min < max")
        return None
    return lo, hi


def _uncertain(base: Machine, table: dict, nominal: dict, problems: list[str]) -> tuple:
    """The box with the file's ranges, each parameter at its nominal (the file's or the paper's)."""
    box = {u.name: u for u in base.uncertain}
    fixed = [f.name for f in dataclasses.fields(base.params) if f.name not in box]
    ranges = {}
    for key, value in table.items():
        if key not in box:
            why = (
                f"not uncertain in the {base.name} (a fixed parameter's value goes under [nominal])"
                if key in fixed
                else f"{base.name} has no parameter {key!r}"
            )
            problems.append(f"uncertain.{key} = {value!r}: {why}; its uncertain parameters are {', '.join(box)}")
            continue
        r = _range(f"uncertain.{key}", value, problems)
        if r is not None and all(
            [_physical(base.params, key, v, f"uncertain.{key}.{end}", problems) for end, v in zip(("min", "max"), r)]
        ):
            ranges[key] = r
    out = []
    for name, u in box.items():
        lo, hi = ranges.get(name, (u.low, u.high))
        value = nominal.get(name, u.nominal)
        if not lo <= value <= hi:
            where = f"nominal.{name} = {value!r}" if name in nominal else f"the paper's nominal {name} = {value!r}"
            fix = "" if name in nominal else f" (give [nominal] {name})"
            problems.append(f"{where} is outside uncertain.{name} = [{lo!r}, {hi!r}]{fix}")
        else:
            out.append(UncertainParameter(name, value, lo, hi, u.unit))
    return tuple(out)


def grid_options(machine: Machine) -> dict:
    """The keywords the machine's grid is made with (``[grid]``'s keys and their values)."""
    params = inspect.signature(machine.grid).parameters
    return {k: p.default for k, p in params.items() if k != "box" and p.default is not inspect.Parameter.empty}


def _grid(base: Machine, table: dict, problems: list[str]) -> dict:
    allowed = grid_options(base)
    out = {}
    for key, value in table.items():
        if key not in allowed:
            problems.append(f"grid.{key} = {value!r}: the {base.name} grid takes {', '.join(allowed)}")
        elif not isinstance(value, int) or isinstance(value, bool) or value < 0:
            problems.append(f"grid.{key} = {value!r}: must be an integer >= 0")
        else:
            out[key] = value
    return out


def _vector(key: str, value, n: int, problems: list[str]) -> tuple[float, ...] | None:
    if not isinstance(value, list) or len(value) != n:
        problems.append(f"{key} = {value!r}: must be a list of {n} numbers (one per tracked output)")
        return None
    out = [_finite(f"{key}[{i + 1}]", v, problems) for i, v in enumerate(value)]
    return None if None in out else tuple(out)


def _reference(base: Machine, table: dict, problems: list[str]) -> dict:
    n = len(base.outputs)
    kinds = {f.name: getattr(base.reference, f.name) for f in dataclasses.fields(base.reference)}
    out = {}
    for key, value in table.items():
        if key not in kinds:
            problems.append(f"reference.{key} = {value!r}: the {base.name} reference takes {', '.join(kinds)}")
            continue
        if isinstance(kinds[key], tuple):
            v = _vector(f"reference.{key}", value, n, problems)
            if v is not None and key == "omega" and min(v) <= 0:
                problems.append(f"reference.omega = {list(v)!r}: a sinusoid's frequency must be > 0")
                continue
            if v is not None and key == "omega" and base.reference_omega is not None and len(set(v)) != 1:
                problems.append(
                    f"reference.omega = {list(v)!r}: the {base.name} design weights one reference frequency "
                    "(its We peak): give every channel the same"
                )
                continue
        else:
            v = _finite(f"reference.{key}", value, problems)
            if v is not None and key == "t_step" and v <= 0:
                problems.append(f"reference.t_step = {v!r}: must be > 0 (the plant starts at rest before the step)")
                continue
        if v is not None:
            out[key] = v
    return out


def _operating_point(base: Machine, table: dict, problems: list[str]) -> dict:
    out = {}
    for key, value in table.items():
        if key not in base.operating_point:
            problems.append(
                f"operating_point.{key} = {value!r}: one entry per wiring, {', '.join(base.operating_point)}"
            )
            continue
        v = _vector(f"operating_point.{key}", value, len(base.outputs), problems)
        if v is not None:
            out[key] = v
    return out


def _windows(base: Machine, data: dict, reference, problems: list[str]) -> dict:
    out = {}
    for key in WINDOWS:
        if key in data:
            v = _finite(key, data[key], problems)
            if v is not None and v <= 0:
                problems.append(f"{key} = {v!r}: must be > 0 (s)")
            elif v is not None:
                out[key] = v
    given = {k: out.get(k, getattr(base, k)) for k in WINDOWS}
    settle, quick, stop = (given[k] for k in WINDOWS)
    if all(k in out for k in WINDOWS if k in data) and not settle < quick <= stop:
        problems.append(
            f"settle = {settle!r}, quick_stop_time = {quick!r}, stop_time = {stop!r}: need "
            "settle < quick_stop_time <= stop_time (the claims' window inside both horizons)"
        )
    t_step = getattr(reference, "t_step", None)
    if t_step is not None and not t_step < settle:
        problems.append(
            f"settle = {settle!r}: must be after the step, reference.t_step = {t_step!r} (the window sees the step)"
        )
    return out


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def load(path, system: str | None = None) -> Machine:
    """The machine of the TOML file ``path``: the paper's ``MACHINES[system]`` with the file's values.

    Parameters
    ----------
    path : str or Path
        The machine file (docs/machines.md).
    system : str, optional
        The machine the command asks for (``varload design SYSTEM``): the file's ``system`` key,
        when it has one, must name the same; one of the two must be there.

    Returns
    -------
    Machine
        A new machine (``MACHINES`` is not changed) whose ``file`` names the file.

    Raises
    ------
    MachineFileError
        Every unknown key, wrong type, empty or reversed range, nominal outside its range,
        non-physical value (a mass <= 0, ...) and inconsistent window, each named with its value.
    OSError
        The file cannot be read.
    """
    path = Path(path)
    raw = path.read_bytes()
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise MachineFileError(path, [f"not TOML: {err}"]) from None
    problems = [
        f"{key} = {data[key]!r}: unknown key (the file's keys: {', '.join(TOP_LEVEL)}; tables {', '.join(TABLES)})"
        for key in data
        if key not in TOP_LEVEL + TABLES
    ]
    name = data.get("system", system)
    if "system" in data and system is not None and data["system"] != system:
        problems.append(f"system = {data['system']!r}: the command asks for {system!r}")
    if name is None or name not in MACHINES:
        problems.append(
            f"system = {name!r}: must name one of {', '.join(MACHINES)}" if name is not None else "system: missing"
        )
        raise MachineFileError(path, problems)
    if not isinstance(data.get("description", ""), str):
        problems.append(f"description = {data['description']!r}: must be a string")
    base = MACHINES[name]
    nominal = _nominal(base, _table(data, "nominal", problems), problems)
    uncertain = _uncertain(base, _table(data, "uncertain", problems), nominal, problems)
    grid = _grid(base, _table(data, "grid", problems), problems)
    reference = dataclasses.replace(base.reference, **_reference(base, _table(data, "reference", problems), problems))
    operating = {**base.operating_point, **_operating_point(base, _table(data, "operating_point", problems), problems)}
    windows = _windows(base, data, reference, problems)
    # the grid's size is checked on the file's box (the paper's while the file's has problems)
    maker = functools.partial(
        base.grid, box=uncertain if len(uncertain) == len(base.uncertain) else base.uncertain, **grid
    )
    try:
        maker()
    except ValueError as err:
        given = ", ".join(f"grid.{k} = {v!r}" for k, v in grid.items()) or "grid (the paper's size)"
        problems.append(f"{given}: {err}")
    if problems:
        raise MachineFileError(path, problems)
    machine = dataclasses.replace(
        base,
        uncertain=uncertain,
        grid=maker,
        reference=reference,
        operating_point=operating,
        nominal_values=tuple(sorted(nominal.items())),
        file=MachineFile(str(path), hashlib.sha256(raw).hexdigest(), data),
        **windows,
    )
    # the printed W1, W2 (eq 19) cover the paper's grid about the paper's p0 only: another grid,
    # p0 or operating point is covered by the fitted cover in every wiring
    mine, paper = describe(machine), describe(base)
    if any(mine[k] != paper[k] for k in COVER_INPUTS):
        machine = dataclasses.replace(machine, paper_cover=dict.fromkeys(base.paper_cover, False))
    return machine


def load_all(paths, system: str | None = None) -> dict[str, Machine]:
    """{system: machine} of the files ``paths`` (one per system).

    Raises
    ------
    MachineFileError
        A bad file (the first one's problems), or two files for one system.
    """
    out = {}
    for path in paths or ():
        m = load(path, system)
        if m.name in out:
            raise MachineFileError(
                path, [f"system = {m.name!r}: {out[m.name].file.path} is a {m.name} machine already"]
            )
        out[m.name] = m
    return out


def describe(machine: Machine) -> dict:
    """Every value the machine uses, as JSON (the paper's where a file gives none)."""
    p = machine.base()
    return {
        "system": machine.name,
        "nominal": {f.name: float(getattr(p, f.name)) for f in dataclasses.fields(p)},
        "uncertain": {u.name: [float(u.low), float(u.high)] for u in machine.uncertain},
        "grid": grid_options(machine),
        "reference": {
            f.name: list(v) if isinstance(v := getattr(machine.reference, f.name), tuple) else float(v)
            for f in dataclasses.fields(machine.reference)
        },
        "operating_point": {w: [float(v) for v in y] for w, y in machine.operating_point.items()},
        "paper_cover": dict(machine.paper_cover),  # per wiring: the printed W1, W2 (else fitted)
        **{k: float(getattr(machine, k)) for k in WINDOWS},
    }


def fingerprint(machine: Machine) -> str:
    """SHA-256 of ``describe(machine)``: equal for machines with the same values, whatever file
    (or none: the paper's) they come from."""
    return hashlib.sha256(json.dumps(describe(machine), sort_keys=True).encode()).hexdigest()


def changes(machine: Machine) -> dict[str, tuple]:
    """{dotted key: (the paper's value, the machine's)} where the machine differs from the paper's."""
    mine, paper = describe(machine), describe(MACHINES[machine.name])
    out = {}
    for key, value in mine.items():
        if isinstance(value, dict):
            out.update({f"{key}.{k}": (paper[key].get(k), v) for k, v in value.items() if paper[key].get(k) != v})
        elif paper[key] != value:
            out[key] = (paper[key], value)
    return out


def summary(machine: Machine) -> dict:
    """What a design file, ``metrics.json`` and the robustness summary record about the machine:
    its file (None: the paper's), the fingerprint, every value used and what differs from the paper."""
    return {
        "file": None if machine.file is None else {"path": machine.file.path, "sha256": machine.file.sha256},
        "description": None if machine.file is None else machine.file.given.get("description"),
        "fingerprint": fingerprint(machine),
        "values": describe(machine),
        "differs_from_paper": {k: {"paper": a, "machine": b} for k, (a, b) in changes(machine).items()},
    }
