"""Build every unit as an FMI 2.0 co-simulation FMU with pythonfmu (``varload build``).

Each FMU's resources hold a small entry module (``ENTRY``, below), the ``plants``,
``controllers`` and ``fmus`` packages it wraps (the same code the monolithic loop runs), a
``requirements.txt`` for the importing machine and, for the sized units, ``unit_config.json``;
``documentation/index.html`` describes the unit (``fmus.documentation``). A machine file's
machine (``machines.file``) gives its plant and feedback a ``unit_config.json`` too: their
parameters' start values (p0) and the plant's start; the paper's machine builds them without.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy
from pythonfmu import FmuBuilder

import varload
from varload import controllers, machines, plants
from varload.controllers.reference import crane_sinusoid
from varload.machines import MACHINES

from .base import slave_class

HERE = Path(__file__).resolve().parent
SHIM_SOURCE = HERE / "shim" / "status_shim.c"
LIFECYCLE_DIR = HERE / "native" / "runtime"  # vl_lifecycle.h, shared by the shim and the native units
INNER_NAME = "varload-pythonfmu-export.so"  # the name status_shim.c loads
# what a pythonfmu unit carries in resources/varload/: the namespace and the packages its slave imports
PACKAGES = [Path(plants.__file__).parent, Path(machines.__file__).parent, Path(controllers.__file__).parent, HERE]
NAMESPACE_INIT = Path(varload.__file__)


def stage_packages(folder: Path) -> Path:
    """``folder/varload`` holding PACKAGES (without caches) under the varload namespace, as the
    unit imports them (``varload.fmus...``)."""
    stage = folder / "varload"
    stage.mkdir()
    shutil.copy2(NAMESPACE_INIT, stage / "__init__.py")
    for package in PACKAGES:
        shutil.copytree(package, stage / package.name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return stage


# pythonfmu 0.7's fmi2Instantiate compiles and runs the slave module's file again in the
# module's namespace and then drops a reference to that namespace it never took (measured:
# the dict's refcount falls one behind its referrers per instance). Run on the full module
# that re-creates every class and function per instance (~60 kB leaked each) and only those
# leaked functions keep the namespace alive; an entry module that only imports the class
# makes nothing new and gives the reference back.
ENTRY = '''"""Entry module of the {model} FMU, written by fmus/build.py (see ENTRY there)."""
import ctypes as _ctypes
_ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))  # pythonfmu 0.7 releases one per run
from varload.fmus.{module} import {cls}
'''

CHANNEL_UNITS = {name: list(m.output_units) for name, m in MACHINES.items()}  # per tracked output


@dataclass(frozen=True)
class UnitSpec:
    """One FMU to build: its slave module, file name and (for sized units) its configuration."""

    model_name: str
    script: str
    config: dict | None = field(default=None)


def _scara_reference(scara) -> UnitSpec:
    from varload.controllers.scara import ScaraFeedback

    scara_fb = ScaraFeedback()  # kind 3 assumes the feedback's default lambda
    return UnitSpec(
        "ScaraReference",
        "varload_reference.py",
        {
            "model_name": "ScaraReference",
            "system": "SCARA",
            "order": scara.reference_order,
            "kind": scara.reference_kind[None],
            "amplitude": list(scara.reference.amplitude),
            "t_step": scara.reference.t_step,
            "omega_m": scara.model.omega_m,
            "xi_m": scara.model.xi_m,
            "lambda": [[l2, l1] for l1, l2 in zip(scara_fb.lambda1.tolist(), scara_fb.lambda2.tolist())],
            "units": CHANNEL_UNITS["scara"],
        },
    )


def _crane_reference(crane) -> UnitSpec:
    from varload.controllers.crane import CraneFeedback

    sine = crane_sinusoid(declared=crane.reference)
    crane_fb = CraneFeedback()  # kind 3 assumes the feedback's default lambda
    return UnitSpec(
        "CraneReference",
        "varload_reference.py",
        {
            "model_name": "CraneReference",
            "system": "crane",
            "order": crane.reference_order,
            "kind": crane.reference_kind[None],
            "amplitude": sine.amplitude.tolist(),
            "offset": sine.offset.tolist(),
            "omega": sine.omega.tolist(),
            "phase": sine.phase.tolist(),
            "t_step": 0.0,
            "omega_m": crane.model.omega_m,
            "xi_m": crane.model.xi_m,
            "lambda": [crane_fb.lambda_x.tolist(), crane_fb.lambda_z.tolist()],
            "units": CHANNEL_UNITS["crane"],
        },
    )


REFERENCES = {"scara": _scara_reference, "crane": _crane_reference}  # machine -> its Reference unit


def reference_configs(machines: dict | None = None) -> list[UnitSpec]:
    """The Reference unit of each machine of ``machines`` (default ``MACHINES``), its reference's values."""
    return [REFERENCES[name](m) for name, m in (MACHINES if machines is None else machines).items()]


def _values(machine) -> dict:
    """What a plant and feedback of ``machine`` take at build time (fmus.config.machine_values)."""
    p = machine.base()
    return {
        "parameters": {f.name: float(getattr(p, f.name)) for f in dataclasses.fields(p)},
        "y0": [float(v) for v in machine.start_output()],
    }


def machine_units(machines: dict | None = None) -> list[UnitSpec]:
    """The plant and feedback of each machine of ``machines`` (default ``MACHINES``): the
    paper's units (``FIXED_UNITS``), or, where a machine file changes their start values
    (nominal parameters, the plant's start), the same units configured with the file's."""
    specs = []
    for name, m in (MACHINES if machines is None else machines).items():
        values = _values(m)
        config = None
        if values != _values(MACHINES[name]):  # the paper's values: the paper's units, byte for byte
            source = {"path": m.file.path, "sha256": m.file.sha256} if m.file is not None else None
            config = {**values, "machine": source}
        for role in ("Plant", "Feedback"):
            spec = next(s for s in FIXED_UNITS if s.model_name == f"{m.stem}{role}")
            specs.append(
                spec if config is None else dataclasses.replace(spec, config={"model_name": spec.model_name, **config})
            )
    return specs


def prefilter_spec(design: dict) -> UnitSpec:
    """The PreFilter unit of a design file (``{"system": ..., "K": {"A", "B", "C", "D"}}``)."""
    system = design["system"]
    if system not in CHANNEL_UNITS:
        raise ValueError(f"design system {system!r}: expected one of {sorted(CHANNEL_UNITS)}")
    K = design.get("K")
    if not isinstance(K, dict) or set("ABCD") - set(K):
        raise ValueError(f"{system} design: K needs the matrices A, B, C, D")
    p = len(CHANNEL_UNITS[system])
    try:
        A, B, C, D = (np.atleast_2d(np.asarray(K[k], dtype=float)) for k in "ABCD")
    except (TypeError, ValueError) as err:
        raise ValueError(f"{system} design: K is not numeric: {err}") from None
    n = A.shape[0] if A.size else 0
    expected = {"A": (n, n), "B": (n, p), "C": (p, n), "D": (p, p)}
    for key, mat in zip("ABCD", (A, B, C, D)):
        if mat.size and mat.shape != expected[key] or (not mat.size and n and key != "D"):
            raise ValueError(
                f"{system} design: K.{key} has shape {mat.shape}, expected {expected[key]} ({p} channels, {n} states)"
            )
        if not np.all(np.isfinite(mat)):
            raise ValueError(f"{system} design: K.{key} has non-finite entries")
    name = f"{system.capitalize()}PreFilter"
    cfg = {
        "model_name": name,
        "system": system,
        "units": CHANNEL_UNITS[system],
        "additive": bool(design.get("additive", False)),
    }
    for key, mat in zip("ABCD", (A, B, C, D)):
        cfg[key] = mat.tolist()
    return UnitSpec(name, "varload_prefilter.py", cfg)


FIXED_UNITS = [
    UnitSpec("ScaraPlant", "varload_scara_plant.py"),
    UnitSpec("ScaraFeedback", "varload_scara_feedback.py"),
    UnitSpec("CranePlant", "varload_crane_plant.py"),
    UnitSpec("CraneFeedback", "varload_crane_feedback.py"),
]


class BuildError(RuntimeError):
    """The FMUs cannot be built on this machine (message says what is missing)."""


def compile_shim(dest: Path) -> Path:
    """Compile fmus/shim/status_shim.c into ``dest`` (a C compiler is needed at build time)."""
    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise BuildError(
            "no C compiler (cc/gcc) on PATH: it builds the FMUs' status shim "
            "(apt-get install -y gcc), or pass --no-shim to ship pythonfmu's binary as it is"
        )
    headers = Path(fmpy.__file__).parent / "c-code"
    # the state machine's table: the native runtime's own header (fmus/native/runtime/vl_lifecycle.h)
    cmd = [
        cc,
        "-shared",
        "-fPIC",
        "-O2",
        "-Wall",
        f"-I{headers}",
        f"-I{LIFECYCLE_DIR}",
        "-o",
        str(dest),
        str(SHIM_SOURCE),
        "-ldl",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise BuildError(f"compiling the status shim failed: {' '.join(cmd)}\n{done.stderr}")
    return dest


def install_shim(fmu: Path, model_identifier: str, shim: Path) -> None:
    """Make the shim the FMU's linux64 entry point, pythonfmu's library the one it loads."""
    entry = f"binaries/linux64/{model_identifier}.so"
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == entry:
                dst.writestr(f"binaries/linux64/{INNER_NAME}", data)
                data = shim.read_bytes()
            dst.writestr(item, data)
    tmp.replace(fmu)


def write_entry(spec: UnitSpec, folder: Path) -> Path:
    """The entry module pythonfmu loads for ``spec`` (``ENTRY``)."""
    cls = slave_class(spec.script)
    entry = folder / f"entry_{spec.model_name}.py"
    entry.write_text(ENTRY.format(model=spec.model_name, module=Path(spec.script).stem, cls=cls.__name__))
    return entry


def build_unit(spec: UnitSpec, out_dir: Path, shim: Path | None = None) -> Path:
    """Write ``out_dir/<model_name>.fmu`` (with the status shim if given) and return its path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="varload_build_") as tmp:
        (Path(tmp) / "entry").mkdir()
        entry = write_entry(spec, Path(tmp) / "entry")  # its own folder: pythonfmu puts it on sys.path
        extra = []
        req = Path(tmp) / "requirements.txt"
        req.write_text(f"numpy>={np.__version__}\nscipy>={scipy.__version__}\n")
        extra.append(req)
        if spec.config is not None:
            cfg = Path(tmp) / "unit_config.json"
            cfg.write_text(json.dumps(spec.config, indent=1))
            extra.append(cfg)
        try:
            fmu = Path(
                FmuBuilder.build_FMU(
                    entry, dest=out_dir / f"{spec.model_name}.fmu", project_files=[stage_packages(Path(tmp)), *extra]
                )
            )
        finally:  # the builder leaves the entry's folder on sys.path and the module imported
            sys.path[:] = [p for p in sys.path if p != str(entry.parent)]
            sys.modules.pop(entry.stem, None)
    if shim is not None:
        install_shim(fmu, spec.model_name, shim)
    add_documentation(fmu)
    return fmu


def add_documentation(fmu: Path) -> None:
    """Write ``documentation/index.html`` into ``fmu``, generated from its modelDescription."""
    from .documentation import index_html

    with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as z:
        page = index_html(ET.fromstring(z.read("modelDescription.xml")))
        z.writestr("documentation/index.html", page)


def design_specs(designs) -> list[UnitSpec]:
    """One PreFilter unit per design file (the file named in a bad one's error)."""
    specs = []
    for path in designs:
        try:
            specs.append(prefilter_spec(json.loads(Path(path).read_text())))
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{path}: {err}") from None
    return specs


def build_all(
    out_dir: Path,
    designs: list[Path] = (),
    *,
    use_shim: bool = True,
    native_dir: Path | None = None,
    fmi3_dir: Path | None = None,
    prefilters_only: bool = False,
    machines: dict | None = None,
) -> list[Path]:
    """Build the fixed units, both references and one PreFilter per design file.

    Parameters
    ----------
    out_dir : Path
        Folder of the pythonfmu units.
    designs : list of Path
        Pre-filter design files (one PreFilter unit each).
    use_shim : bool
        Put the status shim in front of pythonfmu's binary.
    native_dir : Path, optional
        Also build the native twin of every unit there (``fmus.native``).
    fmi3_dir : Path, optional
        Also write each native unit as FMI 3.0 there (needs ``native_dir``).
    prefilters_only : bool
        Build only the PreFilter units of ``designs`` (the other units exist already).
    machines : dict, optional
        {system: Machine} whose plant, feedback and reference units to build (default
        ``MACHINES``, the paper's; a machine file's machine gives its own start values).

    Returns
    -------
    list of Path
        The FMUs written (the pythonfmu ones, then the native ones).
    """
    specs = (machine_units(machines) + reference_configs(machines) if not prefilters_only else []) + design_specs(
        designs
    )
    with tempfile.TemporaryDirectory(prefix="varload_shim_") as tmp:
        shim = compile_shim(Path(tmp) / "shim.so") if use_shim else None
        built = [build_unit(s, out_dir, shim) for s in specs]
    if fmi3_dir is not None and native_dir is None:
        raise ValueError("fmi3_dir needs native_dir: the FMI 3.0 units are made from the native ones")
    if native_dir is not None:
        native = native_twins(built, Path(native_dir))
        built += native
        if fmi3_dir is not None:
            from .native.fmi3 import to_fmi3

            built += [to_fmi3(fmu, Path(fmi3_dir)) for fmu in native]
    return built


def unit_module(model_name: str) -> str:
    """The slave module in fmus/ of a unit (``"ScaraPreFilter"`` -> ``"varload_prefilter"``)."""
    for spec in FIXED_UNITS + reference_configs():
        if spec.model_name == model_name:
            return Path(spec.script).stem
    if model_name.endswith("PreFilter"):
        return "varload_prefilter"
    raise BuildError(f"{model_name!r} is not a varload unit")


def native_twins(python_fmus: list[Path], native_dir: Path, workers: int | None = None) -> list[Path]:
    """The native FMU of each pythonfmu unit in ``python_fmus``, written to ``native_dir``
    (``workers`` processes, default one per core: tracing and cc take seconds per unit)."""
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    from .native.fmi2 import build_native, from_cache

    jobs = [(fmu, unit_module(fmu.stem), Path(native_dir)) for fmu in python_fmus]
    done = {job[0]: from_cache(*job) for job in jobs}  # a cached unit is a copy: no process, no sympy
    todo = [job for job in jobs if done[job[0]] is None]
    workers = workers or min(len(todo), os.cpu_count() or 1)
    if workers <= 1:
        done.update({job[0]: build_native(*job) for job in todo})
    else:
        # forkserver: a fresh single-threaded parent for the workers (the caller may run threads)
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(
            ["varload.fmus.native.fmi2", "varload.fmus.native.trace", "varload.fmus.native.codegen"]
        )
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            done.update(zip((job[0] for job in todo), pool.map(build_native, *zip(*todo))))
    return [done[job[0]] for job in jobs]
