"""Packing.tiled and `quasistatic tile`: a periodic equilibrium repeated is the same material."""

import numpy as np
import pytest

import quasistatic as q
from quasistatic import io
from quasistatic.cli import main
from quasistatic.elasticity import elastic_tensor
from quasistatic.equilibrium import equilibrium_report
from quasistatic.lattices import lattice
from quasistatic.md import prepare_state


@pytest.fixture(scope="module")
def state_d():
    return prepare_state("D", n=60, pressure=1e6, seed=3, progress=False)


def test_tiled_md_state_has_the_same_moduli_and_stress(state_d):
    t = state_d.tiled((2, 1, 3))
    assert t.n == 6 * state_d.n and t.metadata["tiled"] == [2, 1, 3] and t.metadata["tiled_from_n"] == 60
    assert t.packing_fraction == pytest.approx(state_d.packing_fraction, rel=1e-12)
    a, b = elastic_tensor(state_d), elastic_tensor(t)
    # the same sums over six times the contacts, in another order: rounding only
    assert np.abs(b.voigt - a.voigt).max() <= 1e-12 * np.abs(a.voigt).max()
    assert b.pressure == pytest.approx(a.pressure, rel=1e-12)
    assert b.n_backbone_contacts == 6 * a.n_backbone_contacts
    ra, rb = equilibrium_report(state_d), equilibrium_report(t)
    assert rb.force_residual == pytest.approx(ra.force_residual, rel=1e-6)


def test_tiled_lattice_without_stored_forces():
    p = lattice("fcc", 2, 1e-3, 1e-4)
    t = p.tiled((3, 3, 3))
    assert t.contact_forces is None and t.n == 27 * p.n
    assert np.allclose(t.box.matrix, 3 * p.box.matrix)
    assert elastic_tensor(t).shear_modulus == pytest.approx(elastic_tensor(p).shear_modulus, rel=1e-12)


@pytest.mark.parametrize("times", [(0, 1, 1), (1, 2), (1.5, 1, 1), "x"])
def test_bad_times_are_refused(times):
    with pytest.raises(q.InputError, match="times"):
        lattice("fcc", 2).tiled(times)


def test_tile_command(tmp_path, state_d, capsys):
    f, out = tmp_path / "d.h5", tmp_path / "d4.h5"
    io.save(f, state_d)
    assert main(["tile", str(f), "--times", "2,2,1", "-o", str(out)]) == 0
    assert "240 grains" in capsys.readouterr().out
    t = io.load(out)
    assert t.n == 240 and len(t.contact_forces) == 4 * len(state_d.contact_forces)
    assert main(["tile", str(f), "--times", "2,0,1", "-o", str(tmp_path / "x.h5")]) == 2
    assert "--times" in capsys.readouterr().err and not (tmp_path / "x.h5").exists()
