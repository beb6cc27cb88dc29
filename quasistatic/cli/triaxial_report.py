"""``quasistatic triaxial-report``: recorded triaxial tests side by side (peak, critical state, stress–dilatancy)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..errors import InputError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "triaxial-report", help="recorded triaxial tests side by side: peak, critical state, stress-dilatancy",
        description="Read the records of `quasistatic triaxial` outputs and print, per test, the start packing "
                    "fraction, the maximum of q/P (moving average over 0.01 of eps_a), the densest state and the "
                    "critical state (q/P with its standard error, friction angle, Phi_c, z*); per group of labels with "
                    "the same first letter, means and sample standard deviations; and the stress-dilatancy line "
                    "q/P = M + k d (d = -deps_v/deps_a, docs/triaxial.md) with, for --window, each test's mean "
                    "q/P there against the line's prediction from its volume change.",
    )
    p.add_argument("files", nargs="+", metavar="[LABEL=]FILE",
                   help="outputs of quasistatic triaxial; LABEL defaults to the file name without .h5")
    p.add_argument("--from", dest="start", type=float, default=None, metavar="EPS",
                   help="critical state averaged over eps_a >= EPS (default: the last 0.1 of each test)")
    p.add_argument("--calibrate", default=None, metavar="PREFIX",
                   help="fit the stress-dilatancy line on the tests whose label starts with PREFIX (default: all)")
    p.add_argument("--window", default=None, metavar="A,B",
                   help="predict each test's mean q/P over eps_a in [A, B] from its volume change")
    p.add_argument("--plot", metavar="OUT.png", help="draw the curves (q/P smoothed over 0.01 of eps_a)")
    p.add_argument("--dilatancy-plot", metavar="OUT.png", help="draw q/P against the dilatancy rate, with the line")
    p.add_argument("--json", action="store_true", help="print the full result as JSON")
    p.set_defaults(func=run)


def _inputs(items) -> dict:
    out = {}
    for item in items:
        label, sep, file = item.partition("=")
        if not sep:
            label, file = Path(item).name.removesuffix(".h5"), item
        if not label or not file:
            raise InputError(f"{item!r}: expected FILE or LABEL=FILE")
        if label in out:
            raise InputError(f"label {label!r} given twice (name the tests LABEL=FILE)")
        out[label] = Path(file)
    return out


def _window(text: str | None):
    if text is None:
        return None
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"--window {text!r}: expected A,B (two numbers)") from None
    if not (0 <= a < b and math.isfinite(b)):
        raise InputError(f"--window {text!r}: expected 0 <= A < B")
    return a, b


def _pm(v, fmt: str) -> str:
    mean, std = v
    return f"{mean:{fmt}}" + ("" if math.isnan(std) else f" +- {std:{fmt}}")


def run(args) -> int:
    from .. import io
    from ..md.comparison import compare_triaxial
    from ..plots import check_picture_path
    from ._common import print_json, table

    for option, value in (("--plot", args.plot), ("--dilatancy-plot", args.dilatancy_plot)):
        if value:
            check_picture_path(value, option)
    files = _inputs(args.files)
    io.guard_outputs({"--plot": args.plot, "--dilatancy-plot": args.dilatancy_plot}, inputs=files.values())
    window = _window(args.window)
    if args.start is not None and not (0 <= args.start < 1):
        raise InputError(f"--from must lie in [0, 1), got {args.start}")
    records = {}
    for label, path in files.items():
        rec = io.load_log(path)
        if not rec:
            raise InputError(f"{path}: no /log in the file (expected the output of quasistatic triaxial)")
        records[label] = rec
    res = compare_triaxial(records, critical_from=args.start, calibrate=args.calibrate, window=window)
    if args.plot or args.dilatancy_plot:
        _plots(args, records, res)
    if args.json:
        print_json({"files": {k: str(v) for k, v in files.items()}, **res})
        return 0
    rows = []
    for k, s in res["samples"].items():
        c = s.get("critical")
        crit = ([f"{c['q_p']:.3f} +- {c['q_p_sem']:.3f}", f"{c['friction_angle_critical_deg']:.2f}",
                 f"{c['packing_fraction']:.4f}", f"{c['coordination_backbone']:.3f}", f"{c['dilatancy']:+.3f}"]
                if c else ["-"] * 5)
        rows.append([k, f"{s['packing_fraction_initial']:.4f}", f"{s['eps_a_max']:.3f}", f"{s['q_peak_p']:.3f}",
                     f"{s['eps_peak']:.3f}", f"{s['packing_fraction_max']:.4f}", f"{s['eps_packing_fraction_max']:.3f}",
                     *crit])
    print(table(rows, ["test", "Phi0", "eps end", "max q/P", "at eps_a", "densest Phi", "at eps_a", "q/P_c",
                       "φ_c deg", "Phi_c", "z*_c", "dilatancy_c"]))
    if any(g["n_tests"] > 1 for g in res["groups"].values()):
        print()
        print(table([[k, str(g["n_tests"]), _pm(g["q_peak_p"], ".3f"), _pm(g["q_p"], ".3f"),
                      _pm(g["friction_angle_critical_deg"], ".2f"), _pm(g["packing_fraction"], ".4f"),
                      _pm(g["coordination_backbone"], ".3f")] for k, g in res["groups"].items()],
                    ["group", "n", "max q/P", "q/P_c", "φ_c deg", "Phi_c", "z*_c"]))
    sd = res["stress_dilatancy"]
    print(f"\nstress-dilatancy on {', '.join(sd['calibrated_on'])}: q/P = {sd['m']:.3f} + {sd['k']:.3f} d "
          f"(r.m.s. {sd['rms']:.3f}; moving averages over {sd['width']:g} of eps_a, from eps_a = {sd['eps_min']:g})")
    if sd["windows"]:
        rows = []
        for k, w in sd["windows"].items():
            if "skipped" in w:
                rows.append([k, "-", "-", "-", "-", w["skipped"]])
            else:
                rows.append([k, f"{w['dilatancy']:+.3f}", f"{w['observed']:.3f} +- {w['sem']:.3f}",
                             f"{w['predicted']:.3f}", f"{w['residual']:+.3f}", f"{w['excess']:+.3f}"])
        print(f"eps_a in [{window[0]:g}, {window[1]:g}]:")
        print(table(rows, ["test", "d", "observed q/P", "predicted", "residual", "excess over M"]))
    return 0


def _plots(args, records: dict, res: dict) -> None:
    from ..md.dilatancy import StressDilatancy
    from ..md.statistics import loading_rows
    from ..plots import plot_stress_dilatancy, plot_triaxial

    if args.plot:
        crit = [s["critical"] for s in res["samples"].values() if "critical" in s]
        plot_triaxial(list(records.items()), args.plot, smooth=0.01,
                      critical_q_p=sum(c["q_p"] for c in crit) / len(crit) if crit else None,
                      critical_packing_fraction=sum(c["packing_fraction"] for c in crit) / len(crit) if crit else None,
                      title="Triaxial tests (q/P smoothed over 0.01 of eps_a; dashed: mean critical state)")
        print(f"curves drawn in {args.plot}", file=sys.stderr)
    if args.dilatancy_plot:
        sd = res["stress_dilatancy"]
        curves = [(k, loading_rows(r)) for k, r in records.items()]
        plot_stress_dilatancy(curves, StressDilatancy.from_dict(sd), args.dilatancy_plot)
        print(f"stress-dilatancy drawn in {args.dilatancy_plot}", file=sys.stderr)
