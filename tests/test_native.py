"""The native units (fmus/native) against their pythonfmu twins: every unit driven alone with
random parameters inside the boxes and random inputs, every closed loop over its horizon, the
modelDescription, fmpy's source build, and the runtime's own helpers against Python/mpmath.

Equal means |native - python| <= 1e-12 max(1, |python|) for every output at every step.
"""

import ctypes
import math
import shutil
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import hypothesis
import hypothesis.strategies as st
import numpy as np
import pytest
from fmpy import read_model_description

from varload.cosim.unit import Unit
from varload.fmus.native.fmi2 import RUNTIME_SOURCES
from varload.plants import crane, scara

TOL = 1e-12
MODELS = [
    "ScaraPlant",
    "ScaraFeedback",
    "CranePlant",
    "CraneFeedback",
    "ScaraReference",
    "CraneReference",
    "ScaraPreFilter",
    "CranePreFilter",
]
CRANE_STATES = ["R", "L", "theta", "Rd", "Ld", "thetad"]


def _box(rng, uncertain, rename=lambda n: n):
    return {rename(u.name): float(rng.uniform(u.low, u.high)) for u in uncertain}


def _scara_params(rng):
    return _box(rng, scara.UNCERTAIN, lambda n: f"Fv[{n[2:]}]" if n.startswith("Fv") else n)


def _crane_ref(rng, k):
    return {
        f"{a}r{d}": (2.0 if (a, d) == ("z", "") else 0.0) + rng.uniform(-0.2, 0.2)
        for d in ("", "_d", "_dd", "_d3", "_d4")
        for a in ("x", "z")
    }


# per unit: (parameters from rng, inputs from (rng, step))
DRIVE = {
    "ScaraPlant": (_scara_params, lambda r, k: {f"tau[{i}]": r.uniform(-30, 30) for i in range(1, 5)}),
    "ScaraFeedback": (
        lambda r: {"m4": r.uniform(2, 4)},
        lambda r, k: {f"{s}[{i}]": r.uniform(-1, 1) for s in ("q", "qd", "yr", "yr_d", "yr_dd") for i in range(1, 5)},
    ),
    "CranePlant": (
        lambda r: _box(r, crane.UNCERTAIN),
        lambda r, k: {"F": r.uniform(-0.5, 0.5), "T": 9.81 + r.uniform(-1, 1)},
    ),
    "CraneFeedback": (
        lambda r: {"m0": r.uniform(1.0, 1.6), "M0": r.uniform(0.2, 0.6)},
        lambda r, k: {
            **dict(zip(CRANE_STATES, [r.uniform(-0.1, 0.1), 2 + r.uniform(-0.1, 0.1), *r.uniform(-0.1, 0.1, 4)])),
            **_crane_ref(r, k),
        },
    ),
    "ScaraReference": (lambda r: {"kind": int(r.integers(0, 4)), "t_step": r.uniform(0, 1)}, None),
    "CraneReference": (lambda r: {"kind": int(r.integers(0, 4)), "t_step": r.uniform(0, 1)}, None),
    "ScaraPreFilter": (
        lambda r: {"additive": bool(r.integers(0, 2))},
        lambda r, k: {
            **{f"r[{i}]": r.uniform(-1, 1) for i in range(1, 5)},
            **{f"y[{i}]": r.uniform(-1, 1) for i in range(1, 5)},
        },
    ),
    "CranePreFilter": (
        lambda r: {"additive": bool(r.integers(0, 2))},
        lambda r, k: {
            **{f"r[{i}]": r.uniform(-1, 1) for i in range(1, 3)},
            **{f"y[{i}]": r.uniform(-1, 1) for i in range(1, 3)},
        },
    ),
}


def _worst(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(a))))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("model", MODELS)
def test_unit_driven_alone_equals_its_pythonfmu_twin(fmu_dir, native_dir, model, seed):
    rng = np.random.default_rng(seed)
    params_of, inputs_of = DRIVE[model]
    params = params_of(rng)
    h = float(rng.choice([1e-3, 1e-2, 0.05]))
    with Unit(fmu_dir / f"{model}.fmu", "py") as py, Unit(native_dir / f"{model}.fmu", "c") as c:
        outputs = [v.name for v in py.md.modelVariables if v.causality == "output"]
        for u in (py, c):
            u.initialize(params)
        worst, t = 0.0, 0.0
        for k in range(200):
            values = inputs_of(rng, k) if inputs_of else {}
            for u in (py, c):
                if values:
                    u.set(values)
            worst = max(worst, _worst(np.array(py.get(outputs)), np.array(c.get(outputs))))
            for u in (py, c):
                u.step(t, h)
            t = (k + 1) * h
    assert worst <= TOL, f"{model} (seed {seed}, h = {h}, {params}): {worst:.3g}"


@pytest.mark.parametrize("system", ["scara_nominal", "scara_prefilter", "crane_nominal", "crane_prefilter"])
def test_closed_loop_over_its_horizon_equals_the_pythonfmu_loop(ssp_dir, native_ssp_dir, system):
    from varload.cosim.master import Master
    from varload.study.systems import SYSTEMS, substep_overrides

    corner = (
        {"plant": {"m4": 4.0, "Fv[1]": 0.2, "Fv[2]": 0.8}}
        if system.startswith("scara")
        else {"plant": {"m": 1.6, "M": 0.2}}
    )
    results = []
    for folder in (ssp_dir, native_ssp_dir):
        params = {**substep_overrides(system, 1e-2)}
        for unit, values in corner.items():
            params.setdefault(unit, {}).update(values)
        with Master(folder / f"{system}.ssp", params) as master:
            results.append(master.run(SYSTEMS[system].stop_time, 1e-2, progress=False))
    py, c = results
    assert len(py) == len(c) > 900
    for name in py.dtype.names[1:]:
        assert _worst(py[name], c[name]) <= TOL, f"{system} {name}: {_worst(py[name], c[name]):.3g}"


@pytest.mark.parametrize("model", MODELS)
def test_model_description_is_the_pythonfmu_one(fmu_dir, native_dir, model):
    py, c = (read_model_description(str(d / f"{model}.fmu")) for d in (fmu_dir, native_dir))
    fields = ("name", "valueReference", "causality", "variability", "type", "start", "unit", "description")
    n = len(py.modelVariables)  # the native unit's Model Exchange variables follow (states, der(), indicators)
    assert [[getattr(v, f) for f in fields] for v in py.modelVariables] == [
        [getattr(v, f) for f in fields] for v in c.modelVariables[:n]
    ]
    assert all(v.causality == "local" for v in c.modelVariables[n:])
    assert [(u.variable.name, [d.name for d in u.dependencies]) for u in py.outputs] == [
        (u.variable.name, [d.name for d in u.dependencies if d.causality != "local"]) for u in c.outputs
    ]
    assert [(u.variable.name, [d.name for d in u.dependencies]) for u in py.initialUnknowns] == [
        (u.variable.name, [d.name for d in u.dependencies]) for u in c.initialUnknowns[: len(py.initialUnknowns)]
    ]
    assert c.coSimulation.canGetAndSetFMUstate and c.coSimulation.canSerializeFMUstate
    assert not c.coSimulation.needsExecutionTool
    assert c.guid != py.guid  # another binary: another guid
    assert [u.name for u in py.unitDefinitions] == [u.name for u in c.unitDefinitions]


def test_binary_needs_nothing_beyond_libc_and_libm(native_dir):
    with zipfile.ZipFile(native_dir / "CraneFeedback.fmu") as z:
        data = z.read("binaries/linux64/CraneFeedback.so")
    lib = native_dir.parent / "ldd_check.so"
    lib.write_bytes(data)
    done = subprocess.run(["ldd", str(lib)], capture_output=True, text=True, check=True)
    names = {line.split()[0] for line in done.stdout.splitlines() if line.strip()}
    allowed = ("linux-vdso", "libc.so", "libm.so", "/lib64/ld-linux")
    assert all(n.startswith(allowed) for n in names), done.stdout
    assert "python" not in done.stdout


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cmake") is None, reason="fmpy's source build needs cmake (apt-get install cmake)")
def test_fmpy_source_build_gives_the_same_numbers(native_dir, tmp_path):
    from fmpy import extract, simulate_fmu
    from fmpy.build import build_platform_binary

    fmu = native_dir / "CranePlant.fmu"
    ref = simulate_fmu(str(fmu), stop_time=2.0, output_interval=0.01, step_size=0.01, fmi_type="CoSimulation")
    unzipped = tmp_path / "src"
    extract(str(fmu), str(unzipped))
    (unzipped / "binaries" / "linux64" / "CranePlant.so").unlink()
    (tmp_path / "cmake").mkdir()
    build_platform_binary(unzipped, tmp_path / "cmake")
    rebuilt = simulate_fmu(str(unzipped), stop_time=2.0, output_interval=0.01, step_size=0.01, fmi_type="CoSimulation")
    for name in ref.dtype.names:
        np.testing.assert_array_equal(rebuilt[name], ref[name])


def test_sources_are_listed_in_the_model_description(native_dir):
    with zipfile.ZipFile(native_dir / "ScaraPreFilter.fmu") as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        listed = {f.get("name") for f in root.find("CoSimulation").find("SourceFiles")}
        shipped = {n[len("sources/") :] for n in z.namelist() if n.startswith("sources/")}
    assert listed == {"model.c", "varload_runtime.c", "varload_me.c", "fmi2_api.c", "fmi2_me.c"}
    assert listed <= shipped and "model_config.h" in shipped and "varload_runtime.h" in shipped


# -- the runtime's helpers ---------------------------------------------------------------------
EXPOSE = """#include "varload_runtime.h"
#define EXPORT __attribute__((visibility("default")))
EXPORT const char *t_repr(double value, char *buf) { return vl_repr(value, buf); }
EXPORT int t_expm(int n, const double *A, double *E) { return vl_expm(n, A, E); }
EXPORT void t_affine(int p, int n, int q, const double *A, int lda, const double *x, const double *B,
                     int ldb, const double *u, double *y) { vl_affine(p, n, q, A, lda, x, B, ldb, u, y); }
EXPORT void t_affine_t(int p, int n, int q, const double *At, int ldat, const double *x, const double *Bt,
                       int ldbt, const double *u, double *y) { vl_affine_t(p, n, q, At, ldat, x, Bt, ldbt, u, y); }
EXPORT void t_transpose(int n, const double *E, double *Et) { vl_transpose(n, E, Et); }
"""


def _runtime(native_dir, tmp, *defines):
    """The runtime of a native unit compiled in ``tmp`` with its hidden helpers exported (ctypes)."""
    with zipfile.ZipFile(native_dir / "CranePlant.fmu") as z:
        for n in z.namelist():
            if n.startswith("sources/"):
                (tmp / n[len("sources/") :]).write_bytes(z.read(n))
    (tmp / "expose.c").write_text(EXPOSE)
    subprocess.run(
        [
            "cc",
            "-std=c99",
            "-O2",
            "-fPIC",
            "-shared",
            *defines,
            f"-I{tmp}",
            "-o",
            str(tmp / "t.so"),
            *(str(tmp / f) for f in ("model.c", *RUNTIME_SOURCES, "expose.c")),
            "-lm",
        ],
        check=True,
    )
    return ctypes.CDLL(str(tmp / "t.so"))


@pytest.fixture(scope="module")
def runtime(native_dir, tmp_path_factory):
    return _runtime(native_dir, tmp_path_factory.mktemp("runtime"))


@pytest.fixture(scope="module", params=["", "-DVL_NO_AVX"], ids=["default", "no_avx"])
def runtime_paths(native_dir, tmp_path_factory, request):
    """The runtime as built (AVX on an x86 that has it), and without its AVX path."""
    return _runtime(native_dir, tmp_path_factory.mktemp("runtime"), *filter(None, [request.param]))


def test_repr_is_pythons(runtime):
    rng = np.random.default_rng(0)
    values = [
        0.0,
        -0.0,
        1.0,
        0.1,
        1e-5,
        1e16,
        1e15,
        123.456,
        float("nan"),
        float("inf"),
        -float("inf"),
        *rng.normal(size=2000) * 10.0 ** rng.integers(-30, 30, 2000),
        *np.frombuffer(rng.bytes(8 * 2000), dtype=np.float64),
    ]
    runtime.t_repr.restype = ctypes.c_char_p
    buf = ctypes.create_string_buffer(32)
    bad = [v for v in values if runtime.t_repr(ctypes.c_double(v), buf).decode() != repr(float(v))]
    assert bad == []


def _bits(n: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", n))[0]


# every power of two (the lopsided intervals), both ends of the subnormals and the normals, and
# the ties the last digit breaks to even (2^49 + 1/4 and + 3/4: repr .2 and .8)
EDGES = [math.ldexp(1.0, k) for k in range(-1074, 1024)] + [
    _bits(1),
    _bits(2**52 - 1),
    _bits(2**52),
    sys.float_info.max,
    sys.float_info.min,
    562949953421312.25,
    562949953421312.75,
    9007199254740993.0,
    1e22,
    1e23,
    5e-324,
    2.4703282292062328e-324,
]


@hypothesis.settings(max_examples=4000, deadline=None, derandomize=True)  # ~3 s: fast suite
@hypothesis.given(
    st.one_of(
        st.floats(allow_nan=False),
        st.integers(0, 2**64 - 1).map(_bits),
        st.sampled_from(EDGES),
        st.floats(min_value=0.0, max_value=1e-300),
    )
)
def test_repr_is_pythons_for_any_double(runtime, value):
    """vl_repr (exact integer arithmetic, no printf / strtod) gives Python's repr of every double:
    random bit patterns (every exponent, NaN payloads), subnormals, powers of two, huge and tiny."""
    runtime.t_repr.restype = ctypes.c_char_p
    buf = ctypes.create_string_buffer(32)
    assert runtime.t_repr(ctypes.c_double(value), buf).decode() == repr(value)


def test_repr_of_every_power_of_two_and_tie(runtime):
    runtime.t_repr.restype = ctypes.c_char_p
    buf = ctypes.create_string_buffer(32)
    assert [runtime.t_repr(ctypes.c_double(v), buf).decode() for v in EDGES] == [repr(v) for v in EDGES]
    assert runtime.t_repr(ctypes.c_double(562949953421312.25), buf) == b"562949953421312.2"


def test_expm_is_accurate_against_50_digits(runtime):
    import mpmath as mp
    from scipy.linalg import expm

    mp.mp.dps = 50
    rng = np.random.default_rng(1)
    worst = {"C": 0.0, "scipy": 0.0}
    cases = [rng.normal(size=(n, n)) * s for n in (2, 4, 10) for s in (1e-3, 1.0, 10.0)]
    A = -np.diag(np.logspace(0, 5, 8)) + np.triu(rng.normal(size=(8, 8)) * 50, 1)  # stiff, non-normal (a K)
    cases.append(np.block([[A, np.eye(8)], [np.zeros((8, 16))]]) * 1e-2)
    for M in cases:
        n = M.shape[0]
        out = (ctypes.c_double * (n * n))()
        assert runtime.t_expm(n, (ctypes.c_double * (n * n))(*M.reshape(-1)), out) == 0
        exact = np.array(mp.expm(mp.matrix(M.tolist())).tolist(), dtype=float)
        scale = np.linalg.norm(exact)
        worst["C"] = max(worst["C"], np.linalg.norm(np.array(out[:]).reshape(n, n) - exact) / scale)
        worst["scipy"] = max(worst["scipy"], np.linalg.norm(expm(M) - exact) / scale)
    assert worst["C"] < 1e-13, worst


@pytest.mark.parametrize("poles", [(2.0, 2.0), (2.0, 1.3), (2.5, 2.5)])
def test_crane_reference_kind_3_with_equal_and_unequal_channels(fmu_dir, native_dir, poles):
    """Kind 3 takes one matrix exponential per channel; the native unit copies the second when
    both channels' matrices are equal (the default: one pole for both) -- equal to pythonfmu either way."""
    params = {"kind": 3}
    for channel, p in enumerate(poles, start=1):  # (s + p)^4: lambda_k multiplies e^(k)
        params.update({f"lambda[{channel},{k}]": c for k, c in enumerate((p**4, 4 * p**3, 6 * p**2, 4 * p))})
    with Unit(fmu_dir / "CraneReference.fmu", "py") as py, Unit(native_dir / "CraneReference.fmu", "c") as c:
        outputs = [v.name for v in py.md.modelVariables if v.causality == "output"]
        for u in (py, c):
            u.initialize(params)
        worst = 0.0
        for k in range(400):
            worst = max(worst, _worst(np.array(py.get(outputs)), np.array(c.get(outputs))))
            for u in (py, c):
                u.step(k * 0.01, 0.01)
    assert worst <= TOL, f"poles {poles}: {worst:.3g}"


@pytest.mark.parametrize("p", [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 16, 20, 22, 32, 63, 64, 65, 130])
def test_affine_sums_each_row_in_order(runtime_paths, p):
    """vl_affine's rows advance four at a time: each y_i is still (0 + a_i0 x_0) + a_i1 x_1 + ...
    then + (B u)_i, the row-by-row sums bit for bit, in full groups and the rows left over, lda > n."""
    rng = np.random.default_rng(p)
    n, q, lda, ldb = 37, 3, 40, 5
    A, B = rng.standard_normal((p, lda)), rng.standard_normal((p, ldb))
    x, u = rng.standard_normal(n), rng.standard_normal(q)
    expected = np.empty(p)
    for i in range(p):  # the order of the row-by-row loop, in Python floats
        ax = bu = 0.0
        for j in range(n):
            ax += float(A[i, j]) * float(x[j])
        for j in range(q):
            bu += float(B[i, j]) * float(u[j])
        expected[i] = ax + bu
    y = np.full(p + 1, 7.0)  # one past the end: untouched
    ptr = ctypes.POINTER(ctypes.c_double)
    arg = [np.ascontiguousarray(a).ctypes.data_as(ptr) for a in (A, x, B, u, y)]
    runtime_paths.t_affine(p, n, q, arg[0], lda, arg[1], arg[2], ldb, arg[3], arg[4])
    np.testing.assert_array_equal(y[:p], expected)
    assert y[p] == 7.0
    # vl_affine_t from A' and B' (columns contiguous, leading dimension p + 3 > p): the same doubles
    At, Bt = np.zeros((n, p + 3)), np.zeros((q, p + 3))
    At[:, :p], Bt[:, :p] = A[:, :n].T, B[:, :q].T
    y = np.full(p + 1, 7.0)
    arg = [np.ascontiguousarray(a).ctypes.data_as(ptr) for a in (At, x, Bt, u, y)]
    runtime_paths.t_affine_t(p, n, q, arg[0], p + 3, arg[1], arg[2], p + 3, arg[3], arg[4])
    np.testing.assert_array_equal(y[:p], expected)
    assert y[p] == 7.0


def test_transpose_of_a_square_matrix(runtime):
    E = np.random.default_rng(3).standard_normal((7, 7))
    Et = np.zeros((7, 7))
    ptr = ctypes.POINTER(ctypes.c_double)
    runtime.t_transpose(7, E.ctypes.data_as(ptr), Et.ctypes.data_as(ptr))
    np.testing.assert_array_equal(Et, E.T)
