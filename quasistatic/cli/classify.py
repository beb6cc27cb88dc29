"""``quasistatic classify FILE``: which of the states A, B, C, D a packing resembles."""

from __future__ import annotations

from ._common import add_packing_arguments, law_used, print_json, read_packing, table


def add_parser(sub) -> None:
    p = sub.add_parser(
        "classify", help="state classification (A/B/C/D-like) from (Phi, z*) or from the wave speeds",
        description="Which of the isotropic states A, B, C, D a packing resembles: from its packing fraction "
                    "and backbone coordination (Phi, z*), and from what an experiment measures, (Phi, V_P, V_S), "
                    "with z* inferred from the moduli. Reference: the table shipped with quasistatic "
                    "(docs/classify.md).",
    )
    add_packing_arguments(p)
    p.add_argument("--route", choices=("phi-z", "speeds", "both"), default="both",
                   help="phi-z: from (Phi, z*); speeds: from (Phi, V_P, V_S) only; both (default)")
    p.add_argument("--table", metavar="JSON", default=None,
                   help="reference table (default: quasistatic/data/classify_reference.json)")
    p.add_argument("--json", action="store_true", help="print the full result as JSON")
    p.set_defaults(func=run)


def _rows(c):
    rows = [[s, f"{c.distances[s]:.3f}", f"{c.probabilities[s]:.4f}", "<-" if s == c.label else ""]
            for s in sorted(c.distances)]
    return rows


def run(args) -> int:
    from ..classify import ReferenceTable, classify
    from ..elasticity import elastic_tensor

    ref = ReferenceTable.load(args.table)  # first: a bad table is refused before any analysis
    packing = read_packing(args)
    result = elastic_tensor(packing)
    c = classify(result, table=ref, route=args.route, young=getattr(packing.material.law, "E", None),
                 poisson=getattr(packing.material.law, "nu", None))
    law = law_used(args, packing)
    if args.json:
        print_json({**c.to_dict(), "law": law})
        return 0
    from ..laws import describe_law

    print(f"{args.file}: {packing!r}")
    print(f"law: {describe_law(law)}")
    print(f"Phi = {c.packing_fraction:.4f}   P = {c.pressure:.4g} Pa   z* = {c.coordination_backbone:.3f}   "
          f"V_P = {result.wave_speed_p:.4g} m/s   V_S = {result.wave_speed_s:.4g} m/s")
    print(f"reference: {ref!r}; clusters at P = {c.reference_pressure:.3g} Pa")
    for r in (c, c.alternative):
        if r is None:
            continue
        print(f"\nroute {r.route}: label {r.label}, confidence {r.confidence:.3f}, p-value {r.p_value:.3g}"
              + ("  OUTLIER: resembles none of the states" if r.outlier else ""))
        if r.route == "speeds":
            print(f"z* inferred from the wave speeds: {r.coordination_backbone_inferred:.3f} "
                  f"+/- {r.coordination_backbone_sigma:.3f} (measured {r.coordination_backbone:.3f})")
        print(table(_rows(r), ["state", "distance/spread", "probability", ""]))
    if c.flags:
        print(f"\nflags: {', '.join(c.flags)}")
    return 0
