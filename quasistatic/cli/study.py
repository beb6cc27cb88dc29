"""``quasistatic study``: the isotropic-state study (states × seeds × pressures), resumable."""

from __future__ import annotations

from ..errors import InputError
from ._common import add_cluster_options, add_output_option, positive_list


def add_parser(sub) -> None:
    p = sub.add_parser("study", help="prepare and compress A-D packings over seeds and pressures (resumable)",
                       description="For each state and seed, prepare a packing by MD at the first pressure and "
                                   "compress it through the others; writes DIR/<state>_seed<k>.h5 (a series, one "
                                   "packing per pressure). Rerun the same command to resume a killed study.")
    p.add_argument("--n", type=int, default=4000, help="grains per packing (default 4000)")
    p.add_argument("--seeds", type=int, default=2, help="number of seeds, 1..K (default 2)")
    p.add_argument("--states", default="A,B,C,D", help="comma-separated subset of A,B,C,D")
    p.add_argument("--pressures", default="1e4,1e5,1e6,1e7,1e8",
                   help="increasing pressures in Pa, comma-separated; the first is the preparation pressure")
    add_output_option(p, former=("--out",), required=True, metavar="DIR", help="output folder")
    p.add_argument("--md-progress", action="store_true", help="also show the MD progress lines")
    add_cluster_options(p, "the tasks (one per state and seed)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..cluster import check_options
    from ..io import guard_output, output_lock
    from ..study import run_study

    check_options(args.workers, args.scheduler)
    if args.seeds < 1:
        raise InputError(f"--seeds: give at least 1, got {args.seeds}")
    guard_output(args.output, kind="folder", option="-o/--output")
    with output_lock(args.output):  # a second study of the same folder fails at once
        files = run_study(args.output, n=args.n, seeds=range(1, args.seeds + 1),
                          states=[s for s in args.states.split(",") if s.strip()],
                          pressures=positive_list(args.pressures, "--pressures", "(Pa)", increasing=True),
                          quiet=args.quiet, md_progress=args.md_progress and not args.quiet,
                          workers=args.workers, scheduler=args.scheduler)
    print(f"{len(files)} file(s) in {args.output}/. Next: quasistatic report {args.output}")
    return 0
