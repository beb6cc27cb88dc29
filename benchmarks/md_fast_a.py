"""State A by its two frictionless assembly protocols: cost, Φ, z*, moduli (issue 20 §1).

Usage: python benchmarks/md_fast_a.py --candidates minimisation --n 4000 --seeds 1,2
       python benchmarks/md_fast_a.py --study /work/study4000 --n 4000 --seeds 1,2

The first form prepares state A (10 kPa, μ = 0.3) with ``prepare_state(...,
assembly_protocol=CANDIDATE)`` for each candidate and seed; the second reads packings of
today's protocol ("compaction") made by ``quasistatic study`` (``DIR/A_seed<k>.h5``, stage 0
= 10 kPa) and records them from their metadata (their CPU time and steps are those of the
run that made them).  Each row: CPU s, steps, Φ, z, z*, rattler fraction x0, bulk and shear
moduli B, G (quasistatic.elasticity.elastic_tensor), residuals (the run's and the core's
independent equilibrium_report), load average at start and end, machine and versions.
Rows are appended to benchmarks/results/md_fast_a.jsonl; md_fast_a.md is rewritten from
all rows.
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

import numba  # noqa: E402
import numpy as np  # noqa: E402

import quasistatic  # noqa: E402
from quasistatic import io  # noqa: E402
from quasistatic.elasticity import elastic_tensor  # noqa: E402
from quasistatic.equilibrium import equilibrium_report  # noqa: E402
from quasistatic.md import prepare_state, protocol  # noqa: E402

RESULTS = Path(__file__).parent / "results"
#: state A at N = 4000, 10 kPa (issue 3; tests/test_md_validation.py)
RANGES = {"packing_fraction": (0.634, 0.641), "coordination_backbone": (5.9, 6.2)}


def _versions() -> dict:
    return {"quasistatic": quasistatic.__version__, "numpy": np.__version__, "numba": numba.__version__,
            "python": platform.python_version(), "machine": platform.platform(), "processor": platform.machine(),
            "cpus": os.cpu_count()}


def record(packing, candidate: str, seed: int, cpu: float, load0: float, source: str, out: Path) -> dict:
    md = packing.metadata
    rep = equilibrium_report(packing)
    t = time.process_time()
    el = elastic_tensor(packing)
    rec = {"candidate": candidate, "state": "A", "seed": seed, "n": packing.n,
           "pressure": md["pressure_target"], "cpu_s": cpu, "steps": md["steps"],
           "packing_fraction": md["packing_fraction"], "coordination": md["coordination"],
           "coordination_backbone": md["coordination_backbone"], "rattler_fraction": md["rattler_fraction"],
           "bulk_modulus": float(el.bulk_modulus), "shear_modulus": float(el.shear_modulus),
           "moduli_cpu_s": time.process_time() - t, "residuals": md["residuals"],
           "core_force_residual": float(rep.force_residual), "core_torque_residual": float(rep.torque_residual),
           "core_pressure": float(rep.pressure), "minimisation": md.get("minimisation"), "source": source,
           "load_average_start": load0, "load_average_end": os.getloadavg()[0],
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **_versions()}
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "a") as f:
        f.write(json.dumps(rec) + "\n")
    print(f"{candidate:12s} n={rec['n']} seed={seed} cpu={cpu:7.1f} s steps={rec['steps']} "
          f"Phi={rec['packing_fraction']:.4f} z*={rec['coordination_backbone']:.3f} "
          f"x0={rec['rattler_fraction']:.3f} B={rec['bulk_modulus']:.4g} G={rec['shear_modulus']:.4g} "
          f"core force residual {rec['core_force_residual']:.1e}", flush=True)
    return rec


def table(rows: list[dict]) -> str:
    lines = [
        "# State A: frictionless assembly by compaction (today's) and by minimisation",
        "",
        "`benchmarks/md_fast_a.py`; state A at P = 10 kPa, μ = 0.3, criteria force/torque/pressure 1e-4, "
        "kinetic 1e-8; CPU seconds of one process (one thread), shared 2-core machine (load average at the "
        "start and end of each run in the last column).  B, G: quasistatic.elasticity.elastic_tensor (MPa).  "
        f"Ranges at N = 4000: Φ in {list(RANGES['packing_fraction'])}, z* in {list(RANGES['coordination_backbone'])}.",
        "",
        "| protocol | N | seed | CPU s | steps | Φ | z* | x0 | B (MPa) | G (MPa) | core force residual | "
        "minimisations | load |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: (r["n"], r["candidate"], r["seed"], r["date"])):
        mn = r.get("minimisation")
        steps_min = len(mn["phi"]) if mn else "–"
        made_here = r["source"] == "prepare_state"
        load = f"{r['load_average_start']:.1f}–{r['load_average_end']:.1f}" if made_here else "–"
        lines.append(
            f"| {r['candidate']} | {r['n']} | {r['seed']} | {r['cpu_s']:.0f} | {r['steps']} | "
            f"{r['packing_fraction']:.5f} | {r['coordination_backbone']:.3f} | {r['rattler_fraction']:.3f} | "
            f"{r['bulk_modulus'] / 1e6:.1f} | {r['shear_modulus'] / 1e6:.1f} | {r['core_force_residual']:.1e} | "
            f"{steps_min} | {load} |")
    lines += ["", "Rows of `compaction` at N = 4000 are read from the packings of `quasistatic study` "
              "(their CPU s and steps are those of the run that made them, recorded in their metadata; "
              "that run's load is not recorded there).  Candidates named with their changes from the "
              "protocol's constants were run with `--set` (or before a change of the code, as said).  "
              "Not in the table: `start_phi 0.635, compression_step 0.002, tolerance 1e-2 throughout` at "
              "N = 4000, seed 1, stopped unfinished after 625 CPU s.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--candidates", default="minimisation", help="assembly protocols, comma-separated")
    ap.add_argument("--study", default=None, help="folder of a study: record its A_seed<k>.h5 instead")
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override a constant of the minimisation protocol (quasistatic.md.protocol.MINIMISATION_*), "
                         "e.g. --set MINIMISATION_START_PHI=0.635; recorded in the candidate's name")
    ap.add_argument("--save", default=None, help="folder for the HDF5 states")
    ap.add_argument("--out", default=str(RESULTS / "md_fast_a.jsonl"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    seeds = [int(x) for x in args.seeds.split(",")]
    overrides = {}
    for item in args.set:
        name, _, value = item.partition("=")
        if not name.startswith("MINIMISATION_") or not hasattr(protocol, name):
            raise SystemExit(f"--set {item}: not a constant of the minimisation protocol")
        overrides[name] = float(value)
        setattr(protocol, name, float(value))
    label = ", ".join(f"{k[len('MINIMISATION_'):].lower()} {v:g}" for k, v in overrides.items())
    if args.study:
        for seed in seeds:
            path = Path(args.study) / f"A_seed{seed}.h5"
            p = io.load(path, 0)
            if p.n != args.n:
                raise SystemExit(f"{path}: {p.n} grains, not {args.n}")
            record(p, "compaction", seed, float(p.metadata["cpu_seconds"]), os.getloadavg()[0], str(path), out)
    else:
        for cand in args.candidates.split(","):
            for seed in seeds:
                load0 = os.getloadavg()[0]
                t = time.process_time()
                p = prepare_state("A", n=args.n, pressure=1e4, seed=seed, progress=False, assembly_protocol=cand)
                cpu = time.process_time() - t
                if args.save:
                    io.save(Path(args.save) / f"A_{cand}_n{args.n}_s{seed}.h5", p)
                record(p, f"{cand} ({label})" if label else cand, seed, cpu, load0, "prepare_state", out)
    rows = [json.loads(line) for line in out.read_text().splitlines() if line.strip()]
    out.with_suffix(".md").write_text(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
