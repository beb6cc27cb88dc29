"""The main job (``quasistatic demo``) runs end to end on a tiny system and prints computed numbers."""


from quasistatic.cli import main
from quasistatic.elasticity import elastic_tensor
from quasistatic.io import load


def test_demo_small(tmp_path, capsys):
    assert main(["demo", "--n", "60", "--states", "D", "-o", str(tmp_path), "--quiet"]) == 0
    assert (tmp_path / "report.md").stat().st_size > 0
    out = capsys.readouterr().out
    row = [line for line in out.splitlines() if line.strip().startswith("D ")][0].split()
    r = elastic_tensor(load(tmp_path / "state_D.h5"))
    # the printed numbers are those of the saved packing
    assert float(row[1]) == round(r.packing_fraction, 4)
    assert float(row[4]) == round(r.bulk_modulus / 1e6, 1)
    assert float(row[6]) == round(r.wave_speed_p)
    assert 0.5 < r.packing_fraction < 0.7 and r.shear_modulus > 0


def test_demo_c_continues_from_a(tmp_path, capsys):
    assert main(["demo", "--n", "40", "--states", "A,C", "-o", str(tmp_path), "--quiet", "--no-report"]) == 0
    assert "it starts from A's frictionless assembly" in capsys.readouterr().out
    assert load(tmp_path / "state_C.h5").metadata["assembly"].startswith("continued from")
    assert not list(tmp_path.glob(".assembly*"))


def test_demo_rejects_unknown_state(capsys):
    assert main(["demo", "--states", "E"]) == 2
    assert "unknown state" in capsys.readouterr().err
