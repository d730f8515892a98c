"""Lifetime: many instantiate/free cycles in one process, and a clean process exit.

Two pythonfmu 0.7 bugs are worked around in the build (fmus/build.py ENTRY) and the status
shim (fmus/shim/status_shim.c); these tests fail on FMUs built without the workarounds:
~60 KiB leaked per instantiation, and an exit-time read of freed memory in the library's
destructor (the intermittent "corrupted double-linked list").
"""

import json
import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

pytestmark = [
    pytest.mark.slow,  # a thousand FMU cycles and valgrind
    pytest.mark.xdist_group("lifetime"),
]  # one xdist worker runs the cycles (module fixture, 3 min)

HERE = Path(__file__).resolve().parent
CYCLES = 1000
# per-cycle growth after the first 10 %: measured 1.5-3 KiB (native memory pythonfmu's
# fmi2Instantiate never releases); the unpatched build leaks ~60 KiB
MAX_GROWTH_KIB = 8.0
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


def run_child(fmu: Path, tmp: Path, n: int) -> dict:
    tmp.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, TMPDIR=str(tmp), OPENBLAS_NUM_THREADS="1")
    done = subprocess.run(
        [sys.executable, str(HERE / "lifetime_child.py"), str(fmu), str(n)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert done.returncode == 0, f"{fmu.name}: child exited {done.returncode}\n{done.stderr[-2000:]}"
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def lifetimes(any_fmu_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("lifetime")
    with ThreadPoolExecutor(max_workers=2) as pool:  # one child per core
        futures = {m: pool.submit(run_child, any_fmu_dir / f"{m}.fmu", root / m, CYCLES) for m in MODELS}
        return {m: f.result() for m, f in futures.items()}


@pytest.mark.parametrize("model", MODELS)
def test_a_thousand_cycles_do_not_grow_memory_sys_path_or_temp(lifetimes, model):
    r = lifetimes[model]
    growth_kib = (r["rss_end"] - r["rss_warm"]) * 1024 / (r["n"] - r["warm"])
    assert growth_kib < MAX_GROWTH_KIB, f"{model}: {growth_kib:.1f} KiB per cycle ({r})"
    assert r["sys_path_after"] == r["sys_path_before"], r
    assert r["leftover"] == [], f"{model}: extracted folders left behind: {r['leftover'][:5]}"
    # pythonfmu's library: the first copy stays mapped (STB_GNU_UNIQUE symbols), no other
    assert r["mapped_copies"] <= 1, r


def valgrind_errors(text: str, needle: str) -> list[str]:
    """valgrind error records (Invalid read/write/free, Mismatched free) naming ``needle``."""
    blocks = re.split(r"\n==\d+== \n", text)
    kinds = ("Invalid read", "Invalid write", "Invalid free", "Mismatched free")
    return [b for b in blocks if any(k in b for k in kinds) and needle in b]


def test_process_exit_after_freeing_reads_no_freed_memory(any_fmu_dir, tmp_path):
    """Exit after an instance was freed: valgrind sees no invalid access in pythonfmu's
    library (before the shim's fix: an invalid read in finalizePythonInterpreter of the
    shared_ptr block the exit handlers had already freed)."""
    if shutil.which("valgrind") is None:
        if "valgrind" in os.environ.get("VARLOAD_SKIP_HOSTS", "").split(","):
            pytest.skip("VARLOAD_SKIP_HOSTS names valgrind: exit-time memory check skipped on purpose")
        pytest.fail(
            "valgrind is not installed (apt-get install -y valgrind); "
            "set VARLOAD_SKIP_HOSTS=valgrind to skip this check on purpose"
        )
    script = tmp_path / "child.py"
    script.write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(HERE.parent)!r})\n"
        "from cosim.unit import Unit\n"
        "with Unit(sys.argv[1], 'u') as u:\n"
        "    u.initialize(); u.step(0.0, 1e-3)\n"
    )
    env = dict(os.environ, PYTHONMALLOC="malloc", TMPDIR=str(tmp_path))
    done = subprocess.run(
        ["valgrind", "-q", "--num-callers=16", sys.executable, str(script), str(any_fmu_dir / "ScaraPlant.fmu")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    bad = valgrind_errors(done.stderr, "pythonfmu-export") + valgrind_errors(done.stderr, "ScaraPlant.so")
    assert not bad, "invalid memory access in the unit's library:\n" + "\n\n".join(bad)[:4000]
    assert "finalizePythonInterpreter" not in done.stderr, done.stderr[-3000:]
