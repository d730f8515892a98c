"""Source FMUs that link: the four units of the SCARA pre-filter loop, each compiled from the C
files its modelDescription (FMI 2) or sources/buildDescription.xml (FMI 3) lists with
FMI2_FUNCTION_PREFIX / FMI3_FUNCTION_PREFIX = "<modelIdentifier>_", linked into one program with
a small C host (c_host/linked_host.c) that co-simulates the closed loop -- the same numbers as the
project's master on the shipped binaries, a rollback master (Get/DoStep/Set/DoStep) bit for bit
the same without recomputing the pre-filter's matrix exponential, the same output under a
comma-decimal locale, and the same again built with ASan + UBSan and run under valgrind."""

import shutil
import struct
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from varload.cosim.master import Master
from varload.fmus.native.fmi2 import CFLAGS

pytestmark = [
    pytest.mark.slow,  # compiles four units twice (FMI 2 and 3), once more sanitized
    pytest.mark.xdist_group("linked_sources"),
]  # each link once, in one xdist worker

HERE = Path(__file__).resolve().parent
H, N = 2e-3, 500
SYSTEM = "scara_prefilter"
BAD = {"ScaraPlant": ("m4", -1.0)}  # a fresh instance with this parameter fails at initialisation
FLAGS = [f for f in CFLAGS if f not in ("-fPIC", "-shared")] + ["-Wall", "-DVL_COUNT_EXPM"]
SANITIZE = ["-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]


def listed_sources(fmu: Path, dest: Path) -> tuple[str, str, list[str]]:
    """(modelIdentifier, guid, the C files the FMU says to compile): its sources/ into ``dest``."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        for name in z.namelist():
            if name.startswith("sources/") and not name.endswith("/"):
                (dest / Path(name).name).write_bytes(z.read(name))
    if root.get("fmiVersion") == "2.0":
        cs = root.find("CoSimulation")
        return cs.get("modelIdentifier"), root.get("guid"), [f.get("name") for f in cs.find("SourceFiles")]
    build = ET.parse(dest / "buildDescription.xml").getroot()
    files = [f.get("name") for f in build.iter("SourceFile")]
    return root.find("CoSimulation").get("modelIdentifier"), root.get("instantiationToken"), files


def link(fmus: list[Path], version: int, dest: Path, extra: list[str]) -> tuple[Path, dict]:
    """The host with every unit's sources linked in; {modelIdentifier: (table index, guid)}."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler (apt-get install -y gcc): the linked-sources test needs one")
    dest.mkdir(parents=True)
    jobs, table = [], {}
    for index, fmu in enumerate(fmus):
        folder = dest / fmu.stem
        folder.mkdir()
        ident, guid, files = listed_sources(fmu, folder)
        table[ident] = (index, guid)
        jobs += [
            [
                cc,
                *FLAGS,
                *extra,
                f"-DFMI{version}_FUNCTION_PREFIX={ident}_",
                f"-I{folder}",
                "-c",
                str(folder / f),
                "-o",
                str(folder / f"{f}.o"),
            ]
            for f in files
        ]
    (dest / "units.h").write_text("#define VARLOAD_UNITS " + " ".join(f"X({i}_)" for i in table) + "\n")
    headers = dest / fmus[0].stem  # the FMI headers the unit ships
    jobs.append(
        [
            cc,
            *FLAGS,
            *extra,
            f"-DFMI_VERSION={version}",
            f"-I{dest}",
            f"-I{headers}",
            "-c",
            str(HERE / "c_host" / "linked_host.c"),
            "-o",
            str(dest / "host.o"),
        ]
    )
    with ThreadPoolExecutor(max_workers=2) as pool:
        for done in pool.map(lambda cmd: subprocess.run(cmd, capture_output=True, text=True), jobs):
            assert done.returncode == 0, " ".join(done.args) + "\n" + done.stderr[-3000:]
    exe = dest / "host"
    done = subprocess.run(
        [cc, *extra, "-o", str(exe), str(dest / "host.o"), *map(str, sorted(dest.glob("*/*.o"))), "-lm"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr[-3000:]  # before the fix: 63 / 29 multiple definitions
    return exe, table


def _bits(value: float) -> str:
    return struct.pack(">d", value).hex()


def plan(master: Master, table: dict, folder: Path) -> str:
    """The host's input: the master's exchange order, ports, buffer slots and parameters."""
    types = {"Real": 0, "Integer": 1, "Boolean": 2}
    words = [_bits(H), N, len(master.order), len(master.buffer)]
    for name in master.order:
        u = master.units[name]
        ident = u.md.coSimulation.modelIdentifier
        index, guid = table[ident]
        params = [
            (types[u.variables[k].type], u.variables[k].valueReference, _bits(float(v)))
            for k, v in master.parameters[name].items()
        ]
        outs = master.outputs[name]
        port = master.ports[name]
        bad_name, bad_value = BAD.get(ident, (None, 0.0))
        words += [
            index,
            guid,
            (folder / ident).as_uri(),
            len(params),
            *[w for p in params for w in p],
            len(outs),
            master.slot[(name, outs[0].name)] if outs else 0,
            *[v.valueReference for v in outs],
            len(port.early_vrs),
            *[w for p in zip(port.early_vrs, port.early_src) for w in p],
            len(port.late_vrs),
            *[w for p in zip(port.late_vrs, port.late_src) for w in p],
            u.variables[bad_name].valueReference if bad_name else -1,
            _bits(bad_value),
        ]
    return " ".join(map(str, words)) + "\n"


def run(exe: Path, text: str, locale: str = "-", mode: str = "plain", wrapper=()) -> subprocess.CompletedProcess:
    done = subprocess.run([*wrapper, str(exe), locale, mode], input=text, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-4000:]
    return done


def rows(stdout: str) -> np.ndarray:
    lines = [line.split()[1:] for line in stdout.splitlines() if line.startswith("row")]
    return np.array([[struct.unpack(">d", bytes.fromhex(w))[0] for w in line] for line in lines])


def lines_of(stdout: str, tag: str) -> list[list[str]]:
    return [line.split()[1:] for line in stdout.splitlines() if line.startswith(tag + " ")]


@pytest.fixture(scope="module")
def system(native_ssp_dir, native_dir, fmi3_dir):
    """(the .ssp, its units' native FMI 2 and FMI 3 FMUs (conftest's to_fmi3 twins), the master's
    result on the binaries)."""
    ssp = native_ssp_dir / f"{SYSTEM}.ssp"
    with Master(ssp) as m:
        idents = [u.md.coSimulation.modelIdentifier for u in m.units.values()]
        reference = m.run(stop_time=N * H, step_size=H)
        columns = {s: f"{n}.{v}" for (n, v), s in m.slot.items()}
    fmi2 = [native_dir / f"{i}.fmu" for i in idents]
    fmi3 = [fmi3_dir / f.name for f in fmi2]
    return ssp, {2: fmi2, 3: fmi3}, reference, columns


@pytest.fixture(scope="module", params=[2, 3])
def linked(request, system, tmp_path_factory):
    """(FMI version, the linked host, its plan, the plain run in the C locale)."""
    ssp, fmus, _, _ = system
    dest = tmp_path_factory.mktemp(f"linked{request.param}") / "build"
    exe, table = link(fmus[request.param], request.param, dest, [])
    with Master(ssp) as m:
        text = plan(m, table, dest)
    return request.param, exe, text, run(exe, text)


def test_linked_units_cosimulate_as_the_master_does(linked, system):
    _, _, reference, columns = system
    version, _, _, done = linked
    ours = rows(done.stdout)
    assert ours.shape == (N + 1, len(columns))
    worst = max(
        np.max(np.abs(ours[:, s] - reference[c]) / np.maximum(1.0, np.abs(reference[c]))) for s, c in columns.items()
    )
    assert worst <= 1e-12, f"FMI {version}: linked sources differ from the master by {worst:.3g}"
    assert max(np.ptp(reference[c]) for c in columns.values()) > 1e-2  # a trajectory, not constants


def test_state_checks_and_error_paths(linked):
    version, _, _, done = linked
    checks = {(unit, what): int(status) for unit, what, status in lines_of(done.stdout, "check")}
    for unit in ("ScaraReference_", "ScaraPlant_", "ScaraFeedback_", "ScaraPreFilter_"):
        assert checks[(unit, "get_state")] == checks[(unit, "serialize")] == checks[(unit, "deserialize")] == 0
        assert checks[(unit, "set_state")] == 0 and checks[(unit, "restored_step_same")] == 1
        assert checks[(unit, "bad_h")] == 3, (unit, checks)  # fmi2Error / fmi3Error
    for unit in ("ScaraPlant_", "ScaraFeedback_", "ScaraPreFilter_"):  # the units with inputs
        assert checks[(unit, "nan_input")] == 3 and checks[(unit, "step_after_nan")] == 3
    assert checks[("ScaraPlant_", "bad_parameter")] == 3
    assert "parameter m4 = -1.0" in done.stderr and "must be > 0" in done.stderr  # the messages reached the logger
    assert "input " in done.stderr and "is not finite" in done.stderr


def test_rollback_is_bit_identical_and_recomputes_no_matrix_exponential(linked):
    _, exe, text, plain = linked
    rolled = run(exe, text, mode="rollback")
    assert rolled.stdout == plain.stdout  # every row, every state hash, every check
    counts = dict(lines_of(plain.stdout, "expm"))
    assert int(counts["ScaraPreFilter_"]) == 1  # the counter counts: one exponential for the one h
    assert dict(lines_of(rolled.stdout, "expm")) == counts  # 500 SetFMUstate calls, no expm more


def test_comma_decimal_locale_changes_nothing(linked, comma_locale):
    _, exe, text, plain = linked
    german = run(exe, text, locale=comma_locale)
    assert german.stdout == plain.stdout  # rows, state hashes (byte-identical states), checks
    assert german.stderr == plain.stderr  # every message, character for character
    assert f"step size -1.0 at t = {N * H + H!r} s" in german.stderr  # Python's repr, not "1,002"


def test_identical_histories_give_identical_state_bytes(linked):
    _, exe, text, plain = linked
    again = run(exe, text)
    states = lines_of(plain.stdout, "state") + lines_of(plain.stdout, "failed_state")
    assert states == lines_of(again.stdout, "state") + lines_of(again.stdout, "failed_state")
    assert len(states) == 4 + 3  # every unit's, and a latched error's of the three with inputs


def test_sanitized_build_reports_nothing(system, tmp_path, comma_locale):
    """ASan + UBSan (no recovery: the first report fails the run) over both FMI versions: the
    closed loop, the rollback, the error paths, the state functions and free, in the comma locale."""
    ssp, fmus, _, _ = system
    for version in (2, 3):
        exe, table = link(fmus[version], version, tmp_path / f"asan{version}", SANITIZE)
        with Master(ssp) as m:
            text = plan(m, table, tmp_path / f"asan{version}")
        for mode in ("plain", "rollback"):
            done = run(exe, text, locale=comma_locale, mode=mode)
            assert "runtime error" not in done.stderr and "Sanitizer" not in done.stderr, done.stderr[-4000:]
            assert len(lines_of(done.stdout, "check")) >= 30


def test_valgrind_sees_no_uninitialised_bytes(linked, tmp_path):
    """The states are written whole (serialised and hashed): a failure text with stack garbage
    after its end would show in valgrind as a conditional jump on uninitialised values."""
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is not installed (apt-get install -y valgrind)")
    _, exe, text, _ = linked
    short = text.replace(f" {N} ", " 20 ", 1)  # the same units, 20 steps
    done = run(exe, short, wrapper=("valgrind", "-q", "--error-exitcode=99", "--track-origins=yes"))
    assert "uninitialised" not in done.stderr and "Invalid" not in done.stderr, done.stderr[-4000:]
