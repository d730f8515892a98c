"""The native FMU state and the pre-filter's cached hold matrices (Phi, Gamma = expm([[A, B],
[0, 0]] h)): they depend on the parameters and h only (fmus/native/trace.py caches an
exponential only when its entries are), so a restored state with the same parameters keeps
them and one with other parameters rebuilds them. The unit here is ScaraPreFilter rebuilt
from its own sources with -DVL_COUNT_EXPM (a test build: it counts vl_expm calls)."""

import ctypes
import shutil
import subprocess
import zipfile

import numpy as np
import pytest

from varload.cosim.unit import Unit, UnitError
from varload.fmus.native.fmi2 import RUNTIME_SOURCES

H = 1e-2
COUNT = """#include "varload_runtime.h"
__attribute__((visibility("default"))) long t_expm_count(void) { return vl_expm_count; }
"""


def _counting_build(fmu, tmp):
    """``fmu`` with its binary rebuilt from its sources/ counting matrix exponentials."""
    model = fmu.stem
    with zipfile.ZipFile(fmu) as z:
        for n in z.namelist():
            if n.startswith("sources/"):
                (tmp / n[len("sources/") :]).write_bytes(z.read(n))
    (tmp / "count.c").write_text(COUNT)
    lib = tmp / f"{model}.so"
    cc = shutil.which("cc") or shutil.which("gcc")
    subprocess.run(
        [
            cc,
            "-std=c99",
            "-O1",
            "-fPIC",
            "-shared",
            "-DVL_COUNT_EXPM",
            f"-I{tmp}",
            "-o",
            str(lib),
            *(str(tmp / f) for f in ("model.c", *RUNTIME_SOURCES, "count.c")),
            "-lm",
        ],
        check=True,
    )
    out = tmp / f"{model}.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = lib.read_bytes() if item.filename.endswith(f"/{model}.so") else src.read(item)
            dst.writestr(item, data)
    return out


@pytest.fixture(scope="module")
def counting(native_dir, tmp_path_factory):
    """ScaraPreFilter.fmu with its binary rebuilt from sources/ counting matrix exponentials."""
    return _counting_build(native_dir / "ScaraPreFilter.fmu", tmp_path_factory.mktemp("counting"))


@pytest.fixture(scope="module")
def counting_reference(native_dir, tmp_path_factory):
    """CraneReference.fmu, counting: kind 3 (eq 31's start-up correction) is one expm a step."""
    return _counting_build(native_dir / "CraneReference.fmu", tmp_path_factory.mktemp("counting_ref"))


def outputs(u: Unit) -> np.ndarray:
    return u.get([f"u[{i}]" for i in range(1, 5)])


def count(u: Unit) -> int:
    u._fmu.dll.t_expm_count.restype = ctypes.c_long  # each Unit loads its own copy: its own count
    return u._fmu.dll.t_expm_count()


def test_restored_state_keeps_the_hold_matrices_unless_its_parameters_differ(counting):
    inputs = {f"r[{i}]": 0.3 * i for i in range(1, 5)}
    with Unit(counting, "a") as a, Unit(counting, "b") as b, Unit(counting, "fresh") as fresh:
        a.initialize(), fresh.initialize(), b.initialize({"A[1,1]": -0.2})
        for u in (a, b, fresh):
            u.set(inputs)
            u.step(0.0, H)
        assert count(a) == count(b) == 1
        mine = a.get_state()
        for k in range(1, 20):  # a rollback master: each step tried, taken back and redone
            a.step(k * H, H)
            a.set_state(mine)
            a.step(k * H, H)
            fresh.step(k * H, H)
            a.free_state(mine)
            mine = a.get_state()
        assert count(a) == 1  # before: one 8x8 expm per SetFMUstate
        np.testing.assert_array_equal(outputs(a), outputs(fresh))  # bit for bit the run without rollback
        theirs = a.deserialize(b.serialize(b.get_state()))  # b's state: A[1,1] = -0.2, time H
        a.set_state(theirs)
        a.step(H, H), b.step(H, H)
        assert count(a) == 2  # other parameters: the hold matrices rebuilt
        np.testing.assert_array_equal(outputs(a), outputs(b))
        a.set_state(mine)  # back to its own parameters: rebuilt once more
        a.step(20 * H, H), fresh.step(20 * H, H)
        assert count(a) == 3
        np.testing.assert_array_equal(outputs(a), outputs(fresh))
        for state in (mine, theirs):
            a.free_state(state)


def test_identical_histories_give_identical_state_bytes(native_dir):
    """Two instances through the same calls, a latched error included, serialise to the same
    bytes (before: the failure text carried the rest of a 2048-byte stack buffer)."""
    states = []
    for name in ("one", "two"):
        with Unit(native_dir / "ScaraPlant.fmu", name) as u:
            u.initialize({"m4": 2.5})
            u.step(0.0, H)
            ok = u.get_state()
            with pytest.raises(UnitError):
                u.set({"tau[1]": float("inf")})
            failed = u.get_state()
            states.append((u.serialize(ok), u.serialize(failed)))
            u.free_state(ok), u.free_state(failed)
    (ok1, failed1), (ok2, failed2) = states
    assert ok1 == ok2 and failed1 == failed2
    start = failed1.index(b"input tau[1]")
    field = failed1[start : start + 2048]  # VlSaved.failure: the first error's text, then zeros only
    assert field.rstrip(b"\0") == b"input tau[1] = inf at t = 0.01 s is not finite"


def test_a_reset_with_the_same_parameters_keeps_the_hold_matrices(counting):
    """A batch's next run (fmi2Reset, the same K) computes no exponential; other parameters one."""
    inputs = {f"r[{i}]": 0.3 * i for i in range(1, 5)}
    runs = [({}, 1), ({}, 1), ({"A[1,1]": -0.2}, 2), ({"A[1,1]": -0.2}, 2), ({}, 3)]
    with Unit(counting, "reused") as u:
        for params, expected in runs:
            u.initialize(params)
            for k in range(5):
                u.set(inputs)
                u.step(k * H, H)
            assert count(u) == expected, params
            u.reset()


def test_a_reference_reads_its_outputs_back_after_reset(counting_reference):
    """Kind 3 computes exp(A t) at every refresh; after fmi2Reset with the same parameters a run
    reads them back (none computed), before initialisation too; other parameters compute them."""
    names = ["y[1]", "y[2]", "y_d[1]", "y_dd[2]"]

    def run(u, params):
        u.setup_experiment()
        u.enter_initialization()
        u.set({"kind": 3, **params})
        rows = [u.get(names)]  # in initialisation mode: the start branch of the outputs
        u.exit_initialization()
        rows.append(u.get(names))
        for k in range(30):
            u.step(k * H, H)
            rows.append(u.get(names))
        return np.array(rows)

    with Unit(counting_reference, "reused") as u:
        first = run(u, {})
        computed = count(u)
        assert computed >= 30
        u.reset()
        again = run(u, {})
        assert count(u) == computed  # all read back
        u.reset()
        other = run(u, {"amplitude[1]": 0.3})
        assert count(u) >= 2 * computed - 1  # computed anew
    np.testing.assert_array_equal(first, again)
    assert np.max(np.abs(other - first)) > 1e-6
