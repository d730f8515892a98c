"""Writing and reading a result CSV: ``cosim.results`` against fmpy's ``write_csv`` and
``read_csv`` on one run's array (20,001 rows of time and 8 outputs: 20 s at 1 ms), the best of
``--repeat`` runs each; the two writers' files are compared byte for byte first.

    python benchmarks/results_csv.py [--rows 20001] [--repeat 3] [--out benchmarks/results/results_csv.json]
"""

import argparse
import json
import tempfile
import timeit
from pathlib import Path

import fmpy.util
import numpy as np

from varload.cosim.results import read_csv, write_csv


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=20001)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "results_csv.json")
    args = ap.parse_args()
    result = np.zeros(args.rows, dtype=[("time", float)] + [(f"y[{i}]", float) for i in range(1, 9)])
    result["time"] = np.linspace(0.0, (args.rows - 1) * 1e-3, args.rows)
    rng = np.random.default_rng(0)
    for name in result.dtype.names[1:]:
        result[name] = rng.normal(size=args.rows)
    with tempfile.TemporaryDirectory() as tmp:
        ours, theirs = Path(tmp) / "ours.csv", Path(tmp) / "fmpy.csv"
        write_csv(ours, result)
        fmpy.util.write_csv(str(theirs), result)
        assert ours.read_bytes() == theirs.read_bytes(), "write_csv differs from fmpy's"

        def best(f):
            return min(timeit.repeat(f, number=1, repeat=args.repeat))

        times = {
            "write_varload_s": best(lambda: write_csv(ours, result)),
            "write_fmpy_s": best(lambda: fmpy.util.write_csv(str(theirs), result)),
            "read_varload_s": best(lambda: read_csv(ours)),
            "read_fmpy_s": best(lambda: fmpy.util.read_csv(str(ours))),
        }
    print(f"{args.rows} rows x 8 outputs, best of {args.repeat}")
    print(f"{'':6s} {'varload s':>10s} {'fmpy s':>8s} {'ratio':>6s}")
    for op in ("write", "read"):
        v, f = times[f"{op}_varload_s"], times[f"{op}_fmpy_s"]
        print(f"{op:6s} {v:10.3f} {f:8.3f} {f / v:5.1f}x")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"rows": args.rows, **times}, indent=1))


if __name__ == "__main__":
    main()
