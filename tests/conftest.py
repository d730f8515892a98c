"""Shared fixtures: the FMUs are built once per test session into a temporary folder.

``python -m pytest`` runs in two pytest-xdist workers (pyproject.toml); each worker is a session
of its own, with its own temporary folder and its own FMUs. What the workers of one run share is
the folder above theirs (``run_folder``): the cache of native builds and the locks of
``one_worker_at_a_time``."""

import contextlib
import fcntl
import json
import os
from pathlib import Path

# One BLAS / OpenMP thread per process, set before numpy is first imported; the xdist workers and
# every host a test starts inherit it. OpenBLAS's spinning thread pools fight over the two cores
# (the study's batch workers set the same, cosim/executors.py _worker_setup): with them one in-process
# ecos test is many times slower in a two-worker run (docs/performance.md, "The test suite").
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402


def run_folder(tmp_path_factory) -> Path:
    """This run's own temporary folder: the xdist workers' common parent, else the session's
    basetemp. pytest removes it after a passing run (tmp_path_retention_policy = "failed")."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@contextlib.contextmanager
def one_worker_at_a_time(tmp_path_factory, name: str):
    """This run's lock ``name`` (an flock in ``run_folder``): a second worker waits here until the
    first is done, then finds what the first left in the shared cache instead of building it too."""
    with open(run_folder(tmp_path_factory) / f"{name}.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        yield


def pytest_collection_modifyitems(config, items):
    """Under xdist, the tests marked ``xdist_early`` first: xdist hands out the groups
    (``xdist_group``) first, then single tests in this order, and a worker that got a
    minutes-long test last would finish long after the other. Serial runs keep pytest's order."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        items.sort(key=lambda item: item.get_closest_marker("xdist_early") is None)  # stable


@pytest.fixture(scope="session", autouse=True)
def native_cache(tmp_path_factory):
    """This run's own cache of native builds (fmus.native.fmi2): the tests neither read what
    an earlier build left in ~/.cache nor leave anything there; builds within the run share it,
    across xdist workers too (the cache writes each entry under a temporary name, then renames it)."""
    before = os.environ.get("VARLOAD_CACHE")
    cache = run_folder(tmp_path_factory) / "native_cache"
    cache.mkdir(exist_ok=True)
    os.environ["VARLOAD_CACHE"] = str(cache)
    yield Path(os.environ["VARLOAD_CACHE"])
    if before is None:
        os.environ.pop("VARLOAD_CACHE", None)
    else:
        os.environ["VARLOAD_CACHE"] = before


def make_designs(folder):
    """Two small pre-filter designs (not the H-infinity ones: fast to build, easy to check) that keep
    their loops stable at every Table corner: per channel a lag 0.5/(s + a) + d with a weak
    coupling between channels (A sub-diagonal 0.1, C[1, n] = 0.01). SCARA: a = 0.05,
    d = 0.8 (feedthrough, error wiring: closed-loop poles <= -0.35); crane: a = 1, d = 0
    (no feedthrough, additive wiring)."""
    designs = []
    for system, n, a, d in (("scara", 4, 0.05, 0.8), ("crane", 2, 1.0, 0.0)):
        A = -a * np.eye(n) + np.diag([0.1] * (n - 1), -1)
        B = np.eye(n)
        C = 0.5 * np.eye(n)
        C[0, -1] = 0.01
        D = d * np.eye(n)
        path = folder / f"{system}.json"
        path.write_text(
            json.dumps({"system": system, "K": {"A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist()}})
        )
        designs.append(path)
    return designs


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    from varload.fmus.build import build_all

    root = tmp_path_factory.mktemp("fmus")
    build_all(root, make_designs(root))
    return root


@pytest.fixture(scope="session")
def native_dir(fmu_dir, tmp_path_factory):
    """The native twins (fmus/native) of the units in ``fmu_dir``: built by the first xdist worker
    that needs them (one process per core), copied from the shared cache by the other."""
    from varload.fmus.build import native_twins

    out = fmu_dir.parent / "native"
    with one_worker_at_a_time(tmp_path_factory, "native_twins"):
        native_twins(sorted(fmu_dir.glob("*.fmu")), out)
    return out


@pytest.fixture(scope="session")
def fmi3_dir(native_dir):
    """The FMI 3.0 twins (fmus/native/fmi3.py) of the native units."""
    from varload.fmus.native.fmi3 import to_fmi3

    out = native_dir.parent / "fmi3"
    for fmu in sorted(native_dir.glob("*.fmu")):
        to_fmi3(fmu, out)
    return out


@pytest.fixture(scope="session", params=["python", "native"])
def any_fmu_dir(request):
    """The units of either kind: a test taking it runs on the pythonfmu and on the native units."""
    return request.getfixturevalue("fmu_dir" if request.param == "python" else "native_dir")


def pack_systems(units, out):
    """The four systems of study/systems.py packed with the FMUs in ``units`` into ``out``."""
    from varload.cosim.ssp import pack
    from varload.study.systems import SOURCE_DIR, SYSTEMS

    for spec in SYSTEMS.values():
        pack(spec, units, out, sources=SOURCE_DIR)
    return out


@pytest.fixture(scope="session")
def native_ssp_dir(native_dir):
    return pack_systems(native_dir, native_dir.parent / "native_ssp")


@pytest.fixture(scope="session", params=["python", "native"])
def any_ssp_dir(request):
    """The four systems of either kind of unit (``ssp_dir`` or ``native_ssp_dir``)."""
    return request.getfixturevalue("ssp_dir" if request.param == "python" else "native_ssp_dir")


@pytest.fixture(scope="session")
def ssp_dir(fmu_dir):
    return pack_systems(fmu_dir, fmu_dir / "ssp")


def design_filter(fmu_dir, system):
    """The test design of ``system`` as the LinearFilter the monolithic loop uses."""
    from varload.controllers.linear import LinearFilter

    K = json.loads((fmu_dir / f"{system}.json").read_text())["K"]
    return LinearFilter(*(np.array(K[k], dtype=float) for k in "ABCD"))


def build_containers(ssp_dir, out):
    """Every .ssp of ``ssp_dir`` as a container FMU (cosim/container.py) in ``out``."""
    from varload.study.containers import build as build_container

    for ssp in sorted(ssp_dir.glob("*.ssp")):
        build_container(ssp, out)
    return out


@pytest.fixture(scope="session")
def container_dir(ssp_dir):
    """The four closed loops as container FMUs, built once."""
    return build_containers(ssp_dir, ssp_dir.parent / "systems")


@pytest.fixture(scope="session")
def native_container_dir(native_ssp_dir):
    """The four closed loops of native units as container FMUs."""
    return build_containers(native_ssp_dir, native_ssp_dir.parent / "native_systems")


COMMA_LOCALE = "de_DE.UTF-8"


@pytest.fixture(scope="session")
def comma_locale(tmp_path_factory):
    """A locale whose decimal point is a comma (what a German desktop host gets from
    setlocale(LC_ALL, "")), generated with localedef when the machine lacks it (by one xdist
    worker at a time: both would write the same locale archive)."""
    import shutil
    import subprocess

    def present():
        listed = subprocess.run(["locale", "-a"], capture_output=True, text=True).stdout.lower().split()
        return "de_de.utf8" in listed or "de_de.utf-8" in listed

    # .ci/run sets VARLOAD_REQUIRE_LOCALE=1: there the locale checks may not skip
    skip = pytest.fail if os.environ.get("VARLOAD_REQUIRE_LOCALE") == "1" else pytest.skip
    with one_worker_at_a_time(tmp_path_factory, "comma_locale"):
        if shutil.which("locale") and present():
            return COMMA_LOCALE
        if shutil.which("localedef") is None:
            skip(
                f"SKIPPED LOUDLY: no {COMMA_LOCALE} and no localedef to generate it "
                "(apt-get install -y locales): the comma-decimal locale checks did not run"
            )
        done = subprocess.run(["localedef", "-i", "de_DE", "-f", "UTF-8", COMMA_LOCALE], capture_output=True, text=True)
        if done.returncode != 0 or not present():
            skip(
                f"SKIPPED LOUDLY: localedef could not generate {COMMA_LOCALE} ({done.stderr.strip()[-300:]}): "
                "the comma-decimal locale checks did not run"
            )
    return COMMA_LOCALE
