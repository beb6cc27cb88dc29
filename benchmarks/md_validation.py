"""Issue 3 validation table from a finished study folder (N = 4000, seeds 1–2, 10 kPa → 100 MPa).

Usage: python benchmarks/md_validation.py DIR [--out benchmarks/results/md_validation_n4000]

For every ``DIR/<state>_seed<k>.h5`` (written by ``quasistatic study``): Φ, z*, x0 and
the core's independent force residual at each pressure, the preparation CPU time, the
target ranges of issue 3 and the contrasts C − D and z*(A) − z*(C).  Writes OUT.json,
OUT.md and OUT.png (Φ and z* against P).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import quasistatic  # noqa: E402
from quasistatic.equilibrium import equilibrium_report  # noqa: E402
from quasistatic.io import load_series  # noqa: E402

RANGES = {"A": ((0.634, 0.641), (5.9, 6.2)), "B": (None, (5.6, 6.0)),
          "C": ((0.628, 0.640), (4.3, 4.8)), "D": ((0.588, 0.612), (4.3, 4.8))}
HERE = Path(__file__).parent / "results"


def _inside(x, r):
    return "" if r is None else ("in" if r[0] <= x <= r[1] else "OUT")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--out", default=str(HERE / "md_validation_n4000"))
    args = ap.parse_args(argv)
    files = sorted(Path(args.dir).glob("[ABCD]_seed*.h5"))
    if not files:
        print(f"no <state>_seed<k>.h5 files in {args.dir}", file=sys.stderr)
        return 1
    recs = []
    for f in files:
        series, _ = load_series(f)
        state, seed = f.stem.split("_seed")
        path = []
        for p in series:
            m = p.metadata
            rep = equilibrium_report(p)
            path.append({"pressure": m["pressure_target"],
                         **{k: m[k] for k in ("packing_fraction", "coordination_backbone", "coordination",
                                              "rattler_fraction")},
                         "steps": m.get("steps"), "core_force_residual": rep.force_residual})
        m0 = series[0].metadata
        recs.append({"state": state, "seed": int(seed), "n": series[0].n, "path": path,
                     "prepare_cpu_s": m0.get("cpu_seconds", m0.get("cpu_seconds_this_process")),
                     "prepare_cpu_all_processes": "cpu_seconds" in m0, "settings": m0.get("settings")})
    out = Path(args.out)
    meta = {"machine": platform.platform(), "python": platform.python_version(),
            "quasistatic": quasistatic.__version__, "study_dir": str(args.dir)}
    out.with_suffix(".json").write_text(json.dumps({"meta": meta, "records": recs}, indent=1))

    lines = [f"# MD validation: {len(recs)} packings from `{args.dir}`", "",
             f"machine: {meta['machine']}, quasistatic {meta['quasistatic']}", "",
             "## At the preparation pressure (issue 3 ranges)", "",
             "| state | seed | N | Φ | Φ range | z* | z* range | x0 | core force residual | prepare CPU s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    first = {}
    for r in recs:
        q = r["path"][0]
        pr, zr = RANGES[r["state"]]
        first[(r["state"], r["seed"])] = q
        cpu = r["prepare_cpu_s"]
        f, z = q["packing_fraction"], q["coordination_backbone"]
        row = (f"| {r['state']} | {r['seed']} | {r['n']} | {f:.4f} | {_inside(f, pr)} | {z:.3f} | {_inside(z, zr)} | "
               f"{q['rattler_fraction']:.3f} | {q['core_force_residual']:.1e} |")
        lines.append(row + (f" {cpu:.0f}{'' if r['prepare_cpu_all_processes'] else ' †'} |" if cpu is not None
                            else "  |"))
    if not all(r["prepare_cpu_all_processes"] for r in recs):
        lines += ["", "† a file made before the CPU time was summed over the processes of a run: the CPU "
                  "seconds of the process that finished it (for a run resumed from a checkpoint, its share only)."]
    lines += ["", "## Contrasts (issue 3: C − D ≥ 0.015, z*(A) − z*(C) ≥ 1)", "",
              "| seed | Φ(C) − Φ(D) | z*(A) − z*(C) |", "|---|---|---|"]
    for k in sorted({r["seed"] for r in recs}):
        try:
            df = first[("C", k)]["packing_fraction"] - first[("D", k)]["packing_fraction"]
            dz = first[("A", k)]["coordination_backbone"] - first[("C", k)]["coordination_backbone"]
            lines.append(f"| {k} | {df:.4f} | {dz:.3f} |")
        except KeyError:
            pass
    lines += ["", "## Along the isotropic compression path (μ = 0.3)", "",
              "| state | seed | P (Pa) | Φ | z* | x0 | core force residual |", "|---|---|---|---|---|---|---|"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    colors = {"A": "C0", "B": "C1", "C": "C2", "D": "C3"}
    for r in recs:
        ps = [q["pressure"] for q in r["path"]]
        for q in r["path"]:
            lines.append(f"| {r['state']} | {r['seed']} | {q['pressure']:.0e} | {q['packing_fraction']:.4f} | "
                         f"{q['coordination_backbone']:.3f} | {q['rattler_fraction']:.3f} | "
                         f"{q['core_force_residual']:.1e} |")
        style = "o-" if r["seed"] == 1 else "s--"
        lab = f"{r['state']} seed {r['seed']}"
        for ax, k in ((ax1, "packing_fraction"), (ax2, "coordination_backbone")):
            ax.semilogx(ps, [q[k] for q in r["path"]], style, color=colors[r["state"]], label=lab, ms=4)
    ax1.set_xlabel("P (Pa)")
    ax1.set_ylabel("packing fraction Φ")
    ax2.set_xlabel("P (Pa)")
    ax2.set_ylabel("backbone coordination z*")
    ax2.legend(fontsize=7, ncol=2)
    fig.suptitle(f"isotropic compression, N = {recs[0]['n']}, μ = 0.3")
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=120)
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
