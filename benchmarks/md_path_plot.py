"""Table and plot of Φ and z* along isotropic compression paths recorded by
``benchmarks/md_prepare.py --compress`` (benchmarks/results/md_prepare.jsonl).

Usage: python benchmarks/md_path_plot.py [--jsonl FILE] [--out benchmarks/results/md_path.png]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).parent / "results"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--jsonl", default=str(HERE / "md_prepare.jsonl"))
    ap.add_argument("--out", default=str(HERE / "md_path.png"))
    args = ap.parse_args(argv)
    from quasistatic.vocabulary import current_names

    # records of earlier versions name some quantities otherwise (phi, zstar): read under today's names
    recs = [current_names(json.loads(x)) for x in Path(args.jsonl).read_text().splitlines() if x.strip()]
    recs = [r for r in recs if r.get("path")]
    if not recs:
        print("no compression paths recorded")
        return 1
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    lines = ["| state | seed | N | P (Pa) | Φ | z* | x0 |", "|---|---|---|---|---|---|---|"]
    for r in recs:
        ps = [r["pressure"]] + [q["pressure"] for q in r["path"]]
        phi = [r["packing_fraction"]] + [q["packing_fraction"] for q in r["path"]]
        zs = [r["coordination_backbone"]] + [q["coordination_backbone"] for q in r["path"]]
        x0 = [r["rattler_fraction"]] + [q["rattler_fraction"] for q in r["path"]]
        lab = f"{r['state']} s{r['seed']} N={r['n']}"
        ax1.semilogx(ps, phi, "o-", label=lab)
        ax2.semilogx(ps, zs, "o-", label=lab)
        lines += [f"| {r['state']} | {r['seed']} | {r['n']} | {p:.0e} | {f:.4f} | {z:.3f} | {x:.3f} |"
                  for p, f, z, x in zip(ps, phi, zs, x0)]
    ax1.set_xlabel("P (Pa)")
    ax1.set_ylabel("Φ")
    ax2.set_xlabel("P (Pa)")
    ax2.set_ylabel("z*")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    table = "\n".join(lines) + "\n"
    Path(args.out).with_suffix(".md").write_text(table)
    print(table)
    print(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
