"""Extended XYZ (as read and written by OVITO and ASE) ↔ Packing.

Each frame: a line with the grain count N; a comment line of ``key=value`` pairs with
``Lattice="ax ay az bx by bz cx cy cz"`` (the cell vectors a, b, c) and
``Properties=species:S:1:pos:R:3:radius:R:1`` (name:type:columns, any order, other
properties allowed; ``diameter`` is accepted for ``radius``); optional ``Origin="ox oy oz"``
and ``pbc="T T T"`` (any F is an error: the analysis needs a periodic cell); then N rows.
Several frames: ``frame=`` (default last).  ``units``: length unit (m by default).
"""

from __future__ import annotations

import shlex

import numpy as np

from quasistatic.errors import InputError
from quasistatic.packing import Packing

from ._common import TextFile, build_packing, make_material, source_metadata, text_resolution, warn_coarse_positions
from .units import get_units


def _frames(tf: TextFile) -> list[int]:
    """0-based start lines of the frames, following the counts."""
    starts = []
    k = 0
    while k < len(tf):
        if not tf.lines[k].strip():
            k += 1
            continue
        if starts and not tf.lines[k].strip().lstrip("+-").isdigit():
            prev = starts[-1]
            raise tf.error(k + 1, f"expected the grain count of a next frame, found {tf.lines[k][:60]!r}: more rows "
                                  f"than the {tf.lines[prev].split()[0]} announced at line {prev + 1}?")
        n = tf.number(k, "number of grains", int)
        if n <= 0:
            raise tf.error(k + 1, f"number of grains must be positive, got {n}")
        starts.append(k)
        k += n + 2
        if k > len(tf):
            raise tf.error(len(tf) + 1, f"unexpected end of file: the frame at line {starts[-1] + 1} announces "
                                        f"{n} grains (file truncated?)")
    if not starts:
        raise tf.error(None, "empty file")
    return starts


def _info(tf: TextFile, k: int) -> dict:
    try:
        items = shlex.split(tf.lines[k], posix=True)
    except ValueError as exc:
        raise tf.error(k + 1, f"comment line: {exc}") from None
    info = {}
    for it in items:
        key, eq, val = it.partition("=")
        key = key.strip().lower() if eq else it.lower()
        if key in info:
            raise tf.error(k + 1, f"comment line: key {key!r} given twice")
        info[key] = val if eq else "T"
    return info


def _properties(tf: TextFile, k: int, text: str):
    toks = text.split(":")
    if len(toks) % 3:
        raise tf.error(k + 1, f"Properties={text!r}: expected name:type:count triples")
    props, col = {}, 0
    for a in range(0, len(toks), 3):
        name, typ, cnt = toks[a].lower(), toks[a + 1].upper(), toks[a + 2]
        if name in props:
            raise tf.error(k + 1, f"Properties: {name!r} given twice")
        if typ not in ("S", "R", "I", "L") or not cnt.isdigit() or int(cnt) < 1:
            raise tf.error(k + 1, f"Properties: bad entry {':'.join(toks[a:a + 3])!r}")
        props[name] = (col, int(cnt), typ)
        col += int(cnt)
    return props, col


def read(path, *, frame=None, units=None, law=None, density=None) -> Packing:
    """Packing from frame ``frame`` (default last) of an extended XYZ file."""
    tf = TextFile(path)
    u = get_units(units)
    starts = _frames(tf)
    kf = -1 if frame is None else int(frame)
    if not -len(starts) <= kf < len(starts):
        raise InputError(f"{tf.path}: frame {frame} out of range: the file has {len(starts)} frame(s)")
    kf %= len(starts)
    s0 = starts[kf]
    n = tf.number(s0, "number of grains", int)
    info = _info(tf, s0 + 1)
    if "lattice" not in info:
        raise tf.error(s0 + 2, "no Lattice=\"ax ay az bx by bz cx cy cz\": the cell is needed")
    try:
        lat = np.array([float(v) for v in info["lattice"].split()])
    except ValueError:
        raise tf.error(s0 + 2, f"Lattice={info['lattice']!r}: not 9 numbers") from None
    if lat.size != 9 or not np.all(np.isfinite(lat)):
        raise tf.error(s0 + 2, f"Lattice: expected 9 finite numbers, got {info['lattice']!r}")
    pbc = info.get("pbc", "T T T").split()
    if len(pbc) != 3 or any(p.upper() not in ("T", "F", "1", "0", "TRUE", "FALSE") for p in pbc):
        raise tf.error(s0 + 2, f"pbc={info.get('pbc')!r}: expected three T/F")
    if any(p.upper() in ("F", "0", "FALSE") for p in pbc):
        raise tf.error(s0 + 2, f"pbc=\"{info['pbc']}\": not periodic; the static analysis needs a periodic cell")
    origin = np.zeros(3)
    if "origin" in info:
        try:
            origin = np.array([float(v) for v in info["origin"].split()])
        except ValueError:
            origin = np.zeros(0)
        if origin.size != 3 or not np.all(np.isfinite(origin)):
            raise tf.error(s0 + 2, f"Origin={info['origin']!r}: expected 3 numbers")
    props, ncols = _properties(tf, s0 + 1, info.get("properties", "species:S:1:pos:R:3"))
    if "pos" not in props or props["pos"][1] != 3:
        raise tf.error(s0 + 2, "Properties: no pos:R:3")
    rkey = "radius" if "radius" in props else ("diameter" if "diameter" in props else None)
    if rkey is None or props[rkey][1] != 1:
        raise tf.error(s0 + 2, "Properties: no radius:R:1 (or diameter:R:1) column")
    tok = tf.table(s0 + 2, n, ncols, "grains")
    tf.check_last_field(range(s0 + 2, s0 + 2 + n))
    pc, rc = props["pos"][0], props[rkey][0]
    vals = tf.floats(tok[:, [pc, pc + 1, pc + 2, rc]], s0 + 2, ["x", "y", "z", rkey])
    pos = (vals[:, :3] - origin) * u.length
    radii = vals[:, 3] * u.length * (0.5 if rkey == "diameter" else 1.0)
    if rkey == "radius" and "diameter" in props and props["diameter"][1] == 1:  # both: they must agree
        d = tf.floats(tok[:, [props["diameter"][0]]], s0 + 2, ["diameter"])[:, 0]
        off = ~(np.abs(d - 2 * vals[:, 3]) <= 1e-12 * np.abs(d))
        if off.any():
            r = int(np.argmax(off))
            raise tf.error(s0 + 3 + r, f"properties radius and diameter disagree ({float(vals[r, 3])!r} and {float(d[r])!r})")
    meta = {"source": source_metadata(tf, "xyz", u, frame=kf)}
    try:
        material = make_material(law, density)
    except InputError as exc:
        raise tf.error(None, str(exc)) from None
    packing = build_packing(tf, pos, radii, lat.reshape(3, 3).T * u.length, rows=np.arange(s0 + 3, s0 + 3 + n),
                            box_line=s0 + 2, material=material, metadata=meta)
    warn_coarse_positions(tf, packing, text_resolution(tok[:, pc:pc + 3]) * u.length)
    return packing


def write(path, packing: Packing, *, species: str = "X") -> None:
    """Write ``packing`` as one extended-XYZ frame (SI, full precision), readable by OVITO and
    ASE: :func:`loaders.export.write_extxyz` without the grain properties (``quasistatic
    convert -o OUT.xyz`` adds them)."""
    from .export import write_extxyz
    write_extxyz(path, packing, species=species, properties=False)


def sniff(head: str) -> bool:
    lines = head.splitlines()
    return len(lines) >= 2 and lines[0].strip().isdigit() and "lattice=" in lines[1].lower()
