"""Loaders: round trips through every writer, the LAMMPS and YADE sample files, units, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import loaders
import quasistatic as q
from quasistatic.cli import main
from quasistatic.equilibrium import equilibrium_report
from quasistatic.errors import FileFormatError, InputError
from quasistatic.io import load, load_results

DATA = Path(__file__).parent / "data"
#: A packing whose max net force and torque, relative to <F_N> (and <F_N> d), stay below this
#: is called equilibrated by these tests; the LAMMPS samples reach ~1e-10 (tests/data/README.md).
RELAXED = 1e-6
#: ... and an unrelaxed snapshot must exceed this.
UNRELAXED = 1e-2


def random_packing(n=30, tilt=True, seed=0) -> q.Packing:
    rng = np.random.default_rng(seed)
    h = (np.array([[1.0e-2, 1.3e-3, -0.7e-3], [0.0, 1.1e-2, 0.9e-3], [0.0, 0.0, 0.9e-2]]) if tilt
         else np.diag([1e-2, 1.1e-2, 0.9e-2]))
    box = q.Box(h)
    pos = box.cartesian(rng.random((n, 3)))
    return q.Packing(pos, rng.uniform(1e-4, 3e-4, n), box, q.Material(q.HertzMindlin(), 2500.0))


def assert_same_geometry(a: q.Packing, b: q.Packing, rtol=1e-12):
    scale = float(np.abs(a.box.matrix).max())
    np.testing.assert_allclose(b.box.matrix, a.box.matrix, rtol=0, atol=rtol * scale)
    np.testing.assert_allclose(b.radii, a.radii, rtol=rtol, atol=0)
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=rtol * scale)


# ---------------------------------------------------------------- round trips -----
@pytest.mark.parametrize("suffix", [".data", ".dump", ".xyz", ".csv", ".txt"])
@pytest.mark.parametrize("tilt", [False, True])
def test_round_trip_every_writer(tmp_path, suffix, tilt):
    p = random_packing(tilt=tilt)
    path = tmp_path / f"p{suffix}"
    loaders.write(path, p)
    r = loaders.read(path)
    assert_same_geometry(p, r)
    assert r.metadata["source"]["file"] == str(path)
    assert r.metadata["source"]["units"] in ("si", "m")


def test_round_trip_lammps_rotates_a_general_cell(tmp_path):
    rng = np.random.default_rng(3)
    h = np.eye(3) * 1e-2 + 1e-3 * rng.standard_normal((3, 3))  # not upper triangular
    box = q.Box(h)
    p = q.Packing(box.cartesian(rng.random((25, 3))), np.full(25, 2e-4), box)
    for suffix in (".data", ".dump"):
        loaders.write(tmp_path / f"g{suffix}", p)
        r = loaders.read(tmp_path / f"g{suffix}")
        assert np.allclose(np.triu(r.box.matrix), r.box.matrix)
        # a rotation: same cell metric, same volume, same pair distances
        np.testing.assert_allclose(r.box.matrix.T @ r.box.matrix, h.T @ h, rtol=1e-12, atol=1e-18)
        d0 = np.linalg.norm(p.box.minimum_image(p.positions[1:] - p.positions[0]), axis=1)
        d1 = np.linalg.norm(r.box.minimum_image(r.positions[1:] - r.positions[0]), axis=1)
        np.testing.assert_allclose(d1, d0, rtol=1e-10)


def test_round_trip_in_cgs_units(tmp_path):
    p = random_packing()
    loaders.write(tmp_path / "p.data", p, units="cgs")
    text = (tmp_path / "p.data").read_text()
    assert "units = cgs" in text.splitlines()[0]
    r = loaders.read(tmp_path / "p.data")  # the title says cgs
    assert r.metadata["source"]["units"] == "cgs"
    assert_same_geometry(p, r)
    assert r.material.density == pytest.approx(2500.0, rel=1e-12)
    with pytest.raises(FileFormatError, match="units"):
        loaders.read(tmp_path / "p.data", units="si")
    loaders.write(tmp_path / "p.dump", p, units="cgs")
    assert_same_geometry(p, loaders.read(tmp_path / "p.dump", units="cgs"))
    np.testing.assert_allclose(loaders.read(tmp_path / "p.dump").box.matrix, 100 * p.box.matrix)  # cm read as m


def test_units_scale_lengths(tmp_path):
    path = tmp_path / "mm.txt"
    path.write_text("# box 10 10 10\n1 2 3 0.5\n4 5 6 0.5\n")
    p = loaders.read(path, units="mm")
    np.testing.assert_allclose(p.box.matrix, np.eye(3) * 1e-2)
    np.testing.assert_allclose(p.positions[1], [4e-3, 5e-3, 6e-3])
    np.testing.assert_allclose(p.radii, 5e-4)
    with pytest.raises(InputError, match="unknown unit system"):
        loaders.read(path, units="furlong")


def test_round_trip_through_hdf5(tmp_path):
    p = random_packing()
    loaders.write(tmp_path / "p.h5", p)
    r = loaders.read(tmp_path / "p.h5")
    assert_same_geometry(p, r, rtol=0)


def test_gzip_files_are_read_transparently(tmp_path):
    import gzip
    p = random_packing()
    loaders.write(tmp_path / "p.dump", p)
    (tmp_path / "p.dump.gz").write_bytes(gzip.compress((tmp_path / "p.dump").read_bytes()))
    assert loaders.detect(tmp_path / "p.dump.gz") == "lammps_dump"
    assert_same_geometry(p, loaders.read(tmp_path / "p.dump.gz"))
    (tmp_path / "bad.dump.gz").write_bytes(gzip.compress(b"ITEM: TIMESTEP\n0\n")[:-6])
    with pytest.raises(FileFormatError, match="gzip"):
        loaders.read(tmp_path / "bad.dump.gz", format="lammps_dump")


def test_write_refuses_unknown_suffix_and_options(tmp_path):
    p = random_packing()
    with pytest.raises(InputError, match="suffix"):
        loaders.write(tmp_path / "p.unknown", p)
    with pytest.raises(InputError, match="unknown option"):
        loaders.write(tmp_path / "p.xyz", p, colour="red")


def test_plain_header_columns_and_box_option(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("diameter,z,y,x,id\n0.002,0.003,0.002,0.001,7\n0.002,0.006,0.005,0.004,8\n")
    with pytest.raises(FileFormatError, match="box"):
        loaders.read(path)
    p = loaders.read(path, box="0.01 0.01 0.01")
    np.testing.assert_allclose(p.positions[0], [0.001, 0.002, 0.003])
    np.testing.assert_allclose(p.radii, 0.001)
    assert loaders.read(path, box=[0.01, 0.01, 0.01]).box == p.box


def test_unknown_reader_option_is_an_input_error():
    with pytest.raises(InputError, match="unknown option"):
        loaders.read(DATA / "hm.dump", colour="red")


# ---------------------------------------------------------------- detection -------
@pytest.mark.parametrize("name, fmt", [
    ("hm.dump", "lammps_dump"), ("hm.local", "lammps_local"), ("hm.data", "lammps_data"),
    ("tri.dump", "lammps_dump"), ("yade_spheres.txt", "yade"), ("yade_interactions.txt", "yade_interactions"),
])
def test_detect_sample_formats(name, fmt):
    assert loaders.detect(DATA / name) == fmt


def test_detect_by_suffix_and_content(tmp_path):
    p = random_packing()
    for suffix, fmt in ((".xyz", "xyz"), (".csv", "plain"), (".data", "lammps_data"), (".dump", "lammps_dump")):
        loaders.write(tmp_path / f"p{suffix}", p)
        moved = tmp_path / f"renamed_{fmt}.bin"
        (tmp_path / f"p{suffix}").rename(moved)
        assert loaders.detect(moved) == fmt  # from the content alone
    (tmp_path / "x.unknownext").write_text("hello\n")
    with pytest.raises(FileFormatError, match="cannot tell the format"):
        loaders.detect(tmp_path / "x.unknownext")


def test_a_forces_file_is_not_a_packing():
    with pytest.raises(InputError, match="forces"):
        loaders.read(DATA / "hm.local")


# ---------------------------------------------------------------- LAMMPS samples ----
def lammps_sample(name):
    return loaders.read(DATA / f"{name}.dump", forces=DATA / f"{name}.local")


@pytest.mark.parametrize("name, prel", [("hm", 0.01), ("tri", 0.1)])
def test_lammps_relaxed_packing_is_in_equilibrium(name, prel):
    p = lammps_sample(name)
    c = q.find_contacts(p)
    assert len(c) == len(p.contact_forces)  # every LAMMPS pair is a contact of the packing, and only those
    rep = equilibrium_report(p, c)
    assert rep.force_residual < RELAXED and rep.torque_residual < RELAXED
    assert rep.is_equilibrium()
    assert rep.pressure == pytest.approx(1e5, rel=prel)  # the target of the scripts' pressure control
    # the imported normal forces are the Hertz law's at the imported overlaps: same E*, same convention
    c_law = q.find_contacts(p, use_carried_forces=False)
    np.testing.assert_allclose(c_law.normal_force, c.normal_force, rtol=1e-6, atol=1e-9 * c.normal_force.mean())
    # friction is mobilised: Coulomb holds and tangential forces are not negligible
    ft = np.linalg.norm(c.tangential_force, axis=1)
    assert np.all(ft <= 0.3 * c.normal_force * (1 + 1e-6))
    assert ft.max() > 0.1 * c.normal_force.mean()


def test_lammps_triclinic_box_is_tilted():
    p = lammps_sample("tri")
    h = p.box.matrix
    assert h[0, 1] > 0 and h[0, 2] > 0 and h[1, 2] > 0
    assert h[1, 0] == h[2, 0] == h[2, 1] == 0


def test_lammps_relaxed_packing_without_tangential_forces_is_not():
    """Forces from the law alone (no friction forces): the frictional packing is unbalanced,
    so the test above does depend on the imported tangential forces."""
    p = loaders.read(DATA / "hm.dump")
    assert p.contact_forces is None
    assert equilibrium_report(p).force_residual > UNRELAXED


@pytest.mark.parametrize("frame", [1, 2, 3])
def test_lammps_unrelaxed_frames_are_flagged(frame):
    p = loaders.read(DATA / "hm_compress.dump", frame=frame)
    if frame == 3:  # LAMMPS's local dump of that step misses 2 of the 298 contacts: said, not refused
        with pytest.warns(loaders.LoaderWarning, match="296 of the 298 contacts"):
            p = loaders.attach_forces(p, DATA / "hm_compress.local")
    else:
        p = loaders.attach_forces(p, DATA / "hm_compress.local")  # the local frame of the same timestep
    rep = equilibrium_report(p)
    assert rep.n_contacts > 100 and rep.rattler_fraction < 0.9
    assert not rep.is_equilibrium()
    assert rep.force_residual > UNRELAXED


def test_a_gas_is_not_called_equilibrated():
    """Frame 0 of the compression: few contacts, every grain a rattler, so no residual at all;
    ``info`` must still not call it an equilibrium."""
    from quasistatic.cli.info import summary
    p = loaders.attach_forces(loaders.read(DATA / "hm_compress.dump", frame=0), DATA / "hm_compress.local")
    s = summary(p)
    assert s["rattler_fraction"] == 1.0 and s["equilibrium"]["force_residual"] == float("inf")
    assert not s["in_equilibrium"]


def test_lammps_frames_and_timesteps():
    steps = [loaders.read(DATA / "hm_compress.dump", frame=k).metadata["source"]["timestep"] for k in range(4)]
    assert steps == [50000, 55000, 60000, 65000]
    last = loaders.read(DATA / "hm_compress.dump")
    assert last.metadata["source"]["timestep"] == steps[-1]
    assert loaders.read(DATA / "hm_compress.dump", frame=-4).metadata["source"]["timestep"] == steps[0]
    assert loaders.read(DATA / "hm_compress.dump", timestep=steps[1]).metadata["source"]["frame"] == 1
    with pytest.raises(FileFormatError, match="out of range"):
        loaders.read(DATA / "hm_compress.dump", frame=4)
    with pytest.raises(FileFormatError, match="no frame with timestep"):
        loaders.read(DATA / "hm_compress.dump", timestep=1)


def test_local_dump_of_another_step_is_refused():
    p = loaders.read(DATA / "hm_compress.dump", frame=0)
    with pytest.raises(FileFormatError, match="timestep"):
        loaders.attach_forces(p, DATA / "hm.local")


def test_lammps_scaled_positions_and_diameters_match_the_data_file():
    """hm_compress.dump has diameter and xs ys zs; hm.dump radius and x y z; hm.data both."""
    d = loaders.read(DATA / "hm.data")
    p = loaders.read(DATA / "hm.dump")
    assert_same_geometry(p, d, rtol=1e-14)
    assert d.material.density == pytest.approx(2500.0)
    assert p.material.density == pytest.approx(2500.0)  # from the mass column
    c = loaders.read(DATA / "hm_compress.dump")
    assert sorted(np.unique(np.round(c.radii * 2, 9))) == [1.0e-3, 1.2e-3]


def test_lammps_triclinic_data_file_matches_its_dump():
    """tri.data (header line 'xy xz yz') and tri.dump (bounding box + tilts) give the same cell."""
    d = loaders.read(DATA / "tri.data")
    p = loaders.read(DATA / "tri.dump")
    assert_same_geometry(p, d, rtol=1e-14)
    assert d.metadata["source"]["timestep"] == p.metadata["source"]["timestep"]
    text = (DATA / "tri.data").read_text()
    assert "xy xz yz" in text and "Velocities" in text


def test_lammps_net_forces_of_the_dump_vanish_too():
    """LAMMPS's own per-atom net forces (fx fy fz of the dump) agree: the state is at rest."""
    p = lammps_sample("hm")
    assert p.metadata["source"]["max_atom_force"] < RELAXED * q.find_contacts(p).normal_force.mean()
    _, frame = loaders.lammps_dump.read_frame(DATA / "hm.dump")
    assert set(frame.vectors) == {"velocity", "force", "torque"}
    assert np.abs(frame.vectors["velocity"]).max() < 1e-9  # m/s


def test_local_dump_columns_option():
    p = loaders.read(DATA / "hm.dump")
    cf = loaders.read_forces(DATA / "hm.local", p, columns="id1,id2,fn,ftx,fty,ftz,skip,skip,skip")
    ref = loaders.read_forces(DATA / "hm.local", p)
    np.testing.assert_allclose(cf.tangential_force, ref.tangential_force, rtol=0, atol=1e-15)
    with pytest.raises(InputError, match="roles"):
        loaders.read_forces(DATA / "hm.local", p, columns="id1,id2,fn")
    with pytest.raises(InputError, match="unknown role"):
        loaders.read_forces(DATA / "hm.local", p, columns="id1,id2,fn,a,b,c,d,e,f")


def test_the_sign_of_the_tangential_forces_matters():
    """Reading hm.local in the opposite convention flips the tangential forces: out of balance."""
    p = loaders.read(DATA / "hm.dump")
    wrong = p.with_forces(loaders.read_forces(DATA / "hm.local", p, force_on=2))
    assert equilibrium_report(wrong).force_residual > UNRELAXED
    with pytest.raises(InputError, match="force_on"):
        loaders.read_forces(DATA / "hm.local", p, force_on=3)


# ---------------------------------------------------------------- LIGGGHTS sample ---
LIGGGHTS_COLUMNS = "id1,id2,skip,fx,fy,fz,skip,skip,skip,ftx,fty,ftz"


def test_liggghts_relaxed_packing_is_in_equilibrium():
    """LIGGGHTS prints the cell with 6 digits: the data file of the run gives it exactly."""
    p = loaders.read(DATA / "lig.dump", box=DATA / "hm.data", forces=DATA / "lig.local",
                     forces_options={"columns": LIGGGHTS_COLUMNS})
    c = q.find_contacts(p)
    assert len(c) == len(p.contact_forces)
    rep = equilibrium_report(p, c)
    assert rep.force_residual < RELAXED and rep.torque_residual < RELAXED
    c_law = q.find_contacts(p, use_carried_forces=False)
    np.testing.assert_allclose(c_law.normal_force, c.normal_force, rtol=1e-6, atol=1e-9 * c.normal_force.mean())
    # with the dump's own 6-digit cell the contacts across the boundary are off by ~1e-9 m
    coarse = loaders.read(DATA / "lig.dump", forces=DATA / "lig.local", forces_options={"columns": LIGGGHTS_COLUMNS})
    assert equilibrium_report(coarse).force_residual > 10 * rep.force_residual


def test_liggghts_force_convention_and_box_checks():
    p = loaders.read(DATA / "lig.dump", box=DATA / "hm.data")
    with pytest.raises(FileFormatError, match="force_on=1"):
        loaders.read_forces(DATA / "lig.local", p, columns=LIGGGHTS_COLUMNS, force_on=2)
    with pytest.raises(FileFormatError, match="cannot tell what the columns"):
        loaders.read_forces(DATA / "lig.local", p)
    with pytest.raises(FileFormatError, match="does not match the dump's cell"):
        loaders.read(DATA / "lig.dump", box=DATA / "tri.data")
    assert loaders.read(DATA / "lig.dump", box="0.0064494 0.0064494 0.0064494").n == 216


# ---------------------------------------------------------------- YADE sample -------
def test_yade_packing_is_in_equilibrium():
    p = loaders.read(DATA / "yade_spheres.txt", forces=DATA / "yade_interactions.txt")
    assert p.n == 150
    c = q.find_contacts(p)
    assert len(c) == len(p.contact_forces)
    rep = equilibrium_report(p, c)
    assert rep.force_residual < RELAXED and rep.torque_residual < RELAXED
    c_law = q.find_contacts(p, use_carried_forces=False)
    np.testing.assert_allclose(c_law.normal_force, c.normal_force, rtol=1e-6, atol=1e-9 * c.normal_force.mean())
    assert p.metadata["source"]["program"].startswith("2023")


# ---------------------------------------------------------------- CLI ---------------
def test_cli_convert_and_info(tmp_path, capsys):
    out = tmp_path / "hm.h5"
    rc = main(["convert", str(DATA / "hm.dump"), "--forces", str(DATA / "hm.local"), "-o", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "max net force / <F_N>" in text and "in equilibrium" in text
    p = load(out)
    ref = lammps_sample("hm")
    assert_same_geometry(ref, p, rtol=0)
    assert len(p.contact_forces) == len(ref.contact_forces)
    res = load_results(out)["equilibrium"]
    assert res["in_equilibrium"] and res["force_residual"] < RELAXED
    assert main(["info", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["n_particles"] == 216 and s["forces_from"] == "file" and s["in_equilibrium"]
    assert s["equilibrium"]["force_residual"] == pytest.approx(res["force_residual"], rel=1e-9, abs=1e-15)
    assert 0 < s["rattler_fraction"] < 0.5 and s["coordination_backbone"] > s["coordination"]


def test_cli_info_flags_unrelaxed_and_accepts_options(tmp_path, capsys):
    rc = main(["info", str(DATA / "hm_compress.dump"), "--index", "1", "--forces", str(DATA / "hm_compress.local"),
               "--json"])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0 and not s["in_equilibrium"] and s["metadata"]["source"]["frame"] == 1
    path = tmp_path / "p.txt"
    loaders.write(path, random_packing(tilt=False), csv=False)
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[1:]) + "\n")  # drop the box line
    assert main(["info", str(path), "--box", "1e-2", "1.1e-2", "0.9e-2", "--law", "linear:kn=1e3,kt=0,mu=0",
                 "--density", "1000", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["law"]["name"] == "linear" and s["density"] == 1000.0 and s["n_particles"] == 30


def test_cli_liggghts_with_the_cell_of_the_data_file(capsys):
    args = ["info", str(DATA / "lig.dump"), "--forces", str(DATA / "lig.local"), "--columns", LIGGGHTS_COLUMNS,
            "--json"]
    assert main(args + ["--box", str(DATA / "hm.data")]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["in_equilibrium"] and s["equilibrium"]["force_residual"] < RELAXED
    assert main(args + ["--force-on", "2"]) == 2
    assert "force_on=1" in capsys.readouterr().err
    assert main(args + ["--box", "1", "2"]) == 2
    assert "1, 3 or 9 numbers" in capsys.readouterr().err


def test_cli_convert_to_other_formats_and_errors(tmp_path, capsys):
    out = tmp_path / "hm.xyz"
    assert main(["convert", str(DATA / "hm.data"), "-o", str(out)]) == 0
    assert "warning: not in equilibrium" in capsys.readouterr().out  # no friction forces in a data file
    assert_same_geometry(loaders.read(DATA / "hm.data"), loaders.read(out))
    bad = tmp_path / "bad.dump"
    bad.write_bytes(b"ITEM: TIMESTEP\n0\n\x00\x01garbage")
    assert main(["convert", str(bad), "-o", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "line 3" in err
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.parametrize("name", ["hm", "yade"])
def test_imported_packing_gives_moduli(name):
    """The issue's end-to-end check: an imported equilibrated packing gives moduli."""
    elasticity = pytest.importorskip("quasistatic.elasticity")
    if not hasattr(elasticity, "elastic_tensor"):
        pytest.skip("quasistatic.elasticity.elastic_tensor not available")
    p = lammps_sample("hm") if name == "hm" else loaders.read(DATA / "yade_spheres.txt",
                                                              forces=DATA / "yade_interactions.txt")
    r = elasticity.elastic_tensor(p)
    # moduli of a few hundred MPa at 100 kPa (docs/science.md §4); the affine estimate bounds them above
    assert 1e7 < r.shear_modulus < r.bulk_modulus < 1e10
    assert r.bulk_modulus <= r.bulk_affine * (1 + 1e-9)


@pytest.mark.skipif(__import__("shutil").which("lmp") is None, reason="LAMMPS (lmp) not installed")
def test_written_files_are_read_by_lammps(tmp_path):
    """LAMMPS itself reads the data and dump writers' files and writes back the same packing."""
    import subprocess
    p = random_packing(n=40)
    loaders.write(tmp_path / "q.data", p)
    loaders.write(tmp_path / "q.dump", p, timestep=7)
    script = """units si
atom_style sphere
boundary p p p
read_data q.data
write_dump all custom back.dump id type radius x y z modify format float %.17g
clear
units si
atom_style sphere
boundary p p p
read_data q.data
read_dump q.dump 7 x y z box yes
write_dump all custom back2.dump id type radius x y z modify format float %.17g
"""
    (tmp_path / "in.lmp").write_text(script)
    run = subprocess.run(["lmp", "-in", "in.lmp", "-log", "none"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stdout[-2000:]
    for name in ("back.dump", "back2.dump"):
        assert_same_geometry(p, loaders.read(tmp_path / name), rtol=1e-14)
