"""``quasistatic compress``: equilibrated states along an isotropic compression path."""

from __future__ import annotations

from pathlib import Path

from ..errors import ConvergenceError
from ._common import add_packing_arguments, positive_list
from ._md import (
    add_engine_arguments,
    add_inertia_number,
    add_run_arguments,
    checkpoint_path,
    lammps_options,
    lammps_refusals,
    locked_outputs,
    md_progress,
    md_settings,
    read_start,
    unconverged_path,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "compress", help="isotropic compression of an equilibrated packing through a list of pressures",
        description="Compress the packing of FILE (with its contact forces and friction) isotropically through the "
                    "given pressures, equilibrating at each; the output holds the series (labels = pressures) and "
                    "/packing = the last state.",
    )
    add_packing_arguments(p, help="input packing (an equilibrated one, e.g. from `quasistatic prepare`)")
    p.add_argument("--pressures", required=True,
                   help="comma-separated increasing pressures in Pa, e.g. 1e4,1e5,1e6,1e7,1e8")
    add_inertia_number(p, "cap of the compaction rate as an inertia number I = rate * sqrt(m/(P d)) (default 1e-3)")
    add_engine_arguments(p)
    add_run_arguments(p)
    p.set_defaults(func=locked_outputs(run))


def run(args) -> int:
    from .. import io
    from ..md import compress_isotropic

    pressures = positive_list(args.pressures, "--pressures", "(Pa)", increasing=True)
    settings = md_settings(inertia=args.inertia_number)
    engine = lammps_options(args, lammps_refusals(args))
    pack = read_start(args)
    out = Path(args.output)
    if engine is not None:
        return run_lammps(args, pack, pressures, settings, engine, out)
    ckpt = checkpoint_path(args, announce=False)
    try:
        states, run_ = compress_isotropic(pack, pressures, settings=settings, progress=md_progress(args),
                                          checkpoint=ckpt, checkpoint_interval=args.checkpoint_interval,
                                          return_run=True)
    except ConvergenceError as err:
        best = getattr(err, "packing", None)
        if best is not None:
            bad = unconverged_path(out)
            done = [p for p in getattr(err, "done", []) if p is not None]
            io.save(bad, best, series=done + [best], labels=[f"{p.metadata.get('pressure_target', '?')}" for p in done]
                    + ["unconverged"], log=getattr(err, "log", None))
            raise ConvergenceError(f"{err} -> states so far saved to {bad}") from None
        raise
    io.save(out, states[-1], series=states, labels=[f"{p:g}" for p in pressures], log=run_.log_arrays(),
            results={"compress": {"pressures": pressures,
                                  **{k: [s.metadata[k] for s in states]
                                     for k in ("packing_fraction", "coordination", "coordination_backbone")}}})
    ckpt.unlink(missing_ok=True)
    summary(pressures, states, out)
    return 0


def run_lammps(args, pack, pressures, settings, engine: dict, out: Path) -> int:
    """compress --engine lammps: the path run by LAMMPS in a folder next to the output (removed
    afterwards); the output written only once every state passed our criteria."""
    import sys

    from .. import io
    from ..md import lammps

    if pack.contact_forces is not None and not args.quiet:
        print(f"{args.file}: LAMMPS starts from the geometry: its tangential springs start at zero "
              "(a data file cannot carry them)", file=sys.stderr)
    try:
        states, lr, log, text = lammps.compress_isotropic(
            pack, pressures, settings=settings, ranks=engine["ranks"], lmp=engine["lmp"], progress=md_progress(args),
            workdir=out.parent, return_run=True)
    except ConvergenceError as err:
        best = getattr(err, "packing", None)
        if best is None:
            raise
        bad = unconverged_path(out)
        done = list(getattr(err, "done", []))
        io.save(bad, best, series=done + [best], labels=[f"{p.metadata['pressure_target']}" for p in done]
                + ["unconverged"])
        raise ConvergenceError(f"{err} -> states so far saved to {bad}") from None
    io.save(out, states[-1], series=states, labels=[f"{p:g}" for p in pressures], log=log,
            results={"compress": {"pressures": pressures,
                                  **{k: [s.metadata[k] for s in states]
                                     for k in ("packing_fraction", "coordination", "coordination_backbone")}},
                     "lammps": {"input": text}})
    summary(pressures, states, out)
    return 0


def summary(pressures, states, out: Path) -> None:
    from ._common import table

    rows = [[f"{p:.3g}", f"{s.metadata['packing_fraction']:.5f}", f"{s.metadata['coordination']:.4f}",
             f"{s.metadata['coordination_backbone']:.4f}",
             f"{s.metadata['rattler_fraction']:.4f}", f"{s.metadata['residuals']['force']:.1e}"]
            for p, s in zip(pressures, states)]
    print(table(rows, ["P (Pa)", "Phi", "z", "z*", "x0", "force res"]))
    print(f"-> {out}")
