"""``quasistatic stability FILE``: is the equilibrium stable, and what are its zero modes."""

from __future__ import annotations

import sys

from ._common import (
    add_packing_arguments,
    add_stiffness_options,
    input_files,
    law_used,
    missing_forces_hint,
    print_json,
    read_packing,
    table,
)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "stability", help="stability of the equilibrium: definiteness of K, zero modes, hyperstaticity",
        description="Whether the stiffness matrix with its prestress terms is positive definite once the "
                    "trivial modes are removed (symmetric part for non-symmetric K: Hill's condition); how that "
                    "was decided and how reliable it is; zero modes by nature (global, rattlers, rotations, "
                    "two-contact spins, rolling, floppy with their grains); lowest eigenvalues; "
                    "hyperstaticity and, without friction, the isostaticity check.",
    )
    add_packing_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_stiffness_options(p)
    p.add_argument("--modes", type=int, default=6, metavar="K",
                   help="lowest positive eigenpairs to report beyond the unstable and floppy ones (default 6)")
    p.add_argument("--method", choices=("auto", "both", "inertia", "eigsh"), default="auto",
                   help="inertia (LDLᵀ), shift-invert eigenvalues, or both (auto: both up to 60000 unknowns)")
    p.add_argument("--save-modes", metavar="OUT.npz", default=None,
                   help="write the reported modes (displacements, rotations, eigenvalues, geometry) to OUT.npz")
    p.add_argument("--quiet", action="store_true", help="no progress display (its stages, on a terminal)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..errors import InputError
    from ..stability import save_modes, stability

    if args.modes < 0:
        raise InputError(f"--modes must be non-negative, got {args.modes}")
    from ..equilibrium import equilibrium_report
    from ..io import guard_output
    from ..static import static_system
    from ..verdict import verdict

    if args.save_modes:
        guard_output(args.save_modes, inputs=input_files(args), kind="npz", option="--save-modes")
    pk = read_packing(args)
    st = static_system(pk, prestress=args.prestress, sliding=args.sliding)
    v = verdict(equilibrium_report(st))
    res = stability(st, n_modes=args.modes, method=args.method, progress=not args.quiet)
    if args.save_modes:
        save_modes(res, pk, args.save_modes)
    if args.json:
        d = res.to_dict()
        d["file"] = str(args.file)
        d["equilibrium_verdict"] = v.to_dict()
        d["law"] = law_used(args, pk)
        if args.save_modes:
            d["modes_file"] = str(args.save_modes)
        print_json(d)
    else:
        print(format_result(res, str(args.file), v, law_used(args, pk)))
        if args.save_modes:
            print(f"  modes written to {args.save_modes}")
    if v.far and not args.json:
        print(f"warning: max net force / <F_N> = {res.force_residual:.2e}: {v.words}; "
              f"the verdict concerns its current contact forces. {missing_forces_hint(pk)}".rstrip(), file=sys.stderr)
    return 0


def _grains(g, limit: int = 8) -> str:
    g = list(g)
    if not g:
        return "-"
    more = f" … (+{len(g) - limit})" if len(g) > limit else ""
    return " ".join(str(x) for x in g[:limit]) + more


def format_result(res, name: str, verdict, law_record: dict) -> str:
    """The readable report: verdict, reliability, zero modes, lowest eigenvalues, counting;
    ``verdict`` the equilibrium's (quasistatic.verdict.Verdict), ``law_record`` the law used."""
    from ..laws import describe_law

    z = res.zero_modes
    law = "frictionless" if res.frictionless else "frictional"
    sym = (f"symmetric part judged, asymmetry {res.asymmetry:.1e}" if not res.symmetric else "K symmetric")
    lines = [
        f"{name}: {res.n_particles} grains, {res.n_contacts} contacts ({law}), "
        f"{res.n_rattlers} rattlers, {res.n_unknowns} reduced unknowns",
        f"  law                {describe_law(law_record)}",
        f"  verdict            {res.verdict.upper()}"
        f"  (prestress terms {'on' if res.prestress else 'off'}; "
        f"{sym})",
        f"  decided by         {res.decided_by}",
        f"  reliability        {'reliable' if res.reliable else 'NOT reliable'}: margin lambda_min/<K_ii> = "
        f"{res.margin:.3e}, condition {res.condition:.3e}, zero threshold {res.zero_threshold:.3e} N/m",
    ]
    if res.inertia is not None:
        ng, nz, npos = res.inertia
        lines.append(f"  inertia            {ng} negative, {nz} zero, {npos} positive")
    lines += ["", "  zero modes and removed unknowns"]
    rows = [
        ["global translations", z["global_translations"], "one grain pinned"],
        ["rattler DOFs", z["rattler_dofs"], f"{res.n_rattlers} rattlers"],
        ["rotations without stiffness", z["free_rotations"],
         "frictionless: rotations carry nothing" if z["free_rotations"] else "-"],
        ["two-contact spins", z["two_contact_spins"], "spin about the line of the two contact points"],
        ["rolling mechanisms", z["rolling"], "pure rotations deforming no contact"],
        ["floppy mechanisms", z["floppy"], "grains " + _grains(res.floppy_grains) if z["floppy"] else "-"],
    ]
    lines += ["  " + r for r in table(rows, ["kind", "count", "note"]).splitlines()]
    if len(res.eigenvalues):
        lines += ["", "  lowest non-trivial eigenvalues (N/m, rotations scaled by R)"]
        rows = [[k + 1, f"{w:.6e}", f"{w / res.typical_stiffness:.3e}", kind, _grains(g, 6)]
                for k, (w, kind, g) in enumerate(zip(res.eigenvalues, res.mode_kinds, res.mode_grains))]
        lines += ["  " + r for r in table(rows, ["#", "lambda", "lambda/<K_ii>", "kind", "grains"]).splitlines()]
    lines += [
        "",
        f"  hyperstaticity     h = {res.hyperstaticity} = {res.force_unknowns} force unknowns - "
        f"({res.equations} equations - {res.kinematic_modes} kinematic zero modes)",
        f"  z* (backbone)      {res.coordination_backbone:.4f}",
    ]
    if res.isostaticity is not None:
        iso = res.isostaticity
        lines.append(f"  isostaticity       z* - 6 = {iso['coordination_backbone_minus_6']:+.4f}, N_c - (3N' - 3) = "
                     f"{iso['contact_excess']:+d}")
    if res.zero_force_contacts or res.near_contacts:
        lines.append(f"  weak contacts      {res.zero_force_contacts} contacts carrying almost no force, "
                     f"{res.near_contacts} nearly touching pairs")
    lines += verdict.text().splitlines()
    for note in res.notes:
        lines.append(f"  note: {note}")
    return "\n".join(lines)
