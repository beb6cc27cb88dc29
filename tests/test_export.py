"""loaders.export: the picture formats, read back by the real third-party readers (ASE,
meshio) and, for the LAMMPS pair (data + contacts dump local), by our own loaders."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import loaders
from loaders import export
from quasistatic.backbone import rattlers
from quasistatic.cli import main
from quasistatic.contacts import find_contacts
from quasistatic.equilibrium import grain_forces
from quasistatic.errors import InputError
from quasistatic.io import load

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).parents[1]


@pytest.fixture(scope="module")
def hm():
    """The LAMMPS Hertz–Mindlin packing (216 grains, frictional) with its pair forces."""
    return loaders.read(DATA / "hm.dump", forces=DATA / "hm.local")


@pytest.fixture(scope="module")
def sheared(hm):
    """The same grains in a cell that is not upper triangular (LAMMPS files rotate it), law forces."""
    f = np.eye(3)
    f[1, 0], f[2, 1] = 0.04, -0.03
    return hm.with_forces(None).deformed(f)


def test_grain_properties(hm):
    g = export.grain_properties(hm)
    c = find_contacts(hm)
    assert len(g.contacts) == len(c) > 0
    np.testing.assert_array_equal(g.coordination, c.counts(hm.n))
    np.testing.assert_array_equal(g.rattler, rattlers(c, hm.n, False))
    np.testing.assert_array_equal(g.net_force, grain_forces(c, hm.radii)[0])
    assert g.rattler.any() and not g.rattler.all()


def test_extxyz_reads_back_with_ase(hm, tmp_path):
    ase_io = pytest.importorskip("ase.io")
    out = tmp_path / "hm.xyz"
    export.write(out, hm)
    atoms = ase_io.read(out, format="extxyz")
    g = export.grain_properties(hm)
    assert len(atoms) == hm.n and atoms.pbc.all()
    np.testing.assert_array_equal(atoms.get_positions(), hm.positions)  # full precision: bit for bit
    np.testing.assert_array_equal(np.asarray(atoms.cell), hm.box.matrix.T)  # ASE: one cell vector per row
    np.testing.assert_array_equal(atoms.numbers, 0)  # species X: no element
    np.testing.assert_array_equal(atoms.arrays["radius"], hm.radii)
    np.testing.assert_array_equal(atoms.arrays["coordination"], g.coordination)
    np.testing.assert_array_equal(atoms.arrays["rattler"], g.rattler)
    np.testing.assert_array_equal(atoms.arrays["net_force"], g.net_force)
    # our own reader reads it too
    back = loaders.read(out)
    np.testing.assert_array_equal(back.positions, hm.wrapped().positions)
    np.testing.assert_array_equal(back.radii, hm.radii)


def test_loaders_write_xyz_is_the_same_writer_without_properties(hm, tmp_path):
    """loaders.write(".xyz") writes any packing (no contacts needed) and ASE reads it (species X)."""
    ase_io = pytest.importorskip("ase.io")
    loaders.write(tmp_path / "plain.xyz", hm)
    export.write(tmp_path / "full.xyz", hm)
    plain, full = ((tmp_path / f).read_text().splitlines() for f in ("plain.xyz", "full.xyz"))
    assert "Properties=species:S:1:pos:R:3:radius:R:1 " in plain[1]
    assert all(f.startswith(p + " ") for p, f in zip(plain[2:], full[2:]))
    atoms = ase_io.read(tmp_path / "plain.xyz", format="extxyz")
    np.testing.assert_array_equal(atoms.get_positions(), hm.positions)
    np.testing.assert_array_equal(atoms.arrays["radius"], hm.radii)


def _segments(mesh):
    k = next(k for k, c in enumerate(mesh.cells) if c.type == "line")
    return k, mesh.cells[k].data


@pytest.mark.parametrize("name", ["hm", "sheared"])
def test_vtu_reads_back_with_meshio(name, request, tmp_path):
    meshio = pytest.importorskip("meshio")
    p = request.getfixturevalue(name)
    out = tmp_path / "p.vtu"
    export.write(out, p)
    mesh = meshio.read(out)
    g = export.grain_properties(p)
    c = g.contacts
    image = mesh.point_data["image"].astype(bool)
    grain = mesh.point_data["grain"]
    assert (~image).sum() == p.n and image.any()  # some contacts cross the boundary
    np.testing.assert_array_equal(grain[:p.n], np.arange(p.n))
    np.testing.assert_array_equal(mesh.cells_dict["vertex"].ravel(), np.arange(p.n))
    np.testing.assert_allclose(mesh.points[:p.n], p.wrapped().positions, rtol=0, atol=0)
    for key, want in (("radius", g.radius), ("coordination", g.coordination), ("rattler", g.rattler),
                      ("net_force", g.net_force)):
        np.testing.assert_array_equal(mesh.point_data[key], want[grain])
    k, lines = _segments(mesh)
    assert len(lines) == len(c)
    np.testing.assert_array_equal(grain[lines[:, 0]], c.i)
    np.testing.assert_array_equal(grain[lines[:, 1]], c.j)
    # each line is the contact's branch vector: none spans the cell
    seg = mesh.points[lines[:, 1]] - mesh.points[lines[:, 0]]
    np.testing.assert_allclose(seg, c.branch, rtol=0, atol=1e-12 * np.abs(p.box.matrix).max())
    fn = mesh.cell_data["normal_force"]
    ft = mesh.cell_data["tangential_force_magnitude"]
    assert np.isnan(fn[1 - k]).all() and np.isnan(ft[1 - k]).all()  # no force on the vertex cells
    np.testing.assert_array_equal(fn[k], c.normal_force)
    np.testing.assert_array_equal(ft[k], np.linalg.norm(c.tangential_force, axis=1))
    strongest = int(np.argmax(c.normal_force))
    assert fn[k][strongest] == c.normal_force.max() > 0


def test_image_points_are_shared(hm):
    """Two contacts reaching the same image of a grain end on one point."""
    pts, grain, lines = export.contact_segments(hm, find_contacts(hm))
    extra = pts[hm.n:]
    assert len(np.unique(np.round(extra / hm.radii.min(), 6), axis=0)) == len(extra)
    assert lines.max() == len(pts) - 1


@pytest.mark.parametrize("name", ["hm", "sheared"])
def test_lammps_data_and_contacts_read_back_with_our_loaders(name, request, tmp_path):
    p = request.getfixturevalue(name)
    export.write(tmp_path / "p.data", p)
    export.write(tmp_path / "p.local", p)
    text = (tmp_path / "p.local").read_text().splitlines()
    assert text[8] == "ITEM: ENTRIES " + " ".join(export.CONTACT_COLUMNS)
    back = loaders.read(tmp_path / "p.data", law=p.material.law)
    cf = loaders.read_forces(tmp_path / "p.local", back)  # column names: no --columns needed
    c = find_contacts(p)
    assert len(cf) == len(c)
    np.testing.assert_array_equal(cf.i, c.i)
    np.testing.assert_array_equal(cf.j, c.j)
    np.testing.assert_allclose(cf.normal_force, c.normal_force, rtol=1e-12)
    scale = float(np.abs(c.normal_force).max())
    np.testing.assert_allclose(np.linalg.norm(cf.tangential_force, axis=1), np.linalg.norm(c.tangential_force, axis=1),
                               rtol=0, atol=1e-12 * scale)
    # the |F_T| column for colouring
    ftmag = np.array([float(r.split()[3]) for r in text[9:]])
    np.testing.assert_array_equal(ftmag, np.linalg.norm(c.tangential_force, axis=1))
    # the data file with the contacts attached is the same packing in equilibrium terms
    again = find_contacts(back.with_forces(cf))
    np.testing.assert_allclose(again.normal_force, c.normal_force, rtol=1e-12)


@pytest.mark.parametrize("suffix, to", [(".xyz", None), (".vtu", None), (".local", None), (".txt", "vtu"),
                                        (".out", "extxyz"), (".x", "contacts"), (".h5", None)])
def test_cli_convert_picks_the_writer(tmp_path, capsys, suffix, to):
    out = tmp_path / f"hm{suffix}"
    argv = ["convert", str(DATA / "hm.dump"), "--forces", str(DATA / "hm.local"), "-o", str(out)]
    assert main([*argv, *(["--to", to] if to else [])]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    expect = export.format_of(out, to)
    head = out.read_bytes()[:400]
    if expect == "vtu":
        assert head.startswith(b"<?xml") and b"UnstructuredGrid" in head
    elif expect == "extxyz":
        assert b"coordination:I:1:rattler:L:1:net_force:R:3" in head
    elif expect == "contacts":
        assert head.startswith(b"ITEM: TIMESTEP") and b"NUMBER OF ENTRIES" in head
    else:
        assert head.startswith(b"\x89HDF")
    assert main([*argv, *(["--to", to] if to else [])]) == 0  # an output of its own kind is replaced
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]  # no temporary left


def test_cli_convert_refusals(tmp_path, capsys):
    dump = str(DATA / "hm.dump")
    assert main(["convert", dump, "-o", str(tmp_path / "x.vtu"), "--to", "png"]) == 2
    err = capsys.readouterr().err
    assert "output format 'png' unknown" in err and "vtu" in err and not (tmp_path / "x.vtu").exists()
    notes = tmp_path / "notes.vtu"
    notes.write_text("notes\n")
    assert main(["convert", dump, "-o", str(notes)]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err and notes.read_text() == "notes\n"


def test_format_of():
    assert export.format_of("a.vtu") == "vtu" and export.format_of("a.XYZ") == "extxyz"
    assert export.format_of("a.local") == "contacts" and export.format_of("a.h5") == "quasistatic"
    assert export.format_of("a.data") is None  # loaders.write tells it
    assert export.format_of("a", "data") == "lammps_data" and export.format_of("a", "vtk") == "vtu"
    with pytest.raises(InputError, match="yade"):
        export.format_of("a", "yade")  # a reader only


def test_docs_figure_is_drawn_from_the_vtu(tmp_path):
    """docs/figures/export_force_chains.png: the script draws it from a .vtu read back."""
    spec = importlib.util.spec_from_file_location("export_picture", ROOT / "docs" / "figures" / "export_picture.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "fig.png"
    assert mod.main([str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (ROOT / "docs" / "figures" / "export_force_chains.png").stat().st_size < 100_000


def test_vtu_without_meshio_says_which_extra(hm, tmp_path, monkeypatch):
    from quasistatic.errors import MissingDependencyError

    monkeypatch.setitem(sys.modules, "meshio", None)  # as if not installed
    with pytest.raises(MissingDependencyError, match=r"quasistatic\[formats\]"):
        export.write(tmp_path / "p.vtu", hm)
    assert not list(tmp_path.iterdir())


def test_cli_round_trip_through_the_ovito_pair(tmp_path, capsys):
    """convert → .data + contacts .local → convert back: the same contacts and forces."""
    dump, local = str(DATA / "hm.dump"), str(DATA / "hm.local")
    for out in ("hm.data", "contacts.local", "direct.h5"):
        assert main(["convert", dump, "--forces", local, "-o", str(tmp_path / out)]) == 0
    assert main(["convert", str(tmp_path / "hm.data"), "--forces", str(tmp_path / "contacts.local"),
                 "-o", str(tmp_path / "back.h5")]) == 0
    assert "in equilibrium" in capsys.readouterr().out.split("wrote")[-2]  # the back conversion's table
    a, b = (find_contacts(load(tmp_path / f)) for f in ("direct.h5", "back.h5"))  # sorted by (i, j)
    np.testing.assert_array_equal(a.i, b.i)
    np.testing.assert_array_equal(a.j, b.j)
    np.testing.assert_allclose(b.normal_force, a.normal_force, rtol=1e-12)
    np.testing.assert_allclose(b.tangential_force, a.tangential_force, rtol=0, atol=1e-12 * float(a.normal_force.max()))


def test_vtu_of_a_packing_without_contacts(tmp_path):
    import quasistatic as q

    meshio = pytest.importorskip("meshio")
    box = q.Box(np.diag([1e-2] * 3))
    p = q.Packing(np.array([[2e-3, 5e-3, 5e-3], [6e-3, 5e-3, 5e-3]]), np.array([1e-3, 1e-3]), box,
                  q.Material(q.HertzMindlin(), 2500.0))
    export.write(tmp_path / "p.vtu", p)
    mesh = meshio.read(tmp_path / "p.vtu")
    assert [c.type for c in mesh.cells] == ["vertex"] and len(mesh.points) == 2
    assert np.isnan(mesh.cell_data["normal_force"][0]).all()
    np.testing.assert_array_equal(mesh.point_data["rattler"], 1)


def test_contacts_of_a_packing_without_contacts_read_back_empty(tmp_path):
    """A dump local with no rows (a gas) reads back as no contacts, not as a traceback."""
    import loaders
    import quasistatic as q

    box = q.Box(np.diag([1e-2] * 3))
    p = q.Packing(np.array([[2e-3, 5e-3, 5e-3], [6e-3, 5e-3, 5e-3]]), np.array([1e-3, 1e-3]), box,
                  q.Material(q.HertzMindlin(), 2500.0))
    export.write_contacts(tmp_path / "p.local", p)
    forces = loaders.read_forces(tmp_path / "p.local", p)
    assert len(forces.i) == 0 and forces.normal_force.shape == (0,)
