"""OpenModelica's OMSimulator runs our four SSP systems unchanged: its Python API and
its command line (the importer OMEdit uses), at the nominal point and a Table corner, equal to
our master in Gauss-Seidel order (its fixed-step master's order) to 1e-9 -- its CSV prints 12
digits. The pythonfmu units need libpython in a host that is not Python: the command line runs
them with it preloaded (``non_python_host_env``), the native units with no Python at all.

OMSimulator is found through VARLOAD_OMSIMULATOR (docs/fmus.md says how to get it), else in
CI's copy beside the clone; without it these tests skip with a one-line reason, unless VARLOAD_REQUIRE_OMSIMULATOR=1 (``.ci/run``).
"""

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from varload.cosim.master import Master
from varload.study.systems import SYSTEMS, vertex_parameters

from .conftest import non_python_host_env, variant
from .test_libcosim import OUTPUTS, POINTS

pytestmark = pytest.mark.slow  # third-party host OMSimulator

ROOT = Path(__file__).resolve().parents[2]
H = 1e-3  # the FixedStepMaster step our SSDs declare (SystemSpec.step_size)
STOP = {"scara": 2.0, "crane": 3.0}
API_SCRIPT = """
import sys
from OMSimulator import SSP
ssp, stop, h, out = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
i = SSP(ssp).instantiate()
i.setResultFile(out)
i.setFixedStepSize(h)
i.setStopTime(stop)
i.initialize()
i.simulate()
i.terminate()
i.delete()
"""


def omsimulator() -> Path:
    folder = Path(os.environ.get("VARLOAD_OMSIMULATOR", ROOT.parent / "shared" / "tools" / "omsimulator"))
    if not (folder / "bin" / "OMSimulator").is_file():
        reason = f"OMSimulator not found in {folder} (set VARLOAD_OMSIMULATOR to its folder)"
        if os.environ.get("VARLOAD_REQUIRE_OMSIMULATOR") == "1":
            pytest.fail(reason + "; VARLOAD_REQUIRE_OMSIMULATOR=1 makes it required", pytrace=False)
        pytest.skip(reason)
    return folder


def read_result(path: Path, system: str, columns) -> tuple[np.ndarray, np.ndarray]:
    """(time, columns) of OMSimulator's CSV; it writes some times twice, the last row counts."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    data = np.array([[float(x) for x in r] for r in rows[1:] if r])
    last = np.r_[data[1:, 0] != data[:-1, 0], True]
    data = data[last]
    idx = [next(k for k, h in enumerate(header) if h.endswith(f"{system}.{c}")) for c in columns]
    return data[:, 0], data[:, idx]


def case(ssp_dir, tmp_path, name, vertex):
    system = "scara" if name.startswith("scara") else "crane"
    overrides = vertex_parameters(name, POINTS[system][vertex])
    values = {u: {**SYSTEMS[name].parameters.get(u, {}), **overrides.get(u, {})} for u in overrides}
    ssp = variant(ssp_dir / f"{name}.ssp", tmp_path / f"{name}_{vertex}.ssp", proxy=False, values=values)
    columns = [f"plant.{o}" for o in OUTPUTS[system]]
    with Master(ssp_dir / f"{name}.ssp", overrides, record=columns) as m:
        res = m.run(STOP[system], H)
    return system, ssp, columns, res["time"], np.column_stack([res[c] for c in columns])


def check(t, theirs, t_ours, ours):
    assert t.shape == t_ours.shape and np.abs(t - t_ours).max() < 1e-12
    assert np.abs(theirs - ours).max() < 1e-9
    assert np.ptp(ours, axis=0).max() > 1e-3  # a run that moved


@pytest.mark.parametrize("name", sorted(SYSTEMS))
@pytest.mark.parametrize("vertex", [0, 1])
def test_python_api_equals_master(any_ssp_dir, tmp_path, name, vertex):
    ssp_dir = any_ssp_dir
    lib = omsimulator() / "lib" / "x86_64-linux-gnu"
    system, ssp, columns, t_ours, ours = case(ssp_dir, tmp_path, name, vertex)
    out = tmp_path / "api.csv"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(lib), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run(
        [sys.executable, "-c", API_SCRIPT, str(ssp), repr(STOP[system]), repr(H), str(out)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    check(*read_result(out, name, columns), t_ours, ours)


@pytest.mark.parametrize("name", sorted(SYSTEMS))
@pytest.mark.parametrize("vertex", [0, 1])
@pytest.mark.parametrize("kind", ["python", "native"])
def test_command_line_equals_master(request, tmp_path, name, vertex, kind):
    """The importer OMEdit uses: it needs the org.openmodelica annotation our SSDs carry, and
    reports no warning about DefaultExperiment. The native units run with no libpython and no
    PYTHONPATH in its environment."""
    exe = omsimulator() / "bin" / "OMSimulator"
    ssp_dir = request.getfixturevalue("ssp_dir" if kind == "python" else "native_ssp_dir")
    system, ssp, columns, t_ours, ours = case(ssp_dir, tmp_path, name, vertex)
    out = tmp_path / "cli.csv"
    env = non_python_host_env(kind == "python")
    done = subprocess.run(
        [str(exe), str(ssp), f"--stopTime={STOP[system]!r}", f"--resultFile={out}"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    log = done.stdout + done.stderr
    assert done.returncode == 0, log[-3000:]
    assert "warning:" not in log and "error:" not in log, log[-3000:]  # it prints a count only when > 0
    check(*read_result(out, name, columns), t_ours, ours)
