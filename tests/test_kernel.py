"""The C Gauss-Seidel loop (cosim/kernel.c) against the master's Python loop and a closed form."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from varload.cosim import kernel
from varload.cosim.master import Master, SimulationError
from varload.plants.crane import CraneParams
from varload.plants.scara import ScaraParams
from varload.study.systems import SYSTEMS, vertex_parameters

ROOT = Path(__file__).resolve().parents[1]
CORNER = {"scara": ScaraParams(m4=2.0, Fv1=0.8, Fv2=0.2, Fv3=0.08, Fv4=0.02), "crane": CraneParams(m=1.6, M=0.6)}


@pytest.fixture(scope="module", autouse=True)
def kernel_available():
    if kernel.library() is None:
        pytest.fail("the C kernel did not build (is cc installed?): the master would silently be 20x slower")


def run(ssp, overrides, monkeypatch, use_kernel, **kwargs):
    monkeypatch.setenv("VARLOAD_NO_KERNEL", "0" if use_kernel else "1")
    with Master(ssp, overrides) as m:
        return m.run(**kwargs)


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_kernel_equals_python_loop_bit_for_bit(ssp_dir, monkeypatch, name):
    system = "scara" if name.startswith("scara") else "crane"
    overrides = vertex_parameters(name, CORNER[system])
    kw = dict(stop_time=2.0, step_size=1e-2)
    fast = run(ssp_dir / f"{name}.ssp", overrides, monkeypatch, True, **kw)
    slow = run(ssp_dir / f"{name}.ssp", overrides, monkeypatch, False, **kw)
    assert fast.dtype == slow.dtype and len(fast) == 201
    for col in fast.dtype.names:
        assert np.array_equal(fast[col], slow[col]), col


def test_kernel_reports_a_failing_unit_like_the_python_loop(ssp_dir, monkeypatch):
    slack = {"reference": {"amplitude[2]": 0.3, "omega[2]": 7.0, "phase[2]": 0.0}}
    errors = []
    for use_kernel in (True, False):
        with pytest.raises(SimulationError) as info:
            run(ssp_dir / "crane_nominal.ssp", slack, monkeypatch, use_kernel, stop_time=2.0, step_size=1e-3)
        errors.append(info.value)
    fast, slow = errors
    assert str(fast) == str(slow) and "slack rope" in str(fast)
    assert (fast.unit, fast.time) == (slow.unit, slow.time)
    assert len(fast.result) == len(slow.result) > 400
    assert all(np.array_equal(fast.result[c], slow.result[c]) for c in fast.result.dtype.names)


def test_a_failure_in_the_initial_exchange_is_reported_like_the_python_loop(native_ssp_dir, monkeypatch):
    """The exchange in initialisation mode goes through the kernel too: a plant whose start angle
    is out of range fails its first fmi2GetReal there, with the same message, unit and time."""
    errors = []
    for use_kernel in (True, False):
        with pytest.raises(SimulationError) as info:
            run(
                native_ssp_dir / "crane_nominal.ssp", {"plant": {"theta0": 1.6}}, monkeypatch, use_kernel, stop_time=1.0
            )
        errors.append(info.value)
    fast, slow = errors
    assert str(fast) == str(slow) and "fmi2GetReal" in str(fast) and "theta0 = 1.6" in str(fast)
    assert (fast.unit, fast.time) == (slow.unit, slow.time) == ("plant", 0.0)


def test_kernel_on_two_c_fmus_equals_the_closed_form(tmp_path, monkeypatch):
    """A damped mass with a PD law, both FMUs in C (benchmarks/two_fmu): the sampled-data
    loop's answer is known exactly (x_k+1 = Phi x_k + Gamma K x_k)."""
    spec = importlib.util.spec_from_file_location("two_fmu_loop", ROOT / "benchmarks" / "two_fmu_loop.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["two_fmu_loop"] = mod
    spec.loader.exec_module(mod)
    ssp = mod.build(tmp_path)
    n = 5000
    res = run(ssp, {}, monkeypatch, True, stop_time=n * mod.H, step_size=mod.H)
    exact = mod.exact(n, "gauss-seidel")
    assert np.abs(res["mass.x"] - exact).max() < 1e-12
    assert abs(exact[-1]) < 0.5 * abs(exact[0])  # it decays: a real trajectory


def test_the_engines_cache_follows_the_native_units_rule(monkeypatch, tmp_path):
    """cosim.ccache and fmus.native.fmi2 read VARLOAD_CACHE and XDG_CACHE_HOME alike; 'off'
    (no native cache) still gives the compiled libraries a folder, not one named 'off'."""
    from varload.cosim.ccache import cache_dir
    from varload.fmus.native.fmi2 import cache_dir as native_cache_dir

    monkeypatch.setenv("VARLOAD_CACHE", str(tmp_path / "c"))
    assert cache_dir() == native_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("VARLOAD_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == native_cache_dir() == tmp_path / "xdg" / "varload"
    monkeypatch.setenv("VARLOAD_CACHE", "off")
    assert native_cache_dir() is None and cache_dir().name != "off" and cache_dir().is_absolute()
