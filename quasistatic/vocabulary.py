"""One name per quantity, and the names it had before.

The glossary of docs/concepts.md gives each shared quantity one name, used alike by the
result classes, their JSON, the HDF5 files and the command line (those of
``quasistatic moduli --json``: ``packing_fraction``, ``coordination_backbone``,
``rattler_fraction``, ...).  Files written before (schema version 1) and the recorded
benchmark results name some of these quantities otherwise; :data:`FORMER_NAMES` maps each
former name to its one name and :func:`current_names` renames the keys of such a record, so
that the readers accept both.
"""

from __future__ import annotations

__all__ = ["FORMER_NAMES", "current_names", "current_metadata"]

#: former key → its one name, for every key that the toolkit wrote before schema version 2
#: (packing metadata of the MD protocols, run logs, results, report and benchmark records,
#: the columns of the classification reference table).  Each former key had a single
#: meaning in those records, so the renaming needs no context.
FORMER_NAMES = {
    # packing fraction Φ
    "phi": "packing_fraction", "solid_fraction": "packing_fraction", "solid_fraction_std": "packing_fraction_std",
    "phi_initial": "packing_fraction_initial", "phi_max": "packing_fraction_max",
    "phi_at_peak": "packing_fraction_at_peak", "eps_phi_max": "eps_packing_fraction_max",
    "start_phi": "start_packing_fraction",
    # coordination z, z* and the rattler fraction x0
    "z": "coordination", "zstar": "coordination_backbone", "z_star": "coordination_backbone",
    "z_backbone": "coordination_backbone", "start_zstar": "start_coordination_backbone",
    "zstar_initial": "coordination_backbone_initial", "z_star_minus_6": "coordination_backbone_minus_6",
    "x0": "rattler_fraction",
    # friction angles φ (degrees): at the peak of q/P and in the critical state
    "phi_peak_deg": "friction_angle_peak_deg", "phi_deg": "friction_angle_critical_deg",
    # volumetric strain, contact-normal moments along the axis
    "ev_max": "eps_v_max", "ev_final": "eps_v_final", "n3_2": "n2", "n3_4": "n4",
    # moduli and wave speeds (report rows, the reference table, moduli along a triaxial path)
    "bulk": "bulk_modulus", "shear": "shear_modulus", "B": "bulk_modulus", "G": "shear_modulus",
    "vp": "wave_speed_p", "vs": "wave_speed_s",
}


def current_names(record, *, recursive: bool = True):
    """``record`` with every key of :data:`FORMER_NAMES` renamed to its one name (in nested
    dicts and lists too, unless ``recursive`` is False); other keys and all values are left
    as they are.  A record holding a former name and its one name both keeps the latter."""
    if isinstance(record, dict):
        out = {}
        for key, value in record.items():
            new = FORMER_NAMES.get(key, key) if isinstance(key, str) else key
            value = current_names(value) if recursive else value
            if new != key and new in record:
                continue
            out[new] = value
        return out
    if recursive and isinstance(record, list):
        return [current_names(v) for v in record]
    return record


def current_metadata(metadata: dict) -> dict:
    """Packing metadata with the measured quantities that the MD protocols record in it
    (``made_by`` quasistatic.md...) under their one names; any other metadata unchanged."""
    if str(metadata.get("made_by", "")).startswith("quasistatic.md"):
        return current_names(metadata, recursive=False)
    return metadata
