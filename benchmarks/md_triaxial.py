"""Triaxial compression by MD: peak, dilatancy, critical state and cost; the tangent check.

Usage:
  python benchmarks/md_triaxial.py run --files A1=a.h5,D1=d.h5 [--pressure 1e5] [--inertia 1e-3]
         [--to 0.3] [--save-at 0.01,0.05,0.1,0.2] [--save DIR]
  python benchmarks/md_triaxial.py run --prepare A,D --n 1000 --seeds 1,2 ...   (packings made here)
  python benchmarks/md_triaxial.py tangent --files A10k=a.h5,C10k=c.h5 [--amplitudes 1e-6,1e-5,1e-4]
  python benchmarks/md_triaxial.py perf --files D1=d.h5 --tile 2,2,1 [--to 0.02]
  python benchmarks/md_triaxial.py report [--save DIR]

``run`` appends one JSON record per test to results/md_triaxial.jsonl (summary: peak and
critical state; CPU seconds in all and per unit of axial strain; steps; load average;
machine; versions) and, with --save, writes the test's HDF5 output (as `quasistatic
triaxial` does) to DIR/<label>.h5.  ``tangent`` appends the check-tangent tables to
results/md_triaxial_tangent.jsonl.  ``perf`` measures the cost of the loading at a larger N
without preparing a packing: the input is tiled periodically (--tile 2,2,1 makes N = 4000
from N = 1000; an exact equilibrium, correlated across the copies, so for timing only) and
loaded to --to; it appends to results/md_triaxial_perf.jsonl.  ``report`` rebuilds results/md_triaxial.md (tables of
all recorded runs, mean and spread per state) and, from the HDF5 outputs in --save, the
pictures md_triaxial.png (curves), md_triaxial_texture.png (P(cos θ) along one test),
md_triaxial_moduli.png (moduli along one test), md_triaxial_tangent.png.
CPU times are process times of one thread; the load average is recorded next to them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import quasistatic  # noqa: E402
from quasistatic import io  # noqa: E402

RESULTS = Path(__file__).parent / "results"
RUNS = RESULTS / "md_triaxial.jsonl"
TANGENT = RESULTS / "md_triaxial_tangent.jsonl"
PERF = RESULTS / "md_triaxial_perf.jsonl"


def tile(pack, reps):
    """``pack`` repeated reps = (m1, m2, m3) times along its cell vectors, contact forces
    included: an exact equilibrium of the larger cell (quasistatic.Packing.tiled)."""
    return pack.tiled(reps)


def cmd_perf(args) -> int:
    from quasistatic.equilibrium import equilibrium_report
    from quasistatic.md.statistics import phase_cpu, work_steps
    from quasistatic.md.triaxial import triaxial_compression

    reps = [int(x) for x in args.tile.split(",")]
    for label, pack in _packings(args).items():
        big = tile(pack, reps)
        rep = equilibrium_report(big)
        load0 = os.getloadavg()[0]
        t0 = time.process_time()
        res = triaxial_compression(big, args.pressure, to=args.to, inertia_number=args.inertia,
                                   progress=not args.quiet)
        cpu = time.process_time() - t0
        steps_load = work_steps(res.record, 1)
        cpu_load = phase_cpu(res.record, 1)  # the loading phases alone (their CPU clock column)
        strain = float(res.loading()["eps_a"][-1])
        rec = {"label": label, "n": big.n, "tile": reps, "core_force_residual_tiled": rep.force_residual,
               "pressure": args.pressure, "inertia_number": args.inertia, "to": args.to, "strain": strain,
               "cpu_s": cpu, "cpu_s_loading": cpu_load, "steps": work_steps(res.record), "steps_loading": steps_load,
               "cpu_s_per_unit_strain_loading": cpu_load / strain,
               "us_per_particle_step_loading": 1e6 * cpu_load / (steps_load * big.n),
               "load_average_start": load0, "load_average_end": os.getloadavg()[0], **_machine()}
        with open(PERF, "a") as f:
            f.write(json.dumps(rec) + "\n")
        print(f"{label} tiled {reps} -> N = {big.n}: {rec['cpu_s_per_unit_strain_loading']:.0f} CPU s per unit strain "
              f"(loading), {rec['us_per_particle_step_loading']:.3f} us per particle-step, load {load0:.1f}", flush=True)
    return 0


def _machine() -> dict:
    import numba

    return {"quasistatic": quasistatic.__version__, "numba": numba.__version__, "numpy": np.__version__,
            "machine": platform.platform(), "cpu": platform.processor() or platform.machine(),
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "load_average_1min": os.getloadavg()[0]}


def _packings(args) -> dict:
    if args.files:
        out = {}
        for item in args.files.split(","):
            label, _, path = item.partition("=")
            out[label.strip()] = io.load(path.strip())
        return out
    from quasistatic.md import prepare_state

    return {f"{st}{seed}": prepare_state(st, n=args.n, pressure=args.pressure, seed=seed, progress=False)
            for st in args.prepare.split(",") for seed in (int(x) for x in args.seeds.split(","))}


def cmd_run(args) -> int:
    from quasistatic.md.statistics import phase_cpu, work_steps
    from quasistatic.md.tangent import path_moduli
    from quasistatic.md.triaxial import triaxial_compression

    save_at = [float(x) for x in args.save_at.split(",")] if args.save_at else []
    for label, pack in _packings(args).items():
        load0 = os.getloadavg()[0]
        t0 = time.process_time()
        res = triaxial_compression(pack, args.pressure, to=args.to, inertia_number=args.inertia, save_at=save_at,
                                   progress=not args.quiet)
        cpu = time.process_time() - t0
        steps, steps_load = work_steps(res.record), work_steps(res.record, 1)
        cpu_load = phase_cpu(res.record, 1)
        rec = {"label": label, "state": label[0], "n": pack.n, "seed": pack.metadata.get("seed"),
               "start_packing_fraction": pack.packing_fraction,
               "start_coordination_backbone": pack.metadata.get("coordination_backbone"),
               "pressure": args.pressure, "inertia_number": args.inertia, "to": args.to, "save_at": save_at,
               "summary": res.summary, "cpu_s": cpu, "steps": steps, "steps_loading": steps_load,
               "cpu_s_loading": cpu_load, "cpu_s_per_unit_strain": cpu / args.to,
               "cpu_s_per_unit_strain_loading_only": cpu_load / float(res.loading()["eps_a"][-1]),
               "us_per_particle_step_loading": 1e6 * cpu_load / (steps_load * pack.n),
               "states": [{k: s.metadata[k] for k in ("eps_a", "q_p", "packing_fraction", "coordination_backbone",
                                                       "hold")} for s in res.states],
               "load_average_start": load0, **_machine()}
        if args.save:
            out = Path(args.save) / f"{label}.h5"
            mod = path_moduli(res.states, res.strains)
            io.save(out, res.states[-1], series=res.states, labels=res.labels, log=res.record,
                    results={"triaxial": {**res.info, "summary": res.summary, "strains": res.strains},
                             "moduli": mod})
            rec["file"] = str(out)
        RESULTS.mkdir(exist_ok=True)
        with open(RUNS, "a") as f:
            f.write(json.dumps(rec) + "\n")
        sm = res.summary
        cs = sm.get("critical", {})
        print(f"{label}: peak q/P {sm['q_peak_p']:.3f} at {sm['eps_peak']:.4f}, critical q/P {cs.get('q_p', np.nan):.3f}"
              f" (friction angle {cs.get('friction_angle_critical_deg', np.nan):.2f} deg), "
              f"Phi_c {cs.get('packing_fraction', np.nan):.4f}, "
              f"cpu {cpu:.0f} s ({rec['cpu_s_per_unit_strain']:.0f} s per unit strain), load {load0:.1f}",
              flush=True)
    return 0


def cmd_tangent(args) -> int:
    from quasistatic.md.tangent import tangent_check

    amps = [float(x) for x in args.amplitudes.split(",")]
    for label, pack in _packings(args).items():
        if args.mu is not None:  # same state and forces, another Coulomb bound (μ only enters the sliding test)
            pack = pack.with_material(pack.material.with_law(pack.material.law.with_friction(args.mu)))
            label = f"{label} (mu={args.mu:g})"
        t0 = time.process_time()
        r = tangent_check(pack, amps, progress=not args.quiet)
        d = r.to_dict()
        d["info"] = {k: v for k, v in d["info"].items() if k != "log"}
        rec = {"label": label, "n": pack.n, "pressure": float(np.mean(r.reference["lateral_targets"])),
               "cpu_s": time.process_time() - t0, "result": d, **_machine()}
        with open(TANGENT, "a") as f:
            f.write(json.dumps(rec) + "\n")
        if args.save:
            from quasistatic.plots import plot_tangent_check

            plot_tangent_check(r, Path(args.save) / f"tangent_{label}.png", title=f"Tangent check, {label}")
        for k, a in enumerate(r.amplitudes):
            print(f"{label} {a:.0e}: dq load {r.err_dq_load[k]:+.3%} unload {r.err_dq_unload[k]:+.3%}, dev load "
                  f"{r.err_dev_load[k]:+.3%} unload {r.err_dev_unload[k]:+.3%}", flush=True)
    return 0


def _read(path: Path) -> list[dict]:
    """The records, under today's names (those of older records renamed: quasistatic.vocabulary)."""
    from quasistatic.vocabulary import current_names

    if not path.exists():
        return []
    return [current_names(json.loads(line)) for line in path.read_text().splitlines() if line.strip()]


def _spread(values) -> str:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return "-"
    if v.size == 1:
        return f"{v[0]:.4g}"
    return f"{v.mean():.4g} ± {v.std(ddof=1):.2g} ({v.size})"


def cmd_report(args) -> int:
    from quasistatic.md.statistics import triaxial_summary

    runs = _read(RUNS)
    for r in runs:  # summaries with the current definitions where the run's output is at hand
        if r.get("file") and Path(r["file"]).exists():
            r["summary"] = triaxial_summary(io.load_log(r["file"]))
    lines = ["# Triaxial compression by MD (benchmarks/md_triaxial.py)", "",
             "Every recorded run (CPU: process time, one thread, holds and consolidation included; load: "
             "1-minute load average at the start).  Peak: maximum of the moving average of q/P over 0.01 of "
             "ε_a; critical (c): averages over the last 0.1 of ε_a (± standard deviation of q/P there); "
             "dilatancy_c = −dε_v/dε_a fitted there.", "",
             "| label | N | P (Pa) | I | to | start Φ | peak q/P | ε_peak | φ_peak (°) | ε_v max | crit. q/P | φ_c (°) "
             "| Φ_c | z*_c | ⟨n3²⟩_c | dilatancy_c | lateral mean / rms | CPU s | CPU s per unit ε_a | load |",
             "|" + "---|" * 20]
    for r in runs:
        sm = r["summary"]
        cs = sm.get("critical", {})
        lat = sm.get("lateral", {})
        lines.append(
            f"| {r['label']} | {r['n']} | {r['pressure']:g} | {r['inertia_number']:g} | {r['to']:g} | "
            f"{r['start_packing_fraction']:.4f} | {sm['q_peak_p']:.3f} | {sm['eps_peak']:.4f} | "
            f"{sm['friction_angle_peak_deg']:.1f} | "
            f"{sm['eps_v_max']:.4f} | {cs.get('q_p', float('nan')):.3f} ± {cs.get('q_p_std', float('nan')):.3f} | "
            f"{cs.get('friction_angle_critical_deg', float('nan')):.1f} | "
            f"{cs.get('packing_fraction', float('nan')):.4f} | "
            f"{cs.get('coordination_backbone', float('nan')):.3f} | {cs.get('n2', float('nan')):.4f} | "
            f"{cs.get('dilatancy', float('nan')):+.3f} | {lat.get('mean', float('nan')):+.1e} / "
            f"{lat.get('rms', float('nan')):.1e} | {r['cpu_s']:.0f} | {r['cpu_s_per_unit_strain']:.0f} | "
            f"{r['load_average_start']:.1f} |")
    groups = {}
    for r in runs:
        groups.setdefault((r["state"], r["n"], r["pressure"], r["inertia_number"]), []).append(r)
    lines += ["", "Mean ± sample standard deviation (number of samples) per state:", "",
              "| state | N | peak q/P | φ_peak (°) | crit. q/P | φ_c (°) | Φ_c | z*_c |", "|---|---|---|---|---|---|---|---|"]
    for (st, n, _, _), rs in sorted(groups.items()):
        cs = [r["summary"].get("critical", {}) for r in rs]
        lines.append(f"| {st} | {n} | {_spread([r['summary']['q_peak_p'] for r in rs])} | "
                     f"{_spread([r['summary']['friction_angle_peak_deg'] for r in rs])} | "
                     f"{_spread([c.get('q_p') for c in cs])} | "
                     f"{_spread([c.get('friction_angle_critical_deg') for c in cs])} | "
                     f"{_spread([c.get('packing_fraction') for c in cs])} | "
                     f"{_spread([c.get('coordination_backbone') for c in cs])} |")
    tang = _read(TANGENT)
    if tang:
        lines += ["", "## Tangent check (quasistatic check-tangent)", "",
                  "Relative deviation of the MD slopes from triaxial_response(C) of the relaxed reference state.", "",
                  "| sample | N | P (Pa) | static dq/dε_a (MPa) | static dε_v/dε_a | amplitude | dq load | dq unload "
                  "| dε_v load | dε_v unload | contacts ± | sliding | CPU s |", "|" + "---|" * 13]
        for t in tang:
            d = t["result"]
            for k, a in enumerate(d["amplitudes"]):
                lines.append(
                    f"| {t['label']} | {t['n']} | {t['pressure']:.3g} | {d['predicted'][0] / 1e6:.2f} | "
                    f"{d['predicted'][1]:.4f} | {a:.0e} | {d['err_dq_load'][k]:+.2%} | {d['err_dq_unload'][k]:+.2%} | "
                    f"{d['err_dev_load'][k]:+.2%} | {d['err_dev_unload'][k]:+.2%} | {d['contacts_changed'][k]} | "
                    f"{d['sliding'][k]} | {t['cpu_s']:.0f} |")
    (RESULTS / "md_triaxial.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if args.save:
        _pictures(Path(args.save), runs)
    return 0


def _pictures(folder: Path, runs) -> None:
    from quasistatic.plots import plot_orientation_path, plot_path_moduli, plot_triaxial
    from quasistatic.texture import texture

    files = [Path(r["file"]) for r in runs if r.get("file") and Path(r["file"]).exists()]
    if not files:
        return
    import math

    sin = math.sin(math.radians(20.0))
    curves = [(f.stem, io.load_log(f)) for f in files]
    plot_triaxial(curves, RESULTS / "md_triaxial.png", critical_q_p=2 * sin / (1 - sin),
                  critical_packing_fraction=0.596,
                  title="Triaxial compression, P = 100 kPa, I = 1e-3 (dashed: review's φc = 20°, Φc = 0.596)")
    first = files[0]
    states, labels = io.load_series(first)
    tex = [texture(s) for s in states]
    plot_orientation_path(tex, [f"ε_a = {s.metadata['eps_a']:.3f}" for s in states],
                          RESULTS / "md_triaxial_texture.png", title=f"P(cos θ) along the test {first.stem}")
    mod = io.load_results(first).get("moduli")
    if mod:
        plot_path_moduli(mod, RESULTS / "md_triaxial_moduli.png", title=f"Tangent moduli along the test {first.stem}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("run", "tangent", "perf", "report"):
        p = sub.add_parser(name)
        p.add_argument("--files", default=None, help="LABEL=PATH,... packings to use")
        p.add_argument("--prepare", default="A,D", help="states to prepare when no --files")
        p.add_argument("--n", type=int, default=1000)
        p.add_argument("--seeds", default="1")
        p.add_argument("--pressure", type=float, default=1e5)
        p.add_argument("--inertia", type=float, default=1e-3)
        p.add_argument("--to", type=float, default=0.3)
        p.add_argument("--save-at", default="0.005,0.01,0.02,0.04,0.06,0.1,0.2")
        p.add_argument("--amplitudes", default="1e-6,1e-5,1e-4")
        p.add_argument("--save", default=None, help="folder for the HDF5 outputs (and the pictures' sources)")
        p.add_argument("--mu", type=float, default=None, help="tangent: friction coefficient used in the check")
        p.add_argument("--tile", default="2,2,1", help="perf: repetitions of the cell along its three vectors")
        p.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    return {"run": cmd_run, "tangent": cmd_tangent, "perf": cmd_perf, "report": cmd_report}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
