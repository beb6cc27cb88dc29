"""What leaving the rattlers' contacts out of the stiffness matrix changes, packing by packing.

Before the fix, every contact was assembled and the rattlers' DOFs removed (held fixed), so a
contact between a backbone grain and a rattler acted as a spring tying the backbone grain to
a fixed point.  Now (quasistatic.static) only backbone contacts are assembled.  For every
packing of the HDF5 files given (series included) this script computes both, with the same
solver, and records B, G and their relative change.

Usage:
  python benchmarks/rattler_contacts.py LABEL=FILE_OR_DIR ... [--out results/rattler_contacts]

Writes OUT.json (one row per packing) and OUT.md (table, then mean change per state and
pressure), with the machine and versions.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from quasistatic import __version__, io  # noqa: E402
from quasistatic.assembly import assemble  # noqa: E402
from quasistatic.elasticity import elastic_tensor, isotropic_projection  # noqa: E402
from quasistatic.errors import StiffnessError  # noqa: E402
from quasistatic.reduction import reduce_dofs, reduced_solver  # noqa: E402
from quasistatic.static import static_system  # noqa: E402

RESULTS = Path(__file__).parent / "results"


def fixed_rattler_moduli(st) -> tuple[float, float]:
    """(B, G) Pa of the former treatment: every contact assembled, the rattlers' DOFs removed."""
    pk = st.packing
    system = assemble(pk, st.contacts, law=st.law, rattlers=np.zeros(pk.n, bool))
    red = reduce_dofs(pk, st.contacts, system, st.frictionless, rattlers=st.rattlers)
    x = reduced_solver(system, red, packing=pk).solve(system.xi, system.xi_scale)
    return isotropic_projection(system.affine + system.stress_coupling @ x / system.volume)


def _target(packing):
    """The target pressure recorded by the MD run (Pa), or None."""
    for key in ("pressure_target", "target_pressure", "pressure"):
        v = packing.metadata.get(key)
        if isinstance(v, (int, float)) and v > 0:
            return float(v)
    return None


def rows_of(label: str, path: Path):
    files = sorted(path.glob("*.h5")) if path.is_dir() else [path]
    for f in files:
        packs, labels = io.load_series(f)
        if not packs:  # a single packing, no series
            packs, labels = [io.load(f)], [None]
        for k, (pk, lab) in enumerate(zip(packs, labels)):
            t0 = time.process_time()
            st = static_system(pk)
            meta = pk.metadata
            strain = meta.get("eps_a")  # a saved state of a triaxial test: its series is labelled by strain
            row = {"label": label, "file": f.name, "index": k, "state": str(meta.get("state", f.stem)),
                   "seed": meta.get("seed"), "eps_a": strain,
                   "pressure_target": _target(pk) if strain is not None or lab in (None, "") else float(lab),
                   "n": pk.n, "contacts": len(st.contacts), "touching_rattlers": int((~st.backbone).sum()),
                   "rattler_fraction": st.rattler_fraction, "error": None}
            try:
                new = elastic_tensor(st)
                b_old, g_old = fixed_rattler_moduli(st)
            except StiffnessError as exc:  # e.g. a sheared state with a floppy mode: no tangent moduli
                row.update(pressure=math.nan, bulk_before=math.nan, shear_before=math.nan, bulk=math.nan,
                           shear=math.nan, dB=math.nan, dG=math.nan, error=f"{type(exc).__name__}: {exc}"[:200])
            else:
                row.update(pressure=new.pressure, bulk_before=b_old, shear_before=g_old, bulk=new.bulk_modulus,
                           shear=new.shear_modulus, dB=b_old / new.bulk_modulus - 1.0,
                           dG=g_old / new.shear_modulus - 1.0)
            row["cpu_s"] = time.process_time() - t0
            yield row


def write(rows, out: Path) -> None:
    meta = {"machine": platform.node(), "cpu": platform.processor() or platform.machine(),
            "python": sys.version.split()[0], "quasistatic": __version__, "numpy": np.__version__,
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "load_average_1min": os.getloadavg()[0]}
    out.parent.mkdir(parents=True, exist_ok=True)
    with io.atomic_path(out.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps({"rows": rows, "meta": meta}, indent=1))
    lines = [
        "# Contacts touching a rattler: moduli before and after they were left out of K",
        "",
        "Before: every contact assembled, rattlers' DOFs removed (held fixed). After: backbone contacts only "
        "(quasistatic.static). ΔB, ΔG = before / after − 1 (positive: the former treatment was too stiff). "
        f"Made by benchmarks/rattler_contacts.py on {meta['machine']} ({meta['date']}, load {meta['load_average_1min']:.1f}).",
        "",
        "| sample | file | P target (Pa) | N | contacts | touching a rattler | x0 (%) | B after (MPa) | G after (MPa) | "
        "ΔB | ΔG |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        p = "" if r["pressure_target"] is None else f"{r['pressure_target']:g}"
        if r["error"]:
            lines.append(f"| {r['label']} | {r['file']} [{r['index']}] | {p} | {r['n']} | {r['contacts']} | "
                         f"{r['touching_rattlers']} | {100 * r['rattler_fraction']:.2f} | no moduli: "
                         f"{r['error'].split(':')[0]} | | | |")
            continue
        lines.append(f"| {r['label']} | {r['file']} [{r['index']}] | {p} | {r['n']} | {r['contacts']} | "
                     f"{r['touching_rattlers']} ({100 * r['touching_rattlers'] / max(r['contacts'], 1):.2f} %) | "
                     f"{100 * r['rattler_fraction']:.2f} | {r['bulk'] / 1e6:.4g} | {r['shear'] / 1e6:.4g} | "
                     f"{r['dB']:+.2e} | {r['dG']:+.2e} |")
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["label"], r["state"], r["pressure_target"]), []).append(r)
    lines += ["", "Mean change per sample set, state and pressure (number of packings; the saved states of a "
              "triaxial test, labelled by the test, are one group):", "",
              "| sample | state | P target (Pa) | packings | touching a rattler (%) | ΔB | ΔG | largest ΔG |",
              "|---|---|---:|---:|---:|---:|---:|---:|"]
    for (lab, state, p), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2] or 0)):
        rs = [r for r in rs if not r["error"]]
        if not rs:
            continue
        frac = np.mean([r["touching_rattlers"] / max(r["contacts"], 1) for r in rs])
        lines.append(f"| {lab} | {state} | {'' if p is None else f'{p:g}'} | {len(rs)} | {100 * frac:.2f} | "
                     f"{np.mean([r['dB'] for r in rs]):+.2e} | {np.mean([r['dG'] for r in rs]):+.2e} | "
                     f"{max(r['dG'] for r in rs):+.2e} |")
    with io.atomic_path(out.with_suffix(".md")) as tmp:
        tmp.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sources", nargs="+", metavar="LABEL=FILE_OR_DIR")
    ap.add_argument("--out", default=str(RESULTS / "rattler_contacts"))
    args = ap.parse_args(argv)
    rows = []
    for src in args.sources:
        label, _, path = src.rpartition("=")
        for r in rows_of(label or Path(path).stem, Path(path)):
            print(f"{r['label']} {r['file']}[{r['index']}]: {r['touching_rattlers']} of {r['contacts']} contacts "
                  f"touch a rattler, dB {r['dB']:+.2e}, dG {r['dG']:+.2e}" + (f" ({r['error']})" if r["error"] else ""),
                  flush=True)
            rows.append(r)
    write(rows, Path(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
