"""Third-party hosts: a missing host fails the run, unless it is named in VARLOAD_SKIP_HOSTS
(comma-separated, e.g. VARLOAD_SKIP_HOSTS=libcosim), which skips with that reason, loudly."""

import importlib
import os
import sysconfig
import zipfile
from pathlib import Path

import pytest

from varload.cosim.ssp import parameter_set_xml


def require_host(name: str, module: str):
    skipped = {h.strip() for h in os.environ.get("VARLOAD_SKIP_HOSTS", "").split(",") if h.strip()}
    try:
        return importlib.import_module(module)
    except (ImportError, OSError) as err:  # OSError: a host's own shared library is missing
        if isinstance(err, OSError) and "libtbb" in str(err):
            err = OSError(f"{err}; ecos needs Debian's libtbb12 (apt-get install -y libtbb12)")
        if name in skipped:
            pytest.skip(f"host {name} not installed ({err}); skipped because VARLOAD_SKIP_HOSTS names it")
        pytest.fail(
            f"host {name} is missing ({err}): pip install '.[test]' installs it; "
            f"set VARLOAD_SKIP_HOSTS={name} to skip it on purpose",
            pytrace=False,
        )


def non_python_host_env(with_python: bool = True, path_prefix: str | None = None) -> dict:
    """The environment of a host that is not a Python process: this interpreter's libpython
    preloaded and this environment's site-packages on PYTHONPATH (docs/fmus.md: what the
    importing machine needs); ``with_python=False`` strips both, to show what happens without them."""
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONPATH")}
    if with_python:
        env["LD_PRELOAD"] = str(Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY"))
        env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    if path_prefix:
        env["PATH"] = f"{path_prefix}{os.pathsep}{env.get('PATH', '')}"
    return env


def variant(ssp: Path, dest: Path, *, proxy: bool, values: dict) -> Path:
    """The same .ssp with every FMU source as ``proxyfmu://localhost?file=...`` (``proxy``) and
    the parameter sets of the units in ``values`` rewritten with them (the CLI's only way to
    run a vertex)."""
    with zipfile.ZipFile(ssp) as src, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "SystemStructure.ssd" and proxy:
                text = data.decode()
                for fmu in {n for n in src.namelist() if n.endswith(".fmu")}:
                    text = text.replace(f'source="{fmu}"', f'source="proxyfmu://localhost?file={fmu}"')
                data = text.encode()
            unit = Path(item.filename).stem
            if item.filename.endswith(".ssv") and unit in values:
                data = parameter_set_xml(values[unit])
            dst.writestr(item, data)
    return dest
