"""Loaders on bad input: a FileFormatError naming the file and the right line, never a crash."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import loaders
import quasistatic as q
from quasistatic.errors import FileFormatError, InputError

DATA = Path(__file__).parent / "data"


def small_packing(tilt=False):
    rng = np.random.default_rng(5)
    h = np.diag([1e-2, 1e-2, 1e-2])
    if tilt:
        h[0, 1] = 1e-3
    box = q.Box(h)
    return q.Packing(box.cartesian(rng.random((6, 3))), np.full(6, 5e-4), box)


def lines_of(fmt, tmp_path, tilt=False):
    path = tmp_path / f"ok.{ {'lammps_dump': 'dump', 'lammps_data': 'data', 'xyz': 'xyz', 'plain': 'txt'}[fmt] }"
    loaders.write(path, small_packing(tilt), format=fmt)
    lines = path.read_text().splitlines()
    if fmt == "lammps_dump":
        lines = lines[:2] + ["ITEM: UNITS", "si"] + lines[2:]
        path.write_text("\n".join(lines) + "\n")
    return lines


def expect_error(path, line, *fragments, fmt=None, **options):
    """Reading ``path`` raises FileFormatError naming it and ``line`` (None: no line)."""
    with pytest.raises(FileFormatError) as info:
        loaders.read(path, format=fmt, **options)
    msg = str(info.value)
    assert msg.startswith(str(path)), msg
    if line is not None:
        assert re.search(rf"\bline {line}\b", msg), msg
    for frag in fragments:
        assert frag.lower() in msg.lower(), msg
    return msg


def write(tmp_path, name, lines):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


# --------------------------------------------------------------------- LAMMPS dump ---
# layout written by loaders.lammps_dump.write: 1 TIMESTEP, 2 step, 3 UNITS, 4 si, 5 NUMBER, 6 count,
# 7 BOX BOUNDS, 8-10 bounds, 11 ATOMS header, 12.. rows (id type radius x y z); the writer gives no
# UNITS item (LAMMPS's read_dump refuses it), lines_of() puts one in to keep these line numbers
# and to exercise the reader's handling of it
def test_dump_truncated(tmp_path):
    ln = lines_of("lammps_dump", tmp_path)
    expect_error(write(tmp_path, "t.dump", ln[:-2]), 16, "end of file", "truncated")
    expect_error(write(tmp_path, "t2.dump", ln[:8]), 9, "end of file", "box bounds")


def test_dump_counts_disagree(tmp_path):
    ln = lines_of("lammps_dump", tmp_path)
    more = ln[:5] + ["7"] + ln[6:]
    expect_error(write(tmp_path, "a.dump", more), 18, "end of file")
    fewer = ln[:5] + ["5"] + ln[6:]
    expect_error(write(tmp_path, "b.dump", fewer), 17, "more atom rows")
    dup = ln + [ln[-1]]
    expect_error(write(tmp_path, "c.dump", dup), 18, "more atom rows")


def test_dump_missing_columns(tmp_path):
    ln = lines_of("lammps_dump", tmp_path)
    no_r = ln[:10] + ["ITEM: ATOMS id type x y z"] + [" ".join(r.split()[:2] + r.split()[3:]) for r in ln[11:]]
    expect_error(write(tmp_path, "a.dump", no_r), None, "radius")
    assert loaders.read(tmp_path / "a.dump", radius=5e-4).n == 6  # the radius option fills it
    no_z = ln[:10] + ["ITEM: ATOMS id type radius x y"] + [" ".join(r.split()[:5]) for r in ln[11:]]
    expect_error(write(tmp_path, "b.dump", no_z), 11, "position columns")
    short = ln[:13] + [" ".join(ln[13].split()[:5])] + ln[14:]
    expect_error(write(tmp_path, "c.dump", short), 14, "expected 6 columns, found 5")


@pytest.mark.parametrize("token", ["nan", "NaN", "inf", "-inf", "1e999", "abc", "0x10"])
def test_dump_bad_numbers(tmp_path, token):
    ln = lines_of("lammps_dump", tmp_path)
    r = ln[14].split()
    r[4] = token
    bad = ln[:14] + [" ".join(r)] + ln[15:]
    expect_error(write(tmp_path, "a.dump", bad), 15, "column y")


@pytest.mark.parametrize("radius", ["0", "-5e-4"])
def test_dump_zero_or_negative_radius(tmp_path, radius):
    ln = lines_of("lammps_dump", tmp_path)
    r = ln[12].split()
    r[2] = radius
    expect_error(write(tmp_path, "a.dump", ln[:12] + [" ".join(r)] + ln[13:]), 13, "radius must be positive")


def test_dump_atom_far_outside_the_box(tmp_path):
    ln = lines_of("lammps_dump", tmp_path)
    r = ln[15].split()
    r[3] = "0.035"  # box side 0.01: 3.5 cells away
    msg = expect_error(write(tmp_path, "a.dump", ln[:15] + [" ".join(r)] + ln[16:]), 16, "outside the box")
    assert "line 7" in msg  # and it names the box line
    r[3] = "0.012"  # within one cell: wrapped, fine
    p = loaders.read(write(tmp_path, "b.dump", ln[:15] + [" ".join(r)] + ln[16:]))
    assert p.positions[4, 0] == pytest.approx(0.002)  # line 16 is id 5


@pytest.mark.parametrize("flags, axis", [("ff pp pp", "x"), ("pp fs pp", "y"), ("pp pp mm", "z"), ("pp pp ss", "z")])
def test_dump_non_periodic_box(tmp_path, flags, axis):
    ln = lines_of("lammps_dump", tmp_path)
    ln[6] = f"ITEM: BOX BOUNDS {flags}"
    expect_error(write(tmp_path, "a.dump", ln), 7, "periodic", f"along {axis}")


def test_dump_inverted_box_and_duplicate_ids(tmp_path):
    ln = lines_of("lammps_dump", tmp_path)
    bad = ln[:8] + ["0.01 0"] + ln[9:]
    expect_error(write(tmp_path, "a.dump", bad), 9, "must exceed")
    r = ln[13].split()
    r[0] = "1"
    expect_error(write(tmp_path, "b.dump", ln[:13] + [" ".join(r)] + ln[14:]), 14, "appears twice", "lines 12 and 14")


def test_dump_triclinic_header(tmp_path):
    ln = lines_of("lammps_dump", tmp_path, tilt=True)
    assert ln[6] == "ITEM: BOX BOUNDS xy xz yz pp pp pp"
    bad = ln[:7] + [" ".join(ln[7].split()[:2])] + ln[8:]
    expect_error(write(tmp_path, "a.dump", bad), 8, "expected 3 number")


def test_dump_local_given_as_atoms(tmp_path):
    with pytest.raises(FileFormatError, match="local dump"):
        loaders.read(DATA / "hm.local", format="lammps_dump")


# --------------------------------------------------------------------- LAMMPS data ---
# layout: 1 title, 2 blank, 3 atoms, 4 types, 5 blank, 6-8 lo hi, 9 blank, 10 Atoms, 11 blank, 12.. rows
def test_data_counts_disagree(tmp_path):
    ln = lines_of("lammps_data", tmp_path)
    expect_error(write(tmp_path, "a.data", ln[:-1]), 17, "5 rows", "6 atoms")
    expect_error(write(tmp_path, "b.data", ln + [ln[-1]]), 18, "7 rows")


def test_data_bad_rows(tmp_path):
    ln = lines_of("lammps_data", tmp_path)
    r = ln[13].split()
    expect_error(write(tmp_path, "a.data", ln[:13] + [" ".join(r[:6])] + ln[14:]), 14, "expected 7 columns")
    r2 = list(r)
    r2[2] = "-0.001"
    expect_error(write(tmp_path, "b.data", ln[:13] + [" ".join(r2)] + ln[14:]), 14, "radius must be positive")
    r3 = list(r)
    r3[6] = "nan"
    expect_error(write(tmp_path, "c.data", ln[:13] + [" ".join(r3)] + ln[14:]), 14, "non-finite")
    r4 = list(r)
    r4[4] = "5"  # 500 cells away
    expect_error(write(tmp_path, "d.data", ln[:13] + [" ".join(r4)] + ln[14:]), 14, "outside the box")


def test_data_header_problems(tmp_path):
    ln = lines_of("lammps_data", tmp_path)
    expect_error(write(tmp_path, "a.data", ln[:6] + ln[7:]), 9, "ylo yhi")
    expect_error(write(tmp_path, "b.data", ln[:9] + ["Atoms # atomic"] + ln[10:]), 10, "atom style 'atomic'")
    expect_error(write(tmp_path, "c.data", ln[:5] + ["0.01 0 xlo xhi"] + ln[6:]), 6, "hi must exceed lo")
    expect_error(write(tmp_path, "d.data", ln[:9]), None, "no Atoms section")


# --------------------------------------------------------------------- XYZ -----------
def test_xyz_problems(tmp_path):
    ln = lines_of("xyz", tmp_path)
    expect_error(write(tmp_path, "a.xyz", ln[:-1]), 8, "end of file")
    expect_error(write(tmp_path, "b.xyz", [ln[0], ln[1].replace('pbc="T T T"', 'pbc="T T F"')] + ln[2:]), 2, "periodic")
    expect_error(write(tmp_path, "c.xyz", [ln[0], ln[1].split(" Origin")[0].replace("Lattice", "Lattize") +
                                           ' Properties=species:S:1:pos:R:3:radius:R:1'] + ln[2:]), 2, "Lattice")
    expect_error(write(tmp_path, "d.xyz", [ln[0], ln[1].replace("radius:R:1", "mass:R:1")] + ln[2:]), 2, "radius")
    expect_error(write(tmp_path, "e.xyz", ["six"] + ln[1:]), 1, "number of grains")
    expect_error(write(tmp_path, "f.xyz", [ln[0], ln[1].replace('Lattice="', 'Lattice="1 ')] + ln[2:]), 2, "9 finite")


# --------------------------------------------------------------------- plain ---------
def test_plain_problems(tmp_path):
    ln = lines_of("plain", tmp_path)
    expect_error(write(tmp_path, "a.txt", ln[1:]), None, "no cell")
    expect_error(write(tmp_path, "b.txt", ln[:3] + ["1 2 3"] + ln[4:]), 4, "expected 4 columns")
    expect_error(write(tmp_path, "c.txt", ln[:3] + ["0.001 0.002 nan 0.0005"] + ln[4:]), 4, "non-finite")
    expect_error(write(tmp_path, "d.txt", ["# box 0.01 0.01"] + ln[1:]), 1, "1, 3 or 9 numbers")
    expect_error(write(tmp_path, "e.txt", ["# box 0.01 0.01 -0.01"] + ln[1:]), 1, "positive")
    expect_error(write(tmp_path, "f.txt", ["# box 0.0001 0.01 0.01"] + ln[1:]), 3, "outside the box")


# --------------------------------------------------------------------- binary --------
@pytest.mark.parametrize("fmt", ["lammps_dump", "lammps_data", "xyz", "plain", "yade"])
def test_binary_garbage(tmp_path, fmt):
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, 4000, dtype=np.uint8)
    noise[noise == 10] = 0  # no newlines: the garbage is all on line 3
    path = tmp_path / "garbage.bin"
    path.write_bytes(b"ITEM: TIMESTEP\n1\n" + noise.tobytes())
    expect_error(path, 3, "binary", fmt=fmt)
    path.write_bytes(b"# box 1 1 1\n0 0 0 0.1\n0.5 0.5 0.5 \xff\xfe0.1\n")  # invalid UTF-8, no NUL
    expect_error(path, 3, "binary", fmt=fmt)


def test_binary_hdf5_that_is_not_ours(tmp_path):
    import h5py
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f["x"] = [1, 2, 3]
    with pytest.raises(FileFormatError, match="not a quasistatic file"):
        loaders.read(path)


def test_empty_and_missing_files(tmp_path):
    (tmp_path / "empty.dump").write_text("")
    for fmt in ("lammps_dump", "lammps_data", "xyz", "plain", "yade"):
        with pytest.raises(FileFormatError, match="empty.dump"):
            loaders.read(tmp_path / "empty.dump", format=fmt)
    with pytest.raises(FileFormatError, match="no such file"):
        loaders.read(tmp_path / "missing.dump")
    with pytest.raises(InputError, match="unknown"):
        loaders.read(DATA / "hm.dump", format="pdb")


# --------------------------------------------------------------------- force files ---
def test_local_dump_problems(tmp_path):
    p = loaders.read(DATA / "hm.dump")
    ln = (DATA / "hm.local").read_text().splitlines()
    r = ln[12].split()
    r[0] = "9999"
    expect_error_forces(write(tmp_path, "a.local", ln[:12] + [" ".join(r)] + ln[13:]), p, 13, "not a grain")
    r = ln[12].split()
    r[1] = ln[12].split()[0]
    expect_error_forces(write(tmp_path, "b.local", ln[:12] + [" ".join(r)] + ln[13:]), p, 13, "itself")
    expect_error_forces(write(tmp_path, "c0.local", ln[:10] + [ln[9]] + ln[10:]), p, len(ln) + 1, "more rows")
    bumped = ln[:3] + [str(int(ln[3]) + 1)] + ln[4:10] + [ln[9]] + ln[10:]
    expect_error_forces(write(tmp_path, "c.local", bumped), p, 11, "listed twice")
    r = ln[10].split()
    r[6] = str(float(r[6]) + 1e-4)  # separation off by 0.1 d
    expect_error_forces(write(tmp_path, "d.local", ln[:10] + [" ".join(r)] + ln[11:]), p, 11, "disagrees")
    expect_error_forces(write(tmp_path, "e.local", ln[:-3]), p, len(ln) - 2, "end of file")
    expect_error_forces(write(tmp_path, "f.local", ln[:8] + ["ITEM: ENTRIES a b c"] + ln[9:]), p, 9, "cannot tell")


def expect_error_forces(path, packing, line, fragment):
    with pytest.raises(FileFormatError) as info:
        loaders.read_forces(path, packing, format="lammps_local")
    msg = str(info.value)
    assert msg.startswith(str(path)) and re.search(rf"\bline {line}\b", msg) and fragment in msg, msg


def test_yade_interactions_problems(tmp_path):
    p = loaders.read(DATA / "yade_spheres.txt")
    ln = (DATA / "yade_interactions.txt").read_text().splitlines()
    k = next(a for a, s in enumerate(ln) if not s.startswith("#"))
    r = ln[k].split()
    r[2] = "2.0"
    with pytest.raises(FileFormatError, match=rf"line {k + 1}: normal is not a unit vector"):
        loaders.read_forces(write(tmp_path, "a.txt", ln[:k] + ["\t".join(r)] + ln[k + 1:]), p)
    r = ln[k].split()
    r[2:5] = [str(-float(v)) for v in r[2:5]]
    with pytest.raises(FileFormatError, match=rf"line {k + 1}: .*not in contact"):
        loaders.read_forces(write(tmp_path, "b.txt", ln[:k] + ["\t".join(r)] + ln[k + 1:]), p)
    with pytest.raises(FileFormatError, match="YADE interactions"):
        loaders.read(DATA / "yade_interactions.txt", format="yade")


# --------------------------------------------------------------------- YADE spheres --
def test_yade_spheres_problems(tmp_path):
    ln = (DATA / "yade_spheres.txt").read_text().splitlines()
    no_cell = [s for s in ln if not s.startswith("# hSize")]
    expect_error(write(tmp_path, "a.txt", no_cell), None, "no periodic cell", fmt="yade")
    p = loaders.read(write(tmp_path, "b.txt", no_cell), format="yade", box=loaders.read(DATA / "yade_spheres.txt").box)
    assert p.n == 150
    k = next(a for a, s in enumerate(ln) if not s.startswith("#"))
    expect_error(write(tmp_path, "c.txt", ln[:k] + ["\t".join(ln[k].split()[:4])] + ln[k + 1:]), k + 1,
                 "expected 6 columns", fmt="yade")
    expect_error(write(tmp_path, "d.txt", ln[:k + 1] + [ln[k]] + ln[k + 1:]), k + 2, "appears twice", fmt="yade")
    expect_error(write(tmp_path, "e.txt", ["#format x_y_z_w"] + ln[1:]), 1, "not supported", fmt="yade")


def test_general_triclinic_dump_box(tmp_path):
    """'ITEM: BOX BOUNDS abc origin pp pp pp' (LAMMPS 2023+): rows a, b, c with the origin."""
    ln = lines_of("lammps_dump", tmp_path, tilt=True)
    ref = loaders.read(tmp_path / "ok.dump")
    h = ref.box.matrix
    origin = [1e-3, -2e-3, 5e-4]
    rows = [" ".join(repr(float(v)) for v in (*h[:, k], origin[k])) for k in range(3)]
    shifted = []
    for r in ln[11:]:
        t = r.split()
        shifted.append(" ".join(t[:3] + [repr(float(t[3 + a]) + origin[a]) for a in range(3)]))
    path = write(tmp_path, "abc.dump", ln[:6] + ["ITEM: BOX BOUNDS abc origin pp pp pp"] + rows + [ln[10]] + shifted)
    p = loaders.read(path)
    np.testing.assert_allclose(p.box.matrix, h, rtol=0, atol=1e-18)
    np.testing.assert_allclose(p.positions, ref.positions, rtol=0, atol=1e-15)
