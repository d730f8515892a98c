"""Running another platform's native units on this machine: the C host under Wine or qemu-user.

``compile_host(tuple)`` builds ``cosim/host/varload_host.c`` (the master's C loop with an FMU
loader) with that platform's toolchain (``platforms``), ``runner(tuple)`` says how this machine
executes it (directly, Debian's wine64, Debian's qemu-user with the aarch64 C library of
libc6-arm64-cross), and ``run_system`` co-simulates an SSP's closed loop with the platform's
binaries inside its units and returns fmpy's structured array. macOS binaries have no runner
here: they are built and their exports checked, never executed.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import zipfile
from contextlib import contextmanager
from pathlib import Path

from varload.fmus.native import platforms as pl

AARCH64_SYSROOT = Path("/usr/aarch64-linux-gnu")  # Debian's libc6-arm64-cross
WINE_ENV = {"WINEDEBUG": "-all", "WINEDLLOVERRIDES": "mscoree,mshtml="}  # no Mono / Gecko prompts


def _wine() -> tuple[str | None, str | None]:
    """(wine64, wineserver) paths: PATH first, then where Debian's wine64 puts them."""
    wine = (
        shutil.which("wine64")
        or shutil.which("wine")
        or ("/usr/lib/wine/wine64" if Path("/usr/lib/wine/wine64").is_file() else None)
    )
    server = shutil.which("wineserver") or (
        "/usr/lib/wine/wineserver" if Path("/usr/lib/wine/wineserver").is_file() else None
    )
    return wine, server


def runner(tuple_: str) -> tuple[list[str] | None, str | None]:
    """(the command prefix that runs a ``tuple_`` executable here, None) or (None, why not)."""
    if tuple_ == pl.host():
        return [], None
    if tuple_ == "x86_64-windows":
        wine, _ = _wine()
        return ([wine], None) if wine else (None, "no Wine: apt-get install wine64")
    if tuple_ == "aarch64-linux":
        qemu = shutil.which("qemu-aarch64") or shutil.which("qemu-aarch64-static")
        if qemu is None:
            return None, "no qemu-user: apt-get install qemu-user"
        if not (AARCH64_SYSROOT / "lib" / "ld-linux-aarch64.so.1").is_file():
            return None, f"no aarch64 C library in {AARCH64_SYSROOT}: apt-get install libc6-arm64-cross"
        return [qemu, "-L", str(AARCH64_SYSROOT)], None
    return None, f"{tuple_} binaries cannot be executed on this machine (no emulator for it here)"


def host_path(tuple_: str, path: Path) -> str:
    """``path`` as the platform's program sees it (Wine maps / to drive Z:)."""
    return "Z:" + str(path).replace("/", "\\") if tuple_.endswith("windows") else str(path)


def host_uri(tuple_: str, path: Path) -> str:
    return "file:///Z:" + str(path) if tuple_.endswith("windows") else Path(path).as_uri()


def compile_host(tuple_: str, fallback: Path, cache="default") -> Path:
    """The C host for ``tuple_`` (``varload_host`` or ``.exe``), compiled once per source and
    toolchain into the binary cache (into ``fallback`` when there is no cache)."""
    import fmpy

    from varload.cosim.host import KERNEL, SOURCE

    why = pl.missing(tuple_)
    if why:
        raise RuntimeError(why)
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    name = "varload_host.exe" if tuple_.endswith("windows") else "varload_host"
    flags = ["-std=c99", "-O1", "-ffp-contract=off", "-Wall", f"-I{headers}", f"-I{SOURCE.parent}"]
    libs = [] if tuple_.endswith("windows") else ["-ldl"]  # dlopen is in libdl before glibc 2.34
    h = hashlib.sha256(" ".join([*flags[:4], *libs, tuple_, pl.toolchain_version(tuple_)]).encode())
    for f in (SOURCE, KERNEL, *sorted(headers.glob("fmi[23]*.h"))):
        h.update(f.read_bytes())
    root = pl.cache_root() if cache == "default" else cache
    exe = (Path(root) / "hosts" / h.hexdigest()[:40] if root is not None else Path(fallback)) / name
    if exe.is_file():
        return exe
    with tempfile.TemporaryDirectory(prefix="varload_host_") as tmp:  # zig leaves a .pdb / .lib beside it
        out = Path(tmp) / name
        done = subprocess.run(
            [*pl.compiler(tuple_), *flags, "-o", str(out), str(SOURCE), *libs], capture_output=True, text=True
        )
        if done.returncode != 0 or not out.is_file():
            raise RuntimeError(f"compiling the {tuple_} host failed:\n{done.stderr[-3000:]}")
        pl.store(exe, out.read_bytes())
    if not exe.is_file():
        raise RuntimeError(f"could not write the {tuple_} host to {exe}")
    return exe


@contextmanager
def wine_session(prefix: Path):
    """A Wine server kept up for the runs inside (``wineserver -p``), stopped after (``-k``):
    without it every run waits ~3 s for Wine's background processes to let go of its output."""
    _, server = _wine()
    env = {**os.environ, **WINE_ENV, "WINEPREFIX": str(prefix)}
    Path(prefix).mkdir(parents=True, exist_ok=True)
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}  # a pipe would be held open by the server
    if server:
        subprocess.run([server, "-p"], env=env, **quiet)
    wine, _ = _wine()
    if wine and not (Path(prefix) / "system.reg").is_file():  # a new prefix: set it up before the timed runs
        subprocess.run([wine, "wineboot", "--init"], env=env, stdin=subprocess.DEVNULL, timeout=600, **quiet)
    try:
        yield env
    finally:
        if server:
            subprocess.run([server, "-k"], env=env, **quiet)


def run_system(
    ssp: Path,
    tuple_: str,
    work: Path,
    *,
    stop: float,
    step: float,
    parameters=None,
    record=None,
    fmi: str = "2",
    fmi3_dir: Path | None = None,
    env=None,
    timeout: float = 600,
):
    """Co-simulate ``ssp`` with the ``tuple_`` binaries of its units through the C host.

    Parameters
    ----------
    ssp : Path
        A system whose native units carry a ``tuple_`` binary.
    tuple_ : str
        The platform (``platforms.PLATFORMS``); it must have a ``runner`` here.
    work : Path
        A folder for the plan, the unpacked FMI 3 units and the CSV.
    stop, step : float
        The run (from 0).
    parameters, record :
        As ``cosim.master.Master`` takes them.
    fmi : {"2", "3"}
        Run the SSP's FMI 2.0 units, or their FMI 3.0 twins (``fmi3_dir/<Model>.fmu``).
    env : dict, optional
        The process environment (``wine_session``'s for Windows).

    Returns
    -------
    (int, numpy.ndarray or None, str)
        The host's exit code (0; 3 + the FMI status of a failing call), the result (the rows
        that completed), and what the units logged and the host said (stderr).
    """
    from varload.cosim.host import plan
    from varload.cosim.master import Master
    from varload.cosim.results import read_csv

    prefix, why = runner(tuple_)
    if prefix is None:
        raise RuntimeError(why)
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    exe = compile_host(tuple_, work)
    p = pl.PLATFORMS[tuple_]
    with Master(ssp, parameters, record) as master:
        libraries = {}
        for name in master.order:
            unit = master.units[name]
            identifier = unit.md.coSimulation.modelIdentifier
            if fmi == "3":
                folder = work / f"fmi3_{identifier}"
                if not folder.is_dir():
                    with zipfile.ZipFile(Path(fmi3_dir) / f"{identifier}.fmu") as z:
                        z.extractall(folder)
                from fmpy import read_model_description

                token = read_model_description(folder).guid  # fmpy keeps instantiationToken there
            else:
                folder, token = Path(unit._dir), unit.md.guid
            library = folder / "binaries" / p.folder(fmi + ".0") / f"{identifier}{p.suffix}"
            if not library.is_file():
                raise RuntimeError(
                    f"{name}: {identifier} has no {tuple_} binary "
                    f"({library.relative_to(folder)}): build it with varload build --platforms {tuple_}"
                )
            resources = (
                host_path(tuple_, folder / "resources") + ("\\" if tuple_.endswith("windows") else "/")
                if fmi == "3"
                else host_uri(tuple_, folder / "resources")
            )  # FMI 3: a path, FMI 2: a URI
            libraries[name] = (host_path(tuple_, library), token, resources)
        text = plan(master, stop=stop, step=step, libraries=libraries, fmi=fmi)
        (work / "plan.txt").write_text(text)
        out = work / "result.csv"
        out.unlink(missing_ok=True)
        # files, not pipes: Wine's background processes inherit them and would hold a pipe open
        with open(work / "stdout.txt", "w") as so, open(work / "stderr.txt", "w") as se:
            done = subprocess.run(
                [*prefix, host_path(tuple_, exe), host_path(tuple_, work / "plan.txt"), host_path(tuple_, out)],
                stdin=subprocess.DEVNULL,
                stdout=so,
                stderr=se,
                env=env,
                timeout=timeout,
                cwd=work,
            )
    result = read_csv(out) if out.is_file() and out.stat().st_size else None
    return done.returncode, result, (work / "stderr.txt").read_text(errors="replace")


# a Table corner of each machine (the tests' and the benchmark's, as tests/test_native.py's)
CORNER = {"scara": {"plant": {"m4": 4.0, "Fv[1]": 0.2, "Fv[2]": 0.8}}, "crane": {"plant": {"m": 1.6, "M": 0.2}}}


def closed_loop_runs(system: str):
    """(point, step, stop, parameters) of the runs that check a platform on ``system``: the
    nominal point and a Table corner, each over the full horizon at h = 10 ms and for 1 s at
    h = 1 ms, with one RK4 substep per step as the study runs."""
    from .systems import SYSTEMS, substep_overrides

    for point in ("nominal", "corner"):
        for step, stop in ((1e-2, SYSTEMS[system].stop_time), (1e-3, 1.0)):
            params = substep_overrides(system, step)
            for unit, values in (CORNER[system.split("_")[0]] if point == "corner" else {}).items():
                params.setdefault(unit, {}).update(values)
            yield point, step, stop, params
