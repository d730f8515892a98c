"""Is a refactor behaviour-preserving? Compare what two checkouts wrote.

Run the same commands from the commit the refactor starts from (BASE) and from the refactored
one (NEW), e.g. each in its own worktree::

    varload reproduce --out B/full && varload reproduce --quick --out B/quick
    varload robustness scara --vertices 64 --seed 3 --build B/full/build --out B/rob-scara
    varload robustness crane --vertices 64 --seed 3 --build B/full/build --out B/rob-crane

then ``python benchmarks/behaviour_unchanged.py B N``. Compared byte for byte: both
``claims.csv``, the designs' K (``build/designs/*.json``, the "K" entry: the rest holds timings
and versions), every native unit's generated ``sources/model.c`` (additive and error builds),
the SSP systems' ``SystemStructure.ssd`` and ``.ssv`` files, and the robustness maps'
``robustness.csv``. Exit 1 on the first difference of a kind,
listing each.
"""

from __future__ import annotations

import json
import sys
import zipfile
from pathlib import Path


def _zip_member(path: Path, member: str) -> bytes | None:
    with zipfile.ZipFile(path) as z:
        return z.read(member) if member in z.namelist() else None


def _ssp_members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist() if n.endswith((".ssd", ".ssv"))}


def compare(base: Path, new: Path) -> list[str]:
    """The differences between the two output trees (empty: the same behaviour)."""
    diffs = []
    for rel in ("full/claims.csv", "quick/claims.csv", "rob-scara/robustness.csv", "rob-crane/robustness.csv"):
        a, b = base / rel, new / rel
        if not a.is_file() or not b.is_file():
            diffs.append(f"{rel}: missing in {'base' if not a.is_file() else 'new'}")
        elif a.read_bytes() != b.read_bytes():
            diffs.append(f"{rel}: differs")
    for build in ("full/build", "quick/build"):
        for design in sorted((base / build / "designs").glob("*.json")):
            other = new / build / "designs" / design.name
            if not other.is_file() or json.loads(design.read_text())["K"] != json.loads(other.read_text())["K"]:
                diffs.append(f"{build}/designs/{design.name}: K differs")
        for fmu in sorted((base / build).rglob("native/*.fmu")):
            other = new / fmu.relative_to(base)
            if not other.is_file() or _zip_member(fmu, "sources/model.c") != _zip_member(other, "sources/model.c"):
                diffs.append(f"{fmu.relative_to(base)}: model.c differs")
        for ssp in sorted((base / build).rglob("ssp/*.ssp")):
            other = new / ssp.relative_to(base)
            if not other.is_file() or _ssp_members(ssp) != _ssp_members(other):
                diffs.append(f"{ssp.relative_to(base)}: SSD / SSV differ")
    return diffs


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python benchmarks/behaviour_unchanged.py BASE_DIR NEW_DIR")
    found = compare(Path(sys.argv[1]), Path(sys.argv[2]))
    print("\n".join(found) if found else "the same: claims, K, model.c, SSPs and robustness maps")
    sys.exit(1 if found else 0)
