"""``quasistatic triaxial``: triaxial compression by MD, with equilibrated states along the path."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..errors import InputError
from ._common import add_packing_arguments, input_files, positive_list
from ._md import (
    add_inertia_number,
    add_run_arguments,
    best_state_saved,
    checkpoint_path,
    locked_outputs,
    md_progress,
    read_start,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "triaxial", help="triaxial compression by MD: q/P, eps_v, Phi, z*, texture against eps_a; states and moduli",
        description="Triaxial compression of the packing of FILE (its law, friction and springs kept): lateral "
                    "stresses sigma1 = sigma2 = P held, axial strain (axis 3) imposed at a constant rate up to "
                    "--to.  Every check records eps_a, q/P, eps_v, Phi, z, z*, <n3^2>, <n3^4> (/log of the "
                    "output); at each --save-at strain (and at 0 and --to) an equilibrated state is saved in the "
                    "series, with its tangent moduli (/results/moduli).  A checkpoint next to the output lets a "
                    "killed run resume.",
    )
    add_packing_arguments(p, help="input packing (an equilibrated state, e.g. from `quasistatic prepare`)")
    p.add_argument("--pressure", type=float, required=True, help="confining pressure P, Pa")
    p.add_argument("--strain-rate", type=float, default=None, help="axial strain rate, 1/s")
    add_inertia_number(p, "axial rate as an inertia number I = rate * sqrt(m/(P d)) (e.g. 1e-3)", former=())
    p.add_argument("--to", type=float, required=True, help="final axial strain (shortening positive), e.g. 0.3")
    p.add_argument("--save-at", default=None, metavar="LIST",
                   help="comma-separated axial strains at which to save equilibrated states, e.g. 0.01,0.05,0.1")
    p.add_argument("--hold", choices=("stress", "strain"), default="stress",
                   help="equilibration of saved states: at constant stress (default; falls back to fixed strain if "
                        "the creep does not stop) or at fixed axial strain")
    p.add_argument("--zeta", type=float, default=0.98, help="normal damping during the test (default 0.98)")
    p.add_argument("--no-moduli", dest="moduli", action="store_false",
                   help="do not compute the tangent tensors of the saved states")
    p.add_argument("--plot", metavar="OUT.png",
                   help="draw the curves against eps_a (q/P, eps_v, Phi, z*, <n3^2>, <n3^4>); with saved states "
                        "also OUT-texture.png (P(cos theta) along the path) and, with moduli, OUT-moduli.png")
    add_run_arguments(p)
    p.set_defaults(func=locked_outputs(run))


def check_rate_options(args) -> None:
    """Exactly one positive rate option; --to in (0, 1)."""
    if args.strain_rate is not None and args.inertia_number is not None:
        raise InputError("give only one of --strain-rate and --inertia-number")
    if args.strain_rate is None and args.inertia_number is None:
        raise InputError("give the axial rate: --strain-rate (1/s) or --inertia-number")
    for name, v in (("--strain-rate", args.strain_rate), ("--inertia-number", args.inertia_number)):
        if v is not None and not (v > 0 and math.isfinite(v)):
            raise InputError(f"{name} must be positive, got {v}")
    if not (0 < args.to < 1):
        raise InputError(f"--to must lie in (0, 1), got {args.to}")
    if not (args.pressure > 0 and math.isfinite(args.pressure)):
        raise InputError(f"--pressure must be positive, got {args.pressure}")


def run(args) -> int:
    import time

    from .. import io
    from ..md.tangent import path_moduli
    from ..md.triaxial import triaxial_compression
    from ._common import table

    check_rate_options(args)
    if args.plot:
        from ..plots import check_picture_path

        check_picture_path(args.plot, "--plot")  # before the test, not after it
        plot = Path(args.plot)  # and the texture and moduli pictures drawn next to it (_plots)
        io.guard_outputs({"--plot": plot, **{f"--plot ({k})": plot.with_name(f"{plot.stem}-{k}{plot.suffix}")
                                             for k in ("texture", "moduli")}}, inputs=input_files(args))
    save_at = positive_list(args.save_at, "--save-at") if args.save_at else []
    pack = read_start(args)
    out = Path(args.output)
    ckpt = checkpoint_path(args)
    t0 = time.process_time()
    with best_state_saved(out):
        res = triaxial_compression(pack, args.pressure, to=args.to, strain_rate=args.strain_rate,
                                   inertia_number=args.inertia_number, save_at=save_at, zeta=args.zeta,
                                   hold=args.hold, progress=md_progress(args), checkpoint=ckpt,
                                   checkpoint_interval=args.checkpoint_interval)
    md_cpu = time.process_time() - t0
    results = {"triaxial": {**res.info, "summary": res.summary, "strains": res.strains}}
    if args.moduli:
        if not args.quiet:
            print(f"tangent tensors of {len(res.states)} states ...", file=sys.stderr)
        results["moduli"] = path_moduli(res.states, res.strains)
    io.save(out, res.states[-1], series=res.states, labels=res.labels, log=res.record, results=results)
    ckpt.unlink(missing_ok=True)
    if args.plot:
        for path in _plots(Path(args.plot), res, results.get("moduli")):
            print(f"drawn: {path}", file=sys.stderr)
    rows = []
    for k, st in enumerate(res.states):
        m = st.metadata
        row = [f"{m['eps_a']:.5f}", f"{m['q_p']:+.4f}", f"{m.get('eps_v', 0.0):+.5f}", f"{m['packing_fraction']:.5f}",
               f"{m['coordination_backbone']:.3f}", m["hold"]]
        if args.moduli:
            mod = results["moduli"]
            row += [f"{mod['C33'][k] / 1e6:.1f}", f"{mod['C11'][k] / 1e6:.1f}", f"{mod['C44'][k] / 1e6:.1f}"]
        rows.append(row)
    head = ["eps_a", "q/P", "eps_v", "Phi", "z*", "hold"] + (["C33 MPa", "C11 MPa", "C44 MPa"] if args.moduli else [])
    print(table(rows, head))
    sm = res.summary
    lat = sm.get("lateral", {})
    print(f"peak q/P = {sm.get('q_peak_p', float('nan')):.4f} at eps_a = {sm.get('eps_peak', float('nan')):.4f} "
          f"(friction angle {sm.get('friction_angle_peak_deg', float('nan')):.2f} deg, moving average over "
          f"{sm.get('smooth', 0):g}); "
          f"lateral stress: mean {lat.get('mean', float('nan')):+.1e}, r.m.s. {lat.get('rms', float('nan')):.1e} of P")
    if "critical" in sm:
        c = sm["critical"]
        print(f"last {c['window'][1] - c['window'][0]:.3g} of eps_a: q/P = {c['q_p']:.4f} +- {c['q_p_std']:.4f} "
              f"(friction angle {c['friction_angle_critical_deg']:.2f} deg), Phi = {c['packing_fraction']:.4f}, "
              f"z* = {c['coordination_backbone']:.3f}, "
              f"dilatancy -deps_v/deps_a = {c['dilatancy']:+.3f}")
    print(f"{res.info['steps']} steps, {md_cpu:.1f} CPU s -> {out}")
    return 0


def _plots(path: Path, res, moduli) -> list[Path]:
    """The curves in ``path``; P(cos θ) of the saved states and their moduli next to it."""
    from ..plots import plot_orientation_path, plot_path_moduli, plot_triaxial
    from ..texture import texture

    sm = res.summary.get("critical", {})
    plot_triaxial([(path.stem, res.record)], path, critical_q_p=sm.get("q_p"),
                  critical_packing_fraction=sm.get("packing_fraction"))
    out = [path]
    if len(res.states) > 1:
        out.append(path.with_name(f"{path.stem}-texture{path.suffix}"))
        plot_orientation_path([texture(s) for s in res.states], [f"eps_a = {e:.3f}" for e in res.strains], out[-1])
        if moduli is not None:
            out.append(path.with_name(f"{path.stem}-moduli{path.suffix}"))
            plot_path_moduli(moduli, out[-1])
    return out
