"""The wheel is complete: built from this checkout, installed in a fresh venv, it runs
`varload build` and `varload reproduce --quick` from a folder outside the checkout."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.xdist_early  # minutes: pip, a venv, a build and the quick study
def test_installed_wheel_builds_and_reproduces_outside_the_checkout(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(ROOT)],
        check=True,
        capture_output=True,
    )
    wheel = next(wheels.glob("varload-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    # the fresh venv must not see this process's PYTHONPATH: a checkout on it holds the
    # varload.egg-info that `pip wheel` just left there, and pip would take that for an install
    fresh = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    pip = subprocess.run(
        [str(venv / "bin" / "python"), "-m", "pip", "install", "-q", str(wheel)],
        capture_output=True,
        text=True,
        env=fresh,
    )
    assert pip.returncode == 0, pip.stderr[-2000:]
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {"PATH": f"{venv / 'bin'}:/usr/bin:/bin", "HOME": str(tmp_path), "OPENBLAS_NUM_THREADS": "1"}
    for args in (["build", "--out", "b"], ["reproduce", "--quick", "--out", "q", "--no-progress"]):
        run = subprocess.run(
            [str(venv / "bin" / "varload"), *args], cwd=work, env=env, capture_output=True, text=True, timeout=900
        )
        assert run.returncode == 0, (args, run.stdout[-1500:], run.stderr[-3000:])
    assert (work / "b" / "ssp" / "scara_nominal.ssp").is_file()
    assert (work / "q" / "claims.csv").is_file() and "checkout" not in str(work)
    site = next((venv / "lib").glob("python3*/site-packages"))
    assert (site / "varload" / "ssp" / "scara_nominal" / "SystemStructure.ssd").is_file()
    # one import namespace: the packages under varload/, none of them at the top of site-packages
    packages = {"plants", "machines", "controllers", "fmus", "cosim", "study", "ssp"}
    assert {p.name for p in (site / "varload").iterdir() if (p / "__init__.py").is_file()} == packages
    assert not [p.name for p in site.iterdir() if p.name in packages]
