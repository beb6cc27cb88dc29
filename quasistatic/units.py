"""The SI unit of every quantity the toolkit prints or stores, in one table.

:data:`UNITS` maps a quantity's one name (quasistatic.vocabulary, docs/concepts.md) to its
SI unit ("1" for a pure number).  It serves the ``units`` map of every ``--json`` output
(:func:`units_of`), the ``units`` attribute of the HDF5 datasets (quasistatic.io) and the
HTML tables that the result objects show in a notebook (:func:`html_table`).
"""

from __future__ import annotations

import html
import math
import numbers

__all__ = ["UNITS", "units_of", "with_units", "html_table"]

#: quantity name → SI unit ("1": dimensionless).  Keys are the names used in results, JSON,
#: HDF5 datasets and metadata; a key not listed has no unit to state (labels, flags, counts
#: are "1" where they are numbers a reader might mistake for a measure).
UNITS = {
    # geometry and the packing's arrays
    "positions": "m", "radii": "m", "box": "m", "diameter": "m", "orientations": "1",
    "velocities": "m/s", "angular_velocities": "rad/s", "density": "kg/m^3", "volume": "m^3",
    # contact forces and stiffness
    "forces": "N", "contact_forces": "N", "normal_force": "N", "tangential_force": "N", "torques": "N m",
    "mean_normal_force": "N", "branch": "m", "overlap": "m", "normal": "1",
    "eigenvalues": "N/m", "lowest_eigenvalue": "N/m", "typical_stiffness": "N/m", "zero_threshold": "N/m",
    # stresses and moduli
    "pressure": "Pa", "pressure_target": "Pa", "stress": "Pa", "reference_pressure": "Pa",
    "bulk_modulus": "Pa", "shear_modulus": "Pa", "bulk_reuss": "Pa", "shear_reuss": "Pa",
    "bulk_affine": "Pa", "shear_affine": "Pa", "bulk_hill": "Pa", "shear_hill": "Pa", "young_modulus": "Pa",
    "voigt": "Pa", "affine": "Pa", "nonaffine": "Pa", "poisson_ratio": "1",
    "C11": "Pa", "C22": "Pa", "C33": "Pa", "C12": "Pa", "C13": "Pa", "C23": "Pa", "C44": "Pa", "C55": "Pa",
    "C66": "Pa",
    "wave_speed_p": "m/s", "wave_speed_s": "m/s",
    # structure (dimensionless)
    "packing_fraction": "1", "coordination": "1", "coordination_backbone": "1", "rattler_fraction": "1",
    "coordination_backbone_inferred": "1", "coordination_backbone_sigma": "1",
    "n2": "1", "n4": "1", "p2": "1", "p4": "1", "deviator2_norm": "1", "deviator4_norm": "1",
    "force_residual": "1", "torque_residual": "1", "prestress_ratio": "1", "asymmetry": "1",
    "margin": "1", "condition": "1", "confidence": "1", "p_value": "1",
    # triaxial test
    "eps_a": "1", "eps_v": "1", "q_p": "1", "strain_rate": "1/s", "inertia_number": "1", "to": "1",
    "friction_angle_peak_deg": "deg", "friction_angle_critical_deg": "deg", "dilatancy": "1",
    # costs
    "cpu_seconds": "s", "time": "s", "dt": "s",
}


def units_of(record) -> dict:
    """{key: unit} for the keys of ``record`` (a dict, nested dicts and lists of dicts
    searched too) that :data:`UNITS` lists: the ``units`` map of a JSON output."""
    out = {}

    def walk(obj):
        if isinstance(obj, dict):
            for key, value in obj.items():
                if isinstance(key, str) and key in UNITS:
                    out[key] = UNITS[key]
                walk(value)
        elif isinstance(obj, (list, tuple)):
            for value in obj:
                walk(value)

    walk(record)
    return dict(sorted(out.items()))


def with_units(record: dict) -> dict:
    """``record`` with its ``units`` map (:func:`units_of`) added as the last key."""
    return {**record, "units": units_of(record)}


def _cell(value) -> str:
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        v = float(value)
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    return str(value)


def html_table(title: str, rows) -> str:
    """A small HTML table (a notebook's ``_repr_html_``): ``title`` as its caption, one row
    per (label, value, quantity) with the value formatted to 6 significant digits and the
    unit of ``quantity`` from :data:`UNITS` ("" when it has none; "1" shown as "–")."""
    out = [f"<table><caption>{html.escape(title)}</caption>",
           "<thead><tr><th>quantity</th><th>value</th><th>unit</th></tr></thead><tbody>"]
    for label, value, quantity in rows:
        unit = UNITS.get(quantity, "") if quantity else ""
        out.append(f"<tr><td>{html.escape(str(label))}</td><td>{html.escape(_cell(value))}</td>"
                   f"<td>{html.escape('–' if unit == '1' else unit)}</td></tr>")
    out.append("</tbody></table>")
    return "\n".join(out)
