"""``quasistatic moduli``: elastic tensor, moduli and wave speeds of a packing."""

from __future__ import annotations

from ..errors import EquilibriumError, InputError
from ..laws import describe_law
from ..solver_defaults import AMG_ABOVE, ITERATIVE_TOLERANCE, JACOBI_ABOVE, METHODS
from ..verdict import FAR_RESIDUAL as REFUSE_RESIDUAL  # far from equilibrium: moduli refused
from ..verdict import verdict
from ._common import (
    add_option,
    add_packing_arguments,
    add_stiffness_options,
    law_used,
    missing_forces_hint,
    print_json,
    read_packing,
)


def add_parser(sub) -> None:
    p = sub.add_parser("moduli", help="elastic moduli and wave speeds from the stiffness matrix",
                       description="Tangent elastic tensor (6x6 Voigt, Pa), isotropic B and G, Voigt/Reuss/Hill "
                                   "averages, wave speeds, coordination.")
    add_packing_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_stiffness_options(p)
    p.add_argument("--solver", choices=(*METHODS, "petsc"), default="auto",
                   help=f"auto (default): CHOLMOD up to {AMG_ABOVE} reduced unknowns, multigrid CG above "
                        f"(block-Jacobi CG above {JACOBI_ABOVE} without pyamg); cholmod, splu (SciPy SuperLU), "
                        "cg (best preconditioner available), cg-amg, cg-jacobi; petsc: PETSc CG/GMRES with GAMG "
                        "over MPI processes (mpirun -n K quasistatic moduli FILE --solver petsc; make petsc)")
    add_option(p, "--cg-tolerance", former=("--tolerance",), dest="cg_tolerance", type=float,
               default=ITERATIVE_TOLERANCE, metavar="TOL",
               help=f"relative residual of the iterative (CG) solves (default {ITERATIVE_TOLERANCE:g}: "
                    "B and G within 1e-6 of the direct solution)")
    p.add_argument("--ordering", default="default", choices=("default", "amd", "metis", "nesdis", "natural", "best"),
                   help="fill-reducing ordering of the factorization (default: CHOLMOD's choice)")
    p.add_argument("--allow-unbalanced", action="store_true",
                   help=f"compute even far from equilibrium (max net force or torque residual above {REFUSE_RESIDUAL:g})")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..elasticity import elastic_tensor
    from ..equilibrium import equilibrium_report
    from ..static import static_system

    pk = read_packing(args)
    st = static_system(pk, prestress=args.prestress, sliding=args.sliding)  # contacts found once
    eq = equilibrium_report(st)
    v = verdict(eq)
    if v.far and not args.allow_unbalanced:
        raise EquilibriumError(
            f"{args.file}: {v.words} ({eq}); the static method needs an equilibrated packing. "
            f"{missing_forces_hint(pk)}Or pass --allow-unbalanced to compute anyway"
        )
    if not 0.0 < args.cg_tolerance < 1.0:
        raise InputError(f"--cg-tolerance must lie in (0, 1), got {args.cg_tolerance:g}")
    if args.solver == "petsc":
        from .. import distributed

        if args.ordering != "default":
            raise InputError(f"--ordering {args.ordering} orders a factorization: --solver petsc factorizes nothing")
        res = distributed.elastic_tensor(st, tolerance=args.cg_tolerance)
        if distributed.petsc_modules()[1].Get_rank() != 0:
            return 0  # every process has the result; the first one reports it
    else:
        res = elastic_tensor(st, method=args.solver, ordering=args.ordering, tolerance=args.cg_tolerance)
    if args.json:
        d = res.to_dict()
        d["equilibrium"] = eq.to_dict()
        d["equilibrium_verdict"] = v.to_dict()
        d["law"] = law_used(args, pk)
        d["file"] = str(args.file)
        print_json(d)
        return 0
    print(format_result(res, v, law_used(args, pk), str(args.file)))
    return 0


def format_result(res, verdict, law: dict, name: str) -> str:
    """The readable report: ``verdict`` a quasistatic.verdict.Verdict, ``law`` a law_record."""
    c = res.voigt / 1e6
    lines = [
        f"{name}: {res.n_particles} grains, {res.n_contacts} contacts ({res.n_sliding} at the Coulomb limit)",
        f"  packing fraction   {res.packing_fraction:.5f}      pressure {res.pressure:.6g} Pa",
        f"  coordination z     {res.coordination:.4f}      z* (backbone) {res.coordination_backbone:.4f}"
        f"      rattlers {100 * res.rattler_fraction:.2f} %",
        f"  stiffness from     {res.n_backbone_contacts} backbone contacts"
        f" ({res.n_contacts - res.n_backbone_contacts} touch a rattler: free grains, no stiffness)",
        f"  law                {describe_law(law)}",
        *verdict.text().splitlines(),
        "",
        "  tangent elastic tensor C (MPa; order 11 22 33 23 13 12; engineering shear strains)",
    ]
    lines += ["    " + " ".join(f"{v:11.4f}" for v in row) for row in c]
    mb = 1e6
    lines += [
        "",
        "                      B (MPa)     G (MPa)",
        f"  isotropic (Voigt)  {res.bulk_modulus / mb:10.4f}  {res.shear_modulus / mb:10.4f}",
        f"  Reuss              {res.bulk_reuss / mb:10.4f}  {res.shear_reuss / mb:10.4f}",
        f"  Hill               {res.bulk_hill / mb:10.4f}  {res.shear_hill / mb:10.4f}",
        f"  affine (no relax.) {res.bulk_affine / mb:10.4f}  {res.shear_affine / mb:10.4f}",
        f"  non-affine share   {1 - res.bulk_modulus / res.bulk_affine:10.2%}  {1 - res.shear_modulus / res.shear_affine:10.2%}",
        "",
        f"  wave speeds        V_P = {res.wave_speed_p:.2f} m/s   V_S = {res.wave_speed_s:.2f} m/s"
        f"   (rho = {res.density:.1f} kg/m^3)",
        f"  Poisson ratio      {res.poisson_ratio:.4f}      Young modulus {res.young_modulus / mb:.4f} MPa",
        f"  prestress terms    {'on' if res.prestress else 'off'}"
        + (f" (relative size <F_N/l>/<K_N> = {res.prestress_ratio:.2e}, asymmetry of K {res.asymmetry:.1e})"
           if res.prestress else ""),
        f"  solver             {res.solver['method']} ({res.solver['ordering']} ordering), "
        f"{res.solver['n_reduced']} unknowns, nnz(L) = {res.solver['nnz_factor']}, "
        f"{sum(res.solver['timings_s'].values()):.3f} s",
    ]
    return "\n".join(lines)
