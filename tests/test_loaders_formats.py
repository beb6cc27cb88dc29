"""Loaders of the formats without compute names or cells of their own: the column presets of
LAMMPS local dumps, headed plain text with ids, HOOMD-blue GSD, LAMMPS binary restarts, and
the warning on coarse positions."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import loaders
from loaders.lammps_local import PRESETS
from quasistatic.cli import main
from quasistatic.errors import FileFormatError, InputError

DATA = Path(__file__).parent / "data"


def _forces_equal(a, b):
    for f in ("i", "j", "image", "normal_force", "tangential_force"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def _local_with_columns(src: Path, dst: Path, keep: list[int], names: list[str]) -> Path:
    """``src`` (a local dump) with only its columns ``keep``, named ``names``."""
    out = []
    lines = src.read_text().splitlines()
    k = 0
    while k < len(lines):
        ln = lines[k]
        out.append(ln if not ln.startswith("ITEM: ENTRIES") else "ITEM: ENTRIES " + " ".join(names))
        if ln.startswith("ITEM: NUMBER OF ENTRIES"):
            n = int(lines[k + 1])
        if ln.startswith("ITEM: ENTRIES"):
            for row in lines[k + 1:k + 1 + n]:
                tok = row.split()
                out.append(" ".join(tok[c] for c in keep))
            k += n
        k += 1
    dst.write_text("\n".join(out) + "\n")
    return dst


# ------------------------------------------------------------------ column presets ---
def test_granular_preset_reads_the_lammps_sample():
    p = loaders.read(DATA / "hm.dump")
    named = loaders.read_forces(DATA / "hm.local", p)  # the compute IDs of lammps_hm.in
    _forces_equal(loaders.read_forces(DATA / "hm.local", p, columns="granular"), named)
    _forces_equal(loaders.read_forces(DATA / "hm.local", p, columns="id1,id2,fn,ftx,fty,ftz,dx,dy,dz"), named)


def test_granular_preset_with_dist_column(tmp_path):
    """patom1 patom2 dist force p1 p2 p3 p10 p11 p12: the dist column is skipped."""
    p = loaders.read(DATA / "hm.dump")
    lines = (DATA / "hm.local").read_text().splitlines()
    out = []
    for ln in lines:
        tok = ln.split()
        if ln.startswith("ITEM: ENTRIES"):
            ln = "ITEM: ENTRIES c_a[1] c_a[2] c_b[1] c_b[2] c_b[3] c_b[4] c_b[5] c_b[6] c_b[7] c_b[8]"
        elif len(tok) == 9:
            dist = np.linalg.norm([float(t) for t in tok[6:9]])
            ln = " ".join([*tok[:2], repr(dist), *tok[2:]])
        out.append(ln)
    f = tmp_path / "dist.local"
    f.write_text("\n".join(out) + "\n")
    _forces_equal(loaders.read_forces(f, p, columns="granular"), loaders.read_forces(DATA / "hm.local", p))


def test_gran_history_preset(tmp_path):
    """gran/hertz/history: patom1 patom2 force p1 p2 p3 (no x1 - x2: the minimum image)."""
    p = loaders.read(DATA / "hm.dump")
    f = _local_with_columns(DATA / "hm.local", tmp_path / "gh.local", [0, 1, 2, 3, 4, 5],
                            ["c_p[1]", "c_p[2]", "c_q[1]", "c_q[2]", "c_q[3]", "c_q[4]"])
    cf = loaders.read_forces(f, p, columns="gran-history")
    _forces_equal(cf, loaders.read_forces(DATA / "hm.local", p, columns="id1,id2,fn,ftx,fty,ftz,skip,skip,skip"))


def test_liggghts_preset_reads_the_liggghts_sample():
    p = loaders.read(DATA / "lig.dump", box=DATA / "hm.data")
    _forces_equal(loaders.read_forces(DATA / "lig.local", p, columns="liggghts"),
                  loaders.read_forces(DATA / "lig.local", p, columns="id1,id2,skip,fx,fy,fz,skip,skip,skip,ftx,fty,ftz"))


def test_preset_column_count_mismatch_names_file_and_line():
    p = loaders.read(DATA / "hm.dump")
    with pytest.raises(FileFormatError, match=r"hm\.local, line 9: columns=liggghts: the preset fits 12 columns, "
                                              r"the file has 9"):
        loaders.read_forces(DATA / "hm.local", p, columns="liggghts")
    with pytest.raises(FileFormatError, match=r"hm\.local, line 9: columns=gran-history: the preset fits 6 or 7"):
        loaders.read_forces(DATA / "hm.local", p, columns="gran-history")


def test_presets_in_cli_help_and_docs(capsys):
    with pytest.raises(SystemExit):
        main(["info", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    doc = (DATA.parent.parent / "docs" / "loaders.md").read_text()
    for name in PRESETS:
        assert name in help_text
        assert f"| `{name}` |" in doc


def test_preset_from_the_cli(capsys):
    code = main(["info", str(DATA / "lig.dump"), "--box", str(DATA / "hm.data"), "--forces", str(DATA / "lig.local"),
                 "--columns", "liggghts", "--json"])
    assert code == 0 and "216" in capsys.readouterr().out


# ------------------------------------------------------------ headed plain text ---
def _grains():
    rng = np.random.default_rng(3)
    grid = np.stack(np.meshgrid(np.arange(3), np.arange(2), np.arange(2), indexing="ij"), -1).reshape(-1, 3)
    pos = (grid + 0.5) * [1e-2 / 3, 5e-3, 5e-3] + rng.uniform(-1e-4, 1e-4, (12, 3))
    rad = rng.uniform(1e-3, 1.2e-3, 12)
    ids = rng.permutation(np.arange(5, 17))
    return ids, pos.tolist(), rad.tolist()


def test_plain_comment_header_with_ids_any_column_order(tmp_path):
    ids, pos, rad = _grains()
    vel = np.zeros((12, 3))
    a = tmp_path / "a.txt"
    a.write_text("# id x y z r vx vy vz\n" + "".join(
        f"{i} {p[0]!r} {p[1]!r} {p[2]!r} {r!r} {v[0]} {v[1]} {v[2]}\n" for i, p, r, v in zip(ids, pos, rad, vel)))
    b = tmp_path / "b.txt"  # the same grains, columns shuffled, rows in another order
    perm = np.random.default_rng(5).permutation(12)
    b.write_text("# vz r z id vy x vx y\n" + "".join(
        f"0 {rad[k]!r} {pos[k][2]!r} {ids[k]} 0 {pos[k][0]!r} 0 {pos[k][1]!r}\n" for k in perm))
    pa = loaders.read(a, box="0.01")
    pb = loaders.read(b, box="0.01")
    pos, rad, order = np.array(pos), np.array(rad), np.argsort(ids)
    np.testing.assert_allclose(pa.positions, pos[order], rtol=1e-15)  # wrapping: to the last bit
    np.testing.assert_array_equal(pa.radii, rad[order])
    np.testing.assert_array_equal(pb.positions, pa.positions)
    np.testing.assert_array_equal(pb.radii, pa.radii)
    assert pa.metadata["source"]["ids"] == sorted(int(i) for i in ids)


def test_plain_csv_header_with_ids(tmp_path):
    ids, pos, rad = _grains()
    f = tmp_path / "g.csv"
    f.write_text("id,x,y,z,radius\n" + "".join(f"{i},{p[0]!r},{p[1]!r},{p[2]!r},{r!r}\n"
                                               for i, p, r in zip(ids, pos, rad)))
    p = loaders.read(f, box=[0.01, 0.01, 0.01])
    np.testing.assert_allclose(p.positions, np.array(pos)[np.argsort(ids)], rtol=1e-15)
    # from the CLI, the cell from --box
    assert main(["info", str(f), "--box", "0.01"]) == 0


def test_plain_header_errors(tmp_path):
    ids, pos, rad = _grains()
    f = tmp_path / "m.txt"
    f.write_text("# id x y r\n" + "".join(f"{i} {p[0]!r} {p[1]!r} {r!r}\n" for i, p, r in zip(ids, pos, rad)))
    with pytest.raises(FileFormatError, match=r"m\.txt, line 1: missing column 'z' in the header 'id x y r'"):
        loaders.read(f, box="0.01")
    rows = [f"{i} {p[0]!r} {p[1]!r} {p[2]!r} {r!r}" for i, p, r in zip(ids, pos, rad)]
    rows[7] = f"{ids[2]} 0.005 0.005 0.005 0.0005"
    f.write_text("# id x y z r\n" + "\n".join(rows) + "\n")
    with pytest.raises(FileFormatError, match=rf"m\.txt, line 9: grain id {ids[2]} appears twice \(lines 4 and 9\)"):
        loaders.read(f, box="0.01")


def test_plain_grain_outside_the_box_option_says_so(tmp_path):
    f = tmp_path / "o.txt"
    f.write_text("# id x y z r\n1 0.001 0.001 0.001 0.0005\n2 0.05 0.001 0.001 0.0005\n")
    with pytest.raises(FileFormatError, match=r"o\.txt, line 3: .*outside the box given as the box= option \(--box\)"):
        loaders.read(f, box="0.01")


# -------------------------------------------------------------------- HOOMD GSD ---
def _write_gsd(path, frames):
    """A GSD file written by gsd itself: frames of (box [Lx, Ly, Lz, xy, xz, yz], positions, diameters)."""
    gsd_hoomd = pytest.importorskip("gsd.hoomd")
    with gsd_hoomd.open(str(path), mode="w") as traj:
        for step, (box, pos, diam) in enumerate(frames):
            f = gsd_hoomd.Frame()
            f.configuration.step = 1000 * step
            f.configuration.box = box
            f.particles.N = len(pos)
            f.particles.position = pos
            f.particles.diameter = diam
            traj.append(f)
    return path


def _hoomd_grains(box, seed=0):
    """Fractional coordinates, HOOMD positions (centred box, float32) and diameters of 8 grains."""
    rng = np.random.default_rng(seed)
    s = (np.stack(np.meshgrid(*[np.arange(2)] * 3, indexing="ij"), -1).reshape(-1, 3) * 0.5 + 0.25
         + rng.uniform(-0.05, 0.05, (8, 3)))
    from loaders.hoomd import cell_matrix
    h = cell_matrix(box)
    pos = ((s - 0.5) @ h.T).astype(np.float32)
    return h, pos, rng.uniform(0.8, 0.9, 8).astype(np.float32)


@pytest.mark.parametrize("box", [[4.0, 5.0, 6.0, 0.0, 0.0, 0.0], [4.0, 5.0, 6.0, 0.3, -0.2, 0.1]],
                         ids=["orthorhombic", "triclinic"])
def test_gsd_round_trip_through_gsd(tmp_path, box):
    h, pos, diam = _hoomd_grains(box)
    _, pos0, diam0 = _hoomd_grains([4.0, 4.0, 4.0, 0, 0, 0], seed=1)
    f = _write_gsd(tmp_path / "t.gsd", [([4.0, 4.0, 4.0, 0, 0, 0], pos0, diam0), (box, pos, diam)])
    assert loaders.detect(f) == "gsd"
    from loaders.hoomd import cell_matrix
    box = np.asarray(box, dtype=np.float32).astype(float)  # GSD stores the box in single precision
    h = cell_matrix(box)
    p = loaders.read(f, units="mm")
    np.testing.assert_allclose(p.box.matrix, h * 1e-3, rtol=1e-15)
    # a1 = (Lx, 0, 0), a2 = (xy Ly, Ly, 0), a3 = (xz Lz, yz Lz, Lz): HOOMD's convention
    np.testing.assert_allclose(p.box.matrix[:, 1], np.array([box[3] * box[1], box[1], 0]) * 1e-3, rtol=1e-15)
    np.testing.assert_allclose(p.box.matrix[:, 2], np.array([box[4] * box[2], box[5] * box[2], box[2]]) * 1e-3,
                               rtol=1e-15)
    expect = (pos.astype(float) + h.sum(axis=1) / 2) * 1e-3
    np.testing.assert_allclose(p.positions, expect, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(p.radii, diam.astype(float) / 2 * 1e-3)
    src = p.metadata["source"]
    assert (src["format"], src["frame"], src["timestep"], src["units"]) == ("gsd", 1, 1000, "mm")
    first = loaders.read(f, frame=0)
    np.testing.assert_array_equal(first.radii, diam0.astype(float) / 2)
    np.testing.assert_array_equal(loaders.read(f, frame=-2).positions, first.positions)


def test_gsd_from_the_cli_and_errors(tmp_path, capsys):
    box = [4.0, 4.0, 4.0, 0, 0, 0]
    _, pos, diam = _hoomd_grains(box)
    f = _write_gsd(tmp_path / "t.gsd", [(box, pos, diam)])
    assert main(["info", str(f), "--index", "0", "--json"]) == 0
    assert '"gsd"' in capsys.readouterr().out
    with pytest.raises(InputError, match="frame 3 out of range"):
        loaders.read(f, frame=3)
    gsd_hoomd = pytest.importorskip("gsd.hoomd")
    nodiam = tmp_path / "n.gsd"
    with gsd_hoomd.open(str(nodiam), mode="w") as traj:
        fr = gsd_hoomd.Frame()
        fr.configuration.box = box
        fr.particles.N = 8
        fr.particles.position = pos
        traj.append(fr)
    with pytest.raises(FileFormatError, match=r"n\.gsd, frame 0: no particles/diameter"):
        loaders.read(nodiam)
    bad = tmp_path / "b.gsd"
    bad.write_bytes(bytes.fromhex("df65df65df65df65") + b"\0" * 40)
    with pytest.raises(FileFormatError, match=r"b\.gsd: not a readable HOOMD GSD file"):
        loaders.read(bad)


# -------------------------------------------------------------- LAMMPS restart ---
def _restart(tmp_path) -> Path:
    """A file that starts as LAMMPS's restart files do: the C int 16, then its magic string."""
    f = tmp_path / "run.restart"
    f.write_bytes((16).to_bytes(4, "little") + b"LammpS RestartT\0" + bytes(range(256)))
    return f


def test_restart_without_lammps_says_what_to_install(tmp_path, monkeypatch):
    from quasistatic.errors import MissingDependencyError
    f = _restart(tmp_path)
    assert loaders.detect(f) == "lammps_restart"
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    with pytest.raises(MissingDependencyError, match=r"run\.restart: a LAMMPS binary restart file.*needs the program "
                                                     r"'lmp' on PATH \(install LAMMPS.*lmp -r2data run\.restart run\.data"):
        loaders.read(f)
    assert main(["info", str(f)]) == 2


def test_restart_converted_by_lmp(tmp_path, monkeypatch):
    """A fake lmp first on PATH: the invocation and the reading of the data file it writes."""
    f = _restart(tmp_path)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    log = tmp_path / "args.txt"
    lmp = bin_dir / "lmp"
    lmp.write_text(f'#!/bin/sh\necho "$@" > "{log}"\n[ "$3" = "-r2data" ] || exit 1\n'
                   f'cp "{DATA / "hm.data"}" "$5"\n')
    lmp.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}:{Path('/usr/bin')}:{Path('/bin')}")
    p = loaders.read(f)
    assert log.read_text().split()[:4] == ["-log", "none", "-r2data", str(f.resolve())]
    ref = loaders.read(DATA / "hm.data")
    np.testing.assert_array_equal(p.positions, ref.positions)
    np.testing.assert_array_equal(p.radii, ref.radii)
    src = p.metadata["source"]
    assert (src["file"], src["format"], src["converted_by"]) == (str(f), "lammps_restart", "lmp -r2data")
    # LAMMPS failing: its ERROR line in the message
    lmp.write_text('#!/bin/sh\necho "ERROR: Invalid LAMMPS restart file (src/read_restart.cpp:630)"\nexit 1\n')
    with pytest.raises(FileFormatError, match=r"run\.restart: 'lmp -r2data' failed \(exit status 1\): ERROR: Invalid"):
        loaders.read(f)


# ------------------------------------------------------------ coarse positions ---
def _rounded_dump(tmp_path, decimals: int) -> Path:
    """tests/data/hm.dump with x y z printed to ``decimals`` decimals (m)."""
    lines = (DATA / "hm.dump").read_text().splitlines()
    head = next(k for k, ln in enumerate(lines) if ln.startswith("ITEM: ATOMS"))
    cols = lines[head].split()[2:]
    xyz = [cols.index(c) for c in "xyz"]
    for k in range(head + 1, len(lines)):
        tok = lines[k].split()
        for c in xyz:
            tok[c] = f"{float(tok[c]):.{decimals}f}"
        lines[k] = " ".join(tok)
    f = tmp_path / f"r{decimals}.dump"
    f.write_text("\n".join(lines) + "\n")
    return f


def test_coarse_positions_warn_naming_the_file(tmp_path, capsys):
    f = _rounded_dump(tmp_path, 8)  # 1e-8 m, against overlaps of ~1e-7 m
    with pytest.warns(loaders.LoaderWarning, match=r"r8\.dump: positions are printed to 1e-08 m, not small against "
                                                   r"the mean overlap"):
        loaders.read(f)
    assert main(["info", str(f)]) == 0
    assert "r8.dump: positions are printed to 1e-08 m" in capsys.readouterr().err


def test_full_precision_files_do_not_warn(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", loaders.LoaderWarning)
        p = loaders.read(DATA / "hm.dump")
        loaders.read(DATA / "hm.data")
        loaders.read(DATA / "lig.dump", box=DATA / "hm.data")
        for suffix in (".txt", ".xyz", ".data", ".dump"):
            loaders.write(tmp_path / f"p{suffix}", p)
            loaders.read(tmp_path / f"p{suffix}")
        loaders.read(_rounded_dump(tmp_path, 13))  # 1e-13 m: fine against ~1e-7 m


def test_text_resolution():
    from loaders._common import text_resolution
    assert text_resolution(["0.00123457", "1.23457e-03", "-0.00000001", "0.5"]) == pytest.approx(1e-8)
    assert text_resolution(["12", "1.5E+2", "3"]) == 1.0


def test_coarse_positions_in_a_yade_file_warn(tmp_path):
    """YADE sphere exports are checked like the others (rounded to 1e-8 m here)."""
    lines = (DATA / "yade_spheres.txt").read_text().splitlines()
    out = []
    for line in lines:
        tok = line.split()
        if line.startswith("#") or len(tok) < 4:
            out.append(line)
            continue
        for c in (1, 2, 3):  # the file's format: id x y z r matId
            tok[c] = f"{float(tok[c]):.8f}"
        out.append(" ".join(tok))
    f = tmp_path / "coarse_yade.txt"
    f.write_text("\n".join(out) + "\n")
    with pytest.warns(loaders.LoaderWarning, match=r"coarse_yade\.txt: positions are printed to 1e-08 m"):
        loaders.read(f, format="yade")
    with warnings.catch_warnings():
        warnings.simplefilter("error", loaders.LoaderWarning)
        loaders.read(DATA / "yade_spheres.txt", format="yade")
