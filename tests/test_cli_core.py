"""The CLI surface of the analysis core: lattice, moduli, info; errors are one line, exit 2."""

import json

import numpy as np
import pytest

from quasistatic.cli import main
from quasistatic.elasticity import elastic_tensor
from quasistatic.io import load


def test_lattice_then_moduli_json(tmp_path, capsys):
    f = tmp_path / "fcc.h5"
    assert main(["lattice", "fcc", "--cells", "3", "--diameter", "2e-3", "--overlap", "1e-4", "-o", str(f)]) == 0
    capsys.readouterr()
    assert main(["moduli", str(f), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("voigt", "bulk_modulus", "shear_modulus", "wave_speed_p", "wave_speed_s", "packing_fraction",
                "coordination", "coordination_backbone", "rattler_fraction", "n_particles", "solver"):
        assert key in d
    ref = elastic_tensor(load(f))
    assert np.allclose(d["voigt"], ref.voigt, rtol=1e-14, atol=0)
    assert d["n_particles"] == 108 and d["coordination"] == 12
    assert main(["moduli", str(f), "--no-prestress", "--json"]) == 0
    d0 = json.loads(capsys.readouterr().out)
    assert d0["bulk_modulus"] != d["bulk_modulus"] and d0["prestress"] is False


def test_moduli_iterative_solver_options(tmp_path, capsys):
    f = tmp_path / "fcc.h5"
    assert main(["lattice", "fcc", "--cells", "3", "--diameter", "2e-3", "--overlap", "1e-4", "-o", str(f)]) == 0
    ref = elastic_tensor(load(f))
    capsys.readouterr()
    # CG with multigrid at a residual of 1e-10: the quadratic form is then exact to ~1e-10 or better
    assert main(["moduli", str(f), "--solver", "cg-amg", "--cg-tolerance", "1e-10", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["solver"]["method"].startswith("cg")
    assert d["bulk_modulus"] == pytest.approx(ref.bulk_modulus, rel=1e-9)
    assert main(["moduli", str(f), "--cg-tolerance", "2"]) == 2
    assert "--cg-tolerance must lie in (0, 1)" in capsys.readouterr().err


def test_moduli_table_and_info(tmp_path, capsys):
    f = tmp_path / "bcc.h5"
    main(["lattice", "bcc", "-o", str(f)])
    capsys.readouterr()
    assert main(["moduli", str(f)]) == 0
    out = capsys.readouterr().out
    assert "tangent elastic tensor" in out and "V_P" in out
    assert main(["info", str(f)]) == 0
    out = capsys.readouterr().out
    assert "z* = 8.0000" in out and "bcc" in out


def test_law_override_frictionless(tmp_path, capsys):
    f = tmp_path / "fcc.h5"
    main(["lattice", "fcc", "-o", str(f)])
    capsys.readouterr()
    assert main(["moduli", str(f), "--law", "linear:kn=1e3,kt=0,mu=0", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["solver"]["rotations"] is False
    # FCC closed form with prestress (docs/theory.md §6): C11 = 2 (kn − F_N/L) / a, F_N = kn h
    p = load(f)
    a = p.box.matrix[0, 0] / 3
    length = a / np.sqrt(2)
    fn = 1e3 * (2 * p.radii[0] - length)
    assert d["voigt"][0][0] == pytest.approx(2 * (1e3 - fn / length) / a, rel=1e-10)


def test_errors_are_one_line(tmp_path, capsys):
    assert main(["moduli", str(tmp_path / "missing.h5")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such file" in err
    (tmp_path / "junk.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    assert main(["info", str(tmp_path / "junk.h5")]) == 2
    assert "error" in capsys.readouterr().err
    f = tmp_path / "sc.h5"
    main(["lattice", "sc", "-o", str(f)])
    capsys.readouterr()
    assert main(["moduli", str(f), "--law", "linear:kn=1e3,kt=0,mu=0"]) == 2
    err = capsys.readouterr().err
    assert "not positive definite" in err and "stability" in err
    with pytest.raises(SystemExit):
        main(["moduli", str(f), "--law", "spring:k=1"])


def test_unbalanced_packing_refused(tmp_path, capsys):
    import sys
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from builders import disordered_fcc

    from quasistatic.io import save
    f = tmp_path / "u.h5"
    save(f, disordered_fcc(noise=5e-5))
    assert main(["moduli", str(f)]) == 2
    assert "far from equilibrium" in capsys.readouterr().err
    assert main(["moduli", str(f), "--allow-unbalanced", "--json"]) == 0
