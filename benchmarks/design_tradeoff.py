"""Trade-off of the pre-filter designs: worst effect of the uncertainty on unseen vertices against the
robust-stability margin, one point per design and order, the paper's method marked.

python benchmarks/design_tradeoff.py LABEL=DESIGN_JSON:ROBUSTNESS_CSV ... [--out benchmarks/results/design_tradeoff]

Each point: x = 1 / mu_RS peak of the design (``checks["mu"]["rs_peak"]``, the margin over the
paper's cover: the cover may grow by this factor before the loop can lose stability), y = per output
the largest ``dev`` with K over the finished vertices of a ``varload robustness`` run of that design
(its robustness.csv; the vertex's largest distance from the nominal trajectory after the settling
window), divided by the same run's largest ``dev`` of the paper design given first. A label
starting with "paper" is drawn as the paper's method. Failed vertices are counted and printed.
Writes OUT.json (the numbers) and OUT.png (one panel per system).
"""

import argparse
import csv
import json
from pathlib import Path


def point(label: str, design: Path, table: Path) -> dict:
    d = json.loads(design.read_text())
    rows = list(csv.DictReader(open(table, newline="")))
    ok = [r for r in rows if r["status_with"] == "ok" and r["status_without"] == "ok"]
    outs = sorted({k[len("dev_") : -len("_with")] for k in rows[0] if k.startswith("dev_") and k.endswith("_with")})
    c = d["checks"]
    return {
        "label": label,
        "system": d["system"],
        "method": c.get("method", {}).get("method", "paper"),
        "order_per_channel": c.get("order", {}).get("order_per_channel"),
        "K_order": c["K_order"],
        "rs_index": c["rs_index"],
        "mu_rs_peak": c["mu"]["rs_peak"],
        "margin": 1.0 / c["mu"]["rs_peak"],
        "vertices": len(rows),
        "failed": len(rows) - len(ok),
        "dev_max": {o: max(float(r[f"dev_{o}_with"]) for r in ok) for o in outs},
        "worst_max": {o: max(float(r[f"worst_{o}_with"]) for r in ok) for o in outs},
        "worst_max_without_K": {o: max(float(r[f"worst_{o}_without"]) for r in ok) for o in outs},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("points", nargs="+", help="LABEL=DESIGN_JSON:ROBUSTNESS_CSV (the paper design first per system)")
    ap.add_argument("--out", default="benchmarks/results/design_tradeoff")
    args = ap.parse_args(argv)
    pts = []
    for spec in args.points:
        label, rest = spec.split("=", 1)
        design, table = rest.split(":", 1)
        pts.append(point(label, Path(design), Path(table)))
    paper = {}
    for p in pts:
        paper.setdefault(p["system"], p)
        base = paper[p["system"]]["dev_max"]
        p["dev_ratio_to_first"] = {o: v / base[o] for o, v in p["dev_max"].items()}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(pts, indent=1) + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    systems = list(paper)
    fig, axes = plt.subplots(1, len(systems), figsize=(5.2 * len(systems), 4.0), squeeze=False)
    for ax, system in zip(axes[0], systems):
        for p in (q for q in pts if q["system"] == system):
            is_paper = p["label"].startswith("paper")
            for o, v in p["dev_ratio_to_first"].items():
                ax.scatter(p["margin"], v, marker="s" if is_paper else "o", s=50 if is_paper else 30)
                ax.annotate(
                    f"{p['label']} {o}", (p["margin"], v), fontsize=6, xytext=(3, 2), textcoords="offset points"
                )
            if p["failed"]:
                ax.annotate(f"{p['failed']} failed", (p["margin"], 0.02), fontsize=7, color="red")
        ax.axhline(0.5, color="grey", ls="--", lw=0.8)
        ax.set_xlabel("robust-stability margin 1 / mu_RS peak over the cover")
        ax.set_ylabel("max dev on unseen vertices / paper design's")
        ax.set_title(f"{system}: squares = the paper's method", fontsize=9)
        ax.set_ylim(0, None)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=100)
    for p in pts:
        dev = ", ".join(f"{o} {v:.4g}" for o, v in p["dev_max"].items())
        print(
            f"{p['system']} {p['label']}: margin {p['margin']:.3f}, K order {p['K_order']}, dev max {dev}, failed {p['failed']}"
        )
    print(f"written: {out.with_suffix('.json')}, {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
