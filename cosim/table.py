"""A batch's parameter table: read, checked against the system's variables, made into runs.

A table has one run per row and one column per variable to set: ``unit.variable`` for an SSP
system, ``variable`` for one FMU; an optional ``key`` column names the runs (default ``run0000``,
``run0001``, ...). It comes as a CSV file, a pandas DataFrame, a ``{column: values}`` dict, a list
of row dicts, or a sampling spec (a TOML / YAML file or a dict)::

    method = "sobol"        # sobol | lhs | grid | random
    n = 64                  # runs (grid: points per variable)
    seed = 0
    [variables]             # variable -> [min, max] (or {min = .., max = ..})
    "plant.m" = [0.5, 3.0]
    [fixed]                 # optional: the same value in every run
    "plant.mu" = 0.1

Everything is checked before any run starts, and every problem is reported at once in one
``TableError``: a column that names no variable, a variable that cannot be set (an output, a
calculated parameter, a constant, a connected input), a value that is not a number (or not an
integer / Boolean where the variable is one), a duplicate or unsafe key, a range with min > max.
"""

from __future__ import annotations

import difflib
import functools
import math
import re
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

RESERVED = ("key", "status", "message", "seconds", "file")  # the result table's own columns
_KEY = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_REAL = {"Real", "Float64", "Float32"}
_INTEGER = {"Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"}
_SPEC_KEYS = {"method", "n", "seed", "variables", "fixed"}


class TableError(ValueError):
    """A parameter table or sampling spec that cannot run; the message lists every problem."""

    def __init__(self, source: str, problems: list[str]):
        self.problems = problems
        super().__init__(f"{source}: {len(problems)} problem(s): " + "; ".join(problems))


@dataclass(frozen=True)
class Variable:
    """A variable of the system, as a table column may name it."""

    unit: str
    name: str
    type: str
    causality: str
    variability: str
    fed_by: str | None = None  # "unit.output" feeding this input in the SSP

    def why_not_settable(self) -> str | None:
        """None if a table may set it, else the reason."""
        if self.fed_by is not None:
            return f"an input fed by {self.fed_by} (the connection overwrites it)"
        if self.variability == "constant":
            return "a constant"
        if self.causality == "structuralParameter":
            return "a structural parameter (set only in configuration mode)"
        if self.causality not in ("parameter", "input"):
            return (
                f"a{'n' if self.causality[0] in 'aeiou' else ''} {self.causality} (only parameters and inputs are set)"
            )
        if not (self.type in _REAL or self.type in _INTEGER or self.type == "Boolean"):
            return f"of type {self.type} (a table sets numbers and Booleans)"
        return None


@dataclass(frozen=True)
class SystemVariables:
    """The variables of an .ssp (every unit's) or of one .fmu, read without instantiating."""

    path: Path
    single: str | None  # the unit's name for one FMU (columns are then plain variable names)
    variables: dict  # column -> Variable
    outputs: tuple  # recordable columns: every output
    stop_time: float | None
    step_size: float | None
    python_units: bool = False  # a unit runs Python in its host (pythonfmu: resources/slavemodule.txt)

    def column(self, unit: str, name: str) -> str:
        return name if self.single else f"{unit}.{name}"


def system_variables(path) -> SystemVariables:
    """Read the variables of the system at ``path`` (an .ssp or one co-simulation .fmu).

    Read once per file in a process: a file of the same path, inode, size and modification time
    is not read again (a notebook's batches on one system; reading costs tens of ms).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Not an .ssp or .fmu, or an archive the master cannot read.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix not in (".ssp", ".fmu"):
        raise ValueError(f"{path.name}: a system is an .ssp or one .fmu")
    stat = path.stat()
    return _read_variables(path, (stat.st_ino, stat.st_size, stat.st_mtime_ns))


@functools.lru_cache(maxsize=16)
def _read_variables(path: Path, identity: tuple) -> SystemVariables:
    """``system_variables`` of the file whose (inode, size, modification time) is ``identity``
    (with the path, the cache key)."""
    from fmpy import read_model_description

    from .archive import safe_extract
    from .ssp import read_system, single_system

    suffix = path.suffix.lower()
    with tempfile.TemporaryDirectory(prefix="varload_vars_") as folder:
        if suffix == ".fmu":
            desc = single_system(path)
        else:
            safe_extract(path, folder)
            try:
                desc = read_system(path, Path(folder))
            except (ValueError, FileNotFoundError):
                raise
            except Exception as err:  # fmpy's reader raises plain Exception (schema, XML syntax)
                raise ValueError(f"{path}: {err}") from None
        fed = {(dst, inp): f"{src}.{out}" for src, out, dst, inp in desc.connections}
        single = next(iter(desc.components)) if suffix == ".fmu" else None
        variables, outputs, python_units = {}, [], False
        for unit, fmu in desc.components.items():
            with zipfile.ZipFile(fmu) as z:
                python_units |= "resources/slavemodule.txt" in z.namelist()
            for v in read_model_description(str(fmu)).modelVariables:
                column = v.name if single else f"{unit}.{v.name}"
                variables[column] = Variable(
                    unit, v.name, v.type, v.causality, v.variability or "", fed.get((unit, v.name))
                )
                if v.causality == "output":
                    outputs.append(column)
    return SystemVariables(path, single, variables, tuple(outputs), desc.stop_time, desc.step_size, python_units)


@dataclass(frozen=True)
class Table:
    """Checked runs: their keys, the columns set and one row of typed values per run."""

    keys: tuple
    columns: tuple
    rows: tuple  # one tuple of values per run, in the order of ``columns``
    variables: tuple  # the Variable of each column

    def overrides(self, i: int) -> dict:
        """Run i's ``{unit: {variable: value}}``."""
        out: dict = {}
        for var, value in zip(self.variables, self.rows[i]):
            out.setdefault(var.unit, {})[var.name] = value
        return out

    def as_dict(self, i: int) -> dict:
        return dict(zip(self.columns, self.rows[i]))


def read_table(parameters, system: SystemVariables, source: str | None = None) -> Table:
    """The runs ``parameters`` describes, checked against ``system``.

    Parameters
    ----------
    parameters : path, pandas.DataFrame, dict or list of dict
        A CSV file (one run per row), a TOML / YAML sampling spec, a DataFrame, a
        ``{column: values}`` dict, a sampling spec as a dict, or a list of row dicts.
    system : SystemVariables
        What the columns may name.
    source : str, optional
        How messages name the table (default: the file name, or "parameters").

    Returns
    -------
    Table

    Raises
    ------
    TableError
        Every problem of the table at once.
    FileNotFoundError
        A table file that does not exist.

    Examples
    --------
    >>> from varload.cosim.table import SystemVariables, Variable, read_table
    >>> sv = SystemVariables(None, "M", {"m": Variable("M", "m", "Real", "parameter", "fixed")}, (), 1.0, 0.1)
    >>> t = read_table({"m": [1, 2.5]}, sv)
    >>> t.keys, t.rows
    (('run0000', 'run0001'), ((1.0,), (2.5,)))
    >>> read_table({"m": ["heavy"], "mass": [1]}, sv)
    Traceback (most recent call last):
    ...
    varload.cosim.table.TableError: parameters: 2 problem(s): column 'mass' names no variable of M; row 0 (key run0000), column 'm': 'heavy' is not a number
    """
    header, rows, source = _raw(parameters, system, source)
    return _check(header, rows, system, source)


def _raw(parameters, system: SystemVariables, source: str | None) -> tuple[list[str], list[list], str]:
    """(header, rows of raw cells, source name) from any accepted form."""
    import pandas as pd

    if isinstance(parameters, (str, Path)):
        path = Path(parameters)
        source = source or path.name
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such parameter table")
        suffix = path.suffix.lower()
        if suffix == ".csv":
            frame = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
            return [str(c).strip() for c in frame.columns], frame.values.tolist(), source
        if suffix == ".toml":
            import tomllib

            try:
                spec = tomllib.loads(path.read_text())
            except tomllib.TOMLDecodeError as err:
                raise TableError(source, [f"not valid TOML: {err}"]) from None
            return _sampled(spec, system, source)
        if suffix in (".yaml", ".yml"):
            import yaml

            try:
                spec = yaml.safe_load(path.read_text())
            except yaml.YAMLError as err:
                raise TableError(source, [f"not valid YAML: {err}"]) from None
            if not isinstance(spec, dict):
                raise TableError(source, ["a sampling spec is a mapping (method, n, seed, variables)"])
            return _sampled(spec, system, source)
        raise TableError(
            source, [f"a table is a .csv file or a .toml / .yaml sampling spec, not {suffix or 'no suffix'}"]
        )
    source = source or "parameters"
    if isinstance(parameters, pd.DataFrame):
        return [str(c) for c in parameters.columns], parameters.values.tolist(), source
    if isinstance(parameters, dict):
        if "variables" in parameters:
            return _sampled(parameters, system, source)
        frame = pd.DataFrame({k: v if isinstance(v, (list, tuple)) else [v] for k, v in parameters.items()})
        return [str(c) for c in frame.columns], frame.values.tolist(), source
    if isinstance(parameters, list) and all(isinstance(r, dict) for r in parameters):
        frame = pd.DataFrame(parameters)
        return [str(c) for c in frame.columns], frame.where(frame.notna(), "").values.tolist(), source
    raise TypeError(f"parameters: a path, DataFrame, dict or list of dicts, not {type(parameters).__name__}")


def _sampled(spec: dict, system: SystemVariables, source: str) -> tuple[list[str], list[list], str]:
    """(header, rows) of a sampling spec, its ranges and settings checked."""
    from .sampling import METHODS, sample_box

    problems = [f"unknown key {k!r} (a spec has {', '.join(sorted(_SPEC_KEYS))})" for k in spec if k not in _SPEC_KEYS]
    method, n, seed = spec.get("method", "sobol"), spec.get("n"), spec.get("seed", 0)
    if method not in METHODS:
        problems.append(f"method {method!r}: expected one of {', '.join(METHODS)}")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        problems.append(f"n = {n!r}: give the number of runs, an integer >= 1")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        problems.append(f"seed = {seed!r}: an integer >= 0")
    ranges = spec.get("variables")
    if not isinstance(ranges, dict) or not ranges:
        problems.append("variables: give at least one variable -> [min, max]")
        ranges = {}
    lo, hi = [], []
    for name, r in ranges.items():
        if isinstance(r, dict) and set(r) == {"min", "max"}:
            r = [r["min"], r["max"]]
        if not (isinstance(r, (list, tuple)) and len(r) == 2 and all(_is_number(x) for x in r)):
            problems.append(f"variables.{name} = {r!r}: expected [min, max] of two numbers")
            lo.append(0.0), hi.append(0.0)
            continue
        if float(r[0]) > float(r[1]):
            problems.append(f"variables.{name}: min {r[0]} > max {r[1]}")
        lo.append(float(r[0])), hi.append(float(r[1]))
    fixed = spec.get("fixed", {})
    if not isinstance(fixed, dict):
        problems.append("fixed: a mapping variable -> value")
        fixed = {}
    if problems:
        raise TableError(source, problems)
    points = sample_box(lo, hi, n, method, seed)
    header = list(ranges) + list(fixed)
    return header, [list(p) + list(fixed.values()) for p in points.tolist()], source


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _check(header: list[str], rows: list[list], system: SystemVariables, source: str) -> Table:
    problems: list[str] = []
    what = system.single or (system.path.name if system.path else "the system")
    if len(set(header)) != len(header):
        problems.append(f"columns named twice: {sorted({c for c in header if header.count(c) > 1})}")
    key_at = header.index("key") if "key" in header else None
    columns, variables = [], []
    for c in header:
        if c == "key":
            continue
        var = system.variables.get(c)
        if c in RESERVED:
            problems.append(f"column {c!r} is a column of the result table (key, status, message, seconds, file)")
        elif var is None:
            near = difflib.get_close_matches(c, list(system.variables), n=1)
            problems.append(
                f"column {c!r} names no variable of {what}" + (f" (did you mean {near[0]!r}?)" if near else "")
            )
        elif (why := var.why_not_settable()) is not None:
            problems.append(f"column {c!r} cannot be set: it is {why}")
        columns.append(c)
        variables.append(var)
    if not rows:
        problems.append("no rows: a table needs at least one run")
    width = max(4, len(str(len(rows) - 1)))
    keys = [str(r[key_at]).strip() if key_at is not None else f"run{i:0{width}d}" for i, r in enumerate(rows)]
    seen: dict[str, int] = {}
    for i, k in enumerate(keys):
        if not _KEY.match(k) or k.endswith(".failed"):
            problems.append(f"row {i}: key {k!r} is not a file name (letters, digits, . _ - and not ending in .failed)")
        if k in seen:
            problems.append(f"row {i}: key {k!r} is already row {seen[k]}'s")
        seen.setdefault(k, i)
    typed = []
    for i, r in enumerate(rows):
        values = []
        for c, var, cell in zip(columns, variables, (x for j, x in enumerate(r) if j != key_at)):
            value, error = _value(cell, var)
            if error:
                problems.append(f"row {i} (key {keys[i]}), column {c!r}: {error}")
            values.append(value)
        typed.append(tuple(values))
    if problems:
        raise TableError(source, problems)
    return Table(tuple(keys), tuple(columns), tuple(typed), tuple(variables))


def _value(cell, var: Variable | None):
    """(value, None) or (None, why): ``cell`` as the variable's type."""
    text = cell.strip() if isinstance(cell, str) else cell
    if text == "" or text is None or (isinstance(text, float) and math.isnan(text)):
        return None, "empty (give a value, or leave the column out)"
    kind = var.type if var is not None else "Real"
    if kind == "Boolean":
        low = str(text).lower()
        if low in ("true", "1", "1.0"):
            return True, None
        if low in ("false", "0", "0.0"):
            return False, None
        return None, f"{cell!r} is not a Boolean (true/false/1/0)"
    try:
        number = float(text)
    except (TypeError, ValueError):
        return None, f"{cell!r} is not a number"
    if not math.isfinite(number):
        return None, f"{cell!r} is not a finite number"
    if kind in _INTEGER:
        if number != int(number):
            return None, f"{cell!r} is not an integer ({var.name} is {kind})"
        return int(number), None
    return number, None
