"""What the native units cost to build (fmus.build.native_twins): with an empty build cache
(tracing, generating and compiling every unit, two processes) and with a filled one (copies).

    python benchmarks/native_build_time.py BUILD_DIR   # BUILD_DIR/fmus: the pythonfmu units,
                                                       # e.g. out/build of varload reproduce
"""

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("--out", default="benchmarks/results/native_build_time.json")
    args = ap.parse_args()
    from varload.fmus.build import native_twins

    units = sorted((Path(args.build) / "fmus").glob("*.fmu"))
    with tempfile.TemporaryDirectory(prefix="varload_bench_cache_") as cache:
        os.environ["VARLOAD_CACHE"] = cache  # a cache of its own: the first build is cold
        times = {}
        for kind in ("empty cache", "filled cache"):
            start = time.perf_counter()
            native_twins(units, Path(cache) / "out" / kind.split()[0])
            times[kind] = time.perf_counter() - start
            print(f"{len(units)} units, {kind}: {times[kind]:.2f} s")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"units": [u.stem for u in units], "seconds": times}, indent=1) + "\n")


if __name__ == "__main__":
    main()
