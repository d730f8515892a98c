"""The Model Exchange call sequence of the native units (runtime/vl_lifecycle.h, the ME table).

Every ME function in every state an ME instance reaches, FMI 2.0 (section 3.2.3) and FMI 3.0
(section 3.2), each on a fresh CranePlant instance (it has states, inputs and event indicators):
an allowed call returns OK, any other fmi*Error with one message naming the function and the
state, and the FMU state unchanged. Then a whole ME life cycle under ASan and UBSan.
"""

import ctypes
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import extract
from fmpy.fmi1 import FMICallException
from me_host import MeUnit

from varload.fmus.native.fmi2 import RUNTIME_SOURCES
from varload.fmus.native.fmi3 import FMI2_ONLY, FMI3_SOURCES

OK, ERROR = 0, 3
STATES = ["instantiated", "initializationMode", "eventMode", "continuousTimeMode", "terminated", "error"]
NAMES3 = {
    "instantiated": "Instantiated",
    "initializationMode": "InitializationMode",
    "eventMode": "EventMode",
    "continuousTimeMode": "ContinuousTimeMode",
    "terminated": "Terminated",
    "error": "error",
}
EVERY = set(STATES)
READ = {"initializationMode", "eventMode", "continuousTimeMode", "terminated", "error"}
ALLOWED = {  # FMI 2 names; the FMI 3 differences below
    "setDebugLogging": EVERY,
    "enterInitializationMode": {"instantiated"},
    "exitInitializationMode": {"initializationMode"},
    "terminate": {"eventMode", "continuousTimeMode"},
    "reset": EVERY,
    "getReal": READ,
    "setReal": {"instantiated", "initializationMode", "eventMode", "continuousTimeMode"},
    "enterEventMode": {"eventMode", "continuousTimeMode"},
    "newDiscreteStates": {"eventMode"},
    "enterContinuousTimeMode": {"eventMode"},
    "completedIntegratorStep": {"continuousTimeMode"},
    "setTime": {"eventMode", "continuousTimeMode"},
    "setContinuousStates": {"continuousTimeMode"},
    "getContinuousStates": READ,
    "getNominalsOfContinuousStates": READ,
    "getDirectionalDerivative": READ,
    "doStep": set(),
}
FMI3_CHANGES = {"getReal": {"instantiated"} | READ, "setReal": ALLOWED["setReal"] | {"terminated"}}
FMI3_NAMES = {"getReal": "getFloat64", "setReal": "setFloat64", "newDiscreteStates": "updateDiscreteStates"}


def _calls(unit: MeUnit) -> dict:
    f, v3 = unit.fmu, unit.fmi3
    calls = {
        "setDebugLogging": lambda: f.setDebugLogging(False, []),
        "enterInitializationMode": (lambda: f.enterInitializationMode(startTime=0.0))
        if v3
        else f.enterInitializationMode,
        "exitInitializationMode": f.exitInitializationMode,
        "terminate": f.terminate,
        "reset": f.reset,
        "getReal": lambda: unit.get(["m"]),
        "setReal": lambda: unit.set({"F": 0.1}),
        "enterEventMode": f.enterEventMode,
        "newDiscreteStates": f.updateDiscreteStates if v3 else f.newDiscreteStates,
        "enterContinuousTimeMode": f.enterContinuousTimeMode,
        "completedIntegratorStep": f.completedIntegratorStep,
        "setTime": lambda: f.setTime(0.0),
        "setContinuousStates": lambda: unit.set_states([0.0, 2.0, 0, 0, 0, 0]),
        "getContinuousStates": unit.get_states,
        "getNominalsOfContinuousStates": lambda: f.getNominalsOfContinuousStates(
            (unit.nx * ctypes.c_double)(), unit.nx
        ),
        "getDirectionalDerivative": lambda: unit.directional(["der(x[4])"], ["x[3]"], [1.0]),
    }
    calls["doStep"] = lambda: _do_step(unit)
    return calls


def _do_step(unit):
    """fmi*DoStep on a Model Exchange instance: the symbol is in the library (co-simulation)."""
    fn = getattr(unit.fmu.dll, "fmi3DoStep" if unit.fmi3 else "fmi2DoStep")
    c, t, h = ctypes.c_void_p(unit.fmu.component), ctypes.c_double(0.0), ctypes.c_double(0.01)
    if unit.fmi3:
        flag, last = ctypes.c_bool(False), ctypes.c_double()
        status = fn(
            c, t, h, ctypes.c_bool(True), ctypes.byref(flag), ctypes.byref(flag), ctypes.byref(flag), ctypes.byref(last)
        )
    else:
        status = fn(c, t, h, ctypes.c_int(1))
    if status != 0:
        raise FMICallException("doStep", status)


def _drive_to(unit: MeUnit, state):
    if state == "instantiated":
        return
    if not unit.fmi3:
        unit.fmu.setupExperiment(startTime=0.0)
    unit.fmu.enterInitializationMode(**({"startTime": 0.0} if unit.fmi3 else {}))
    if state == "initializationMode":
        return
    unit.fmu.exitInitializationMode()
    if state == "eventMode":
        return
    unit.event_update()
    unit.continuous()
    if state == "terminated":
        unit.fmu.enterEventMode()
        unit.fmu.terminate()
    elif state == "error":  # a non-finite state: a model error, latched
        with pytest.raises(FMICallException):
            unit.set_states([0.0, math.nan, 0, 0, 0, 0])


def _status(fn):
    try:
        fn()
        return OK
    except FMICallException as err:
        return err.status


def walk(fmu, tmp, version, state):
    """Every call of the table in ``state``, each on a fresh instance."""
    unzipped = extract(str(fmu), str(Path(tmp) / f"unzipped_{version}_{state}"))
    for call, allowed in ALLOWED.items():
        allowed = FMI3_CHANGES.get(call, allowed) if version == 3 else allowed
        unit = MeUnit(unzipped, None)
        try:
            _drive_to(unit, state)
            n = len(unit.messages)
            status = _status(_calls(unit)[call])
            new = [m for m in unit.messages[n:] if "error" in m.lower() or "not allowed" in m]
            if state in allowed:
                assert status == OK, (version, call, state, unit.messages[n:])
                continue
            assert status == ERROR, (version, call, state)
            name = FMI3_NAMES.get(call, call) if version == 3 else call
            function = f"fmi{version}{name[0].upper()}{name[1:]}"
            state_name = NAMES3[state] if version == 3 else state
            assert len(new) == 1 and f"{function} is not allowed in state {state_name} " in new[0], (call, state, new)
        finally:
            unit.free()


@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("version", [2, 3])
def test_every_model_exchange_function_in_every_state(native_dir, fmi3_dir, tmp_path, version, state):
    walk((native_dir if version == 2 else fmi3_dir) / "CranePlant.fmu", tmp_path, version, state)


@pytest.mark.slow  # compiles the runtime with the sanitizers
def test_the_model_exchange_walk_under_asan_and_ubsan(native_dir, fmi3_dir, tmp_path):
    """The walk with the runtime compiled -fsanitize=address,undefined: no report."""
    import zipfile

    cc = shutil.which("cc") or shutil.which("gcc")
    runtimes = [
        subprocess.run([cc, f"-print-file-name={lib}"], capture_output=True, text=True).stdout.strip()
        for lib in ("libasan.so", "libubsan.so")
    ]
    if not all(Path(r).is_absolute() for r in runtimes):
        pytest.fail(f"{cc} has no ASan/UBSan runtimes ({runtimes}): apt-get install -y libasan8 libubsan1")
    fmus = []
    for version, folder in ((2, native_dir), (3, fmi3_dir)):
        src = folder / "CranePlant.fmu"
        unzipped = tmp_path / f"v{version}"
        zipfile.ZipFile(src).extractall(unzipped)
        sources = unzipped / "sources"
        names = (
            RUNTIME_SOURCES if version == 2 else [*(f for f in RUNTIME_SOURCES if f not in FMI2_ONLY), *FMI3_SOURCES]
        )
        lib = next((unzipped / "binaries" / ("linux64" if version == 2 else "x86_64-linux")).glob("*.so"))
        done = subprocess.run(
            [
                cc,
                "-std=c99",
                "-O1",
                "-g",
                "-fPIC",
                "-shared",
                "-fsanitize=address,undefined",
                "-fno-sanitize-recover=all",
                f"-I{sources}",
                "-o",
                str(lib),
                *(str(sources / f) for f in ("model.c", *names)),
                "-lm",
            ],
            capture_output=True,
            text=True,
        )
        assert done.returncode == 0, done.stderr
        repacked = tmp_path / f"CranePlant{version}.fmu"
        shutil.make_archive(str(repacked.with_suffix("")), "zip", unzipped)
        repacked.with_suffix(".zip").rename(repacked)
        fmus.append((str(repacked), version))
    script = (
        "import sys; sys.path.insert(0, sys.argv[1]); from test_me_state_machine import STATES, walk\n"
        f"for f, v in {fmus!r}:\n    for s in STATES: walk(f, sys.argv[2], v, s)\nprint('walked')"
    )
    env = dict(
        os.environ,
        LD_PRELOAD=" ".join(runtimes),
        ASAN_OPTIONS="detect_leaks=0:abort_on_error=0",
        UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1",
    )
    done = subprocess.run(
        [sys.executable, "-c", script, str(Path(__file__).parent), str(tmp_path / "walk")],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert done.returncode == 0 and "walked" in done.stdout, done.stderr[-4000:]
    assert "runtime error" not in done.stderr and "AddressSanitizer" not in done.stderr, done.stderr[-4000:]
