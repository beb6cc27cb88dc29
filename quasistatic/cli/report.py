"""``quasistatic report``: a Markdown report with figures on the packings of a folder."""

from __future__ import annotations

from ._common import add_cluster_options, add_output_option


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="Markdown report with figures on a study folder",
                       description="Read every *.h5 of DIR and write a report: table of Phi, z*, x0, B, G, V_P, "
                                   "V_S, texture; V_P and V_S against P with power-law fits; moduli against z* "
                                   "and Phi; stability; classification; provenance (docs/report.md).")
    p.add_argument("folder", metavar="DIR", help="folder of quasistatic HDF5 files (e.g. from quasistatic study)")
    add_output_option(p, former=("--out",), default=None, metavar="FILE",
                      help="report file (default DIR/report.md)")
    add_cluster_options(p, "the analysis (one task per file)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from ..cluster import check_options
    from ..io import guard_outputs
    from ..study import write_report

    check_options(args.workers, args.scheduler)
    out = Path(args.output) if args.output else Path(args.folder) / "report.md"  # and its numbers, <stem>.json
    guard_outputs({"-o/--output": (out, "text"),
                   "-o/--output (numbers)": (out.with_name(f"{out.stem}.json"), "text")},
                  inputs=sorted(Path(args.folder).glob("*.h5")))
    path = write_report(args.folder, args.output, quiet=args.quiet, workers=args.workers,
                        scheduler=args.scheduler)
    print(f"report written to {path}")
    return 0
