"""``quasistatic compress``: equilibrated states along an isotropic compression path."""

from __future__ import annotations

from pathlib import Path

from ..errors import ConvergenceError
from ._common import positive_list
from ._md import add_run_arguments, checkpoint_path, locked_outputs, md_settings, read_start, unconverged_path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "compress", help="isotropic compression of an equilibrated packing through a list of pressures",
        description="Compress the packing of FILE (with its contact forces and friction) isotropically through the "
                    "given pressures, equilibrating at each; the output holds the series (labels = pressures) and "
                    "/packing = the last state.",
    )
    p.add_argument("file", help="input HDF5 file (an equilibrated packing, e.g. from `quasistatic prepare`)")
    p.add_argument("--pressures", required=True,
                   help="comma-separated increasing pressures in Pa, e.g. 1e4,1e5,1e6,1e7,1e8")
    p.add_argument("--inertia", type=float, default=None, help="inertia-number cap (default 1e-3)")
    add_run_arguments(p)
    p.set_defaults(func=locked_outputs(run))


def run(args) -> int:
    from .. import io
    from ..md import compress_isotropic
    from ._common import table

    pressures = positive_list(args.pressures, "--pressures", "(Pa)", increasing=True)
    settings = md_settings(inertia=args.inertia)
    pack = read_start(args.file)
    out = Path(args.output)
    ckpt = checkpoint_path(args, announce=False)
    try:
        states, run_ = compress_isotropic(pack, pressures, settings=settings, progress=not args.quiet,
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
                                  "phi": [s.metadata["phi"] for s in states],
                                  "z": [s.metadata["z"] for s in states],
                                  "zstar": [s.metadata["zstar"] for s in states]}})
    ckpt.unlink(missing_ok=True)
    rows = [[f"{p:.3g}", f"{s.metadata['phi']:.5f}", f"{s.metadata['z']:.4f}", f"{s.metadata['zstar']:.4f}",
             f"{s.metadata['rattler_fraction']:.4f}", f"{s.metadata['residuals']['force']:.1e}"]
            for p, s in zip(pressures, states)]
    print(table(rows, ["P (Pa)", "phi", "z", "z*", "x0", "force res"]))
    print(f"-> {out}")
    return 0
