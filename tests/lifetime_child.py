"""Child process of tests/test_lifetime.py: instantiate/initialise/step/free one FMU N times.

Run as ``python tests/lifetime_child.py FMU N``; prints one JSON line with the resident set
size after 10 % of the cycles and at the end, sys.path's length before and after, the
leftover extracted folders and how many copies of pythonfmu's library are still mapped.
"""

import json
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from varload.cosim.unit import Unit  # noqa: E402


def rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def mapped_copies() -> int:
    with open("/proc/self/maps") as f:
        return len({line.split()[-1] for line in f if "pythonfmu-export" in line})


def main(path: str, n: int) -> dict:
    warm = max(1, n // 10)
    path_before = len(sys.path)
    rss_warm = None
    for k in range(n):
        with Unit(path, f"cycle{k}", logging_on=False) as unit:
            unit.initialize()
            unit.step(0.0, 1e-3)
        if k + 1 == warm:
            rss_warm = rss_mib()
    return {
        "rss_warm": rss_warm,
        "rss_end": rss_mib(),
        "warm": warm,
        "n": n,
        "sys_path_before": path_before,
        "sys_path_after": len(sys.path),
        "leftover": sorted(os.listdir(tempfile.gettempdir())),
        "mapped_copies": mapped_copies(),
    }


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], int(sys.argv[2]))), flush=True)
