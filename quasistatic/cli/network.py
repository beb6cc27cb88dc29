"""``quasistatic network FILE``: contact network statistics (z, z*, x0, components, forces)."""

from __future__ import annotations

from ._common import add_packing_arguments, input_files, law_used, print_json, read_packing, table


def add_parser(sub) -> None:
    p = sub.add_parser(
        "network", help="contact network: z, z*, rattlers, components, force distribution",
        description="Contact network of a packing: coordination z and z* (rattlers removed iteratively), "
                    "rattler fraction x0, backbone components, contacts per grain, P(F/<F>), strong and "
                    "weak sub-networks.",
    )
    add_packing_arguments(p)
    p.add_argument("--force-bins", type=int, default=20, metavar="N", help="bins of F/<F> (default 20)")
    p.add_argument("--json", action="store_true", help="print the full result as JSON")
    p.add_argument("--graphml", metavar="OUT.graphml", help="write the contact graph as GraphML")
    p.add_argument("--plot", metavar="OUT.png", help="draw the normal-force distribution P(F/<F>)")
    p.add_argument("--slice", metavar="OUT.png", help="draw a slab of the packing with its force chains")
    p.add_argument("--slice-axis", type=int, default=3, metavar="A", help="axis normal to the slab, 1-3 (default 3)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..contacts import find_contacts
    from ..equilibrium import equilibrium_report
    from ..io import guard_outputs
    from ..laws import describe_law, is_frictionless
    from ..network import contact_graph, network_summary, write_graphml
    from ..verdict import verdict

    guard_outputs({"--graphml": (args.graphml, "graphml"), "--plot": args.plot, "--slice": args.slice},
                  inputs=input_files(args))
    packing = read_packing(args)
    contacts = find_contacts(packing)
    graph = contact_graph(packing, contacts, frictionless=is_frictionless(packing.material.law))
    summary = network_summary(packing, contacts, force_bins=args.force_bins, graph=graph)
    v, law = verdict(equilibrium_report(packing, contacts)), law_used(args, packing)
    if args.graphml:
        write_graphml(graph, args.graphml)
    if args.plot or args.slice:
        from .. import plots

        if args.plot:
            plots.plot_force_distribution(summary, args.plot)
        if args.slice:
            plots.plot_slice(packing, args.slice, contacts, axis=args.slice_axis)
    if args.json:
        print_json({**summary.to_dict(), "equilibrium_verdict": v.to_dict(), "law": law})
    else:
        print(f"{args.file}: {packing!r}")
        print(f"law: {describe_law(law)}")
        print(v.text())
        print(table(summary.rows(), ["quantity", "value", "note"]))
        vals = summary.count_values
        print("\ncontacts per grain: " + "  ".join(
            f"{k}:{a}/{b}" for k, a, b in zip(vals, summary.count_histogram_all, summary.count_histogram_backbone)
            if a or b) + "   (k: all grains / non-rattlers, backbone contacts)")
        for name in ("graphml", "plot", "slice"):
            if getattr(args, name):
                print(f"wrote {getattr(args, name)}")
    return 0
