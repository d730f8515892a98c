"""Our SSP systems in ecos (ecospy): in our process, and out of it -- the ecos command line
(FMUs loaded in the ecos process) and proxyfmu (every FMU in its own process).

ecos's fixed-step algorithm is Jacobi like libcosim's, and it advances time by repeated
addition (t += h): at h = 10 ms its 100th step starts at 0.99999999999999 s, so the SCARA
reference's step at t = 1 s comes one step late. The comparisons therefore use h = 2^-7 s,
for which that sum is exact. Out of our process the FMUs need libpython preloaded and
PYTHONPATH set (``python_host_env``); the ecos CSV has 6 decimals, hence 1e-6 there.
"""

import csv
import os
import stat
import subprocess
from pathlib import Path

import numpy as np
import pytest

from varload.controllers.closed_loop import crane_loop, scara_loop
from varload.cosim.master import Master
from varload.study.systems import SYSTEMS, vertex_parameters

from .conftest import non_python_host_env, require_host, variant
from .test_libcosim import CONTINUOUS_TOL, OUTPUTS, POINTS

pytestmark = [
    pytest.mark.slow,  # third-party host ecos, in and out of process
    pytest.mark.xdist_group("ecos"),
]  # one xdist worker: no two proxyfmu servers pick local ports at once

H = 2.0**-7  # exact under repeated addition
# ecos applies an SSP's ParameterBindings only when their parameter set is named (the name
# of every .ssv varload writes); without it the pre-filter loops run in the wrong wiring
PARAMETER_SET = "varload"


@pytest.fixture(autouse=True)
def _ecos_tmpdir(tmp_path_factory, monkeypatch):
    """ecos unpacks every .ssp into $TMPDIR/ecos_ssp_* and leaves it there: point TMPDIR (in this
    process and the hosts started from it) into pytest's own temporary tree."""
    monkeypatch.setenv("TMPDIR", str(tmp_path_factory.mktemp("ecos_tmp")))


def ecos_binaries() -> Path:
    """ecospy's bundled ``ecos`` and ``proxyfmu``; the wheel ships them without the run bit."""
    ecospy = require_host("ecos", "ecospy")
    folder = Path(ecospy.__file__).parent / "binaries"
    for name in ("ecos", "proxyfmu"):
        exe = folder / name
        if not os.access(exe, os.X_OK):
            exe.chmod(exe.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return folder


def python_host_env(with_python: bool = True) -> dict:
    """``non_python_host_env`` with ecos's binaries on PATH (proxyfmu)."""
    return non_python_host_env(with_python, path_prefix=str(ecos_binaries()))


def n_steps(name: str) -> int:
    return int(round(SYSTEMS[name].stop_time / H))


def master_jacobi(ssp, overrides, columns, steps) -> np.ndarray:
    with Master(ssp, overrides, record=columns) as m:
        res = m.run(steps * H, H, order="jacobi")
    return np.column_stack([res[c] for c in columns])


def run_ecospy(ssp, values, columns, steps) -> np.ndarray:
    """``values``: every parameter to set before init (``parameter_set`` would apply the SSP's
    own set after them, overwriting a vertex's values)."""
    ecospy = require_host("ecos", "ecospy")
    ecospy.EcosLib.set_log_level("err")
    rows = []
    with ecospy.EcosSimulation(ssp_path=str(ssp), step_size=H) as sim:
        for unit, pairs in values.items():
            for var, value in pairs.items():
                setter = (
                    sim.set_bool
                    if isinstance(value, bool)
                    else (sim.set_integer if isinstance(value, int) else sim.set_real)
                )
                setter(f"{unit}::{var}", value)
        sim.init()
        ids = [c.replace(".", "::", 1) for c in columns]
        rows.append([sim.get_real(i) for i in ids])
        for _ in range(steps):
            sim.step()
            rows.append([sim.get_real(i) for i in ids])
        assert sim.get_time() == steps * H
        sim.terminate()
    return np.array(rows)


@pytest.mark.parametrize("name", sorted(SYSTEMS))
@pytest.mark.parametrize("vertex", [0, 1])
def test_ecos_in_process_equals_master_in_jacobi_order(ssp_dir, name, vertex):
    system = "scara" if name.startswith("scara") else "crane"
    p = POINTS[system][vertex]
    overrides = vertex_parameters(name, p)
    columns = [f"plant.{o}" for o in OUTPUTS[system]]
    steps = n_steps(name)
    values = {
        u: {**SYSTEMS[name].parameters.get(u, {}), **overrides.get(u, {})}
        for u in {*SYSTEMS[name].parameters, *overrides}
    }
    theirs = run_ecospy(ssp_dir / f"{name}.ssp", values, columns, steps)
    ours = master_jacobi(ssp_dir / f"{name}.ssp", overrides, columns, steps)
    assert theirs.shape == ours.shape
    assert np.abs(ours - theirs).max() < 1e-9
    if "prefilter" not in name:  # the monolithic continuous loop, same vertex
        loop = scara_loop(p) if system == "scara" else crane_loop(p)
        cont = loop.simulate(steps * H, H).y
        assert np.abs(theirs - cont).max() < CONTINUOUS_TOL[system]


def read_ecos_csv(path: Path, columns) -> np.ndarray:
    with open(path, newline="") as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    header = [h.strip() for h in rows[0]]
    idx = [header.index(c.replace(".", "::", 1) + "[REAL]") for c in columns]
    return np.array([[float(r[i]) for i in idx] for r in rows[1:] if r])


def csv_config(path: Path, columns) -> Path:
    """An ecos CsvConfig logging only ``columns`` (its full-log header is out of order when a
    unit has Integer or Boolean variables)."""
    units: dict[str, list[str]] = {}
    for c in columns:
        unit, var = c.split(".", 1)
        units.setdefault(unit, []).append(var)
    body = "".join(
        f'<ecos:component name="{u}">' + "".join(f'<ecos:variable name="{v}"/>' for v in vs) + "</ecos:component>"
        for u, vs in units.items()
    )
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<ecos:CsvConfig xmlns:ecos='
        '"http://github.com/Ecos-platform/libecos/resources/schema/CsvConfig">'
        f"<ecos:components>{body}</ecos:components></ecos:CsvConfig>\n"
    )
    return path


def run_ecos_cli(ssp: Path, workdir: Path, steps: int, env: dict, columns) -> subprocess.CompletedProcess:
    workdir.mkdir(parents=True, exist_ok=True)
    config = csv_config(workdir / "csv_config.xml", columns)
    return subprocess.run(
        [
            str(ecos_binaries() / "ecos"),
            "simulate",
            "--path",
            str(ssp),
            "--stepSize",
            repr(H),
            "--stopTime",
            repr(steps * H),
            "--parameterSet",
            PARAMETER_SET,
            "--csvConfig",
            str(config),
            "--noParallel",
            "-l",
            "warn",
        ],
        cwd=workdir,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


OUT_OF_PROCESS = [
    (name, vertex, proxy)
    for name in sorted(SYSTEMS)
    for vertex in (0, 1)
    for proxy in (False, True)
    if proxy or vertex == 0
]  # proxyfmu at both points, the plain CLI at the nominal one


@pytest.mark.parametrize(
    "name, vertex, proxy", OUT_OF_PROCESS, ids=[f"{n}-{v}-{'proxyfmu' if p else 'cli'}" for n, v, p in OUT_OF_PROCESS]
)
def test_ecos_out_of_process_equals_master(ssp_dir, tmp_path, name, vertex, proxy):
    """The ecos executable is a non-Python host; with proxyfmu every FMU runs in a process of
    its own. A vertex goes in as the plant's parameter set (the CLI has no per-run overrides)."""
    system = "scara" if name.startswith("scara") else "crane"
    overrides = vertex_parameters(name, POINTS[system][vertex])
    values = {"plant": {**SYSTEMS[name].parameters["plant"], **overrides["plant"]}}
    ssp = variant(ssp_dir / f"{name}.ssp", tmp_path / f"{name}_{vertex}.ssp", proxy=proxy, values=values)
    steps = n_steps(name) // 4  # the first quarter: every transient of the reference
    columns = [f"plant.{o}" for o in OUTPUTS[system]]
    done = run_ecos_cli(ssp, tmp_path / "run", steps, python_host_env(), columns)
    assert done.returncode == 0, f"ecos failed ({done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    theirs = read_ecos_csv(tmp_path / "run" / f"{ssp.stem}.csv", columns)
    ours = master_jacobi(ssp_dir / f"{name}.ssp", overrides, columns, steps)
    assert theirs.shape == ours.shape
    assert np.abs(ours - theirs).max() < 1e-6  # ecos writes 6 decimals


def test_without_libpython_the_non_python_host_is_told_what_is_missing(ssp_dir, tmp_path):
    env = python_host_env(with_python=False)
    done = subprocess.run(
        [
            str(ecos_binaries() / "ecos"),
            "simulate",
            "--path",
            str(ssp_dir / "scara_nominal.ssp"),
            "--stepSize",
            repr(H),
            "--stopTime",
            "0.1",
            "-l",
            "debug",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    text = done.stdout + done.stderr
    assert "undefined symbol: _Py" in text and "LD_PRELOAD=<libpython3.x.so>" in text, text[-3000:]
    assert done.returncode != -11, "the host crashed instead of failing (segmentation fault)"


NATIVE_OUT_OF_PROCESS = [(name, proxy) for name in sorted(SYSTEMS) for proxy in (False, True)]


@pytest.mark.parametrize(
    "name, proxy", NATIVE_OUT_OF_PROCESS, ids=[f"{n}-{'proxyfmu' if p else 'cli'}" for n, p in NATIVE_OUT_OF_PROCESS]
)
def test_ecos_runs_the_native_units_with_no_python_in_the_environment(native_ssp_dir, tmp_path, name, proxy):
    """No libpython preloaded, no PYTHONPATH: the native units need neither."""
    system = "scara" if name.startswith("scara") else "crane"
    overrides = vertex_parameters(name, POINTS[system][1])
    values = {"plant": {**SYSTEMS[name].parameters["plant"], **overrides["plant"]}}
    ssp = variant(native_ssp_dir / f"{name}.ssp", tmp_path / f"{name}.ssp", proxy=proxy, values=values)
    steps = n_steps(name)
    columns = [f"plant.{o}" for o in OUTPUTS[system]]
    env = python_host_env(with_python=False)
    assert "LD_PRELOAD" not in env and "PYTHONPATH" not in env
    done = run_ecos_cli(ssp, tmp_path / "run", steps, env, columns)
    assert done.returncode == 0, f"ecos failed ({done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    theirs = read_ecos_csv(tmp_path / "run" / f"{ssp.stem}.csv", columns)
    ours = master_jacobi(native_ssp_dir / f"{name}.ssp", overrides, columns, steps)
    assert theirs.shape == ours.shape
    assert np.abs(ours - theirs).max() < 1e-6  # ecos writes 6 decimals
