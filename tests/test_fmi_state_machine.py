"""The FMI call-sequence state machine (fmus/native/runtime/vl_lifecycle.h, the status shim,
fmus/base.py): every function in every reachable state of one unit of each kind -- pythonfmu
(FMI 2 through the shim), native FMI 2, native FMI 3 -- against the standard's tables written
out below; then the step's time checks, logging categories, the '#' escape and fmi2GetStatus.

A refused call must return fmi2Error/fmi3Error with a message naming the function and the
state, and change nothing: the serialised FMU state (every variable, the time, the hidden state,
the life-cycle state) is byte-identical before and after it.
"""

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)
from fmpy.fmi3 import FMU3Slave

from varload.fmus.native.fmi2 import RUNTIME_SOURCES
from varload.fmus.native.fmi3 import FMI2_ONLY, FMI3_SOURCES

OK, DISCARD, ERROR = 0, 2, 3
H = 0.01
KINDS = ["python", "native", "fmi3"]
STATES = ["instantiated", "initializationMode", "stepComplete", "terminated", "error"]
NAMES3 = {
    "instantiated": "Instantiated",
    "initializationMode": "InitializationMode",
    "stepComplete": "StepMode",
    "terminated": "Terminated",
    "error": "error",
}
EVERY = set(STATES)
# FMI 2.0.4 section 4.2.4, co-simulation, the states a synchronous unit reaches ("error": after
# a model error, where only getters for diagnosis, the FMU state, Reset and FreeInstance go on)
FMI2_ALLOWED = {
    "setDebugLogging": EVERY,
    "setupExperiment": {"instantiated"},
    "enterInitializationMode": {"instantiated"},
    "exitInitializationMode": {"initializationMode"},
    "terminate": {"stepComplete"},
    "reset": EVERY,
    "getReal": {"initializationMode", "stepComplete", "terminated", "error"},
    "setReal": {"instantiated", "initializationMode", "stepComplete"},
    "getFMUstate": EVERY,
    "doStep": {"stepComplete"},
    "getStatus": {"stepComplete", "terminated"},
}
# FMI 3.0 co-simulation without event mode (the Reference-FMUs' masks); fmi3EnterStepMode leaves
# Event Mode, which no unit has
FMI3_ALLOWED = {
    "setDebugLogging": EVERY,
    "enterInitializationMode": {"instantiated"},
    "exitInitializationMode": {"initializationMode"},
    "enterStepMode": set(),
    "terminate": {"stepComplete"},
    "reset": EVERY,
    "getFloat64": EVERY,
    "setFloat64": {"instantiated", "initializationMode", "stepComplete", "terminated"},
    "getFMUState": EVERY,
    "doStep": {"stepComplete"},
}


@pytest.fixture(scope="module")
def units(fmu_dir, native_dir, fmi3_dir, tmp_path_factory):
    """{kind: (unzipped ScaraPlant, FMI version)}: the plant has inputs, fixed and tunable
    parameters and outputs (FMI 3.0: conftest's to_fmi3 twin of the native unit)."""
    root = tmp_path_factory.mktemp("fsm")
    fmus = {
        "python": (fmu_dir / "ScaraPlant.fmu", 2),
        "native": (native_dir / "ScaraPlant.fmu", 2),
        "fmi3": (fmi3_dir / "ScaraPlant.fmu", 3),
    }
    return {kind: (extract(str(path), str(root / kind)), version) for kind, (path, version) in fmus.items()}


class Host:
    """One instance driven through fmpy's low-level class, every message it logs kept."""

    def __init__(self, unzipped, version, name="probe", logging_on=False):
        self.md = read_model_description(unzipped)
        self.version, self.messages, self.t = version, [], 0.0
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        kw = dict(
            guid=self.md.guid,
            unzipDirectory=unzipped,
            instanceName=name,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
        )
        if version == 2:
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log2)
            self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self.fmu = FMU2Slave(**kw)
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        else:
            self.fmu = FMU3Slave(**kw)
            self.fmu.instantiate(loggingOn=logging_on, logMessage=self._log3)

    def _log2(self, env, name, status, category, message):
        self.messages.append((status, category.decode(), message.decode()))

    def _log3(self, env, status, category, message):
        self.messages.append((status, category.decode(), message.decode()))

    def errors(self):
        return [m for s, _, m in self.messages if s == ERROR]

    def status(self, fn, *args):
        """The FMI status of ``fn(*args)`` (fmpy raises for anything worse than a warning)."""
        try:
            fn(*args)
            return OK
        except FMICallException as err:
            return err.status

    # -- the calls of the tables, valid arguments for this unit --------------------------------
    def calls(self):
        f, vr = self.fmu, self.vr
        if self.version == 2:
            return {
                "setDebugLogging": lambda: f.setDebugLogging(False, []),
                "setupExperiment": lambda: f.setupExperiment(startTime=0.0),
                "enterInitializationMode": f.enterInitializationMode,
                "exitInitializationMode": f.exitInitializationMode,
                "terminate": f.terminate,
                "reset": f.reset,
                "getReal": lambda: f.getReal([vr["m1"]]),
                "setReal": lambda: f.setReal([vr["tau[1]"]], [1.0]),
                "getFMUstate": lambda: f.freeFMUstate(f.getFMUstate()),
                "doStep": lambda: f.doStep(self.t, H),
                "getStatus": lambda: f.getStatus(0),  # fmi2DoStepStatus
            }
        return {
            "setDebugLogging": lambda: f.setDebugLogging(False, []),
            "enterInitializationMode": lambda: f.enterInitializationMode(startTime=0.0),
            "exitInitializationMode": f.exitInitializationMode,
            "enterStepMode": f.enterStepMode,
            "terminate": f.terminate,
            "reset": f.reset,
            "getFloat64": lambda: f.getFloat64([vr["m1"]]),
            "setFloat64": lambda: f.setFloat64([vr["tau[1]"]], [1.0]),
            "getFMUState": lambda: f.freeFMUState(f.getFMUState()),
            "doStep": lambda: f.doStep(self.t, H),
        }

    def start(self, name):
        return float(next(v.start for v in self.md.modelVariables if v.name == name))

    def set_real(self, names, values):
        setter = self.fmu.setReal if self.version == 2 else self.fmu.setFloat64
        setter([self.vr[n] for n in names], values)

    def get_real(self, names):
        getter = self.fmu.getReal if self.version == 2 else self.fmu.getFloat64
        return getter([self.vr[n] for n in names])

    def setup(self, stop=None):
        if self.version == 2:
            self.fmu.setupExperiment(startTime=0.0, stopTime=stop)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=0.0, stopTime=stop)

    def drive_to(self, state):
        """Take the fresh instance into ``state`` (FMI 2 names)."""
        if state == "instantiated":
            return
        self.setup()
        if state == "initializationMode":
            return
        self.fmu.exitInitializationMode()
        self.step(0.0, H)
        if state == "terminated":
            self.fmu.terminate()
        elif state == "error":  # a non-finite input: a model error, latched
            assert self.status(self.set_real, ["tau[2]"], [math.nan]) == ERROR

    def step(self, t, h):
        self.fmu.doStep(t, h)
        self.t = t + h

    def snapshot(self) -> bytes:
        """The serialised FMU state: every variable, time, hidden and life-cycle state."""
        f = self.fmu
        if self.version == 2:
            state = f.getFMUstate()
            data = f.serializeFMUstate(state)
            f.freeFMUstate(state)
        else:
            state = f.getFMUState()
            data = f.serializeFMUState(state)
            f.freeFMUState(state)
        return bytes(data)

    def free(self):
        self.fmu.freeInstance()


def fmi_name(version, call):
    return f"fmi{version}{call[0].upper()}{call[1:]}"


def walk(unzipped, version, state):
    """Call every function of the table in ``state``, each on a fresh instance, and check it."""
    table = FMI2_ALLOWED if version == 2 else FMI3_ALLOWED
    state_name = state if version == 2 else NAMES3[state]
    for call, allowed_in in table.items():
        host = Host(unzipped, version)
        try:
            host.drive_to(state)
            before, n_errors = host.snapshot(), len(host.errors())
            status = host.status(host.calls()[call])
            if state in allowed_in:
                assert status == OK, (call, state, host.errors()[n_errors:])
                continue
            assert status == ERROR, (call, state)
            new = host.errors()[n_errors:]
            assert len(new) == 1, (call, state, new)
            assert f"{fmi_name(version, call)} is not allowed in state {state_name} " in new[0], new[0]
            if state == "error":
                assert "after an earlier error: input tau[2] = nan" in new[0], new[0]
            assert host.snapshot() == before, f"refused {call} in {state} changed the FMU state"
        finally:
            host.free()


@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("kind", KINDS)
def test_every_function_in_every_state(units, kind, state):
    walk(*units[kind], state)


@pytest.mark.slow  # compiles the runtime and the shim with the sanitizers: 9 s
def test_the_walk_under_asan_and_ubsan(units, tmp_path):
    """The walk with the native units' runtime and the pythonfmu unit's status shim compiled
    -fsanitize=address,undefined (fmpy in a Python with the sanitizer runtimes preloaded; the
    pythonfmu library behind the shim as it is): no report, every assertion holds."""
    import fmpy

    from varload.fmus.build import LIFECYCLE_DIR, SHIM_SOURCE

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler (apt-get install -y gcc): the native units need one anyway")
    runtimes = [
        subprocess.run([cc, f"-print-file-name={lib}"], capture_output=True, text=True).stdout.strip()
        for lib in ("libasan.so", "libubsan.so")
    ]
    if not all(Path(r).is_absolute() for r in runtimes):
        pytest.fail(f"{cc} has no ASan/UBSan runtimes ({runtimes}): apt-get install -y libasan8 libubsan1")
    flags = [
        "-O1",
        "-g",
        "-fPIC",
        "-shared",
        "-fsanitize=address,undefined",
        "-fno-sanitize-recover=all",
        f"-I{Path(fmpy.__file__).parent / 'c-code'}",
    ]
    dirs = []
    for kind in KINDS:
        unzipped, version = units[kind]
        folder = tmp_path / kind
        shutil.copytree(unzipped, folder)
        sources = folder / "sources"
        lib = next((folder / "binaries" / ("linux64" if version == 2 else "x86_64-linux")).glob("*.so"))
        if kind == "python":  # the shim in front of pythonfmu's library
            files = [f"-I{LIFECYCLE_DIR}", str(SHIM_SOURCE), "-ldl"]
        else:
            names = (
                RUNTIME_SOURCES
                if version == 2
                else [*(f for f in RUNTIME_SOURCES if f not in FMI2_ONLY), *FMI3_SOURCES]
            )
            files = ["-std=c99", f"-I{sources}", *(str(sources / f) for f in ("model.c", *names)), "-lm"]
        done = subprocess.run([cc, *flags, "-o", str(lib), *files], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        dirs.append((str(folder), version))
    script = (
        "import sys; sys.path.insert(0, sys.argv[1]); from test_fmi_state_machine import STATES, walk\n"
        f"for d, v in {dirs!r}:\n    for s in STATES: walk(d, v, s)\nprint('walked')"
    )
    env = dict(
        os.environ,
        LD_PRELOAD=" ".join(runtimes),
        ASAN_OPTIONS="detect_leaks=0:abort_on_error=0",
        UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1",
    )
    done = subprocess.run(
        [sys.executable, "-c", script, str(Path(__file__).parent)], capture_output=True, text=True, env=env, timeout=600
    )
    assert done.returncode == 0 and "walked" in done.stdout, done.stderr[-4000:]
    assert "runtime error" not in done.stderr and "AddressSanitizer" not in done.stderr, done.stderr[-4000:]


@pytest.mark.parametrize("kind", KINDS)
def test_a_misuse_latches_nothing(units, kind):
    """Wrong state, bad time, h <= 0, a fixed parameter after initialisation: fmi2Error, and the
    next proper call works -- the outputs equal those of an instance that never saw the misuse."""
    unzipped, version = units[kind]
    clean, used = Host(unzipped, version), Host(unzipped, version)
    try:
        for host in (clean, used):
            host.setup()
            host.fmu.exitInitializationMode()
            host.set_real(["tau[1]"], [2.0])
        misuse = [
            lambda: used.step(0.0, 0.0),
            lambda: used.step(0.0, -H),
            lambda: used.step(math.nan, H),
            lambda: used.step(5.0, H),
            lambda: used.set_real(["m1"], [3.0]),
            used.calls()["enterInitializationMode"],
            used.calls()["exitInitializationMode"],
        ]
        for fn in misuse:
            assert used.status(fn) == ERROR
        for host in (clean, used):
            host.step(0.0, H)
            host.step(H, H)
        outputs = [v.name for v in clean.md.modelVariables if v.causality == "output"]
        assert used.get_real(outputs) == clean.get_real(outputs)
        assert used.get_real(["m1"]) == [used.start("m1")]  # the refused write stored nothing
    finally:
        clean.free(), used.free()


@pytest.mark.parametrize("kind", KINDS)
def test_steps_must_continue_one_another(units, kind):
    unzipped, version = units[kind]
    host = Host(unzipped, version)
    try:
        host.setup()
        host.fmu.exitInitializationMode()
        host.step(0.0, H)
        fn = f"fmi{version}DoStep"
        for t in (0.0, 2 * H, H + 1e-6, H - 2e-9):  # a repeat, a skip, off by more than the tolerance
            assert host.status(host.fmu.doStep, t, H) == ERROR, t
            assert (
                f"{fn}: currentCommunicationPoint = {t!r} s does not continue the last step, which "
                f"ended at t = {H!r} s" in host.errors()[-1]
            )
        host.step(H + 5e-10, H)  # within 1e-9 max(1, |h|): a master's rounding
        saved = host.fmu.getFMUstate() if version == 2 else host.fmu.getFMUState()
        host.step(host.t, H)
        # after a restore the expected time is the restored one
        (host.fmu.setFMUstate if version == 2 else host.fmu.setFMUState)(saved)
        assert host.status(host.fmu.doStep, host.t, H) == ERROR
        host.step(H + 5e-10 + H, H)
    finally:
        host.free()


@pytest.mark.parametrize("kind", KINDS)
def test_no_step_past_stop_time(units, kind):
    unzipped, version = units[kind]
    host = Host(unzipped, version)
    try:
        host.setup(stop=2 * H)
        host.fmu.exitInitializationMode()
        host.step(0.0, H)
        assert host.status(host.fmu.doStep, H, 1.5 * H) == ERROR
        assert (
            f"fmi{version}DoStep: the step from t = {H!r} s (h = {1.5 * H!r} s) ends past stopTime = "
            f"{2 * H!r} s" in host.errors()[-1]
        )
        host.step(H, H + 1e-12)  # ends within the tolerance of stopTime: the last step
        assert host.status(host.fmu.doStep, host.t, H) == ERROR
    finally:
        host.free()


@pytest.mark.parametrize("kind", KINDS)
def test_error_state_getters(units, kind):
    """After a model error the outputs have no value (error, NaN); parameters still read."""
    unzipped, version = units[kind]
    host = Host(unzipped, version)
    try:
        host.drive_to("error")
        getter = host.fmu.getReal if version == 2 else host.fmu.getFloat64
        assert host.get_real(["m1", "m4"]) == [host.start("m1"), host.start("m4")]
        assert host.status(getter, [host.vr["q[1]"]]) == ERROR
        assert ("fmi2GetReal" if version == 2 else "fmi3GetFloat64") in host.errors()[-1]
        assert "output q[1] has no value in state error" in host.errors()[-1]
        host.fmu.reset()  # back to instantiated, usable again
        host.t = 0.0
        host.drive_to("stepComplete")
        assert math.isfinite(host.get_real(["q[1]"])[0])
    finally:
        host.free()


def _events(host):
    return [(c, m) for s, c, m in host.messages if s == OK]


@pytest.mark.parametrize("kind", KINDS)
def test_logging_categories(units, kind):
    unzipped, version = units[kind]
    host = Host(unzipped, version, logging_on=False)
    try:
        host.setup()  # logging off: no transition is logged
        assert host.messages == []
        assert host.status(host.fmu.doStep, 0.0, H) == ERROR  # errors reach the host even so
        assert len(host.messages) == 1 and host.messages[0][:2] == (ERROR, "logStatusError")
        host.fmu.setDebugLogging(True, ["logEvents"])
        host.fmu.exitInitializationMode()
        events = _events(host)
        assert len(events) == 1 and events[0][0] == "logEvents"
        state = "stepComplete" if version == 2 else "StepMode"
        assert f"fmi{version}ExitInitializationMode: " in events[0][1] and f"-> {state}" in events[0][1]
        # an unknown category is an error naming it, and changes nothing
        assert host.status(host.fmu.setDebugLogging, True, ["logEvents", "logNonsense"]) == ERROR
        assert "unknown log category logNonsense (categories[1])" in host.errors()[-1]
        host.fmu.setDebugLogging(True, ["logStatusDiscard"])  # exactly this one now
        host.step(0.0, H)
        host.fmu.terminate()
        assert len(_events(host)) == 1
        if version == 2:
            assert host.status(host.fmu.getIntegerStatus, 0) == DISCARD
            assert host.messages[-1][:2] == (DISCARD, "logStatusDiscard")
        host.fmu.setDebugLogging(True, [])  # no categories: all of them
        host.fmu.reset()
        assert len(_events(host)) == 2 and _events(host)[-1][0] == "logEvents"
        get, put = (
            (host.fmu.getFMUstate, host.fmu.setFMUstate)
            if version == 2
            else (host.fmu.getFMUState, host.fmu.setFMUState)
        )
        put(get())
        restored = (
            "fmi2SetFMUstate: restored a state in instantiated"
            if version == 2
            else "fmi3SetFMUState: restored a state in Instantiated"
        )
        assert len(_events(host)) == 3 and f"{restored} at t = 0" in _events(host)[-1][1]
        host.fmu.setDebugLogging(False, [])
        host.setup()
        assert len(_events(host)) == 3
    finally:
        host.free()


@pytest.mark.parametrize("kind", KINDS)
def test_hash_and_percent_in_messages(units, kind):
    """FMI 2 messages are printf formats where '#r12#' names a variable: '#' and '%' doubled;
    FMI 3 messages are plain text."""
    unzipped, version = units[kind]
    host = Host(unzipped, version, name="arm#1 at 100%")
    try:
        assert host.status(host.fmu.doStep, 0.0, H) == ERROR
        expected = "arm##1 at 100%%: " if version == 2 else "arm#1 at 100%: "
        assert host.errors()[-1].startswith(expected), host.errors()[-1]
    finally:
        host.free()


@pytest.mark.parametrize("kind", ["python", "native"])
def test_get_status(units, kind):
    unzipped, _ = units[kind]
    host = Host(unzipped, 2)
    f = host.fmu
    try:
        host.setup()
        f.exitInitializationMode()
        assert f.getRealStatus(2) == 0.0  # fmi2LastSuccessfulTime before any step: the start
        host.step(0.0, H)
        host.step(H, H)
        assert f.getStatus(0) == OK and f.getRealStatus(2) == host.t
        assert f.getBooleanStatus(3) is False  # fmi2Terminated: the unit never asks to stop
        assert "pending" in f.getStringStatus(1)
        assert host.status(f.doStep, 0.0, H) == ERROR  # a refused step ...
        assert f.getStatus(0) == ERROR and f.getRealStatus(2) == host.t  # ... time unchanged
        host.step(host.t, H)
        assert f.getStatus(0) == OK
        for fn, kind_ in ((f.getRealStatus, 0), (f.getStatus, 2), (f.getIntegerStatus, 0)):
            assert host.status(fn, kind_) == DISCARD
        f.terminate()
        assert f.getRealStatus(2) == host.t
    finally:
        host.free()
