"""``quasistatic prepare``: an equilibrated isotropic packing by recipe A, B, C or D."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ._md import (
    add_engine_arguments,
    add_inertia_number,
    add_run_arguments,
    best_state_saved,
    checkpoint_path,
    lammps_options,
    lammps_refusals,
    locked_outputs,
    md_progress,
    md_settings,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "prepare", help="make an equilibrated isotropic packing (recipes A-D, MD compaction)",
        description="Compact a seeded granular gas of glass beads to mechanical equilibrium at the given pressure "
                    "by recipe A (mu0=0), B (mu0=0.02), C (A dilated x1.005, mixed, recompressed) or D (mu0=0.3); "
                    "final friction 0.3.  A checkpoint next to the output lets a killed run resume.",
    )
    p.add_argument("--state", choices=["A", "B", "C", "D"], default="A", help="recipe (default A)")
    p.add_argument("--n", type=int, default=4000, help="number of grains (default 4000)")
    p.add_argument("--pressure", type=float, default=1e4, help="target pressure, Pa (default 1e4)")
    p.add_argument("--seed", type=int, default=0, help="random seed, an integer >= 0 (default 0)")
    p.add_argument("--mu", type=float, default=0.3, help="final friction coefficient (default 0.3)")
    p.add_argument("--zeta", type=float, default=None,
                   help="normal damping of the frictionless phases, fraction of critical (default 0.98)")
    add_inertia_number(p, "cap of the compaction rate as an inertia number I = rate * sqrt(m/(P d)) (default 1e-3)")
    p.add_argument("--dt-fraction", type=float, default=None, help="time step / collision time (default 0.04)")
    p.add_argument("--max-inertial-times", type=float, default=None,
                   help="give up a phase after this many inertial times sqrt(m/(P d)) (default 3000)")
    p.add_argument("--assembly-protocol", choices=["compaction", "minimisation"], default="compaction",
                   help="frictionless assembly of A and C: compaction (damped MD under pressure control, default) or "
                        "minimisation (the gas compressed fast above jamming, then decompressed step by step with "
                        "energy minimisations at fixed volume; docs/md.md)")
    add_engine_arguments(p)
    add_run_arguments(p)
    p.set_defaults(func=locked_outputs(run))


def settings_from_args(args):
    """The MD Settings of the options, each checked under its name; --zeta is refused where no
    phase is frictionless (B and D with --mu > 0: their damping is zeta_frictional), rather
    than recorded and ignored."""
    if args.zeta is not None and args.state in ("B", "D") and args.mu > 0:
        raise InputError(f"--zeta is the damping of the frictionless phases, and recipe {args.state} with "
                         f"--mu {args.mu:g} has none (its phases are damped by zeta_frictional)")
    return md_settings(zeta=args.zeta, inertia=args.inertia_number, dt_fraction=args.dt_fraction,
                       max_inertial_times=args.max_inertial_times)


def run(args) -> int:
    from .. import io
    from ..md import prepare_state

    out = Path(args.output)
    settings = settings_from_args(args)
    minimising = args.assembly_protocol == "minimisation"
    if minimising and args.state not in ("A", "C"):
        raise InputError(f"--assembly-protocol minimisation is a frictionless assembly (recipes A and C), "
                         f"not recipe {args.state}")
    engine = lammps_options(args, {**lammps_refusals(args), "--assembly-protocol minimisation": (
        minimising, "the LAMMPS recipe assembles by compaction")})
    if engine is not None:
        return run_lammps(args, out, settings, engine)
    ckpt = checkpoint_path(args)
    with best_state_saved(out):
        pack, run_ = prepare_state(
            args.state, n=args.n, pressure=args.pressure, seed=args.seed, mu=args.mu,
            settings=settings, progress=md_progress(args), checkpoint=ckpt,
            checkpoint_interval=args.checkpoint_interval, return_run=True,
            assembly_protocol=args.assembly_protocol,
        )
    io.save(out, pack, log=run_.log_arrays(), results={"prepare": pack.metadata})
    ckpt.unlink(missing_ok=True)
    summary(args, pack, out)
    return 0


def run_lammps(args, out: Path, settings, engine: dict) -> int:
    """prepare --engine lammps: the recipe run by LAMMPS in a folder next to the output
    (removed afterwards); the output written only once the state passed our criteria."""
    from .. import io
    from ..md import lammps

    with best_state_saved(out):
        pack, lr, log, text = lammps.prepare_state(
            args.state, n=args.n, pressure=args.pressure, seed=args.seed, mu=args.mu, settings=settings,
            ranks=engine["ranks"], lmp=engine["lmp"], progress=md_progress(args), workdir=out.parent,
            return_run=True)
    io.save(out, pack, log=log, results={"prepare": pack.metadata, "lammps": {"input": text}})
    summary(args, pack, out)
    return 0


def summary(args, pack, out: Path) -> None:
    md = pack.metadata
    print(f"state {args.state}: n = {pack.n}, Phi = {md['packing_fraction']:.5f}, z = {md['coordination']:.4f}, "
          f"z* = {md['coordination_backbone']:.4f}, "
          f"rattlers = {md['rattler_fraction']:.4f}, steps = {md['steps']}, "
          f"residuals: force {md['residuals']['force']:.2e}, torque {md['residuals']['torque']:.2e}, "
          f"pressure {md['residuals']['pressure']:+.2e}"
          + (f"; LAMMPS {md['engine_version']}, {md['ranks']} rank(s), CPU {md['cpu_seconds']:.1f} s, "
             f"wall {md['wall_seconds']:.1f} s" if md.get("engine") == "lammps" else "") + f" -> {out}")
