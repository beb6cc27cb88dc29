"""HDF5 schema: exact round trips, atomic writes, clear errors on bad files."""

import h5py
import numpy as np
import pytest
from builders import disordered_fcc

import quasistatic as q
from quasistatic import io
from quasistatic.lattices import lattice


def _same(a, b):
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.radii, b.radii)
    assert a.box == b.box and a.material == b.material and a.metadata == b.metadata
    if a.contact_forces is None:
        assert b.contact_forces is None
    else:
        for f in ("i", "j", "image", "normal_force", "tangential_force"):
            assert np.array_equal(getattr(a.contact_forces, f), getattr(b.contact_forces, f))


def test_round_trip_exact(tmp_path):
    p = disordered_fcc()
    p = q.Packing(p.positions, p.radii, p.box, q.Material(q.Linear(1e3, 0, 0), 1000.0, "soft"),
                  {"seed": 3, "note": "é"}, p.contact_forces)
    f = tmp_path / "p.h5"
    io.save(f, p, series=[p, lattice("sc", 2)], labels=["a", "b"], log={"t": [0, 1], "P": [1.0, 2.0]},
            results={"moduli": {"B": 1.5}})
    _same(p, io.load(f))
    packs, labels = io.load_series(f)
    assert labels == ["a", "b"]
    _same(p, packs[0])
    assert io.load(f, index=-1).n == 8
    assert np.array_equal(io.load_log(f)["P"], [1.0, 2.0])
    assert io.load_results(f) == {"moduli": {"B": 1.5}}


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    f = tmp_path / "p.h5"
    io.save(f, lattice("fcc", 2))
    before = f.read_bytes()

    class Boom(q.Packing):
        pass

    with pytest.raises(TypeError):
        io.save(f, lattice("fcc", 2), log={"bad": object()})
    assert f.read_bytes() == before
    assert [x.name for x in tmp_path.iterdir()] == ["p.h5"]


def test_written_files_get_the_usual_mode(tmp_path):
    """Files are written through a private temporary (mkstemp, 0600); the result has the mode
    a plain open() gives under the current umask (set here to 022: 0644)."""
    import os
    import stat

    old = os.umask(0o022)
    try:
        f = tmp_path / "p.h5"
        io.save(f, lattice("fcc", 2))
        assert stat.S_IMODE(f.stat().st_mode) == 0o644
    finally:
        os.umask(old)


def test_bad_files(tmp_path):
    f = tmp_path / "p.h5"
    io.save(f, lattice("fcc", 2))
    data = f.read_bytes()
    (tmp_path / "trunc.h5").write_bytes(data[: len(data) // 2])
    with pytest.raises(q.FileFormatError, match="trunc.h5"):
        io.load(tmp_path / "trunc.h5")
    with h5py.File(tmp_path / "foreign.h5", "w") as g:
        g["x"] = 1
    with pytest.raises(q.FileFormatError, match="not a quasistatic file"):
        io.load(tmp_path / "foreign.h5")
    with h5py.File(f, "a") as g:
        g.attrs["schema_version"] = io.SCHEMA_VERSION + 1
    with pytest.raises(q.FileFormatError, match="newer"):
        io.load(f)
    (tmp_path / "text.h5").write_text("hello")
    with pytest.raises(q.FileFormatError, match="text.h5"):
        io.load(tmp_path / "text.h5")
    with pytest.raises(q.FileFormatError, match="no such file"):
        io.load(tmp_path / "missing.h5")


def test_corrupt_dataset_is_reported(tmp_path):
    f = tmp_path / "p.h5"
    io.save(f, lattice("fcc", 2))
    with h5py.File(f, "a") as g:
        del g["packing/radii"]
        g["packing/radii"] = -np.ones(32)
    with pytest.raises(q.FileFormatError, match="radii"):
        io.load(f)
