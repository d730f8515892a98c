"""The native units on every platform (fmus/native/platforms.py, study/hosts.py, cosim/host/): what a
missing toolchain or a failing compiler does, what each binary links and exports, and the four
closed loops run by the C host under Wine (x86_64-windows) and qemu-user (aarch64-linux) against
this machine's run of the same units."""

import os
import re
import shutil
import zipfile
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from varload.fmus.native import platforms as pl
from varload.study import hosts

REQUIRED = os.environ.get("VARLOAD_REQUIRE_CROSS") == "1"  # .ci/run: the cross runs may not skip
SYSTEMS = ["scara_nominal", "scara_prefilter", "crane_nominal", "crane_prefilter"]
TOL = 1e-9  # relative to max(1, |y|); measured (benchmarks/cross_platform.py): Wine <= 3.6e-12, qemu 0
# FMI 2.0's Model Exchange functions: a co-simulation-only FMI 2 unit has no reason to export them
FMI2_MODEL_EXCHANGE = {
    f"fmi2{n}"
    for n in (
        "EnterEventMode",
        "NewDiscreteStates",
        "EnterContinuousTimeMode",
        "CompletedIntegratorStep",
        "SetTime",
        "SetContinuousStates",
        "GetDerivatives",
        "GetEventIndicators",
        "GetContinuousStates",
        "GetNominalsOfContinuousStates",
    )
}
MACHO_LINKER_SYMBOLS = {"__mh_dylib_header", "___dso_handle"}  # zig's Mach-O linker defines both in every dylib
# one xdist worker runs the module: cross_units builds the 16 units for every platform once, wine_env boots one prefix
pytestmark = pytest.mark.xdist_group("platforms")


def need(what: str | None) -> None:
    """Skip, loudly, when a tool is missing; fail instead where CI requires it."""
    if what:
        if REQUIRED:
            pytest.fail(f"VARLOAD_REQUIRE_CROSS=1 but {what}")
        pytest.skip(what)


def test_platform_names_parse_with_fmi2_aliases_and_errors_name_the_choices():
    assert pl.parse("win64,linux64") == ["x86_64-windows", "x86_64-linux"]
    assert pl.parse("all") == list(pl.PLATFORMS)
    assert pl.parse(["aarch64-linux", "aarch64-linux"]) == ["aarch64-linux"]
    with pytest.raises(pl.PlatformError, match="unknown platform 'win32'.*x86_64-windows"):
        pl.parse("win32")
    assert {p.folder("2.0") for p in pl.PLATFORMS.values()} == {
        "linux64",
        "aarch64-linux",
        "win64",
        "darwin64",
        "aarch64-darwin",
    }


def test_a_missing_cross_toolchain_skips_its_platforms_with_how_to_install(native_dir, tmp_path, monkeypatch, capsys):
    from varload.study.build_command import cross_build as _cross_build

    fmu = Path(shutil.copy(native_dir / "CranePlant.fmu", tmp_path))
    before = zipfile.ZipFile(fmu).namelist()
    monkeypatch.setattr(pl, "zig", lambda: None)
    assert _cross_build(Namespace(platforms=None), [fmu]) == 0  # the default set skips what it cannot build
    out = capsys.readouterr().out
    for t in ("aarch64-linux", "x86_64-windows", "x86_64-darwin", "aarch64-darwin"):
        assert f"skipped {t}: no zig (the cross compiler): pip install ziglang" in out
    assert "platforms: x86_64-linux (1 native FMUs)" in out
    assert zipfile.ZipFile(fmu).namelist() == before
    assert _cross_build(Namespace(platforms="win64"), [fmu]) == 1  # named explicitly: an error
    assert "failed x86_64-windows: no zig" in capsys.readouterr().err


@pytest.mark.slow
def test_a_failing_compiler_stops_only_its_platform(native_dir, tmp_path, monkeypatch):
    need(pl.missing("aarch64-linux"))
    fmu = Path(shutil.copy(native_dir / "ScaraReference.fmu", tmp_path))
    bad = pl.Platform("x86_64-darwin", "darwin64", ".dylib", "no_such_arch-macos")
    monkeypatch.setitem(pl.PLATFORMS, "x86_64-darwin", bad)
    failed = pl.add_binaries(fmu, ["x86_64-darwin", "aarch64-linux"], cache=None)
    assert list(failed) == ["x86_64-darwin"] and "failed" in failed["x86_64-darwin"]
    assert "no_such_arch" in failed["x86_64-darwin"]  # the compiler's own message
    assert set(pl.binaries(fmu)) == {"x86_64-linux", "aarch64-linux"}


# -- every unit on every platform ------------------------------------------------------------
@pytest.fixture(scope="module")
def cross_units(native_dir, fmi3_dir, tmp_path_factory):
    """{"2.0" / "3.0": folder} of copies of conftest's native units and their FMI 3 twins
    (fmi3_dir, to_fmi3 of the same units) with every platform."""
    need(pl.missing("x86_64-windows"))
    root = tmp_path_factory.mktemp("cross")
    fmi2, fmi3 = root / "native", root / "fmi3"
    fmi2.mkdir()
    fmi3.mkdir()
    units = [Path(shutil.copy(f, fmi2)) for f in sorted(native_dir.glob("*.fmu"))]
    units += [Path(shutil.copy(fmi3_dir / f.name, fmi3)) for f in list(units)]
    failed = pl.cross_build(units, list(pl.PLATFORMS))
    assert not failed, failed
    return {"2.0": fmi2, "3.0": fmi3}


def _standard_functions(fmu: zipfile.ZipFile, version: str) -> set[str]:
    """The functions the standard header the unit was compiled with declares (FMIx_Export ...)."""
    header = fmu.read(f"sources/fmi{version[0]}Functions.h").decode()
    return set(re.findall(rf"FMI{version[0]}_Export\s+fmi{version[0]}\w+TYPE\s+(fmi{version[0]}\w+)\s*;", header))


def _inspect(data: bytes, suffix: str, identifier: str):
    """(needed libraries, exported names, machine, extra facts) of a shared library."""
    try:
        import lief
    except ImportError:
        need("no lief, which reads PE / ELF / Mach-O: pip install lief")
    lief.logging.disable()  # its notes on empty sections are not findings
    b = lief.parse(list(data))
    if suffix == ".dll":
        exports = {e.name for e in b.get_export().entries}
        return {i.name for i in b.imports}, exports, str(b.header.machine).split(".")[-1], {}
    if suffix == ".so":
        exports = {s.name for s in b.exported_symbols}
        return set(b.libraries), exports, str(b.header.machine_type).split(".")[-1], {}
    exports = (
        {e.symbol.name for e in b.dyld_info.exports}
        if b.has_dyld_info
        else {e.symbol.name for e in b.dyld_exports_trie.exports}
    )
    kinds = lief.MachO.LoadCommand.TYPE
    id_name = [c.name for c in b.commands if c.command == kinds.ID_DYLIB]
    libs = {c.name for c in b.commands if c.command == kinds.LOAD_DYLIB}
    minos = b.build_version.minos if b.has_build_version else b.version_min.version
    signed = any(c.command == kinds.CODE_SIGNATURE for c in b.commands)  # Apple silicon loads signed code only
    return (
        libs,
        exports,
        str(b.header.cpu_type).split(".")[-1],
        {"id": id_name, "minos": list(minos)[:2], "signed": signed},
    )


MACHINES = {
    "x86_64-linux": "X86_64",
    "aarch64-linux": "AARCH64",
    "x86_64-windows": "AMD64",
    "x86_64-darwin": "X86_64",
    "aarch64-darwin": "ARM64",
}


@pytest.mark.slow
@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_every_binary_needs_only_the_os_and_exports_only_fmi(cross_units, version):
    seen = 0
    for path in sorted(cross_units[version].glob("*.fmu")):
        with zipfile.ZipFile(path) as z:
            standard = _standard_functions(z, version)
            assert len(standard) >= 40, "the header's FMI functions could not be read"
            if version == "2.0" and b"<ModelExchange" not in z.read("modelDescription.xml"):
                standard -= FMI2_MODEL_EXCHANGE
            found = pl.binaries(path)
            assert set(found) == set(pl.PLATFORMS), f"{path.name}: {sorted(found)}"
            for t, entry in found.items():
                p = pl.PLATFORMS[t]
                libs, exports, machine, facts = _inspect(z.read(entry), p.suffix, path.stem)
                if p.suffix == ".so":
                    assert libs <= {"libc.so.6", "libm.so.6"}, (path.name, t, libs)
                elif p.suffix == ".dll":  # KERNEL32 and the Universal C Runtime's API sets only
                    assert all(n == "KERNEL32.dll" or n.startswith("api-ms-win-crt-") for n in libs), libs
                else:
                    assert libs == {"/usr/lib/libSystem.B.dylib"}, (path.name, t, libs)
                    assert facts["id"] == [f"@rpath/{path.stem}.dylib"]
                    assert facts["signed"] or t == "x86_64-darwin"
                    assert facts["minos"] == ([10, 13] if t == "x86_64-darwin" else [11, 0])
                    exports = {e[1:] for e in exports - MACHO_LINKER_SYMBOLS}  # C names have a leading _
                assert machine == MACHINES[t], (path.name, t, machine)
                assert exports == standard, (path.name, t, sorted(exports - standard), sorted(standard - exports))
                seen += 1
    assert seen == 8 * len(pl.PLATFORMS)


@pytest.mark.slow
def test_a_cached_binary_is_the_one_a_fresh_build_makes(cross_units, tmp_path):
    fmu = cross_units["2.0"] / "CranePlant.fmu"
    with zipfile.ZipFile(fmu) as z:
        version, identifier, files = pl.fmu_sources(z)
        for n in z.namelist():
            if n.startswith("sources/"):
                (tmp_path / Path(n).name).write_bytes(z.read(n))
        for t, entry in pl.binaries(fmu).items():
            if t == pl.host():
                continue
            fresh = pl.compile_binary(t, tmp_path, files, identifier + pl.PLATFORMS[t].suffix, cache=None)
            assert fresh == z.read(entry), f"{t}: a fresh build differs from the FMU's (cached) binary"


# -- the closed loops where they can run ----------------------------------------------------
@pytest.fixture(scope="module")
def cross_ssp(cross_units, tmp_path_factory):
    from tests.conftest import pack_systems

    return pack_systems(cross_units["2.0"], tmp_path_factory.mktemp("cross_ssp"))


@pytest.fixture(scope="module")
def wine_env(tmp_path_factory):
    need(hosts.runner("x86_64-windows")[1])
    with hosts.wine_session(tmp_path_factory.mktemp("wineprefix")) as env:
        yield env


def _worst(a, b):
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


@pytest.mark.slow
@pytest.mark.parametrize("version", ["2", "3"])
@pytest.mark.parametrize("target", [pl.host(), "x86_64-windows", "aarch64-linux"])
@pytest.mark.parametrize("system", SYSTEMS)
def test_the_closed_loop_on_the_other_platform_equals_this_machines_run(
    cross_ssp, cross_units, request, tmp_path, system, target, version
):
    from varload.cosim.master import Master

    need(hosts.runner(target)[1])
    env = request.getfixturevalue("wine_env") if target.endswith("windows") else None
    for point, step, stop, params in hosts.closed_loop_runs(system):
        with Master(cross_ssp / f"{system}.ssp", params) as master:
            ref = master.run(stop, step)
        work = tmp_path / f"{point}_{step}"
        code, res, err = hosts.run_system(
            cross_ssp / f"{system}.ssp",
            target,
            work,
            stop=stop,
            step=step,
            parameters=params,
            fmi=version,
            fmi3_dir=cross_units["3.0"],
            env=env,
        )
        assert code == 0, f"{target} host: exit {code}\n{err[-2000:]}"
        assert res.dtype.names == ref.dtype.names and len(res) == len(ref) == round(stop / step) + 1
        tol = 0.0 if target == pl.host() else TOL  # this machine's host runs the master's own loop: bit for bit
        for name in ref.dtype.names:
            assert _worst(res[name], ref[name]) <= tol, (
                f"{system} {point} h={step} {name}: {_worst(res[name], ref[name]):.3g}"
            )


def _messages(err: str) -> list[str]:
    return [line for line in err.splitlines() if "status 3" in line]  # the units' fmi2Error / fmi3Error lines


@pytest.fixture(scope="module")
def plant_alone(cross_units, tmp_path_factory):
    """ScaraPlant with only tau[1] connected (SSP wants a connection): nothing overwrites tau[2]."""
    from varload.cosim.ssp import SystemSpec, pack

    spec = SystemSpec(
        "plant_alone",
        "ScaraPlant, tau[1] from the reference",
        {"reference": "ScaraReference", "plant": "ScaraPlant"},
        (("reference", "y[1]", "plant", "tau[1]"),),
        {},
        1.0,
    )
    return pack(spec, cross_units["2.0"], tmp_path_factory.mktemp("alone"))


@pytest.mark.slow
@pytest.mark.parametrize("version", ["2", "3"])
@pytest.mark.parametrize("target", ["x86_64-windows", "aarch64-linux"])
def test_bad_inputs_fail_with_the_same_message_as_on_this_machine(
    cross_ssp, cross_units, plant_alone, request, tmp_path, target, version
):
    need(hosts.runner(target)[1])
    env = request.getfixturevalue("wine_env") if target.endswith("windows") else None
    cases = {
        "m4 = -1": (cross_ssp / "scara_nominal.ssp", {"plant": {"m4": -1.0}}),
        "NaN input": (plant_alone, {"plant": {"tau[2]": float("nan")}}),
        "crane m = NaN": (cross_ssp / "crane_nominal.ssp", {"plant": {"m": float("nan")}}),
    }
    for case, (ssp, params) in cases.items():
        outcomes = [
            hosts.run_system(
                ssp,
                t,
                tmp_path / case.replace(" ", "_") / t,
                stop=0.1,
                step=1e-2,
                parameters=params,
                fmi=version,
                fmi3_dir=cross_units["3.0"],
                env=env,
            )
            for t in (pl.host(), target)
        ]
        (code_here, _, err_here), (code_there, _, err_there) = outcomes
        assert code_here == code_there == 6, (case, code_here, code_there, err_there[-1000:])  # 3 + Error
        assert _messages(err_here) and _messages(err_here) == _messages(err_there), (case, err_here, err_there)


@pytest.mark.slow
def test_varload_build_puts_every_platform_into_the_ssps_and_the_containers(cross_units, fmu_dir, tmp_path, capsys):
    from varload.study.cli import main

    out = tmp_path / "build"
    designs = [a for system in ("scara", "crane") for a in ("--design", str(fmu_dir / f"{system}.json"))]
    assert main(["build", "--out", str(out), *designs]) == 0
    assert f"platforms: {', '.join(pl.PLATFORMS)} (16 native FMUs)" in capsys.readouterr().out
    for archive in sorted(out.glob("ssp/*.ssp")) + sorted(out.glob("systems/*.fmu")):
        with zipfile.ZipFile(archive) as z:
            inner = [n for n in z.namelist() if n.endswith(".fmu")]  # an SSP's units
            folders = {n.split("/binaries/")[0] for n in z.namelist() if "/binaries/" in n}  # a container's
            assert inner or folders, archive.name
            for n in inner:
                (tmp_path / "x.fmu").write_bytes(z.read(n))
                assert set(pl.binaries(tmp_path / "x.fmu")) == set(pl.PLATFORMS), (archive.name, n)
            for folder in folders:
                found = {
                    n.split("/binaries/")[1].split("/")[0] for n in z.namelist() if n.startswith(folder + "/binaries/")
                }
                assert found == {p.fmi2 for p in pl.PLATFORMS.values()}, (archive.name, folder, found)
