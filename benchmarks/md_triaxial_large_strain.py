"""Triaxial tests carried beyond ε_a = 0.3: is the critical state reached, and is a maximum a peak?

Usage:
    quasistatic triaxial STUDY/D_seed1.h5 --index 1 --pressure 1e5 --inertia-number 1e-3 \\
        --to 0.6 --save-at 0.3 --no-moduli -o D1_long.h5           # (one run per sample)
    python benchmarks/md_triaxial_large_strain.py D1=D1_long.h5 A1=A1_long.h5 ... [--from 0.3]

For each recorded test (the output of `quasistatic triaxial`): the critical state averaged
over ε_a ≥ ``--from`` (q/P with the standard error of its mean from the correlation length
of its fluctuations, `quasistatic.md.statistics.correlated_sem`; Φ, z*, ⟨n3²⟩, dilatancy),
the maximum of q/P smoothed over 0.01 of ε_a with the solid fraction there, the densest
state of the loading, and the maximum's excess over the critical value in units of the
smoothed curve's standard deviation in the window (the noise a maximum is judged against:
the slow validation test calls a maximum within 3 of them "no peak").  Labels starting
with the same letter form a group (mean ± sample standard deviation).

Writes benchmarks/results/md_triaxial_large_strain.{md,json,png} (QS_RESULTS: elsewhere).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import numpy as np

import quasistatic
from quasistatic import io
from quasistatic.errors import InputError
from quasistatic.md.statistics import friction_angle, loading_rows, triaxial_summary

RESULTS = Path(os.environ.get("QS_RESULTS", Path(__file__).parent / "results"))
STEM = "md_triaxial_large_strain"
SMOOTH = 0.01  # ε_a width of the moving average (as triaxial_summary)


def analyse(label: str, path: Path, start: float) -> dict:
    """Summary of one recorded test with its critical state over ε_a ≥ start."""
    rec = io.load_log(path)
    rows = loading_rows(rec)
    end = float(rows["eps_a"][-1])
    if end < start + 0.05:
        raise InputError(f"{path}: the test ends at eps_a = {end:.3f}, not beyond --from {start} + 0.05")
    sm = triaxial_summary(rec, critical_from=start)
    res = io.load_results(path).get("triaxial", {})  # the test's parameters and step count
    c = sm["critical"]
    excess = sm["q_peak_p"] - c["q_p"]
    return {"label": label, "file": str(path), "zeta": res.get("zeta"), "inertia_number": res.get("inertia_number"),
            "packing_fraction_initial": sm["packing_fraction_initial"],
            "coordination_backbone_initial": float(rows["coordination_backbone"][0]), "eps_end": end,
            **{k: sm[k] for k in ("q_peak_p", "eps_peak", "packing_fraction_at_peak", "packing_fraction_max",
                                  "eps_packing_fraction_max")}, "critical": c,
            "excess": excess, "excess_relative": excess / c["q_p"], "excess_in_smooth_std": excess / c["q_smooth_std"],
            # the log's CPU clock continues over resumed processes (the result's own counts only the last)
            "steps": res.get("steps"), "cpu_s": float(np.nanmax(rec["cpu_s"])), "record": rec}


def _spread(values, fmt: str) -> str:
    v = np.asarray(values, float)
    return f"{v.mean():{fmt}} ± {v.std(ddof=1):{fmt}}" if v.size > 1 else f"{v[0]:{fmt}}"


def report(rows: list[dict], start: float) -> list[str]:
    lines = [f"# Triaxial tests beyond ε_a = 0.3 (benchmarks/{STEM}.py)", "",
             f"{platform.platform()}, Python {platform.python_version()}, numpy {np.__version__}, "
             f"quasistatic {quasistatic.__version__}.", "",
             f"Critical state (c): averages over ε_a ≥ {start:g} (q/P ± standard error of the mean, ℓ the "
             "correlation length of its fluctuations).  Maximum: of q/P smoothed over 0.01 of ε_a, with Φ there; "
             "Φ_max: the densest state of the loading.  Excess = maximum − q/P_c, in units of the smoothed "
             "curve's standard deviation s in the window (≤ 3: no peak in the slow validation test).", "",
             "| sample | ζ | I | Φ0 | z*0 | ε end | max q/P | ε at max | Φ at max | Φ_max (ε) | q/P_c | ℓ | φ_c (°) | Φ_c | z*_c "
             "| ⟨n3²⟩_c | dilatancy_c | excess | excess / s | steps | CPU s |", "|" + "---|" * 21]
    for r in rows:
        c = r["critical"]
        cpu = f"{r['cpu_s']:.0f}" if r["cpu_s"] is not None else "-"
        lines.append(
            f"| {r['label']} | {r['zeta']:g} | {r['inertia_number']:g} | {r['packing_fraction_initial']:.4f} | "
            f"{r['coordination_backbone_initial']:.3f} | {r['eps_end']:.3f} | "
            f"{r['q_peak_p']:.3f} | {r['eps_peak']:.3f} | {r['packing_fraction_at_peak']:.4f} | "
            f"{r['packing_fraction_max']:.4f} ({r['eps_packing_fraction_max']:.3f}) | "
            f"{c['q_p']:.3f} ± {c['q_p_sem']:.3f} | {c['correlation_length']:.3f} | "
            f"{c['friction_angle_critical_deg']:.2f} | {c['packing_fraction']:.4f} | "
            f"{c['coordination_backbone']:.3f} | "
            f"{c['n2']:.4f} | "
            f"{c['dilatancy']:+.3f} | {r['excess_relative']:+.1%} | {r['excess_in_smooth_std']:.1f} | "
            f"{r['steps']} | {cpu} |")
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(r["label"][0], []).append(r)
    lines += ["", "Per group (mean ± sample standard deviation):", "",
              "| group | samples | q/P_c | φ_c (°) | Φ_c | z*_c | ⟨n3²⟩_c | max q/P | excess (fraction of q/P_c) |",
              "|" + "---|" * 9]
    for g, rs in sorted(groups.items()):
        qc = [r["critical"]["q_p"] for r in rs]
        lines.append(f"| {g} | {len(rs)} | {_spread(qc, '.3f')} | {friction_angle(float(np.mean(qc))):.2f} | "
                     f"{_spread([r['critical']['packing_fraction'] for r in rs], '.4f')} | "
                     f"{_spread([r['critical']['coordination_backbone'] for r in rs], '.3f')} | "
                     f"{_spread([r['critical']['n2'] for r in rs], '.4f')} | "
                     f"{_spread([r['q_peak_p'] for r in rs], '.3f')} | "
                     f"{_spread([r['excess_relative'] for r in rs], '.3f')} |")
    allq = [r["critical"]["q_p"] for r in rows]
    allf = [r["critical"]["packing_fraction"] for r in rows]
    lines += ["", f"All samples: q/P_c = {_spread(allq, '.3f')} (φ_c = {friction_angle(float(np.mean(allq))):.2f}°), "
              f"Φ_c = {_spread(allf, '.4f')}."]
    return lines


def _plot(rows: list[dict], start: float, path: Path) -> None:
    from quasistatic.plots import plot_triaxial

    qc = float(np.mean([r["critical"]["q_p"] for r in rows]))
    fc = float(np.mean([r["critical"]["packing_fraction"] for r in rows]))
    # q/P smoothed as in the table (the raw chunk means hide the maximum in noise)
    plot_triaxial([(r["label"], r["record"]) for r in rows], path, critical_q_p=qc, critical_packing_fraction=fc,
                  smooth=SMOOTH,
                  title=f"Triaxial tests to large strain, P = 100 kPa, I = 1e-3 (q/P smoothed over {SMOOTH:g} of "
                        f"ε_a; dashed: mean critical state over ε_a ≥ {start:g})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=FILE, the output of quasistatic triaxial")
    ap.add_argument("--from", dest="start", type=float, default=0.3, help="start of the critical window (ε_a)")
    args = ap.parse_args(argv)
    rows = []
    for item in args.runs:
        label, sep, file = item.partition("=")
        if not sep or not label or not file:
            ap.error(f"run {item!r}: expected LABEL=FILE")
        rows.append(analyse(label, Path(file), args.start))
    lines = report(rows, args.start)
    RESULTS.mkdir(parents=True, exist_ok=True)
    keep = [{k: v for k, v in r.items() if k != "record"} for r in rows]
    for name, text in ((f"{STEM}.md", "\n".join(lines) + "\n"),
                       (f"{STEM}.json", io.strict_dumps({"from": args.start, "runs": keep}, indent=1))):
        with io.atomic_path(RESULTS / name) as tmp:
            tmp.write_text(text)
    _plot(rows, args.start, RESULTS / f"{STEM}.png")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
