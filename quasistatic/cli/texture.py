"""``quasistatic texture FILE``: contact-orientation histogram, ⟨n²⟩, ⟨n⁴⟩, fabric tensors."""

from __future__ import annotations

import numpy as np

from ._common import add_packing_arguments, input_files, law_used, print_json, read_packing, table


def add_parser(sub) -> None:
    p = sub.add_parser(
        "texture", help="texture: P(cos θ) normalised to z*, <n3^2>, <n3^4>, fabric tensors",
        description="Distribution of contact orientations relative to an axis: histogram of |cos θ| summing "
                    "to the coordination number, <n^2>, <n^4>, Legendre reconstruction, fabric tensors and "
                    "their deviatoric invariants, real spherical-harmonic coefficients up to degree 4.",
    )
    add_packing_arguments(p)
    p.add_argument("--axis", type=int, default=3, metavar="A", help="axis 1, 2 or 3 (default 3, compression axis)")
    p.add_argument("--bins", type=int, default=10, metavar="N", help="bins of |cos θ| on [0, 1] (default 10)")
    p.add_argument("--all-contacts", action="store_true",
                   help="use all contacts (histogram sums to z) instead of the backbone (sums to z*)")
    p.add_argument("--json", action="store_true", help="print the full result as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="draw the histogram with the Legendre reconstruction")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..equilibrium import equilibrium_report
    from ..io import guard_output
    from ..laws import describe_law
    from ..texture import texture
    from ..verdict import verdict

    if args.plot:
        guard_output(args.plot, inputs=input_files(args), option="--plot")
    packing = read_packing(args)
    tex = texture(packing, axis=args.axis, bins=args.bins, which="all" if args.all_contacts else "backbone")
    v, law = verdict(equilibrium_report(packing)), law_used(args, packing)
    if args.plot:
        from ..plots import plot_texture

        plot_texture(tex, args.plot)
    if args.json:
        print_json({**tex.to_dict(), "equilibrium_verdict": v.to_dict(), "law": law})
        return 0
    z = "z" if tex.which == "all" else "z*"
    print(f"{args.file}: {packing!r}")
    print(f"law: {describe_law(law)}")
    print(v.text())
    print(f"axis {tex.axis}, {tex.n_contacts} contacts ({tex.which}), histogram sums to {z} = {tex.coordination:.4f}")
    exp = tex.expected_histogram()
    rows = [(f"[{a:.2f}, {b:.2f}{']' if k == len(tex.histogram) - 1 else ')'}", f"{h:.4f}", f"{e:.4f}")
            for k, (a, b, h, e) in enumerate(zip(tex.bin_edges[:-1], tex.bin_edges[1:], tex.histogram, exp))]
    rows.append(("sum", f"{tex.histogram.sum():.4f}", f"{exp.sum():.4f}"))
    print(table(rows, ["|cos θ|", "contacts/grain", "Legendre"]))
    ev = ", ".join(f"{v:.4f}" for v in tex.fabric2_eigenvalues)
    print()
    print(table([
        ("<n^2>", f"{tex.n2:.5f}", "isotropic 1/3"),
        ("<n^4>", f"{tex.n4:.5f}", "isotropic 1/5"),
        ("<P2>", f"{tex.p2:+.5f}", "(3<n^2> - 1)/2"),
        ("<P4>", f"{tex.p4:+.5f}", "(35<n^4> - 30<n^2> + 3)/8"),
        ("F2 eigenvalues", ev, "F2 = <n n>, trace 1"),
        ("|dev F2|", f"{tex.deviator2_norm:.5f}", "0 if isotropic"),
        ("|dev F4|", f"{tex.deviator4_norm:.5f}", "0 if isotropic"),
        ("axisymmetric", "yes" if tex.axisymmetric else "no",
         "p(m != 0) = " + ", ".join(f"l={l}: {p:.2g}" for l, p in tex.axisymmetry_pvalue.items())),
    ], ["quantity", "value", "note"]))
    print("\nreal spherical-harmonic coefficients c_lm = <Y_lm(n)>, polar axis = axis "
          f"{tex.axis} (m = -l..l):")
    for l, c in tex.sh_coefficients.items():
        print(f"  l={l}: " + " ".join(f"{v:+.4f}" for v in np.asarray(c)))
    if args.plot:
        print(f"wrote {args.plot}")
    return 0
