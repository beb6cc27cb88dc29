"""Prepare states A–D and record Φ, z*, rattler fraction, residuals and CPU time.

Usage: python benchmarks/md_prepare.py --states A,B,C,D --n 4000 --seeds 1,2 [--pressure 1e4]
       [--zeta 0.98] [--save DIR]

Appends one JSON record per run to benchmarks/results/md_prepare.jsonl (machine and
versions included) and prints a table with the target ranges of issue 3.  With --compress
each state is then compressed to 1e5, 1e6, 1e7, 1e8 Pa and Φ, z* recorded along the path.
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


import quasistatic  # noqa: E402
from quasistatic import io  # noqa: E402
from quasistatic.equilibrium import equilibrium_report  # noqa: E402
from quasistatic.md import compress_isotropic, prepare_state  # noqa: E402

#: What a record keeps of a state's metadata (the names of quasistatic.md.prepare_state's).
QUANTITIES = ("packing_fraction", "coordination", "coordination_backbone", "rattler_fraction")
RANGES = {  # issue 3, N = 4000 at 10 kPa: (Φ range, z* range)
    "A": ((0.634, 0.641), (5.9, 6.2)),
    "B": (None, (5.6, 6.0)),
    "C": ((0.628, 0.640), (4.3, 4.8)),
    "D": ((0.588, 0.612), (4.3, 4.8)),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--states", default="A,B,C,D")
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--pressure", type=float, default=1e4)
    ap.add_argument("--zeta", type=float, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a quasistatic.md.Settings field (numbers), e.g. --set gas_speed=0.1")
    ap.add_argument("--compress", action="store_true")
    ap.add_argument("--save", default=None, help="folder for the HDF5 states")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "md_prepare.jsonl"))
    args = ap.parse_args(argv)
    over = {} if args.zeta is None else {"zeta": args.zeta}
    for item in args.set:
        key, _, value = item.partition("=")
        over[key.strip()] = float(value)
    rows = []
    for st in args.states.split(","):
        for seed in (int(x) for x in args.seeds.split(",")):
            t = time.process_time()
            p = prepare_state(st, n=args.n, pressure=args.pressure, seed=seed, progress=False, **over)
            cpu = time.process_time() - t
            rep = equilibrium_report(p)
            md = p.metadata
            rec = {"state": st, "seed": seed, "n": args.n, "pressure": args.pressure,
                   **{q: md[q] for q in QUANTITIES}, "steps": md["steps"],
                   "cpu_s": cpu, "core_force_residual": rep.force_residual,
                   "core_torque_residual": rep.torque_residual, "core_pressure": rep.pressure,
                   "settings": md["settings"], "quasistatic": quasistatic.__version__,
                   "machine": platform.platform(), "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                   "load_average_1min": os.getloadavg()[0]}
            if args.save:
                io.save(Path(args.save) / f"{st}_n{args.n}_s{seed}.h5", p, results={"prepare": md})
            if args.compress:
                path = compress_isotropic(p, [1e5, 1e6, 1e7, 1e8], progress=False)
                rec["path"] = [{"pressure": q.metadata["pressure_target"], **{k: q.metadata[k] for k in QUANTITIES}}
                               for q in path]
            rec["cpu_s_total"] = time.process_time() - t
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            with open(args.out, "a") as f:
                f.write(json.dumps(rec) + "\n")
            pr, zr = RANGES[st]
            ok_p = "-" if pr is None else ("ok" if pr[0] <= rec["packing_fraction"] <= pr[1] else "OUT")
            ok_z = "ok" if zr[0] <= rec["coordination_backbone"] <= zr[1] else "OUT"
            rows.append(rec)
            print(f"{st} seed {seed}: Phi = {rec['packing_fraction']:.4f} ({ok_p}), "
                  f"z* = {rec['coordination_backbone']:.3f} ({ok_z}), "
                  f"x0 = {rec['rattler_fraction']:.3f}, steps = {rec['steps']}, cpu = {cpu:.0f} s, "
                  f"core residuals {rep.force_residual:.1e}/{rep.torque_residual:.1e}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
