"""LAMMPS / LIGGGHTS ``dump local`` files of pair quantities → ContactForces of a packing.

Each row is one pair (atom ids ``id1``, ``id2``).  What each column means is given by the
``columns`` option, a comma-separated list of roles, one per column (``skip`` for unused):

==========  ======================================================================
id1, id2    atom ids of the pair (LAMMPS ``compute property/local patom1 patom2``)
fn          normal force magnitude, repulsive positive (``compute pair/local force``)
fx fy fz    force on atom 1 due to atom 2, total or normal part only
ftx fty ftz tangential force on atom 1 due to atom 2 (``pair/local p1 p2 p3`` of
            ``pair_style granular``)
dx dy dz    x1 − x2, the separation (``pair/local p10 p11 p12`` of ``pair_style granular``)
==========  ======================================================================

Without ``columns`` the roles are read from the column names: the role names themselves
(LAMMPS ``dump_modify colname``), or compute IDs named after them: ``c_ids[1] c_ids[2]``,
``c_fn``, ``c_f[1..3]``, ``c_ft[1..3]``, ``c_del[1..3]`` (see tests/data/README.md).
``columns`` may also name a preset of :data:`PRESETS` (the usual set-ups, whatever the
compute IDs): ``granular``, ``gran-history``, ``liggghts``.

The normal force is ``fn``, else the normal component of ``f``; the tangential force is
``ft`` projected on the tangent plane, else the tangential part of ``f``; with neither the
normal force is NaN (the law fills it).  The contact image comes from ``dx dy dz`` when
given, else from the minimum image of the two grains.  Forces are returned in the
package's convention (by i on j, i.e. minus the force on atom 1).
"""

from __future__ import annotations

import numpy as np

from quasistatic.errors import InputError
from quasistatic.packing import ContactForces, Packing

from ._common import TextFile, atom_index, check_coverage, check_unique_pairs, file_units, finite_rows, source_of
from ._lammps import frame_starts, pick_frame, read_frame_header

ROLES = ("id1", "id2", "fn", "fx", "fy", "fz", "ftx", "fty", "ftz", "dx", "dy", "dz")
_ALIASES = {"c_ids[1]": "id1", "c_ids[2]": "id2", "c_fn": "fn", "c_f[1]": "fx", "c_f[2]": "fy", "c_f[3]": "fz",
            "c_ft[1]": "ftx", "c_ft[2]": "fty", "c_ft[3]": "ftz", "c_del[1]": "dx", "c_del[2]": "dy", "c_del[3]": "dz"}
#: Named column layouts of the usual set-ups: preset → {column count: roles}.  A preset
#: fits a dump of one of its column counts; another count is an error naming the line (the
#: counts of different presets differ, so a wrong preset is always caught).
PRESETS = {
    # pair_style granular: property/local patom1 patom2; pair/local [dist] force p1 p2 p3 p10 p11 p12
    # (p1-p3 the tangential force on atom 1, p10-p12 x1 - x2: the pair style's single() quantities)
    "granular": {9: "id1,id2,fn,ftx,fty,ftz,dx,dy,dz",
                 10: "id1,id2,skip,fn,ftx,fty,ftz,dx,dy,dz"},
    # pair_style gran/hooke, gran/hooke/history, gran/hertz/history: patom1 patom2; pair/local
    # [dist] force p1 p2 p3 (p1-p3 the tangential force on atom 1; these styles give no x1 - x2)
    "gran-history": {6: "id1,id2,fn,ftx,fty,ftz",
                     7: "id1,id2,skip,fn,ftx,fty,ftz"},
    # LIGGGHTS compute pair/gran/local id force force_normal force_tangential: id1 id2 and a
    # periodicity flag, then the three forces on atom 1 (total, normal, tangential)
    "liggghts": {12: "id1,id2,skip,fx,fy,fz,skip,skip,skip,ftx,fty,ftz"},
}
#: A pair farther apart than (1 + SEPARATION_TOLERANCE)(R_i + R_j) is not a contact of the packing.
SEPARATION_TOLERANCE = 1e-3


def _roles(tf: TextFile, names: list[str], columns, line: int) -> dict:
    """{role: column index}."""
    if columns is None:
        roles = [n if n in ROLES else _ALIASES.get(n.lower()) for n in names]
    elif isinstance(columns, str) and columns.strip().lower() in PRESETS:
        name = columns.strip().lower()
        layouts = PRESETS[name]
        if len(names) not in layouts:
            counts = " or ".join(str(c) for c in sorted(layouts))
            raise tf.error(line, f"columns={name}: the preset fits {counts} columns, the file has {len(names)} "
                                 f"({' '.join(names)}); see docs/loaders.md or give the roles one per column")
        roles = layouts[len(names)].split(",")
    else:
        roles = [c.strip() for c in columns.split(",")] if isinstance(columns, str) else [str(c) for c in columns]
        if len(roles) != len(names):
            raise InputError(f"columns={columns!r}: {len(roles)} roles for the {len(names)} columns "
                             f"of {tf.path} ({' '.join(names)})")
        for r in roles:
            if r not in ROLES + ("skip", "-"):
                raise InputError(f"columns: unknown role {r!r}; known: {', '.join(ROLES)}, skip; "
                                 f"or a preset: {', '.join(PRESETS)}")
    out = {}
    for k, r in enumerate(roles):
        if r in (None, "skip", "-"):
            continue
        if r in out:
            raise InputError(f"columns: role {r!r} given twice")
        out[r] = k
    for group in (("fx", "fy", "fz"), ("ftx", "fty", "ftz"), ("dx", "dy", "dz")):
        have = [g in out for g in group]
        if any(have) and not all(have):
            raise tf.error(line, f"columns: {'/'.join(group)} must be given together")
    missing = [r for r in ("id1", "id2") if r not in out]
    if missing or not ({"fn", "fx", "ftx"} & set(out)):
        raise tf.error(
            line,
            f"cannot tell what the columns {' '.join(names)} hold: need id1, id2 and fn, fx/fy/fz or ftx/fty/ftz; "
            "name the computes ids, fn, f, ft, del or give columns=id1,id2,fn,... (one role per column)",
        )
    return out


def read_forces(path, packing: Packing, *, columns=None, frame=None, timestep=None, units=None,
                check_step: bool = True, force_on: int = 1) -> ContactForces:
    """Contact forces of ``packing`` from a local dump of the same step.

    Frame: ``frame`` or ``timestep`` if given, else the packing's timestep
    (``metadata["source"]["timestep"]``) if the file has it, else the last.  ``units``:
    default the packing's source units.  With ``check_step``, a step or a cell different
    from the packing's is an error.  ``force_on``: 1 if the force columns (f, ft) are the
    forces on atom 1 due to atom 2 (LAMMPS pair/local), 2 for the opposite convention.
    """
    if force_on not in (1, 2, "1", "2"):
        raise InputError(f"force_on={force_on!r}: expected 1 or 2")
    tf = TextFile(path)
    src = source_of(packing)
    if frame is None and timestep is None and src.get("timestep") is not None and frame_starts(tf):
        steps = [tf.number(s + 1, "timestep", int) for s in frame_starts(tf)]
        if src["timestep"] in steps:
            timestep = src["timestep"]
    _, start = pick_frame(tf, frame, timestep)
    hdr = read_frame_header(tf, start, "ENTRIES")
    u = file_units(tf, hdr.units, hdr.units_line, units if units is not None or hdr.units else src.get("units"))
    if check_step and src.get("timestep") is not None and hdr.timestep != src["timestep"]:
        raise tf.error(start + 2, f"timestep {hdr.timestep} differs from the packing's ({src['timestep']}, "
                                  f"{src.get('file', 'its file')}): forces of another step")
    h = hdr.matrix * u.length
    # to the precision of a 6-digit box (LIGGGHTS prints the cell so)
    if check_step and not np.allclose(h, packing.box.matrix, rtol=0, atol=1e-5 * np.abs(h).max()):
        raise tf.error(hdr.box_line, "the cell differs from the packing's: forces of another step or another file")
    roles = _roles(tf, hdr.columns, columns, hdr.first_row)
    end = hdr.first_row + hdr.count
    if end < len(tf) and tf.lines[end].strip() and not tf.lines[end].startswith("ITEM:"):
        raise tf.error(end + 1, f"more rows than 'NUMBER OF ENTRIES' = {hdr.count}")
    tok = tf.table(hdr.first_row, hdr.count, len(hdr.columns), "entries")
    if end == len(tf):  # the frame ends the file: its last number must not be cut
        tf.require_final_newline("LAMMPS")
    rows = np.arange(hdr.first_row + 1, end + 1)
    sel = sorted(roles, key=roles.get)
    vals = tf.floats(tok[:, [roles[r] for r in sel]], hdr.first_row, sel) if hdr.count else np.zeros((0, len(sel)))
    v = {r: vals[:, k] for k, r in enumerate(sel)}
    id1 = tf.integers(v["id1"], hdr.first_row, "id1")
    id2 = tf.integers(v["id2"], hdr.first_row, "id2")
    i = atom_index(tf, packing, id1, rows)
    j = atom_index(tf, packing, id2, rows)
    same = i == j
    if same.any():
        raise tf.error(int(rows[np.argmax(same)]), f"atom {int(id1[np.argmax(same)])} paired with itself")
    with np.errstate(over="ignore", invalid="ignore"):
        cf = _split(tf, packing, roles, v, id1, id2, i, j, rows, u, -1.0 if int(force_on) == 1 else 1.0)
    fn = cf.normal_force
    if len(fn) and np.isfinite(fn).all() and np.median(fn) < 0:
        raise tf.error(hdr.first_row, "the normal forces come out attractive for most pairs: the force columns "
                                      f"seem to be in the other convention (give force_on={3 - int(force_on)})")
    check_coverage(tf, packing, cf)
    return cf


def _split(tf, packing, roles, v, id1, id2, i, j, rows, u, sign) -> ContactForces:
    """Contact images and the normal / tangential split of the pair forces (see module docstring)."""
    box = packing.box
    pos = packing.positions
    rad = packing.radii
    dr = pos[j] - pos[i]
    if "dx" in roles:
        branch = -np.column_stack([v["dx"], v["dy"], v["dz"]]) * u.length
        big = ~np.all(np.abs(branch) < float(np.abs(box.matrix).max()) * 1e3, axis=1)
        if big.any():
            k = int(np.argmax(big))
            raise tf.error(int(rows[k]), f"separation dx dy dz of atoms {int(id1[k])} and {int(id2[k])} is absurd")
        image = np.round(box.fractional(branch - dr)).astype(np.int64)
        miss = np.linalg.norm(dr + box.cartesian(image.astype(float)) - branch, axis=1)
        bad = miss > SEPARATION_TOLERANCE * (rad[i] + rad[j])
        if bad.any():
            k = int(np.argmax(bad))
            raise tf.error(int(rows[k]), f"separation of atoms {int(id1[k])} and {int(id2[k])} disagrees with the "
                                         f"packing by {miss[k]:.3g} m: forces of another step or file?")
    else:
        image = -np.round(box.fractional(dr)).astype(np.int64)
        branch = dr + box.cartesian(image.astype(float))
    dist = np.linalg.norm(branch, axis=1)
    zero = ~(dist > 0)
    if zero.any():
        k = int(np.argmax(zero))
        raise tf.error(int(rows[k]), f"atoms {int(id1[k])} and {int(id2[k])} coincide: duplicate grains or a corrupt file")
    far = dist > (1.0 + SEPARATION_TOLERANCE) * (rad[i] + rad[j])
    if far.any():
        k = int(np.argmax(far))
        raise tf.error(int(rows[k]), f"atoms {int(id1[k])} and {int(id2[k])} do not touch in the packing "
                                     f"(gap {dist[k] - rad[i[k]] - rad[j[k]]:.3g} m): forces of another step or file?")
    n = branch / dist[:, None]
    nc = len(i)
    # sign: the file's force on atom 1 due to 2 is minus the force by 1 (i) on 2 (j)
    f12 = sign * np.column_stack([v["fx"], v["fy"], v["fz"]]) * u.force if "fx" in roles else None
    if "fn" in roles:
        fn = v["fn"] * u.force
    elif f12 is not None:
        fn = np.einsum("ij,ij->i", f12, n)
    else:
        fn = np.full(nc, np.nan)
    if "ftx" in roles:
        ft = sign * np.column_stack([v["ftx"], v["fty"], v["ftz"]]) * u.force
        ft = ft - np.einsum("ij,ij->i", ft, n)[:, None] * n
    elif f12 is not None:
        ft = f12 - np.einsum("ij,ij->i", f12, n)[:, None] * n
    else:
        ft = np.zeros((nc, 3))
    finite_rows(tf, np.column_stack([fn, ft]), rows, "forces")
    check_unique_pairs(tf, i, j, image, id1, id2, rows)
    return ContactForces(i, j, image, fn, ft)


def sniff(head: str) -> bool:
    lines = head.lstrip().splitlines()
    return bool(lines) and lines[0].startswith("ITEM: TIMESTEP") and "ITEM: ENTRIES" in head
