"""YADE text exports: spheres with the periodic cell, and interactions with their forces.

Spheres — the layout of ``yade.export.textExt`` (first line ``#format <name>``, with name
``x_y_z_r``, ``x_y_z_r_matId`` or ``id_x_y_z_r_matId``, tab- or space-separated rows), with
the cell in a comment line::

    #format id_x_y_z_r_matId
    # hSize h11 h12 h13 h21 h22 h23 h31 h32 h33     (O.cell.hSize row by row; columns = cell vectors)
    # density 2500                                   (optional, kg/m3)
    0	0.0012	0.0031	0.0007	0.0005	0

``textExt`` itself prints 6 digits and no cell; tests/data/make_yade.py writes the same
layout at full precision with the cell (``box=`` gives the cell for files without one).
Without an id column the bodies are numbered 0, 1, ... in file order.  YADE keeps
unwrapped positions in periodic cells: give ``unwrapped=True`` for raw ``state.pos``.

Interactions — one real interaction per row (layout of make_yade.py)::

    #format yade_interactions id1_id2_nx_ny_nz_fn_fsx_fsy_fsz
    3	17	nx	ny	nz	fn	fsx	fsy	fsz

``n`` = ``i.geom.normal`` (from id1 towards id2), ``fn`` = ``i.phys.normalForce · n``
(repulsive positive), ``fs`` = ``i.phys.shearForce``: in YADE the force on id2 is
``normalForce + shearForce``, i.e. by id1 on id2, the package's convention.  The contact
image is found from the geometry (and checked against ``n``).
"""

from __future__ import annotations

import re

import numpy as np

from quasistatic.errors import InputError
from quasistatic.packing import ContactForces, Packing

from ._common import (
    TextFile,
    atom_index,
    box_option,
    build_packing,
    check_coverage,
    check_unique_ids,
    check_unique_pairs,
    file_units,
    finite_rows,
    make_material,
    source_metadata,
    source_of,
    text_resolution,
    warn_coarse_positions,
)

SPHERE_FORMATS = {"x_y_z_r": ["x", "y", "z", "r"], "x_y_z_r_matid": ["x", "y", "z", "r", "matId"],
                  "id_x_y_z_r_matid": ["id", "x", "y", "z", "r", "matId"], "id_x_y_z_r": ["id", "x", "y", "z", "r"]}
INTERACTION_FORMAT = "yade_interactions"
INTERACTION_COLUMNS = ["id1", "id2", "nx", "ny", "nz", "fn", "fsx", "fsy", "fsz"]


def _scan(tf: TextFile):
    """(format name, {comment key: (text, line)}, 0-based data line indices)."""
    fmt = None
    keys = {}
    data = []
    for k, ln in enumerate(tf.lines):
        s = ln.strip()
        if not s:
            continue
        if s.startswith("#"):
            m = re.match(r"^#\s*format\s+(\S+)(?:\s+(\S+))?", s)
            if m and fmt is None and not data:
                fmt = (m.group(1).lower(), (m.group(2) or "").lower())
                continue
            m = re.match(r"^#\s*(hsize|density|units|yade)\b[:=]?\s*(.*)$", s, re.I)
            if m:
                key = m.group(1).lower()
                if key in keys:  # two cells (or densities): which one is meant?
                    raise tf.error(k + 1, f"'# {m.group(1)}' given twice (lines {keys[key][1] + 1} and {k + 1})")
                keys[key] = (m.group(2), k)
            continue
        data.append(k)
    if fmt is None:
        raise tf.error(1, "not a YADE export: no '#format ...' first line")
    return fmt, keys, data


def _integers(tf: TextFile, values: np.ndarray, rows: np.ndarray, name: str) -> np.ndarray:
    """int64 ids from float ``values`` of the rows at 1-based lines ``rows`` (not consecutive:
    comment lines may sit between them)."""
    bad = (values != np.round(values)) | (np.abs(values) > 2.0**53)
    if bad.any():
        r = int(np.argmax(bad))
        raise tf.error(int(rows[r]), f"column {name}: {float(values[r])!r} is not an integer")
    return values.astype(np.int64)


def _rows(tf: TextFile, data: list[int], names: list[str]) -> np.ndarray:
    toks = []
    for k in data:
        row = tf.lines[k].split()
        if len(row) != len(names):
            raise tf.error(k + 1, f"expected {len(names)} columns ({' '.join(names)}), found {len(row)}")
        toks.append(row)
    if not toks:
        raise tf.error(None, "no data rows")
    tf.check_last_field(data)
    tok = np.array(toks, dtype=str)
    try:
        vals = tok.astype(float)
        ok = np.all(np.isfinite(vals))
    except ValueError:
        ok = False
    if not ok:
        vals = np.array([[tf.parse(tok[r, c], k, f"column {name}") for c, name in enumerate(names)]
                         for r, k in enumerate(data)])
    return vals


def read(path, *, box=None, units=None, law=None, density=None, unwrapped=False) -> Packing:
    """Packing from a YADE spheres export (see the module docstring)."""
    tf = TextFile(path)
    (fmt, _), keys, data = _scan(tf)
    if fmt == INTERACTION_FORMAT:
        raise tf.error(1, "this is a YADE interactions file: read it with the spheres file (forces=...)")
    if fmt not in SPHERE_FORMATS:
        raise tf.error(1, f"YADE format {fmt!r} not supported; known: {', '.join(SPHERE_FORMATS)}")
    names = SPHERE_FORMATS[fmt]
    u = file_units(tf, keys["units"][0].strip() or None if "units" in keys else None,
                   keys["units"][1] + 1 if "units" in keys else None, units)
    h = box_line = None
    if "hsize" in keys:
        text, k = keys["hsize"]
        vals = [tf.parse(t, k, "hSize") for t in text.replace(",", " ").split()]
        if len(vals) != 9:
            raise tf.error(k + 1, f"hSize: expected 9 numbers, found {len(vals)}")
        h, box_line = np.array(vals).reshape(3, 3), k + 1
    h, box_line = box_option(tf, box, h, box_line)
    if h is None:
        raise tf.error(None, "no periodic cell: add '# hSize h11 ... h33' (O.cell.hSize) or give box=...")
    vals = _rows(tf, data, names)
    col = {n: vals[:, c] for c, n in enumerate(names)}
    rows = np.array(data) + 1
    ids = _integers(tf, col["id"], rows, "id") if "id" in col else np.arange(len(data), dtype=np.int64)
    if "id" in col:
        check_unique_ids(tf, ids, what="body id", rows=rows, minimum=0)
        order = np.argsort(ids, kind="stable")
    else:
        order = np.arange(len(ids))
    if "matId" in col and len(np.unique(col["matId"])) > 1:  # one material per packing, as for LAMMPS densities
        r = int(np.argmax(col["matId"] != col["matId"][0]))
        raise tf.error(int(rows[r]), f"matId {col['matId'][r]:g} differs from the {col['matId'][0]:g} of line {rows[0]}: "
                                     "a packing has one material")
    file_density = None
    if "density" in keys:
        file_density = tf.parse(keys["density"][0].split()[0] if keys["density"][0].split() else "",
                                keys["density"][1], "density") * u.density
        if not file_density > 0:
            raise tf.error(keys["density"][1] + 1, "density must be positive")
    pos = np.column_stack([col["x"], col["y"], col["z"]])[order] * u.length
    radii = col["r"][order] * u.length
    meta = {"source": source_metadata(tf, "yade", u, ids=[int(v) for v in ids[order]],
                                      program=keys["yade"][0].strip() if "yade" in keys else None)}
    try:
        material = make_material(law, density, file_density)
    except InputError as exc:
        raise tf.error(None, str(exc)) from None
    packing = build_packing(tf, pos, radii, h * u.length, rows=rows[order], box_line=box_line, unwrapped=unwrapped,
                            material=material, metadata=meta)
    xyz = [names.index(c) for c in ("x", "y", "z")]
    warn_coarse_positions(tf, packing, text_resolution([tf.lines[k].split()[c] for k in data[:1000] for c in xyz])
                          * u.length)
    return packing


def read_forces(path, packing: Packing, *, units=None) -> ContactForces:
    """Contact forces of ``packing`` from a YADE interactions export (module docstring)."""
    tf = TextFile(path)
    (fmt, layout), keys, data = _scan(tf)
    if fmt != INTERACTION_FORMAT:
        raise tf.error(1, f"not a YADE interactions file (format {fmt!r}, expected {INTERACTION_FORMAT!r})")
    if layout and layout != "_".join(INTERACTION_COLUMNS).lower():  # another column order would be misread
        raise tf.error(1, f"interactions layout {layout!r} not supported; expected {'_'.join(INTERACTION_COLUMNS)}")
    if units is None and "units" not in keys:
        units = source_of(packing).get("units")
    u = file_units(tf, keys["units"][0].strip() or None if "units" in keys else None,
                   keys["units"][1] + 1 if "units" in keys else None, units)
    if "hsize" in keys:
        text, k = keys["hsize"]
        vals = [tf.parse(t, k, "hSize") for t in text.replace(",", " ").split()]
        if len(vals) != 9:
            raise tf.error(k + 1, f"hSize: expected 9 numbers, found {len(vals)}")
        h = np.array(vals).reshape(3, 3) * u.length
        if not np.allclose(h, packing.box.matrix, rtol=1e-9, atol=1e-12 * np.abs(h).max()):
            raise tf.error(k + 1, "the cell differs from the packing's: interactions of another state or file")
    if not data:
        cf = ContactForces(np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)))
        check_coverage(tf, packing, cf)
        return cf
    vals = _rows(tf, data, INTERACTION_COLUMNS)
    rows = np.array(data) + 1
    id1 = _integers(tf, vals[:, 0], rows, "id1")
    id2 = _integers(tf, vals[:, 1], rows, "id2")
    i = atom_index(tf, packing, id1, rows)
    j = atom_index(tf, packing, id2, rows)
    same = i == j
    if same.any():
        raise tf.error(int(rows[np.argmax(same)]), f"body {int(id1[np.argmax(same)])} paired with itself")
    n = vals[:, 2:5]
    with np.errstate(over="ignore", invalid="ignore"):
        norm = np.linalg.norm(n, axis=1)
    bad = ~(np.abs(norm - 1.0) <= 1e-6)
    if bad.any():
        k = int(np.argmax(bad))
        raise tf.error(int(rows[k]), f"normal is not a unit vector (|n| = {norm[k]:.6g})")
    n = n / norm[:, None]
    rad = packing.radii
    dr = packing.positions[j] - packing.positions[i]
    guess = n * (rad[i] + rad[j])[:, None]
    image = np.round(packing.box.fractional(guess - dr)).astype(np.int64)
    branch = dr + packing.box.cartesian(image.astype(float))
    dist = np.linalg.norm(branch, axis=1)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        cos = np.einsum("ij,ij->i", branch, n) / dist
    off = ~((cos >= 1 - 1e-6) & (dist <= (1 + 1e-3) * (rad[i] + rad[j])))
    if off.any():
        k = int(np.argmax(off))
        raise tf.error(int(rows[k]), f"bodies {int(id1[k])} and {int(id2[k])} are not in contact along the given "
                                     "normal in the packing: interactions of another state or file?")
    fn = vals[:, 5] * u.force
    ft = vals[:, 6:9] * u.force
    with np.errstate(over="ignore", invalid="ignore"):
        ft = ft - np.einsum("ij,ij->i", ft, branch / dist[:, None])[:, None] * branch / dist[:, None]
    finite_rows(tf, np.column_stack([fn, ft]), rows, "forces")
    check_unique_pairs(tf, i, j, image, id1, id2, rows)
    cf = ContactForces(i, j, image, fn, ft)
    check_coverage(tf, packing, cf)
    return cf


def sniff(head: str) -> bool:
    first = head.lstrip().split("\n", 1)[0].lower()
    return first.startswith("#format") and any(f in first for f in (*SPHERE_FORMATS, INTERACTION_FORMAT))


def sniff_interactions(head: str) -> bool:
    return head.lstrip().lower().startswith(f"#format {INTERACTION_FORMAT}")
