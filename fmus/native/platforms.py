"""The platforms a native unit carries a binary for, and the toolchains that build them.

A native FMU (FMI 2.0 or 3.0) is its generated C in ``sources/`` plus one shared library per
platform in ``binaries/``. The build machine's own platform (x86_64 Linux here) is compiled with
the machine's ``cc`` (``fmus/native/fmi2.py``, ``fmi3.py``); every other platform with
``zig cc`` from the ``ziglang`` PyPI package, one install that targets Windows, Linux on
aarch64 and both macOS architectures with their C libraries inside (``pip install ziglang``,
or ``pip install 'varload[cross]'``). ``add_binaries`` compiles an FMU's own sources for the
platforms asked and writes the libraries into it; a missing toolchain or a failing compiler
is reported per platform and never stops the others.

Folder names (``binaries/<name>/``): FMI 3.0 uses its platform tuples; FMI 2.0 standardises
only win64, linux64 and darwin64 (x86_64) and, from 2.0.4 on, says "for any other platforms the
platform tuples defined in FMI 3.0" should be used, so aarch64 Linux and Apple silicon get
``aarch64-linux`` and ``aarch64-darwin`` in FMI 2.0 as well.

Every binary is cached by the SHA-256 of what it is made of (the source files' bytes, the
target, the flags and the compiler's version), so a cached binary is the one a fresh build makes.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import platform as _host
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cache, lru_cache
from pathlib import Path

# the flags of fmus/native/fmi2.py (no FMA: the same sums on every platform), without -fPIC
COMMON_FLAGS = ("-std=c99", "-O1", "-ffp-contract=off", "-shared", "-Wall")
INSTALL_ZIG = "pip install ziglang (or pip install 'varload[cross]')"


@dataclass(frozen=True)
class Platform:
    """One target: its FMI 3 tuple, its FMI 2 folder, the library suffix and zig's target."""

    tuple: str
    fmi2: str
    suffix: str
    zig_target: str
    flags: tuple[str, ...] = ()

    def folder(self, fmi_version: str) -> str:
        """``binaries/<folder>`` of this platform in an FMU of ``fmi_version`` ("2.0" or "3.0")."""
        return self.fmi2 if fmi_version.startswith("2") else self.tuple


# glibc 2.17 (2012): the oldest zig links against, so the aarch64 units load on old boards too;
# macOS 10.13 / 11.0: zig's default minimum is the newest macOS, which older Macs refuse
PLATFORMS = {
    p.tuple: p
    for p in (
        Platform("x86_64-linux", "linux64", ".so", "x86_64-linux-gnu.2.17", ("-fPIC",)),
        Platform("aarch64-linux", "aarch64-linux", ".so", "aarch64-linux-gnu.2.17", ("-fPIC", "-g0")),
        # -g0 / -s: no debug information, which holds build paths (-s: no PDB beside the DLL, no debug
        # directory with its path and stamp)
        Platform("x86_64-windows", "win64", ".dll", "x86_64-windows-gnu", ("-s",)),
        Platform("x86_64-darwin", "darwin64", ".dylib", "x86_64-macos.10.13", ("-g0",)),
        Platform("aarch64-darwin", "aarch64-darwin", ".dylib", "aarch64-macos.11.0", ("-g0",)),
    )
}
ALIASES = {"linux64": "x86_64-linux", "win64": "x86_64-windows", "darwin64": "x86_64-darwin"}


class PlatformError(ValueError):
    """A platform name that is not one of PLATFORMS (the message lists them)."""


def host() -> str:
    """The tuple of the machine the build runs on (its binary is compiled with ``cc``)."""
    machine = {"amd64": "x86_64", "arm64": "aarch64"}.get(_host.machine().lower(), _host.machine().lower())
    system = {"linux": "linux", "darwin": "darwin", "win32": "windows"}.get(sys.platform, sys.platform)
    return f"{machine}-{system}"


def parse(names: str | list[str] | None) -> list[str]:
    """Platform tuples from a comma-separated list or a list (FMI 2 names allowed; "all")."""
    if names is None:
        return list(PLATFORMS)
    items = names.split(",") if isinstance(names, str) else list(names)
    out = []
    for item in (i.strip() for i in items):
        if not item:
            continue
        if item == "all":
            out += [p for p in PLATFORMS if p not in out]
            continue
        name = ALIASES.get(item, item)
        if name not in PLATFORMS:
            raise PlatformError(
                f"unknown platform {item!r}: choose from {', '.join(PLATFORMS)} (or {', '.join(ALIASES)}, all)"
            )
        if name not in out:
            out.append(name)
    return out


@lru_cache(maxsize=1)
def zig() -> tuple[str, ...] | None:
    """The command that runs zig (the ziglang package's, else a ``zig`` on PATH), or None."""
    if importlib.util.find_spec("ziglang") is not None:
        return (sys.executable, "-m", "ziglang")
    found = shutil.which("zig")
    return (found,) if found else None


@cache
def toolchain_version(tuple_: str) -> str:
    """What names the compiler of ``tuple_`` in a cache key (``cc --version`` or zig's)."""
    if tuple_ == host():
        cc = shutil.which("cc") or shutil.which("gcc")
        return subprocess.run([cc, "--version"], capture_output=True, text=True).stdout if cc else ""
    command = zig()
    return (
        "zig " + subprocess.run([*command, "version"], capture_output=True, text=True).stdout.strip() if command else ""
    )


def missing(tuple_: str) -> str | None:
    """Why ``tuple_`` cannot be built here and how to get its toolchain, or None."""
    if tuple_ == host():
        if shutil.which("cc") or shutil.which("gcc"):
            return None
        return "no C compiler (cc/gcc) on PATH: apt-get install -y gcc"
    return None if zig() else f"no zig (the cross compiler): {INSTALL_ZIG}"


def compiler(tuple_: str) -> list[str]:
    """The C compiler of ``tuple_``: this machine's ``cc``, else ``zig cc -target ...``."""
    if tuple_ == host():
        return [shutil.which("cc") or shutil.which("gcc")]
    return [*zig(), "cc", "-target", PLATFORMS[tuple_].zig_target]


def command(tuple_: str, sources: Path, files: list[str], output: Path) -> list[str]:
    """The compiler call that builds the shared library ``output`` for ``tuple_`` from ``files``
    in ``sources``."""
    p = PLATFORMS[tuple_]
    extra = list(p.flags)
    if p.suffix == ".dylib":  # the install name defaults to the build path; the host's rpath finds it
        extra.append(f"-Wl,-install_name,@rpath/{output.name}")
    return [
        *compiler(tuple_),
        *COMMON_FLAGS,
        *extra,
        f"-I{sources}",
        "-o",
        str(output),
        *(str(sources / f) for f in files),
        "-lm",
    ]


def cache_root() -> Path | None:
    from .fmi2 import cache_dir

    root = cache_dir()
    return None if root is None else root / "native" / "binaries"


def binary_key(tuple_: str, sources: Path, files: list[str], name: str) -> str:
    """SHA-256 of what the binary is made of: every file in ``sources`` (the compiled ones and
    the headers they include), the file list, the target, the compile command's flags and the
    compiler's version."""
    h = hashlib.sha256(f"varload-binary 1 {tuple_} {name} {' '.join(files)}\0".encode())
    h.update(" ".join(command(tuple_, Path("S"), files, Path(name))[1:]).encode() + b"\0")
    h.update(toolchain_version(tuple_).encode() + b"\0")
    for f in sorted(sources.iterdir()):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def compile_binary(tuple_: str, sources: Path, files: list[str], name: str, cache="default") -> bytes:
    """The shared library ``name`` for ``tuple_`` from ``files`` in ``sources`` (cached).

    Raises
    ------
    RuntimeError
        The toolchain is missing (the message says how to install it) or the compiler failed
        (its message, shortened).
    """
    why = missing(tuple_)
    if why:
        raise RuntimeError(why)
    root = cache_root() if cache == "default" else cache
    key = binary_key(tuple_, sources, files, name)
    kept = None if root is None else Path(root) / key[:40] / name
    if kept is not None and kept.is_file():
        return kept.read_bytes()
    with tempfile.TemporaryDirectory(prefix=f"varload_{tuple_}_") as tmp:
        # relative paths from a fixed layout: no temporary folder's name reaches the binary
        shutil.copytree(sources, Path(tmp) / "src")
        (Path(tmp) / "out").mkdir()
        cmd = command(tuple_, Path("src"), files, Path("out") / name)
        done = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
        output = Path(tmp) / "out" / name  # beside it zig leaves an import library (.lib) no FMU needs
        if done.returncode != 0 or not output.is_file():
            raise RuntimeError(f"{' '.join(cmd[:6])} ... failed:\n{(done.stderr or done.stdout)[-3000:]}")
        data = output.read_bytes()
    if kept is not None:
        store(kept, data)
    return data


def store(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` under a unique temporary name, then rename it: a parallel build
    never sees half a file; a cache that cannot be written costs time, not the build."""
    part = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, part = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(part, 0o755)
        os.replace(part, path)
        part = None
    except OSError:
        pass
    finally:
        if part is not None:
            Path(part).unlink(missing_ok=True)


def fmu_sources(z: zipfile.ZipFile) -> tuple[str, str, list[str]]:
    """(fmiVersion, modelIdentifier, the C files to compile) of an FMU with sources/."""
    md = ET.fromstring(z.read("modelDescription.xml"))
    version = md.get("fmiVersion")
    identifier = md.find("CoSimulation").get("modelIdentifier")
    if version.startswith("2"):
        files = [f.get("name") for f in md.findall("CoSimulation/SourceFiles/File")]
    else:
        build = ET.fromstring(z.read("sources/buildDescription.xml"))
        files = [f.get("name") for f in build.iter("SourceFile")]
    if not files:
        raise RuntimeError(f"{z.filename}: no C sources listed to compile")
    return version, identifier, files


def add_binaries(fmu: Path, platforms: list[str], cache="default", workers: int = 2) -> dict[str, str]:
    """Compile ``fmu``'s own sources/ for each of ``platforms`` and write them into ``fmu``.

    Parameters
    ----------
    fmu : Path
        A native unit (FMI 2.0 or 3.0) with its sources/; rewritten in place.
    platforms : list of str
        Platform tuples (``parse``); the one already in the FMU is compiled again only if absent.
    cache : Path, None or "default"
        Where compiled binaries are kept (default under ``fmus.native.fmi2.cache_dir()``).
    workers : int
        Compilers run at once.

    Returns
    -------
    dict
        ``{tuple: reason}`` of every platform that was not built (missing toolchain, compiler
        error); empty when all were.
    """
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as z:
        version, identifier, files = fmu_sources(z)
        names = set(z.namelist())
        with tempfile.TemporaryDirectory(prefix="varload_cross_") as tmp:
            sources = Path(tmp)
            for n in names:
                if n.startswith("sources/") and not n.endswith("/") and n != "sources/buildDescription.xml":
                    (sources / Path(n).name).write_bytes(z.read(n))
            jobs = {}
            for t in platforms:
                p = PLATFORMS[t]
                entry = f"binaries/{p.folder(version)}/{identifier}{p.suffix}"
                if entry not in names:
                    jobs[t] = entry

            def build(t):
                try:
                    return t, compile_binary(t, sources, files, identifier + PLATFORMS[t].suffix, cache), None
                except (RuntimeError, OSError, subprocess.SubprocessError) as err:  # that platform's, not the build's
                    return t, None, f"{type(err).__name__}: {err}" if not isinstance(err, RuntimeError) else str(err)

            with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
                results = list(pool.map(build, jobs))
    failed = {t: why for t, _, why in results if why}
    built = {jobs[t]: data for t, data, why in results if not why}
    if built:
        part = fmu.with_name(f".{os.getpid()}.{fmu.name}")
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                if item.filename not in built:  # a binary that appeared meanwhile is replaced, not doubled
                    dst.writestr(item, src.read(item))
            for entry in sorted(built):  # a fixed date: the same binaries make the same archive entry
                info = zipfile.ZipInfo(entry, date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type, info.external_attr = zipfile.ZIP_DEFLATED, 0o755 << 16
                dst.writestr(info, built[entry])
        os.replace(part, fmu)
    return failed


def binaries(fmu: Path) -> dict[str, str]:
    """``{tuple: entry}`` of the shared libraries an FMU carries for the platforms above."""
    with zipfile.ZipFile(fmu) as z:
        md = ET.fromstring(z.read("modelDescription.xml"))
        names = set(z.namelist())
    version = md.get("fmiVersion")
    identifier = md.find("CoSimulation").get("modelIdentifier")
    found = {}
    for t, p in PLATFORMS.items():
        entry = f"binaries/{p.folder(version)}/{identifier}{p.suffix}"
        if entry in names:
            found[t] = entry
    return found


def cross_build(fmus: list[Path], platforms: list[str], cache="default", workers: int = 2) -> dict[str, str]:
    """``add_binaries`` for every FMU in ``fmus``; ``{tuple: reason}`` of the platforms that
    failed or could not be tried (the first unit's reason), the others built into every FMU."""
    wanted = [t for t in platforms if t != host()]  # the build machine's binary is already inside
    failed = {t: why for t in wanted if (why := missing(t))}
    todo = [t for t in wanted if t not in failed]
    if not todo:
        return failed
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        for result in pool.map(lambda f: add_binaries(f, todo, cache, workers=1), fmus):
            for t, why in result.items():
                failed.setdefault(t, why)
    return failed
