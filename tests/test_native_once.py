"""What a native unit no longer computes twice, and that it computes the same numbers:

- the RK4 stage function's invariant values, once a step (fmus/native/cprint.py ``Hoist``):
  the crane feedback's stage function no longer calls sin or cos (the held rope angle's);
- the pre-filter's exp([[A, B], [0, 0]] h), kept over fmi2Reset while its parameters stay
  (varload_runtime.c ``vl_reconfigure``): a batch's next run computes none;
- a Reference's outputs (no states, no inputs: a function of t and its parameters), kept from
  its last run and read back by a run after fmi2Reset at the same times (``memo_read``).
"""

import ctypes
import random
import re
import shutil
import subprocess
import zipfile
from functools import partial

import numpy as np
import pytest
import sympy
from fmpy import read_model_description
from test_native import DRIVE

from varload.cosim.unit import Unit
from varload.fmus.build import unit_module
from varload.fmus.native import codegen, cprint, fmi2
from varload.fmus.native.trace import Section

HOISTED = ["CraneFeedback", "CranePlant", "ScaraPlant"]


def _stage_function(model_c: str) -> str:
    return model_c.split("static int model_rhs(", 1)[1].split("\n}\n", 1)[0]


@pytest.fixture(scope="module")
def unhoisted(fmu_dir, native_dir, tmp_path_factory):
    """Per unit: the native FMU with its binary rebuilt from model.c printed without hoisting."""
    out = {}
    root = tmp_path_factory.mktemp("unhoisted")
    for model in HOISTED:
        src = root / f"{model}_src"
        guid = read_model_description(str(native_dir / f"{model}.fmu")).guid
        mp = pytest.MonkeyPatch()
        mp.setattr(codegen, "model_c", partial(codegen.model_c, hoist=False))
        try:
            fmi2.generate_sources(fmu_dir / f"{model}.fmu", unit_module(model), src, guid)
        finally:
            mp.undo()
        binary = fmi2.compile_library(src, root / f"{model}.so")
        fmu = root / f"{model}.fmu"
        member = f"binaries/linux64/{model}.so"
        with zipfile.ZipFile(native_dir / f"{model}.fmu") as z_in, zipfile.ZipFile(fmu, "w") as z_out:
            for item in z_in.infolist():
                data = binary.read_bytes() if item.filename == member else z_in.read(item)
                z_out.writestr(item, data)
        out[model] = (fmu, (src / "model.c").read_text())
    return out


def test_the_stage_function_reads_what_the_step_computed(native_dir, unhoisted):
    with zipfile.ZipFile(native_dir / "CraneFeedback.fmu") as z:
        hoisted = z.read("sources/model.c").decode()
    _, plain = unhoisted["CraneFeedback"]
    # the held rope angle's sin and cos: inside model_rhs without hoisting, outside with it
    assert re.search(r"\b(sin|cos)\(", _stage_function(plain))
    assert not re.search(r"\b(sin|cos)\(", _stage_function(hoisted))
    assert "m->rhs_ctx = rhs_ctx;" in hoisted and "rhs_ctx" not in plain


@pytest.mark.parametrize("model", HOISTED)
def test_hoisting_changes_no_bit(native_dir, unhoisted, model):
    """200 steps of random inputs, h = 10 ms (10 RK4 substeps): every output and the state equal."""
    rng = np.random.default_rng(7)
    params_of, inputs_of = DRIVE[model]
    params = params_of(rng)
    fmu, _ = unhoisted[model]
    with Unit(native_dir / f"{model}.fmu", "hoisted") as a, Unit(fmu, "plain") as b:
        outputs = [v.name for v in a.md.modelVariables if v.causality == "output"]
        for u in (a, b):
            u.initialize(params)
        for k in range(200):
            values = inputs_of(rng, k)
            for u in (a, b):
                u.set(values)
                u.step(k * 1e-2, 1e-2)
            np.testing.assert_array_equal(np.array(a.get(outputs)), np.array(b.get(outputs)), err_msg=f"step {k}")
            sa, sb = a.get_state(), b.get_state()
            assert a.serialize(sa) == b.serialize(sb), f"state after step {k}"
            a.free_state(sa), b.free_state(sb)


def test_a_unit_without_rk4_has_no_stage_function(native_dir):
    with zipfile.ZipFile(native_dir / "CranePreFilter.fmu") as z:
        source = z.read("sources/model.c").decode()
    assert "model_rhs" not in source and "rhs_ctx" not in source


def _prefilter_run(unit, params: dict, steps: int = 60) -> np.ndarray:
    rng = np.random.default_rng(3)
    outputs = [v.name for v in unit.md.modelVariables if v.causality == "output"]
    unit.initialize(params)
    rows = []
    for k in range(steps):
        unit.set({**{f"r[{i}]": rng.uniform(-1, 1) for i in (1, 2)}, **{f"y[{i}]": rng.uniform(-1, 1) for i in (1, 2)}})
        unit.step(k * 1e-2, 1e-2)
        rows.append(unit.get(outputs))
    return np.array(rows)


def test_the_prefilter_cache_follows_its_parameters_over_reset(native_dir):
    """Run, reset with A[1,1] changed, reset back: each run equals a fresh instance's, bit for bit
    (a cache kept for other parameters would give the first run's K)."""
    fmu = native_dir / "CranePreFilter.fmu"
    a11 = float(next(v.start for v in read_model_description(str(fmu)).modelVariables if v.name == "A[1,1]"))
    changed = {"A[1,1]": 0.5 * a11 - 0.1}
    with Unit(fmu, "reused") as reused:
        first = _prefilter_run(reused, {})
        reused.reset()
        other = _prefilter_run(reused, changed)
        reused.reset()
        again = _prefilter_run(reused, {})
    with Unit(fmu, "fresh") as fresh:
        expected_other = _prefilter_run(fresh, changed)
    with Unit(fmu, "fresh") as fresh:
        expected_first = _prefilter_run(fresh, {})
    np.testing.assert_array_equal(first, expected_first)
    np.testing.assert_array_equal(again, expected_first)
    np.testing.assert_array_equal(other, expected_other)
    assert np.max(np.abs(other - first)) > 1e-9  # the change reaches the outputs


def _reference_run(unit, params: dict, h: float = 1e-2, steps: int = 150, early: bool = False) -> np.ndarray:
    """Outputs at every step; ``early``: read in initialisation mode first (the start branch)."""
    outputs = [v.name for v in unit.md.modelVariables if v.causality == "output"]
    unit.setup_experiment()
    unit.enter_initialization()
    unit.set(params)
    rows = [unit.get(outputs)] if early else []
    unit.exit_initialization()
    rows.append(unit.get(outputs))
    for k in range(steps):
        unit.step(k * h, h)
        rows.append(unit.get(outputs))
    return np.array(rows)


@pytest.mark.parametrize("model", ["CraneReference", "ScaraReference"])
def test_a_reference_reused_over_reset_gives_a_fresh_ones_outputs(native_dir, model):
    """The same parameters (read back), other parameters, another step, then the first again:
    each run bit for bit a fresh instance's."""
    fmu = native_dir / f"{model}.fmu"
    runs = [
        ({"initial[1]": 0.4}, 1e-2, False),
        ({"initial[1]": 0.4}, 1e-2, True),  # read before initialisation now: another sequence
        ({"initial[1]": 0.4}, 1e-2, True),
        ({"amplitude[1]": 0.3}, 1e-2, False),
        ({}, 2e-2, False),
        ({"kind": 3}, 1e-2, False),
        ({"kind": 0, "initial[1]": 0.4}, 1e-2, True),
        ({"kind": 0, "initial[1]": 0.4}, 1e-2, True),
    ]
    with Unit(fmu, "reused") as reused:
        got = []
        for params, h, early in runs:
            got.append(_reference_run(reused, params, h, early=early))
            reused.reset()
    for (params, h, early), outputs in zip(runs, got):
        with Unit(fmu, "fresh") as fresh:
            expected = _reference_run(fresh, params, h, early=early)
            np.testing.assert_array_equal(outputs, expected, err_msg=f"{params}, h = {h}, early = {early}")
    # (a Reference's start branch gives what its initialised branch gives at t0: the key's
    # initialised flag guards other units, and these runs check that another sequence recomputes)
    assert np.max(np.abs(got[3] - got[0])) > 1e-6  # the amplitude reaches the outputs


def test_a_reference_rolled_back_recomputes_what_it_does_not_hold(native_dir):
    """A master that retries a step from a saved state: the times repeat out of order."""
    fmu = native_dir / "CraneReference.fmu"
    with Unit(fmu, "fresh") as fresh:
        expected = _reference_run(fresh, {}, steps=40)
    with Unit(fmu, "rolled") as unit:
        _reference_run(unit, {}, steps=40)  # the memo holds a whole run
        unit.reset()
        outputs = [v.name for v in unit.md.modelVariables if v.causality == "output"]
        unit.initialize({})
        got = [unit.get(outputs)]
        for k in range(40):
            saved = unit.get_state()
            unit.step(k * 1e-2, 0.5e-2)  # a trial half step, then back
            unit.get(outputs)
            unit.set_state(saved)
            unit.free_state(saved)
            unit.step(k * 1e-2, 1e-2)
            got.append(unit.get(outputs))
    np.testing.assert_array_equal(np.array(got), expected)


STAGE = {"s0": "x[0]", "s1": "x[1]"}
S0, S1 = (sympy.Symbol(n, real=True) for n in STAGE)
P = [sympy.Symbol(f"v{k}", real=True) for k in range(4)]


def _random_expression(rng: random.Random, depth: int):
    """Stage symbols, parameters and constants under the operations the units' C prints."""
    if depth == 0 or rng.random() < 0.2:
        return rng.choice([S0, S1, *P, *P, sympy.Float(rng.uniform(-3, 3)), sympy.Integer(rng.randint(1, 3))])
    a, b = _random_expression(rng, depth - 1), _random_expression(rng, depth - 1)
    return rng.choice(
        [
            lambda: a + b,
            lambda: a - b,
            lambda: a * b,
            lambda: a / b,
            lambda: a * b**-1.0,  # a Float exponent: sympy printed x*1.0/b here
            lambda: a ** rng.choice([2, 3, -2]),
            lambda: sympy.sqrt(sympy.Abs(a)),
            lambda: sympy.sin(a) * sympy.cos(b),
            lambda: sympy.Piecewise((a, P[3] > 0), (b, True)),
        ]
    )()


def _stage_c(exprs, hoisted: bool) -> list[str]:
    section = Section(assignments=[(f"dx[{i}]", e) for i, e in enumerate(exprs)])
    if not hoisted:
        return codegen._Emitter(section, STAGE).emit(codegen._call_code)
    hoist = cprint.Hoist({S0, S1}, section)
    body = codegen._Emitter(section, STAGE, hoist=hoist).emit(codegen._call_code)
    return [*hoist.setup(), *body]


def test_hoisted_and_plain_c_of_random_expressions_agree_bit_for_bit(tmp_path):
    """80 random stage functions, each compiled both ways with the units' flags, on 400 inputs:
    the same doubles (NaN aside, whose sign bit x - s and x + (-s) may set differently)."""
    rng = random.Random(11)
    exprs = []
    while len(exprs) < 80:  # a constant folded to zoo (1/0) has no C; one without s or v tests nothing
        e = _random_expression(rng, 4)
        if not e.has(sympy.zoo, sympy.nan, sympy.oo) and e.free_symbols & {S0, S1} and e.free_symbols & set(P):
            exprs.append(e)
    exprs.append(S0 * P[0] ** sympy.Float(-1.0))
    n = len(exprs)
    prelude = "#include <math.h>\ntypedef struct { const double *rhs_ctx; } Inst;\n"
    source = prelude + "".join(
        f"void {name}(const double *x, const double *V, double *dx) {{ Inst mm, *m = &mm; (void) m;\n"
        + "\n".join(_stage_c(exprs, hoisted))
        + "\n}\n"
        for name, hoisted in (("plain", False), ("hoisted", True))
    )
    assert "rhs_ctx[" in source
    (tmp_path / "stage.c").write_text(source)
    lib = tmp_path / "stage.so"
    cc = shutil.which("cc") or shutil.which("gcc")
    subprocess.run([cc, *fmi2.CFLAGS, "-o", str(lib), str(tmp_path / "stage.c"), "-lm"], check=True)
    dll = ctypes.CDLL(str(lib))
    ptr = ctypes.POINTER(ctypes.c_double)
    values = np.random.default_rng(5)
    for _ in range(400):
        x, v = values.uniform(-2, 2, 2), values.uniform(-2, 2, 4)
        out = {name: np.zeros(n) for name in ("plain", "hoisted")}
        for name, y in out.items():
            getattr(dll, name)(x.ctypes.data_as(ptr), v.ctypes.data_as(ptr), y.ctypes.data_as(ptr))
        nan = np.isnan(out["plain"])
        assert (np.isnan(out["hoisted"]) == nan).all()
        assert (out["plain"][~nan].view(np.uint64) == out["hoisted"][~nan].view(np.uint64)).all()


def test_min_and_max_have_no_c_here():
    """fmin(-0, +0) may give either zero and GCC swaps fmin's operands by context: refused."""
    with pytest.raises(NotImplementedError, match="bit-stable"):
        cprint.Printer({}).doprint(sympy.Min(P[0], S0))
