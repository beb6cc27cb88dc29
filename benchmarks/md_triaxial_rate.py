"""What sets the critical state of the triaxial test: loading rate, damping, sample.

Usage:
  python benchmarks/md_triaxial_rate.py run --files A1=a.h5,D1=d.h5 [--index 0]
         [--inertia 1e-3,3e-4,1e-4] [--zeta 0.98] [--pressure 1e5] [--to 0.3]
  python benchmarks/md_triaxial_rate.py report

``run`` loads each packing (an isotropic state at the confining pressure, e.g. from
``quasistatic study``), compresses it by ``quasistatic.md.triaxial_compression`` for every
pair (I, ζ) given, and appends one JSON record per test to
results/md_triaxial_rate.jsonl: peak and critical state from ``triaxial_summary``, CPU
seconds, steps, load average, machine, versions, and the curve q/P, ε_v, Φ against ε_a
(chunk means, thinned to 600 points).  ``report`` rebuilds results/md_triaxial_rate.md
(one row per test) and md_triaxial_rate.png (q/P and ε_v against ε_a, one panel per
sample).  Review §6, Table 1: the critical state should not depend on I below 1e-4; at
I = 1e-3 it may.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import quasistatic  # noqa: E402
from quasistatic import io  # noqa: E402
from quasistatic.md.statistics import correlated_sem  # noqa: E402

# QS_RESULTS: another folder for the records and tables (trial runs)
RESULTS = Path(os.environ.get("QS_RESULTS", Path(__file__).parent / "results"))
RUNS = RESULTS / "md_triaxial_rate.jsonl"
CURVE_POINTS = 600


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def _versions() -> dict:
    import numba

    return {"python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__,
            "quasistatic": quasistatic.__version__, "machine": platform.processor() or platform.machine(),
            "platform": platform.platform()}


def _thin(rows: dict, k: int = CURVE_POINTS) -> dict:
    n = rows["eps_a"].size
    idx = np.unique(np.linspace(0, n - 1, min(k, n)).round().astype(int))
    return {name: [float(v) for v in rows[name][idx]] for name in ("eps_a", "q_p", "eps_v", "packing_fraction")}


def cmd_run(args) -> int:
    from quasistatic.md import triaxial_compression

    files = dict(item.split("=", 1) for item in args.files.split(","))
    for label, path in files.items():
        pack = io.load(path, args.index)
        for inertia in _floats(args.inertia):
            for zeta in _floats(args.zeta):
                load0 = os.getloadavg()[0]
                t0 = time.process_time()
                res = triaxial_compression(pack, args.pressure, to=args.to, inertia_number=inertia, zeta=zeta,
                                           progress=not args.quiet, unloading_rescale=not args.no_rescale,
                                           affine_contact_velocity=not args.no_affine)
                cpu = time.process_time() - t0
                rec = {"label": label, "file": str(path), "index": args.index, "n": pack.n,
                       "pressure": args.pressure, "inertia": inertia, "zeta": zeta, "to": args.to,
                       "unloading_rescale": not args.no_rescale, "affine_contact_velocity": not args.no_affine,
                       "summary": res.summary, "cpu_s": cpu, "steps": int(res.info.get("steps", 0)),
                       "load_start": load0, "load_end": os.getloadavg()[0], "versions": _versions(),
                       "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                       "curve": _thin(res.loading())}
                RESULTS.mkdir(exist_ok=True)
                with open(RUNS, "a") as f:
                    f.write(json.dumps(rec) + "\n")
                c = res.summary.get("critical", {})
                print(f"{label} I={inertia:g} zeta={zeta:g}: peak q/P {res.summary['q_peak_p']:.3f}, "
                      f"critical q/P {c.get('q_p', float('nan')):.3f} "
                      f"(friction angle {c.get('friction_angle_critical_deg', float('nan')):.2f} deg), "
                      f"CPU {cpu:.0f} s", flush=True)
    return cmd_report(args)


def _records() -> list[dict]:
    """The records, under today's names (those of older records renamed: quasistatic.vocabulary)."""
    from quasistatic.vocabulary import current_names

    if not RUNS.exists():
        return []
    return [current_names(json.loads(x)) for x in RUNS.read_text().splitlines() if x.strip()]


def cmd_report(args) -> int:
    recs = _records()
    if not recs:
        print(f"no records in {RUNS}", file=sys.stderr)
        return 1
    v = recs[-1]["versions"]
    lines = ["# Triaxial critical state against loading rate and damping (benchmarks/md_triaxial_rate.py)", "",
             f"{v['platform']}, Python {v['python']}, numpy {v['numpy']}, numba {v['numba']}, "
             f"quasistatic {v['quasistatic']}; CPU: process time of one thread, consolidation included; load: "
             "1-minute load average at the start.", "",
             "Peak: maximum of the moving average of q/P over 0.01 of ε_a.  Critical: averages over the last "
             "0.1 of ε_a (± the standard deviation of q/P there); ℓ: the strain over which those "
             "fluctuations stay correlated (autocorrelation above 1/e), s.e. = std √(2ℓ / 0.1), the "
             "standard error of the mean with one independent value per 2ℓ; dilatancy = −dε_v/dε_a "
             "fitted there.", "",
             "F_T rescaled: the tangential springs rescaled by K_T(h)/K_T(h_old) on unloading (the law of "
             "docs/science.md §1; \"no\": `run --no-rescale`, an experiment on the incremental law).  L l: the "
             "affine part of the contacts' relative velocity included (\"no\": `run --no-affine`, an experiment).", "",
             "| sample | N | I | ζ | F_T rescaled | L l | peak q/P | ε_peak | crit. q/P | ℓ | s.e. | φ_c (°) | Φ_c | z*_c | "
             "dilatancy | steps | CPU s | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(recs, key=lambda r: (r["label"], -r["inertia"], -r["zeta"], not r.get("unloading_rescale", True),
                                         not r.get("affine_contact_velocity", True))):
        s, c = r["summary"], r["summary"].get("critical", {})
        ell, se = _correlation(r["curve"], c)
        lines.append(f"| {r['label']} | {r['n']} | {r['inertia']:g} | {r['zeta']:g} | "
                     f"{'yes' if r.get('unloading_rescale', True) else 'no'} | "
                     f"{'yes' if r.get('affine_contact_velocity', True) else 'no'} | {s['q_peak_p']:.3f} | "
                     f"{s['eps_peak']:.3f} | {c.get('q_p', np.nan):.3f} ± {c.get('q_p_std', np.nan):.3f} | "
                     f"{ell:.3f} | {se:.3f} | {c.get('friction_angle_critical_deg', np.nan):.2f} | "
                     f"{c.get('packing_fraction', np.nan):.4f} | "
                     f"{c.get('coordination_backbone', np.nan):.3f} | {c.get('dilatancy', np.nan):+.3f} | "
                     f"{r['steps']} | "
                     f"{r['cpu_s']:.0f} | {r['load_start']:.1f} |")
    out = RESULTS / "md_triaxial_rate.md"
    with io.atomic_path(out) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    _plot(recs, RESULTS / "md_triaxial_rate.png")
    print(f"-> {out}, {RESULTS / 'md_triaxial_rate.png'}")
    return 0


def _correlation(curve: dict, critical: dict) -> tuple[float, float]:
    """(ℓ, standard error of the window mean of q/P) from the thinned curve's last window."""
    if "window" not in critical:
        return np.nan, np.nan
    ea, q = np.asarray(curve["eps_a"]), np.asarray(curve["q_p"])
    sel = ea >= critical["window"][0]
    return correlated_sem(q[sel], ea[sel])


def _plot(recs, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = sorted({r["label"] for r in recs})
    fig, axes = plt.subplots(2, len(labels), figsize=(4.2 * len(labels), 6.2), sharex=True, squeeze=False)
    for j, label in enumerate(labels):
        ax_q, ax_v = axes[0, j], axes[1, j]
        for r in sorted((r for r in recs if r["label"] == label), key=lambda r: (-r["inertia"], -r["zeta"])):
            cv = r["curve"]
            name = (f"I = {r['inertia']:g}, ζ = {r['zeta']:g}"
                    + ("" if r.get("unloading_rescale", True) else ", no F_T rescaling")
                    + ("" if r.get("affine_contact_velocity", True) else ", no L l"))
            ax_q.plot(cv["eps_a"], cv["q_p"], lw=0.9, label=name)
            ax_v.plot(cv["eps_a"], cv["eps_v"], lw=0.9, label=name)
        ax_q.set_title(f"{label} (N = {recs[0]['n']})")
        ax_q.set_ylabel("q / P")
        ax_v.set_ylabel("ε_v (contraction > 0)")
        ax_v.set_xlabel("ε_a")
        ax_q.legend(fontsize=7)
        for ax in (ax_q, ax_v):
            ax.grid(alpha=0.3)
    fig.tight_layout()
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("run")
    p.add_argument("--files", required=True, help="LABEL=PATH,... isotropic packings at the confining pressure")
    p.add_argument("--index", type=int, default=None, help="state of each file's series (default: /packing)")
    p.add_argument("--pressure", type=float, default=1e5)
    p.add_argument("--inertia", default="1e-3,3e-4,1e-4", help="inertia numbers, comma-separated")
    p.add_argument("--zeta", default="0.98", help="normal damping during the loading, comma-separated")
    p.add_argument("--to", type=float, default=0.3)
    p.add_argument("--no-rescale", action="store_true",
                   help="Hertz-Mindlin springs not rescaled on unloading (the engine option unloading_rescale=False)")
    p.add_argument("--no-affine", action="store_true",
                   help="contact relative velocity without its affine part L l (the engine option "
                        "affine_contact_velocity=False: what a code deforming the cell by remapping positions "
                        "computes)")
    p.add_argument("--quiet", action="store_true")
    sub.add_parser("report")
    args = ap.parse_args(argv)
    return cmd_run(args) if args.cmd == "run" else cmd_report(args)


if __name__ == "__main__":
    sys.exit(main())
