"""``quasistatic info FILE``: what a packing file holds, and how close it is to equilibrium.

Reads any format the loaders read (and quasistatic HDF5 files); prints N, the cell, Φ, the
law and density, the contacts (z, z*, rattlers), the equilibrium residuals and the file's
provenance.  ``--json`` prints the same as one JSON object.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..backbone import coordination_backbone, rattlers
from ..contacts import coordination, find_contacts
from ..equilibrium import equilibrium_report
from ..laws import describe_law, is_frictionless, law_record
from ..packing import Packing
from ..verdict import EQUILIBRIUM_TOLERANCE, verdict, verdict_lines
from ._common import add_option, add_packing_arguments, law_used, print_json, read_packing, table

#: Text values longer than this are summarised in the table (the full value is in --json),
#: so that the table fits a 100-column terminal.
VALUE_WIDTH = 64


def add_equilibrium_tolerance(p) -> None:
    """``--equilibrium-tolerance`` (former spelling ``--tolerance``) of ``info`` and ``convert``."""
    add_option(p, "--equilibrium-tolerance", former=("--tolerance",), dest="equilibrium_tolerance", type=float,
               default=EQUILIBRIUM_TOLERANCE, metavar="TOL",
               help="residual (max net force and torque, relative) below which the packing is in equilibrium "
                    f"(default {EQUILIBRIUM_TOLERANCE:g})")


def summary(packing: Packing, tolerance: float = EQUILIBRIUM_TOLERANCE, law_used: dict | None = None) -> dict:
    """Everything ``info`` reports, as a JSON-ready dict (SI units); ``law_used``: the law
    with its parameters' sources (:func:`quasistatic.laws.law_record`, default: all defaults)."""
    law = packing.material.law
    contacts = find_contacts(packing, law)
    frictionless = is_frictionless(law)
    ratt = rattlers(contacts, packing.n, frictionless)
    rep = equilibrium_report(packing, contacts)
    v = verdict(rep, tolerance)
    out = {
        "n_particles": packing.n,
        "box": packing.box.matrix.tolist(),
        "box_lengths": packing.box.lengths.tolist(),
        "volume": packing.box.volume,
        "packing_fraction": packing.packing_fraction,
        "mean_diameter": float(2 * packing.radii.mean()),
        "diameter_range": [float(2 * packing.radii.min()), float(2 * packing.radii.max())],
        "law": law_record(law) if law_used is None else law_used,
        "density": packing.material.density,
        "forces_from": "file" if packing.contact_forces is not None else "law",
        "n_contacts": len(contacts),
        "coordination": coordination(contacts, packing.n),
        "coordination_backbone": coordination_backbone(contacts, ratt),
        "rattler_fraction": float(ratt.mean()),
        "equilibrium": rep.to_dict(),
        "equilibrium_verdict": v.to_dict(),
        "in_equilibrium": v.in_equilibrium,
        "equilibrium_tolerance": tolerance,
        "metadata": packing.metadata,
    }
    if packing.contact_forces is not None and len(contacts):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from_law = find_contacts(packing, law, use_carried_forces=False)
        fn = contacts.normal_force
        out["normal_force_law_vs_file"] = float(np.abs(from_law.normal_force - fn).max() / fn.mean()) if fn.mean() > 0 else None
    return out


def format_summary(path, s: dict) -> str:
    """Human-readable table of :func:`summary`."""
    eq = s["equilibrium"]
    lengths = " x ".join(f"{v:.6g}" for v in s["box_lengths"])
    h = np.array(s["box"])
    tilted = bool(np.any(np.abs(h - np.diag(np.diag(h))) > 0))
    src = s["metadata"].get("source")
    src = src if isinstance(src, dict) else {}
    rows = [
        ("file", str(path)),
        ("format", src.get("format", "quasistatic")),
        ("grains N", s["n_particles"]),
        ("cell lengths (m)", lengths + (" (triclinic)" if tilted else "")),
        ("cell volume (m3)", f"{s['volume']:.6g}"),
        ("packing fraction", f"{s['packing_fraction']:.6f}"),
        ("mean diameter (m)", f"{s['mean_diameter']:.6g}"),
        ("law", describe_law(s["law"])),
        ("solid density (kg/m3)", f"{s['density']:.6g}"),
        ("contact forces from", s["forces_from"]),
        ("contacts", s["n_contacts"]),
        ("coordination", f"z = {s['coordination']:.4f}, z* = {s['coordination_backbone']:.4f} (without rattlers)"),
        ("rattler fraction", f"{s['rattler_fraction']:.4f}"),
        ("pressure (Pa)", f"{eq['pressure']:.6g}"),
        *verdict_lines(s["equilibrium_verdict"]),
    ]
    if s.get("normal_force_law_vs_file") is not None:
        rows.append(("max |F_N(law) - F_N(file)| / <F_N>", f"{s['normal_force_law_vs_file']:.3e}"))
    for k, v in s["metadata"].items():
        if k != "source" or not src:
            rows.append((f"metadata.{k}", _short(v)))
    for k, v in src.items():
        if k in ("ids", "columns", "format"):
            continue
        rows.append((f"source.{k}", _short(v)))
    return table(rows, ["quantity", "value"])


def _short(value) -> str:
    """``value`` as text of at most VALUE_WIDTH characters: a long one (the MD settings of a
    packing that MD made) is cut, saying how long it was."""
    text = str(value)
    if len(text) <= VALUE_WIDTH:
        return text
    tail = f"... ({len(text)} chars, see --json)"
    return text[:VALUE_WIDTH - len(tail)] + tail


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("info", help="describe a packing file: N, cell, contacts, equilibrium residuals",
                              description=__doc__)
    add_packing_arguments(p, former_index=("--frame",))
    add_equilibrium_tolerance(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    packing = read_packing(args)
    s = summary(packing, args.equilibrium_tolerance, law_used(args, packing))
    if args.json:
        print_json({"file": str(args.file), **s})
    else:
        print(format_summary(args.file, s))
    return 0
