"""Cost of the MD step against N (500 … 32000), one core, with the fitted exponent.

Usage: NUMBA_NUM_THREADS=1 python benchmarks/md_scaling.py [--sizes 500,1000,2000,4000,8000,16000,32000]
           [--repeats 3] [--no-lammps] [--report]

The system of benchmarks/md_step.py (dense frictional Hertz–Mindlin packing at 3e7 Pa, step
0.04 τ_c, skin 0.15 ⟨d⟩, velocities 1 % of ⟨d⟩/τ_i, isotropic pressure control).  Sizes up to
4000 are made directly (md_step.dense_packing); larger ones by tiling (:func:`tile`: 8000 =
1000·2³, 16000 = 2000·2³, 32000 = 4000·2³, springs carried, so the copies are in
equilibrium), and 4000 also as 500·2³ to show that tiling does not change the cost.  Each
timing is a fresh process (md_step.run_worker), CPU time of the timed steps only; the
minimum over the repeats is kept.  Also, per size: the cost of one neighbour-list rebuild
and of one equilibrium check, and LAMMPS gran/hertz/history on the same system.  Fits
t = a N^b (least squares in log–log) for the time per step, per rebuild and per check.
Writes benchmarks/results/md_scaling.{json,md,png}; runs are appended to
md_scaling_runs.jsonl (``--report`` rebuilds the table from them).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import md_lammps  # noqa: E402
import md_step  # noqa: E402

RESULTS = HERE / "results"
PRESSURE = 3e7
#: how each size is made: ("direct",) or ("tile", base N, (mx, my, mz))
RECIPES = {500: ("direct",), 1000: ("direct",), 2000: ("direct",), 4000: ("direct",),
           8000: ("tile", 1000, (2, 2, 2)), 16000: ("tile", 2000, (2, 2, 2)), 32000: ("tile", 4000, (2, 2, 2))}
CONTROL = (4000, ("tile", 500, (2, 2, 2)))


def tile(packing, reps):
    """``packing`` repeated reps = (m1, m2, m3) times along its cell vectors, contact forces
    included: an exact equilibrium of the larger cell (quasistatic.Packing.tiled)."""
    return packing.tiled(reps)


def packing_path(n, recipe, seed=0) -> Path:
    if recipe[0] == "direct":
        return md_step.CACHE / f"md_dense_N{n}_P{PRESSURE:.0e}_seed{seed}.h5"
    base, reps = recipe[1], recipe[2]
    return md_step.CACHE / f"md_dense_N{n}_P{PRESSURE:.0e}_seed{seed}_tile{base}x{'x'.join(map(str, reps))}.h5"


def make(n, recipe, seed=0):
    from quasistatic import io

    path = packing_path(n, recipe, seed)
    if recipe[0] == "direct":
        md_step.dense_packing(n, PRESSURE, seed)
    elif not path.exists():
        base = md_step.dense_packing(recipe[1], PRESSURE, seed)
        io.save(path, tile(base, recipe[2]))
    return path


def stage_costs(path) -> dict:
    """CPU ms of one neighbour-list rebuild and of one equilibrium check (minimum of 5)."""
    from quasistatic import io

    eng, _ = md_step.engine_for(io.load(path), PRESSURE, True)
    return {"rebuild_ms": md_step._min_cpu(eng.rebuild, 5) * 1e3,
            "check_ms": md_step._min_cpu(lambda: eng.check(False), 5) * 1e3}


def fit(ns, ts) -> dict:
    """t = a N^b by least squares on log t against log N."""
    b, loga = np.polyfit(np.log(ns), np.log(ts), 1)
    return {"exponent": float(b), "prefactor": float(np.exp(loga))}


def report(runs, out_dir=RESULTS) -> dict:
    rows = {}
    for r in runs:
        key = (r["n"], r["recipe"])
        row = rows.setdefault(key, {"n": r["n"], "recipe": r["recipe"], "us": [], "lammps_us": [], "rebuild_ms": [],
                                    "check_ms": [], "load": []})
        row["us"].append(r["us"])
        row["load"].append(r["load_average_1min"])
        for k in ("lammps_us", "rebuild_ms", "check_ms"):
            if r.get(k) is not None:
                row[k].append(r[k])
        row.update(pairs_per_grain=r["pairs_per_grain"], contacts_per_grain=r["contacts_per_grain"],
                   rebuilds=r["rebuilds"], steps=r["steps"])
    table = []
    for (n, recipe), row in sorted(rows.items()):
        table.append({"n": n, "recipe": recipe, "us_min": min(row["us"]), "us_median": float(np.median(row["us"])),
                      "repeats": len(row["us"]), "lammps_us_min": min(row["lammps_us"]) if row["lammps_us"] else None,
                      "rebuild_ms": min(row["rebuild_ms"]) if row["rebuild_ms"] else None,
                      "check_ms": min(row["check_ms"]) if row["check_ms"] else None,
                      "pairs_per_grain": row["pairs_per_grain"], "contacts_per_grain": row["contacts_per_grain"],
                      "rebuilds_per_run": row["rebuilds"], "steps": row["steps"],
                      "load_average_1min": [min(row["load"]), max(row["load"])]})
    main = [t for t in table if t["recipe"] == "main"]
    ns = np.array([t["n"] for t in main], float)
    fits = {"step": fit(ns, ns * np.array([t["us_min"] for t in main]))}
    for k in ("rebuild_ms", "check_ms"):
        sel = [t for t in main if t[k] is not None]
        if len(sel) >= 3:
            fits[k.replace("_ms", "")] = fit([t["n"] for t in sel], [t[k] for t in sel])
    sel = [t for t in main if t["lammps_us_min"] is not None]
    if len(sel) >= 3:
        fits["lammps_step"] = fit([t["n"] for t in sel], [t["n"] * t["lammps_us_min"] for t in sel])
    rec = {"benchmark": "md_scaling", "pressure": PRESSURE, "table": table, "fits": fits,
           "machine": md_step.machine(), "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    from quasistatic import io

    with io.atomic_path(out_dir / "md_scaling.json") as tmp:
        Path(tmp).write_text(json.dumps(rec, indent=2) + "\n")
    lines = ["# MD step against N (one core, CPU time)", "",
             "Dense frictional Hertz–Mindlin packing at 3e7 Pa (benchmarks/md_step.py), pressure control; minimum "
             "over fresh-process repeats.", "",
             "| N | made by | µs per particle-step (min) | median | LAMMPS gran/hertz/history | rebuild ms | check ms "
             "| pairs / grain | contacts / grain | load |", "|---|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        how = "direct" if t["recipe"] == "main" and RECIPES.get(t["n"], ("",))[0] == "direct" else (
            "tiled " + (f"{RECIPES[t['n']][1]}·2³" if t["recipe"] == "main" else f"{CONTROL[1][1]}·2³"))
        lm = f"{t['lammps_us_min']:.3f}" if t["lammps_us_min"] is not None else ""
        rb = f"{t['rebuild_ms']:.2f}" if t["rebuild_ms"] is not None else ""
        ck = f"{t['check_ms']:.1f}" if t["check_ms"] is not None else ""
        lines.append(f"| {t['n']} | {how} | {t['us_min']:.3f} | {t['us_median']:.3f} | {lm} | {rb} | {ck} | "
                     f"{t['pairs_per_grain']:.2f} | {t['contacts_per_grain']:.2f} | "
                     f"{t['load_average_1min'][0]:.1f}–{t['load_average_1min'][1]:.1f} |")
    lines += ["", "Fits t = a N^b over the sizes of the main series:", ""]
    for k, f in fits.items():
        lines.append(f"* {k.replace('_', ' ')}: b = {f['exponent']:.3f}")
    with io.atomic_path(out_dir / "md_scaling.md") as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    try:
        plot(table, fits, out_dir / "md_scaling.png")
    except ImportError:  # pragma: no cover - matplotlib is a dependency of the project
        pass
    print("\n".join(lines))
    return rec


def plot(table, fits, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from quasistatic import io

    main = [t for t in table if t["recipe"] == "main"]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([t["n"] for t in main], [t["us_min"] for t in main], "o-", label="quasistatic.md (min)")
    lm = [t for t in main if t["lammps_us_min"] is not None]
    if lm:
        ax.plot([t["n"] for t in lm], [t["lammps_us_min"] for t in lm], "s--", label="LAMMPS gran/hertz/history")
    ctl = [t for t in table if t["recipe"] != "main"]
    if ctl:
        ax.plot([t["n"] for t in ctl], [t["us_min"] for t in ctl], "x", ms=9, label="tiled control (500·2³)")
    ax.set_xscale("log")
    ax.set_xlabel("N")
    ax.set_ylabel("CPU µs per particle-step")
    ax.set_ylim(bottom=0)
    ax.set_title(f"MD step, one core: time per step ∝ N^{fits['step']['exponent']:.2f}")
    ax.legend()
    fig.tight_layout()
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, RECIPES)))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--no-control", action="store_true", help="skip the tiled 4000 = 500·2³ control")
    ap.add_argument("--report", action="store_true", help="rebuild the outputs from the recorded runs only")
    ap.add_argument("--fresh", action="store_true", help="forget the recorded runs")
    args = ap.parse_args(argv)
    log_path = RESULTS / "md_scaling_runs.jsonl"
    RESULTS.mkdir(parents=True, exist_ok=True)
    if args.fresh and log_path.exists():
        log_path.unlink()
    if not args.report:
        from quasistatic import io
        from quasistatic.md import Engine

        jobs = [(int(n), RECIPES[int(n)], "main") for n in args.sizes.split(",")]
        if not args.no_control:
            jobs.append((CONTROL[0], CONTROL[1], "control"))
        paths = {(n, tag): make(n, recipe) for n, recipe, tag in jobs}
        for rep in range(args.repeats):
            for n, _recipe, tag in jobs:
                path = paths[(n, tag)]
                steps = int(min(20000, max(500, 2e7 / n)))
                r = md_step.run_worker(path, PRESSURE, steps, "pressure")
                rec = {"n": n, "recipe": tag, "steps": steps, "us": r["us"], "rebuilds": r["rebuilds"],
                       "pairs_per_grain": r["pairs_per_grain"], "contacts_per_grain": r["contacts_per_grain"],
                       "load_average_1min": os.getloadavg()[0], "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
                if tag == "main" and rep == 0:
                    rec.update(stage_costs(path))
                if tag == "main" and not args.no_lammps:
                    pack = io.load(path).wrapped()
                    sysd = md_lammps.system(Engine.from_packing(pack), PRESSURE)
                    lr = md_lammps.run_lammps(pack, sysd, "hertz-history", steps)
                    rec.update(lammps_us=lr["loop_cpu_us"], lammps=lr["lammps"])
                with open(log_path, "a") as f:
                    f.write(json.dumps(rec) + "\n")
                print(f"[{rep + 1}/{args.repeats}] N = {n} ({tag}): {r['us']:.4f} us per particle-step"
                      + (f", LAMMPS {rec['lammps_us']:.4f}" if "lammps_us" in rec else "")
                      + f" (load {rec['load_average_1min']:.1f})", flush=True)
    runs = [json.loads(x) for x in log_path.read_text().splitlines() if x.strip()]
    report(runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
