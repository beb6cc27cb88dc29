"""MD accuracy against cost: equilibrium tolerance, time step, damping and rate cap against
the change they make in Φ, z*, B and G (N = 1000, P = 10 kPa, μ = 0.3 by default).

Usage:
  python benchmarks/md_accuracy.py run [--only KEY,KEY] [--n 1000] [--pressure 1e4]
  python benchmarks/md_accuracy.py report

``run`` goes through the configurations below in order and appends one JSON record per
configuration to benchmarks/results/md_accuracy.jsonl, skipping those already recorded
(so a killed run is resumed by starting it again).  Two kinds of configuration:

* ``tol``: one preparation with loose criteria (force = torque = pressure = 1e-2,
  kinetic = 1e-4), then the *same* engine relaxed further, level by level, to 1e-3 … 1e-7
  (kinetic = tol²: E_kin/E_el is quadratic in the residual velocities, as the default
  1e-4 / 1e-8 pair).  Each level records Φ, z*, B, G, the core's independent residual and
  the CPU time of that level.  The errors against the tightest level isolate the effect
  of the tolerance from that of the sample (same trajectory).
* ``set``: a whole preparation with one Settings override (dt_fraction, zeta_frictional,
  inertia).  These are different trajectories: their change against the default is
  statistical and is compared with the spread between seeds at the default.

``report`` writes benchmarks/results/md_accuracy.md (tables) and md_accuracy.png.
With QS_FROZEN=1 the imported package must come from /tmp/wt (a frozen copy of the
code); its path is recorded in every record.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import quasistatic  # noqa: E402

if os.environ.get("QS_FROZEN") == "1" and not str(Path(quasistatic.__file__).resolve()).startswith("/tmp/wt/"):
    sys.exit(f"QS_FROZEN=1 but quasistatic imported from {quasistatic.__file__}, not /tmp/wt")

from quasistatic.elasticity import elastic_tensor  # noqa: E402
from quasistatic.equilibrium import equilibrium_report  # noqa: E402
from quasistatic.errors import ConvergenceError  # noqa: E402
from quasistatic.md import Criteria, prepare_state  # noqa: E402
from quasistatic.md.protocol import equilibrate  # noqa: E402

RESULTS = Path(__file__).parent / "results"
OUT = RESULTS / "md_accuracy.jsonl"
LEVELS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7)
# cap of each continued relaxation, in inertial times (≈ 3800 steps each at 10 kPa): FIRE
# reaches 1e-4 in a few thousand steps, so a level needing more than ~40 000 steps is stalled
LEVEL_INERTIAL_TIMES = 10.0

# (key, kind, state, seed, overrides) in the order they are run (cheapest, most informative first)
CONFIGS = [
    ("tol-D-s1", "tol", "D", 1, {}),
    ("set-D-s1-default", "set", "D", 1, {}),
    ("set-D-s2-default", "set", "D", 2, {}),
    ("tol-A-s1", "tol", "A", 1, {}),
    ("set-D-s1-dt0.07", "set", "D", 1, {"dt_fraction": 0.07}),
    ("set-D-s2-dt0.07", "set", "D", 2, {"dt_fraction": 0.07}),
    ("set-D-s1-dt0.02", "set", "D", 1, {"dt_fraction": 0.02}),
    ("set-D-s2-dt0.02", "set", "D", 2, {"dt_fraction": 0.02}),
    ("set-D-s1-zetaf0.3", "set", "D", 1, {"zeta_frictional": 0.3}),
    ("set-D-s2-zetaf0.3", "set", "D", 2, {"zeta_frictional": 0.3}),
    ("set-D-s1-I3e-3", "set", "D", 1, {"inertia": 3e-3}),
    ("set-D-s2-I3e-3", "set", "D", 2, {"inertia": 3e-3}),
    ("set-D-s1-I3e-4", "set", "D", 1, {"inertia": 3e-4}),
    ("set-D-s2-I3e-4", "set", "D", 2, {"inertia": 3e-4}),
    ("set-D-s3-default", "set", "D", 3, {}),
    ("set-D-s4-default", "set", "D", 4, {}),
    ("set-D-s3-dt0.07", "set", "D", 3, {"dt_fraction": 0.07}),
    ("set-D-s3-dt0.02", "set", "D", 3, {"dt_fraction": 0.02}),
    ("tol-D-s2", "tol", "D", 2, {}),
    ("set-A-s2-default", "set", "A", 2, {}),
    ("set-A-s2-I3e-4", "set", "A", 2, {"inertia": 3e-4}),
    ("tol-A-s2", "tol", "A", 2, {}),
]


def criteria(tol: float) -> Criteria:
    return Criteria(force=tol, torque=tol, pressure=tol, kinetic=tol * tol)


def environment() -> dict:
    import numba
    import scipy
    return {"quasistatic": quasistatic.__version__, "quasistatic_file": quasistatic.__file__,
            "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "numba": numba.__version__, "machine": platform.platform(), "processor": platform.machine(),
            "cpus": os.cpu_count(), "nice": os.nice(0), "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def measure(packing, target: float) -> dict:
    """Φ, z*, x0, B, G and the core's residuals of an equilibrated packing (moduli in Pa)."""
    t = time.process_time()
    el = elastic_tensor(packing)
    rep = equilibrium_report(packing)
    return {"packing_fraction": float(packing.packing_fraction),
            **{q: float(getattr(el, q)) for q in ("coordination_backbone", "coordination", "rattler_fraction",
                                                 "bulk_modulus", "shear_modulus")},
            "core_force_residual": rep.force_residual, "core_torque_residual": rep.torque_residual,
            "core_pressure_error": rep.pressure / target - 1.0, "cpu_moduli_s": time.process_time() - t}


def run_tol(state: str, seed: int, n: int, pressure: float, over: dict) -> dict:
    t0 = time.process_time()
    pack, run = prepare_state(state, n=n, pressure=pressure, seed=seed, progress=False, return_run=True,
                              criteria=criteria(LEVELS[0]), **over)
    cpu = time.process_time() - t0
    material = pack.material
    levels = [{"tol": LEVELS[0], "converged": True, "cpu_s": cpu, "steps": int(pack.metadata["steps"]),
               "md_residuals": pack.metadata["residuals"], **measure(pack, pressure)}]
    print(f"  {state} seed {seed} tol {LEVELS[0]:.0e}: {levels[-1]['packing_fraction']:.5f} "
          f"z*={levels[-1]['coordination_backbone']:.4f} cpu {cpu:.1f} s", flush=True)
    for tol in LEVELS[1:]:
        run.settings = replace(run.settings, criteria=criteria(tol), max_inertial_times=LEVEL_INERTIAL_TIMES)
        step0 = run.engine.step
        t = time.process_time()
        converged = True
        try:
            c = equilibrate(run, f"tol {tol:.0e}", pressure, material.law)
        except ConvergenceError as err:
            converged, c = False, err.check
        cpu = time.process_time() - t
        p = run.engine.to_packing(material, {})
        rec = {"tol": tol, "converged": converged, "cpu_s": cpu, "steps": int(run.engine.step - step0),
               "md_residuals": {"force": c.force_residual, "torque": c.torque_residual,
                                "pressure": c.pressure / pressure - 1.0, "kinetic": float(c.kinetic)},
               **measure(p, pressure)}
        levels.append(rec)
        print(f"  {state} seed {seed} tol {tol:.0e}: {rec['packing_fraction']:.5f} "
              f"z*={rec['coordination_backbone']:.4f} B={rec['bulk_modulus']:.5g} G={rec['shear_modulus']:.5g} "
              f"cpu {cpu:.1f} s steps {rec['steps']} "
              f"core |F| {rec['core_force_residual']:.1e} {'' if converged else 'NOT CONVERGED'}", flush=True)
        if not converged:
            break
    return {"levels": levels, "settings": run.settings.to_dict()}


def run_set(state: str, seed: int, n: int, pressure: float, over: dict) -> dict:
    t = time.process_time()
    pack = prepare_state(state, n=n, pressure=pressure, seed=seed, progress=False, **over)
    cpu = time.process_time() - t
    out = {"cpu_s": cpu, "steps": int(pack.metadata["steps"]), "md_residuals": pack.metadata["residuals"],
           "settings": pack.metadata["settings"], **measure(pack, pressure)}
    print(f"  {state} seed {seed} {over}: Phi {out['packing_fraction']:.5f} z*={out['coordination_backbone']:.4f} "
          f"B={out['bulk_modulus']:.5g} G={out['shear_modulus']:.5g} cpu {cpu:.1f} s steps {out['steps']}", flush=True)
    return out


def load(path: Path = OUT) -> list[dict]:
    """The records, under today's names (those of older records renamed: quasistatic.vocabulary)."""
    from quasistatic.vocabulary import current_names

    if not path.exists():
        return []
    return [current_names(json.loads(line)) for line in path.read_text().splitlines() if line.strip()]


def cmd_run(args) -> int:
    done = {r["key"] for r in load() if r.get("n") == args.n and r.get("pressure") == args.pressure}
    only = set(args.only.split(",")) if args.only else None
    env = environment()
    print(f"quasistatic from {env['quasistatic_file']}", flush=True)
    # compile (or load) the kernels outside the timed runs
    prepare_state("A", n=60, pressure=1e6, seed=0, progress=False)
    for key, kind, state, seed, over in CONFIGS:
        if key in done or (only and key not in only):
            continue
        print(f"{key} ...", flush=True)
        load0 = os.getloadavg()
        t = time.time()
        body = (run_tol if kind == "tol" else run_set)(state, seed, args.n, args.pressure, over)
        rec = {"key": key, "kind": kind, "state": state, "seed": seed, "n": args.n, "pressure": args.pressure,
               "mu": 0.3, "overrides": over, **body, "wall_s": time.time() - t,
               "load_average_start": load0, "load_average_end": os.getloadavg(), **env}
        OUT.parent.mkdir(parents=True, exist_ok=True)
        with open(OUT, "a") as f:  # append-only log: one complete line per finished run
            f.write(json.dumps(rec) + "\n")
    return 0


QUANTITIES = (("packing_fraction", "Φ", "abs"), ("coordination_backbone", "z*", "abs"), ("bulk_modulus", "B", "rel"),
              ("shear_modulus", "G", "rel"))


def _err(x: dict, ref: dict, key: str, kind: str) -> float:
    d = x[key] - ref[key]
    return d / ref[key] if kind == "rel" else d


def _setting_label(over: dict) -> str:
    return ", ".join(f"{k} = {v:g}" for k, v in over.items()) or "default"


def _latest(records: list[dict]) -> dict:
    """The last record of every key (a re-run replaces an earlier one)."""
    out = {}
    for r in records:
        out[r["key"]] = r
    return out


def tol_table(rec: dict) -> tuple[list[str], dict]:
    lv = [x for x in rec["levels"] if x["converged"]]
    ref = lv[-1]
    lines = [f"**{rec['state']}, seed {rec['seed']}** (reference: tolerance {ref['tol']:.0e})", "",
             "| tolerance | steps | CPU s (level) | CPU s (cumulative) | MD force res. | core force res. | "
             "core torque res. | Φ | ΔΦ | z* | Δz* | B (MPa) | ΔB/B | G (MPa) | ΔG/G |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    cum = 0.0
    for x in rec["levels"]:
        cum += x["cpu_s"]
        x["cpu_cum"] = cum
        e = {k: _err(x, ref, k, kind) for k, _, kind in QUANTITIES}
        lines.append(
            f"| {x['tol']:.0e}{'' if x['converged'] else ' (not reached)'} | {x['steps']} | {x['cpu_s']:.1f} | "
            f"{cum:.1f} | {x['md_residuals']['force']:.1e} | {x['core_force_residual']:.1e} | "
            f"{x['core_torque_residual']:.1e} | {x['packing_fraction']:.6f} | {e['packing_fraction']:+.1e} | "
            f"{x['coordination_backbone']:.4f} | {e['coordination_backbone']:+.1e} | {x['bulk_modulus'] / 1e6:.4f} | "
            f"{e['bulk_modulus']:+.1e} | {x['shear_modulus'] / 1e6:.4f} | {e['shear_modulus']:+.1e} |")
    return lines, ref


def _stats(runs: list[dict]) -> dict:
    out = {k: float(np.mean([r[k] for r in runs])) for k in (*(q for q, _, _ in QUANTITIES), "cpu_s", "steps")}
    out["n"] = len(runs)
    return out


def set_tables(sets: list[dict]) -> list[str]:
    lines = ["| state | seed | setting | Φ | z* | x0 | B (MPa) | G (MPa) | steps | CPU s | core force res. |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(sets, key=lambda r: (r["state"], _setting_label(r["overrides"]), r["seed"])):
        lines.append(f"| {r['state']} | {r['seed']} | {_setting_label(r['overrides'])} | {r['packing_fraction']:.4f} | "
                     f"{r['coordination_backbone']:.3f} | {r['rattler_fraction']:.3f} | "
                     f"{r['bulk_modulus'] / 1e6:.3f} | {r['shear_modulus'] / 1e6:.3f} | {r['steps']} | "
                     f"{r['cpu_s']:.1f} | {r['core_force_residual']:.1e} |")
    lines += ["", "Seed means of each setting and their change Δ against the mean of all m default runs "
              "(ΔB, ΔG relative).  Any change of a setting gives an unrelated trajectory, so the runs are "
              "independent samples and pairing by seed buys nothing.  σ: sample standard deviation between "
              "the default runs; the statistical error of Δ for k seeds is σ √(1/k + 1/m), and the ratio "
              "Δ / (σ √(1/k + 1/m)) in brackets means something only well above 2 (σ itself comes from few "
              "seeds).", ""]
    for state in sorted({r["state"] for r in sets}):
        runs = [r for r in sets if r["state"] == state]
        sig = default_sigma(runs)
        if sig:
            lines += [f"{state}: σ over {sig['n']} default seeds: Φ {sig['packing_fraction']:.4f}, "
                      f"z* {sig['coordination_backbone']:.3f}, B {sig['bulk_modulus']:.1e} (relative), "
                      f"G {sig['shear_modulus']:.1e} (relative).", ""]
        lines += ["| state | setting | seeds | Φ | ΔΦ | z* | Δz* | ΔB/B | ΔG/G | CPU s | CPU / default |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        labels = sorted({_setting_label(r["overrides"]) for r in runs}, key=lambda s: (s != "default", s))
        for lab in labels:
            grp = [r for r in runs if _setting_label(r["overrides"]) == lab]
            seeds = sorted(r["seed"] for r in grp)
            st = _stats(grp)
            base = [r for r in runs if not r["overrides"]]
            cells = []
            if lab == "default" or not base:
                cells = ["–"] * 4
                ratio = "–"
            else:
                dflt = _stats(base)
                scale = np.sqrt(1.0 / len(grp) + 1.0 / len(base))
                for k, _, kind in QUANTITIES:
                    d = (st[k] - dflt[k]) / dflt[k] if kind == "rel" else st[k] - dflt[k]
                    f = "+.1e" if kind == "rel" else ("+.4f" if k == "packing_fraction" else "+.3f")
                    z = f" ({d / (sig[k] * scale):+.1f})" if sig and sig[k] > 0 else ""
                    cells.append(format(d, f) + z)
                ratio = f"{st['cpu_s'] / dflt['cpu_s']:.2f}"
            lines.append(f"| {state} | {lab} | {','.join(map(str, seeds))} | {st['packing_fraction']:.4f} | "
                         f"{cells[0]} | {st['coordination_backbone']:.3f} | {cells[1]} | {cells[2]} | {cells[3]} | "
                         f"{st['cpu_s']:.1f} | {ratio} |")
        lines.append("")
    return lines


def default_sigma(runs: list[dict]) -> dict | None:
    """Sample standard deviation between seeds of the default runs (moduli relative to their mean)."""
    d = [r for r in runs if not r["overrides"]]
    if len(d) < 2:
        return None
    out = {"n": len(d)}
    for k, _, kind in QUANTITIES:
        x = np.array([r[k] for r in d])
        out[k] = float(np.std(x, ddof=1) / (x.mean() if kind == "rel" else 1.0))
    return out


def plot(tols: list[dict], sets: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 4, figsize=(16, 7.5))
    for rec in tols:
        lv = [x for x in rec["levels"] if x["converged"]]
        ref, cum, pts = lv[-1], 0.0, []
        for x in lv[:-1]:
            cum += x["cpu_s"]
            pts.append((cum, x))
        for a, (k, name, kind) in zip(ax[0], QUANTITIES):
            xs = [c for c, _ in pts]
            ys = [max(abs(_err(x, ref, k, kind)), 1e-12) for _, x in pts]
            a.semilogy(xs, ys, "o-", label=f"{rec['state']} seed {rec['seed']}")
            for c, x, y in zip(xs, [x for _, x in pts], ys):
                a.annotate(f"{x['tol']:.0e}", (c, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
            a.set_title(f"|{name} − {name}(ref)|" + (f" / {name}" if kind == "rel" else "") + " (0 drawn at 1e-12)",
                        fontsize=9)
            a.set_xlabel("cumulative CPU s (preparation + levels)")
    ax[0][0].legend(fontsize=8)
    ax[0][0].set_ylabel("tolerance sequence, same run\n(error against its tightest level)")
    d_sets = [r for r in sets if r["state"] == "D"]
    base = [r for r in d_sets if not r["overrides"]]
    ref = _stats(base) if base else None
    sig = default_sigma(d_sets)
    labels = sorted({_setting_label(r["overrides"]) for r in d_sets if r["overrides"]})
    for a, (k, name, kind) in zip(ax[1], QUANTITIES):
        if ref is None:
            break
        if sig:  # one run scatters by σ about the mean
            a.axhspan(-sig[k], sig[k], color="0.85", zorder=0, label=f"± σ ({sig['n']} default seeds)")
        a.axhline(0.0, color="0.5", lw=0.8)
        groups = [("default", base, "k.")] + [
            (lab, [r for r in d_sets if _setting_label(r["overrides"]) == lab], m)
            for m, lab in zip("osD^v<>ph*", labels)]
        for lab, grp, m in groups:
            xs = [r["cpu_s"] / ref["cpu_s"] for r in grp]
            ys = [_err(r, ref, k, kind) for r in grp]
            a.plot(xs, ys, m, ms=7, mfc="none" if lab != "default" else None, label=lab)
        a.set_xlabel("CPU / mean CPU of the default runs")
        a.set_title(f"D: {name} − mean {name}(default)" + (f", / {name}" if kind == "rel" else ""), fontsize=9)
    ax[1][0].set_ylabel("settings (different trajectories:\nstatistical differences)")
    ax[1][0].legend(fontsize=7)
    fig.suptitle("quasistatic.md accuracy against cost, N = 1000, P = 10 kPa, μ = 0.3", fontsize=11)
    fig.tight_layout()
    from quasistatic.io import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def report(records: list[dict]) -> int:
    from quasistatic.io import atomic_path
    recs = list(_latest(records).values())
    if not recs:
        raise SystemExit(f"no records in {OUT}")
    tols = [r for r in recs if r["kind"] == "tol"]
    sets = [r for r in recs if r["kind"] == "set"]
    loads = [x for r in recs for x in (r["load_average_start"][0], r["load_average_end"][0])]
    e = recs[-1]
    lines = ["# MD accuracy against cost (`benchmarks/md_accuracy.py`)", "",
             f"N = {e['n']}, P = {e['pressure']:g} Pa, μ = {e['mu']}, one thread, niced (nice {e['nice']}); "
             f"{e['machine']}, {e['cpus']} CPUs shared; Python {e['python']}, numpy {e['numpy']}, scipy {e['scipy']}, "
             f"numba {e['numba']}, quasistatic {e['quasistatic']} ({e['quasistatic_file']}); "
             f"{min(r['date'] for r in recs)} – {max(r['date'] for r in recs)}.  1-minute load average "
             f"{min(loads):.1f}–{max(loads):.1f} during the runs: times are process CPU seconds.  "
             "Moduli B, G: `elastic_tensor` (isotropic projection of the tangent tensor, prestress on, "
             "sliding contacts elastic).  Raw records: `md_accuracy.jsonl`; plot: `md_accuracy.png`.", "",
             "## Equilibrium tolerance (same run relaxed level by level)", "",
             "force = torque = pressure = tolerance, kinetic = tolerance².  Level 1e-2 is a full "
             "preparation with those criteria for every equilibration phase; each next level continues "
             f"the same engine (FIRE restarted, cap {LEVEL_INERTIAL_TIMES:g} inertial times per level).  "
             "Errors are against the tightest level reached.", ""]
    for rec in sorted(tols, key=lambda r: r["state"], reverse=True):
        t, _ = tol_table(rec)
        lines += t + [""]
    lines += ["## Time step, damping, rate cap (whole preparations)", "",
              "Each row is a different trajectory: a change against the default is a statistical "
              "difference, to be read against the seed spread at the default.", ""]
    lines += set_tables(sets) + [""]
    lines += ["## Summary", ""] + summary_lines(tols, sets) + [""]
    lines += ["## Recommendation", "", RECOMMENDATION.strip(), ""]
    path = RESULTS / "md_accuracy.md"
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines))
    plot(tols, sets, RESULTS / "md_accuracy.png")
    print("\n".join(lines))
    return 0


def summary_lines(tols: list[dict], sets: list[dict]) -> list[str]:
    """The key numbers of the tables, as bullet points (all computed from the records)."""
    out = []
    for rec in sorted(tols, key=lambda r: (r["state"], r["seed"])):
        lv = [x for x in rec["levels"] if x["converged"]]
        ref, first = lv[-1], rec["levels"][0]
        extra = sum(x["cpu_s"] for x in rec["levels"][1:])
        parts = []
        for x in lv[:-1]:
            if x["tol"] not in (1e-2, 1e-3, 1e-4):
                continue
            e = {k: abs(_err(x, ref, k, kind)) for k, _, kind in QUANTITIES}
            parts.append(f"at {x['tol']:.0e}: |ΔΦ| {e['packing_fraction']:.0e}, |Δz*| "
                         f"{e['coordination_backbone']:.0e}, |ΔB|/B {e['bulk_modulus']:.0e}, "
                         f"|ΔG|/G {e['shear_modulus']:.0e} (pressure error {abs(x['core_pressure_error']):.0e}, "
                         f"core force residual {x['core_force_residual']:.0e})")
        for x in rec["levels"]:
            if not x["converged"]:  # a stalled level: how far the state drifted while creeping
                e = {k: _err(x, ref, k, kind) for k, _, kind in QUANTITIES}
                parts.append(f"level {x['tol']:.0e} NOT reached in {x['steps']} steps (force residual stuck at "
                             f"{x['md_residuals']['force']:.0e}); that state against the reference: ΔΦ "
                             f"{e['packing_fraction']:+.0e}, Δz* {e['coordination_backbone']:+.0e}, "
                             f"ΔB/B {e['bulk_modulus']:+.0e}, ΔG/G {e['shear_modulus']:+.0e}")
        pe = abs(ref["core_pressure_error"] - first["core_pressure_error"])
        if pe > 0.1 * first["tol"]:  # only where the pressure error is the one near its tolerance
            parts.append("at 1e-02, (|ΔB|/B, |ΔG|/G) / |Δ(P/P*)| = " + ", ".join(
                f"{abs(_err(first, ref, k, 'rel')) / pe:.2f}" for k in ("bulk_modulus", "shear_modulus")))
        out.append(f"* Tolerance, {rec['state']} seed {rec['seed']}: the preparation at 1e-2 took {first['cpu_s']:.1f} "
                   f"CPU s; relaxing it on to {ref['tol']:.0e} took {extra:.1f} s more "
                   f"({100 * extra / first['cpu_s']:.0f} %, {sum(x['steps'] for x in rec['levels'][1:])} steps).  "
                   "Errors against that state " + "; ".join(parts) + ".")
    for rec in sorted(tols, key=lambda r: (r["state"], r["seed"])):
        # same compaction, equilibrated directly at 1e-4 or through 1e-2, 1e-3: the route matters
        dflt = [r for r in sets if r["state"] == rec["state"] and r["seed"] == rec["seed"] and not r["overrides"]]
        lv = [x for x in rec["levels"] if x["tol"] == 1e-4 and x["converged"]]
        if dflt and lv:
            e = {k: _err(dflt[0], lv[0], k, kind) for k, _, kind in QUANTITIES}
            out.append(f"* Route, {rec['state']} seed {rec['seed']}: the default preparation (equilibrated at 1e-4 "
                       f"directly) against the 1e-4 level of the sequence (same compaction, through 1e-2 and 1e-3): "
                       f"ΔΦ {e['packing_fraction']:+.0e}, Δz* {e['coordination_backbone']:+.0e}, "
                       f"ΔB/B {e['bulk_modulus']:+.0e}, ΔG/G {e['shear_modulus']:+.0e}.")
    for state in sorted({r["state"] for r in sets}):
        runs = [r for r in sets if r["state"] == state]
        sig = default_sigma(runs)
        base = [r for r in runs if not r["overrides"]]
        if not base:
            continue
        dflt = _stats(base)
        for lab in sorted({_setting_label(r["overrides"]) for r in runs if r["overrides"]}):
            grp = [r for r in runs if _setting_label(r["overrides"]) == lab]
            st = _stats(grp)
            scale = np.sqrt(1.0 / len(grp) + 1.0 / len(base))
            parts = []
            for k, name, kind in QUANTITIES:
                d = (st[k] - dflt[k]) / dflt[k] if kind == "rel" else st[k] - dflt[k]
                z = f" ({d / (sig[k] * scale):+.1f} σ√(1/k+1/m))" if sig and sig[k] > 0 else ""
                parts.append(f"{name} {d:+.1e}{z}" if kind == "rel" else f"{name} {d:+.4f}{z}")
            out.append(f"* {state}, {lab} (seeds {','.join(str(r['seed']) for r in grp)}): CPU × "
                       f"{st['cpu_s'] / dflt['cpu_s']:.2f} of the default mean; mean change against the mean of the "
                       f"{len(base)} default runs: " + ", ".join(parts) + ".")
        if sig:
            out.append(f"* {state}, seed-to-seed σ at the default ({sig['n']} seeds): "
                       f"Φ {sig['packing_fraction']:.4f}, "
                       f"z* {sig['coordination_backbone']:.3f}, B {sig['bulk_modulus']:.1e}, "
                       f"G {sig['shear_modulus']:.1e} (relative).")
    return out


# Read from the summary above (no number of its own: those are all in the computed bullets).
RECOMMENDATION = """
* **Equilibrium tolerance: keep 1e-4.**  Relaxing on from 1e-2 to 1e-7 costs a small fraction of
  a preparation (the compaction is the cost); below 1e-4 nothing measurable changes, and already
  the route to equilibrium (directly at 1e-4 or through 1e-2 and 1e-3, same compaction) moves G
  more than the tolerance does below 1e-3.  At 1e-2 the moduli error of D is set by the *pressure*
  criterion (ratio of the moduli error to the pressure error in the bullet; a fixed Hertz network
  would give 1/3), not by the force balance; Φ and z* hardly move.  For A the frictionless FIRE
  stage ends far below any of these tolerances, so the criterion makes no difference.  All these
  errors are orders of magnitude below the seed-to-seed spread at N = 1000.  But a tolerance
  below 1e-4 is not always reachable: D seed 2 stalled at 1e-5 (a creeping, nearly unstable
  region), and while creeping it moved z* and G more than the whole 1e-2 → 1e-4 relaxation did;
  1e-4 is both sufficient and safe.
* **Time step: keep 0.04 for production; 0.07 for screening.**  0.07 cuts the CPU of D by more
  than half with changes inside or near the seed spread.  0.02 roughly doubles the cost and gave
  stiffer D states (B and G up by a few per cent in both seeds, several σ): a hint that the D
  moduli depend on the collision resolution at the per-cent level, not established (two seeds, σ
  from four; 0.07 moves B the same way, not the opposite, which argues for noise or for the default
  runs sitting low).  dt_fraction 0.1 made FIRE stall for A (docs/md.md): stay at or below 0.07.
* **Damping of frictional phases: keep ζ = 0.05.**  ζ = 0.3 lowers Φ of D in both seeds by
  several σ (the effect documented in docs/md.md); the moduli stay within about 2 σ.
* **Rate cap: keep I = 1e-3, or 3e-3 to save time.**  3e-3 is cheaper with Φ, B, G unchanged within
  the spread.  3e-4 costs more and gave stiffer D states, the same direction as dt 0.02.
* **Caveat on all the settings rows.**  Every variant, in both directions of dt and of I, has z*
  above the mean of the default runs (bracketed ratios): the default runs may sit low in z*, B and G
  by chance, which inflates every Δ in the same direction.  Four or more seeds per setting are
  needed before any per-cent effect on the D moduli is acted on.
* **Where to spend CPU.**  At N = 1000 the sample-to-sample spread (σ of Φ, z*, B, G in the
  summary) dominates every numerical error measured here; more seeds or a larger N buy more
  accuracy than a tighter tolerance or a smaller step.
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--only", default=None)
    r.add_argument("--n", type=int, default=1000)
    r.add_argument("--pressure", type=float, default=1e4)
    sub.add_parser("report")
    args = ap.parse_args(argv)
    if args.cmd == "run":
        return cmd_run(args)
    return report(load())


if __name__ == "__main__":
    sys.exit(main())
