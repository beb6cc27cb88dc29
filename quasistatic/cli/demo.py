"""``quasistatic demo``: the main job on a built-in default.

Prepares small isotropic packings of glass beads in the four states A, B, C, D of the
review by the toolkit's own MD compaction (10 kPa, μ = 0.3), checks their equilibrium
independently, and prints Φ, z*, x0, B, G, V_P, V_S for each — the review's isotropic-state
table in miniature — then writes a Markdown report with texture, stability, classification
and figures (``quasistatic report``).  The packings are saved to ``-o/--output`` for further commands
(`quasistatic moduli|stability|texture|network FILE.h5`).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ._common import add_output_option, table

STATES = ("A", "B", "C", "D")


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="prepare small A-D packings by MD and print their moduli and wave speeds",
                       description="Prepare small isotropic packings in the states A, B, C, D (MD compaction of "
                                   "glass beads to 10 kPa) and print their packing fraction, coordination, rattler "
                                   "fraction, moduli and wave speeds.")
    p.add_argument("--n", type=int, default=500, help="grains per packing (default 500; the review uses 4000)")
    p.add_argument("--seed", type=int, default=1, help="random seed of the initial granular gas")
    p.add_argument("--pressure", type=float, default=1e4, help="confining pressure in Pa (default 1e4)")
    p.add_argument("--states", default="A,B,C,D", help="comma-separated subset of A,B,C,D")
    add_output_option(p, former=("--out",), default="demo-out", metavar="DIR",
                      help="folder for the packings and the report (default demo-out)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--no-report", dest="report", action="store_false",
                   help="skip the Markdown report (texture, stability, classification, figures)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..elasticity import elastic_tensor
    from ..equilibrium import equilibrium_report
    from ..io import save
    from ..md import prepare_state  # imports numba: only here

    states = [s.strip().upper() for s in args.states.split(",") if s.strip()]
    bad = [s for s in states if s not in STATES]
    if bad:
        from ..errors import InputError

        raise InputError(f"--states: unknown state(s) {', '.join(bad)}; choose among A, B, C, D")
    out = Path(args.output)
    from ..io import guard_outputs

    guard_outputs({"-o/--output": (out, "folder"),
                   **{f"-o/--output (state {s})": (out / f"state_{s}.h5", "hdf5") for s in states},
                   **{f"-o/--output (report {n})": (out / n, "text")
                      for n in ("report.md", "report.json") if args.report}})
    rows = []
    t_all = time.perf_counter()
    # A and C of one seed share their frictionless assembly: made once, then removed
    out.mkdir(parents=True, exist_ok=True)
    shared = out / f".assembly_seed{args.seed}.ckpt" if {"A", "C"} <= set(states) else None
    if shared is not None and shared.exists():
        shared.unlink()  # left by a killed demo, maybe with other parameters
    for state in states:
        t0 = time.process_time()
        print(f"preparing state {state} ({args.n} grains, P = {args.pressure:g} Pa) ...", file=sys.stderr)
        packing = prepare_state(state, n=args.n, pressure=args.pressure, seed=args.seed, progress=not args.quiet,
                                assembly=shared if state in ("A", "C") else None)
        cpu = time.process_time() - t0
        path = out / f"state_{state}.h5"
        save(path, packing)
        eq = equilibrium_report(packing)
        r = elastic_tensor(packing)
        rows.append([state, f"{r.packing_fraction:.4f}", f"{r.coordination_backbone:.3f}",
                     f"{100 * r.rattler_fraction:.1f}", f"{r.bulk_modulus / 1e6:.1f}", f"{r.shear_modulus / 1e6:.1f}",
                     f"{r.wave_speed_p:.0f}", f"{r.wave_speed_s:.0f}", f"{eq.force_residual:.1e}", f"{cpu:.0f}"])
    if shared is not None:
        shared.unlink(missing_ok=True)
    print(f"\nIsotropic states at P = {args.pressure:g} Pa, {args.n} glass beads (E = 70 GPa, nu = 0.3, mu = 0.3), "
          f"seed {args.seed}:\n")
    print(table(rows, ["state", "Phi", "z*", "x0 (%)", "B (MPa)", "G (MPa)", "V_P (m/s)", "V_S (m/s)",
                       "max|F|/<F_N>", "MD CPU (s)"]))
    if shared is not None:
        print("(MD CPU of C: its own phases; it starts from A's frictionless assembly)")
    if args.report:
        from ..study import write_report

        print("writing the report (texture, stability, classification, figures) ...", file=sys.stderr)
        report = write_report(out)
        print(f"\nreport: {report}")
    print(f"\npackings saved in {out}/; {time.perf_counter() - t_all:.0f} s in all. "
          f"Next: quasistatic moduli {out}/state_{states[0]}.h5")
    return 0
