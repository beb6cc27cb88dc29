"""Stress–dilatancy of recorded triaxial tests: is the maximum of a D sample its dilatancy?

Usage:
    python benchmarks/md_triaxial_stress_dilatancy.py A1=A1_long.h5 A2=A2_long.h5 D1=D1_long.h5 ... \\
        [--lammps benchmarks/results/md_lammps_triaxial.json] [--window 0.08,0.22] [--calibrate A1,A2]

The relation q/P = M + k d (d = −dε_v/dε_a, quasistatic.md.dilatancy) is fitted on the
dense samples only (labels starting with A, or those of --calibrate), then used to
*predict* every sample's mean q/P over the window (default ε_a 0.08–0.22, which holds the
maxima of the D samples) from its volume change there alone, and over the critical window (ε_a ≥ --from).  Residuals are
compared with the window mean's standard error and with the sample-to-sample spread of the
critical q/P (what a fit on other samples cannot know).  With ``--lammps``, the same for the
LAMMPS curves of benchmarks/md_lammps_triaxial.py (calibrated on its own A curves).
Also: what the relation implies for a sample that dilates from Φ0 to Φ_c (the review's D,
0.606 → 0.596), averaged over the strain the dilation takes.

Writes benchmarks/results/md_triaxial_stress_dilatancy.{md,json,png} (QS_RESULTS: elsewhere).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
from pathlib import Path

import numpy as np

import quasistatic
from quasistatic import io
from quasistatic.errors import InputError
from quasistatic.md.dilatancy import fit_stress_dilatancy, window_prediction
from quasistatic.md.statistics import loading_rows

RESULTS = Path(os.environ.get("QS_RESULTS", Path(__file__).parent / "results"))
STEM = "md_triaxial_stress_dilatancy"
WIDTH, EPS_MIN = 0.04, 0.03  # moving-average width and first strain of the fit (docs/triaxial.md)
#: the review's D (SCIENCE.md §3, §6): start and critical solid fractions
REVIEW_PHI0, REVIEW_PHIC = 0.606, 0.596


def _ours(items) -> dict:
    out = {}
    for item in items:
        label, sep, file = item.partition("=")
        if not sep or not label or not file:
            raise InputError(f"run {item!r}: expected LABEL=FILE")
        out[label] = loading_rows(io.load_log(Path(file)))
    return out


def _lammps(path: Path) -> dict:
    """{label: curve} of the LAMMPS record (one entry per LAMMPS run: the D1-FT0 row repeats D1's)."""
    out, seen = {}, set()
    for r in json.loads(Path(path).read_text()):
        c = {k: np.asarray(v, float) for k, v in r["lammps_curve"].items()}
        key = (c["eps_a"].size, float(c["q_p"].sum()))
        if key not in seen:
            seen.add(key)
            out[r["label"]] = c
    return out


def analyse(curves: dict, window, start: float, code: str, calibrate=None) -> dict:
    """The relation fitted on ``calibrate`` (labels; default: those starting with A) and its predictions."""
    names = [k for k in curves if k.startswith("A")] if calibrate is None else [k for k in calibrate if k in curves]
    dense = {k: curves[k] for k in names}
    if not dense:
        raise InputError(f"{code}: no curve to calibrate the relation on (labels A…, or --calibrate)")
    rel = fit_stress_dilatancy(dense, width=WIDTH, eps_min=EPS_MIN)
    each = {k: fit_stress_dilatancy([c], width=WIDTH, eps_min=EPS_MIN) for k, c in curves.items()}
    rows = []
    for k, c in curves.items():
        end = float(c["eps_a"][-1])
        r = {"label": k, "fit": each[k].__dict__, "window": window_prediction(c, *window, rel, what=k)}
        if end > start + 0.05:
            r["critical"] = window_prediction(c, start, end, rel, what=k)
        rows.append(r)
    crit = [r["critical"]["observed"] for r in rows if "critical" in r]
    spread = float(np.std(crit, ddof=1)) if len(crit) > 1 else math.nan
    return {"code": code, "relation": rel.__dict__, "calibrated_on": sorted(dense), "rows": rows,
            "critical_spread": spread}


def review_excess(k: float) -> dict:
    """Mean q/P − M over a dilation from REVIEW_PHI0 to REVIEW_PHIC spread over Δε_a (the relation's k)."""
    dev = REVIEW_PHI0 / REVIEW_PHIC - 1.0  # volume gain V_c/V_0 − 1 = −Δε_v
    return {"volume_gain": dev, "excess": {f"{de:g}": k * dev / de for de in (0.1, 0.2, 0.3)}}


def report(results: list[dict], window, start: float) -> list[str]:
    lines = [f"# Stress–dilatancy of the triaxial tests (benchmarks/{STEM}.py)", "",
             f"{platform.platform()}, Python {platform.python_version()}, numpy {np.__version__}, "
             f"quasistatic {quasistatic.__version__}.", "",
             f"q/P = M + k d, d = −dε_v/dε_a: moving averages over {WIDTH:g} of ε_a, points ε_a ≥ {EPS_MIN:g}, "
             "fitted on dense (A) curves only (named below, per code). Window columns: mean q/P observed (± standard error "
             "from the correlation length) and predicted from the window's volume change, "
             f"M + k (ε_v(a) − ε_v(b))/(b − a); window [{window[0]:g}, {window[1]:g}] holds the D samples' maxima, "
             f"critical [{start:g}, end].  σ_c: sample-to-sample standard deviation of the critical q/P.", ""]
    for res in results:
        rel = res["relation"]
        spread = (f"σ_c = {res['critical_spread']:.3f}" if math.isfinite(res["critical_spread"])
                  else "no critical windows (the tests end before --from + 0.05): residual over the s.e. alone")
        lines += [f"## {res['code']}: M = {rel['m']:.3f}, k = {rel['k']:.3f} (r.m.s. {rel['rms']:.3f}, "
                  f"{rel['points']} points; fitted on {', '.join(res['calibrated_on'])}); {spread}", "",
                  "| sample | own M | own k | own r.m.s. | d (window) | observed | predicted | residual | "
                  "residual / √(s.e.² + σ_c²) | excess over M | d (critical) | observed (c) | predicted (c) |",
                  "|" + "---|" * 13]
        sc = res["critical_spread"] if math.isfinite(res["critical_spread"]) else 0.0
        for r in res["rows"]:
            w, f = r["window"], r["fit"]
            c = r.get("critical")
            crit = (f"{c['dilatancy']:+.3f} | {c['observed']:.3f} ± {c['sem']:.3f} | {c['predicted']:.3f}"
                    if c else "- | - | -")
            z = w["residual"] / math.hypot(w["sem"], sc)
            lines.append(f"| {r['label']} | {f['m']:.3f} | {f['k']:.3f} | {f['rms']:.3f} | {w['dilatancy']:+.3f} | "
                         f"{w['observed']:.3f} ± {w['sem']:.3f} | {w['predicted']:.3f} | {w['residual']:+.3f} | "
                         f"{z:+.1f} | {w['excess']:+.3f} | {crit} |")
        lines.append("")
    k = results[0]["relation"]["k"]
    rv = review_excess(k)
    lines += [f"A sample dilating from Φ0 = {REVIEW_PHI0} to Φ_c = {REVIEW_PHIC} (the review's D) gains "
              f"{rv['volume_gain']:.2%} of volume; with k = {k:.3f} its q/P must then exceed M on average by "
              + ", ".join(f"{v:.3f} over Δε_a = {de}" for de, v in rv["excess"].items())
              + " (≥ the maximum excess, which is larger than the mean)."]
    return lines


def _plot(curves: dict, rel: dict, calibrated_on, path: Path) -> None:
    from quasistatic.md.dilatancy import StressDilatancy
    from quasistatic.plots import plot_stress_dilatancy

    along = [k for k in curves if k[0] == "A"][:1] + [k for k in curves if k[0] == "D"][:3]  # one A, the Ds
    plot_stress_dilatancy(list(curves.items()), StressDilatancy.from_dict(rel), path, along=along,
                          title=f"Stress–dilatancy, N = 4000, P = 100 kPa, I = 1e-3 (line fitted on "
                                f"{', '.join(calibrated_on)})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=FILE, the output of quasistatic triaxial")
    ap.add_argument("--lammps", type=Path, help="benchmarks/results/md_lammps_triaxial.json")
    ap.add_argument("--window", default="0.08,0.22", help="ε_a window of the prediction, 'a,b'")
    ap.add_argument("--calibrate", default=None, metavar="LABELS",
                    help="comma-separated labels of our tests to fit the line on (default: those starting with A)")
    ap.add_argument("--from", dest="start", type=float, default=0.3, help="start of the critical window (ε_a)")
    args = ap.parse_args(argv)
    try:
        window = tuple(float(x) for x in args.window.split(","))
        if len(window) != 2 or not 0 <= window[0] < window[1]:
            raise ValueError
    except ValueError:
        ap.error(f"--window {args.window!r}: expected 'a,b' with 0 <= a < b")
    ours = _ours(args.runs)
    calibrate = args.calibrate.split(",") if args.calibrate else None
    if calibrate and not set(calibrate) <= set(ours):
        ap.error(f"--calibrate {args.calibrate!r}: not among the labels {sorted(ours)}")
    results = [analyse(ours, window, args.start, "this engine", calibrate)]
    if args.lammps:
        results.append(analyse(_lammps(args.lammps), window, args.start, "LAMMPS"))
    lines = report(results, window, args.start)
    RESULTS.mkdir(parents=True, exist_ok=True)
    payload = {"window": window, "from": args.start, "width": WIDTH, "eps_min": EPS_MIN, "results": results,
               "review": review_excess(results[0]["relation"]["k"])}
    for name, text in ((f"{STEM}.md", "\n".join(lines) + "\n"), (f"{STEM}.json", io.strict_dumps(payload, indent=1))):
        with io.atomic_path(RESULTS / name) as tmp:
            tmp.write_text(text)
    _plot(ours, results[0]["relation"], results[0]["calibrated_on"], RESULTS / f"{STEM}.png")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
