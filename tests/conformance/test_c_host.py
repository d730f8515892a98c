"""A plain C host (tests/conformance/c_host/fmi2_host.c, compiled here) runs our FMUs -- the
pythonfmu ones with libpython preloaded, the native ones in an environment without libpython or
PYTHONPATH -- gets the same numbers as fmpy, the same fmi2Error on bad input, and a message
saying what to preload when a pythonfmu unit finds no libpython."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from varload.cosim.archive import safe_extract
from varload.cosim.unit import Unit

from .conftest import non_python_host_env

pytestmark = [
    pytest.mark.slow,  # a C compiler and a host process per case
    pytest.mark.xdist_group("c_host"),
]  # the host compiled once, in one xdist worker

HERE = Path(__file__).resolve().parent
H, N = 1e-2, 200


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler (apt-get install -y gcc): the C host test needs one, as the FMU build does")
    exe = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    done = subprocess.run(
        [cc, "-O2", "-Wall", f"-I{headers}", "-o", str(exe), str(HERE / "c_host" / "fmi2_host.c"), "-ldl"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    return exe


def run_host(host, fmu_dir, tmp_path, model, sets, gets, env):
    folder = tmp_path / model
    safe_extract(fmu_dir / f"{model}.fmu", folder)
    with Unit(fmu_dir / f"{model}.fmu", "refs") as u:
        vr = {n: v.valueReference for n, v in u.variables.items()}
        guid = u.md.guid
    args = [
        str(host),
        str(folder),
        model,
        guid,
        repr(H),
        str(N),
        "set",
        *(f"{vr[k]}={v!r}" for k, v in sets.items()),
        "get",
        *(str(vr[g]) for g in gets),
    ]
    return subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture(params=["python", "native"])
def kind(request, fmu_dir):
    """(units, host environment): a native unit runs where no Python is."""
    if request.param == "python":
        return fmu_dir, non_python_host_env()
    return request.getfixturevalue("native_dir"), non_python_host_env(with_python=False)


def test_c_host_equals_fmpy(host, kind, tmp_path):
    fmu_dir, env = kind
    gets = [f"q[{i}]" for i in range(1, 5)]
    done = run_host(host, fmu_dir, tmp_path, "ScaraPlant", {"m4": 2.0}, gets, env)
    assert done.returncode == 0, done.stderr[-3000:]
    theirs = np.loadtxt(done.stdout.splitlines(), delimiter=",")
    rows = []
    with Unit(fmu_dir / "ScaraPlant.fmu", "plant") as u:  # the same calls through fmpy
        u.initialize({"m4": 2.0}, stop_time=N * H)
        for k in range(N + 1):
            rows.append([k * H, *u.get(gets)])
            if k < N:
                u.step(k * H, H)
    ours = np.array(rows)
    assert theirs.shape == ours.shape == (N + 1, 5)
    assert np.abs(theirs - ours).max() < 1e-12
    assert abs(theirs[-1, 3]) > 0.01  # the lighter load sinks: a trajectory, not a constant


def test_c_host_gets_fmi2error_with_the_message(host, kind, tmp_path):
    fmu_dir, env = kind
    done = run_host(host, fmu_dir, tmp_path, "ScaraPlant", {"m4": -1.0}, ["q[1]"], env)
    assert done.returncode == 3 + 3, done.stderr  # 3 + fmi2Error
    assert "parameter m4 = -1.0" in done.stderr and "fmi2ExitInitializationMode returned status 3" in done.stderr


def test_c_host_without_libpython_is_told_what_to_preload(host, fmu_dir, tmp_path):
    done = run_host(host, fmu_dir, tmp_path, "ScaraPlant", {}, ["q[1]"], non_python_host_env(with_python=False))
    assert done.returncode == 3 + 4, done.stderr  # fmi2Instantiate failed: fatal
    assert "undefined symbol: _Py" in done.stderr and "LD_PRELOAD=<libpython3.x.so>" in done.stderr
