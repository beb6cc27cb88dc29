"""``quasistatic study`` and ``quasistatic report`` end to end on tiny packings."""

import json
import shutil

import numpy as np
import pytest

from quasistatic.cli import main
from quasistatic.elasticity import elastic_tensor
from quasistatic.io import load, load_series, save
from quasistatic.study import TABLE_HEADERS, power_law_fit

ARGS = ["--n", "40", "--seeds", "1", "--states", "A,D", "--pressures", "1e4,1e5", "--quiet"]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    assert main(["study", *ARGS, "-o", str(d)]) == 0
    assert main(["report", str(d), "--quiet"]) == 0
    return d


def _table(report: str) -> dict:
    lines = report.splitlines()
    k = lines.index("## Table at the lowest pressure")
    head = [c.strip() for c in lines[k + 2].strip("|").split("|")]
    assert head == TABLE_HEADERS
    rows = {}
    for line in lines[k + 4:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = dict(zip(head, cells))
    return rows


def test_study_writes_series(study):
    for state in "AD":
        packs, labels = load_series(study / f"{state}_seed1.h5")
        assert labels == ["10000", "100000"] and len(packs) == 2
        assert packs[0].metadata["state"] == state and packs[0].n == 40
    assert not (study / ".checkpoints").exists()


def test_report_table_matches_elastic_tensor(study):
    rows = _table((study / "report.md").read_text(encoding="utf-8"))
    assert set(rows) == {"A", "D"}
    for state, row in rows.items():
        r = elastic_tensor(load(study / f"{state}_seed1.h5", 0))
        assert row["Φ"] == f"{r.packing_fraction:.4f}"
        assert row["z*"] == f"{r.coordination_backbone:.3f}"
        assert row["x0 (%)"] == f"{100 * r.rattler_fraction:.2f}"
        assert row["B (MPa)"] == f"{r.bulk_modulus / 1e6:.3f}"
        assert row["G (MPa)"] == f"{r.shear_modulus / 1e6:.3f}"
        assert row["V_P (m/s)"] == f"{r.wave_speed_p:.1f}"
        assert row["V_S (m/s)"] == f"{r.wave_speed_s:.1f}"


def test_report_numbers_match_moduli_json(study, capsys):
    data = json.loads((study / "report.json").read_text())
    checked = 0
    for s in data["samples"]:
        for row in s["rows"]:
            capsys.readouterr()
            assert main(["moduli", str(study / s["file"]), "--json", "--index", str(row["index"])]) == 0
            m = json.loads(capsys.readouterr().out)
            for name in ("packing_fraction", "coordination_backbone", "rattler_fraction", "bulk_modulus",
                         "shear_modulus", "wave_speed_p", "wave_speed_s", "pressure"):
                assert row[name] == pytest.approx(m[name], rel=1e-12, abs=0), (s["file"], name)
            checked += 1
    assert checked == 4


def test_report_contents_and_figures(study):
    text = (study / "report.md").read_text(encoding="utf-8")
    for section in ("## Wave speeds against pressure", "## Moduli against z* and Φ", "## Stability and classification",
                    "## Provenance", "exponent b", "quasistatic 0.", "numpy", "scipy", '"dt_fraction"'):
        assert section in text
    figs = sorted((study / "report_figures").glob("*.png"))
    assert [f.name for f in figs] == ["moduli_vs_phi.png", "moduli_vs_zstar.png", "speeds_vs_pressure.png"]
    for f in figs:
        assert f.stat().st_size > 1000 and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"report_figures/{f.name}" in text
    assert "stable" in text or "unstable" in text or "marginal" in text


def test_report_goes_on_past_a_packing_without_moduli(study, tmp_path):
    """An unstable equilibrium (frictionless simple cubic: negative prestress directions) has
    no moduli: the report says so, leaves it out of the fits and reports the rest."""
    from quasistatic.lattices import lattice
    from quasistatic.packing import Material

    d = tmp_path / "with_unstable"
    shutil.copytree(study, d)
    glass = Material.glass()
    sc = lattice("sc", cells=3, diameter=1e-3, overlap=1e-5, material=glass.with_law(glass.law.with_friction(0.0)))
    save(d / "X_sc.h5", sc)
    assert main(["report", str(d), "--quiet"]) == 0
    text = (d / "report.md").read_text(encoding="utf-8")
    assert "Packings without moduli" in text and "| X_sc.h5 | 0 |" in text and "IndefiniteStiffnessError" in text
    assert "not classified: no packing of the file has moduli" in text
    data = json.loads((d / "report.json").read_text())
    x = [s for s in data["samples"] if s["file"] == "X_sc.h5"][0]
    assert x["rows"][0]["bulk_modulus"] is None and x["rows"][0]["coordination_backbone"] == pytest.approx(6.0)
    # the other samples' numbers are unchanged
    assert _table(text)["A"] == _table((study / "report.md").read_text(encoding="utf-8"))["A"]


def test_power_law_fit_exact_and_errors():
    p = np.geomspace(1e4, 1e8, 5)
    f = power_law_fit(p, 123.4 * (p / 1e4) ** 0.2345, x_ref=1e4)
    assert abs(f.exponent - 0.2345) < 1e-12 and f.prefactor == pytest.approx(123.4, rel=1e-12)
    assert f.exponent_err < 1e-12 and f.n_points == 5
    rng = np.random.default_rng(0)
    g = power_law_fit(p, 100 * p ** 0.25 * np.exp(0.01 * rng.normal(size=5)))
    assert 0 < g.exponent_err < 0.01 and g.prefactor_err > 0
    assert np.isnan(power_law_fit([1, 2], [1, 2]).exponent_err)


def test_study_resumes_without_recomputing(study, tmp_path, capsys):
    d = tmp_path / "s"
    shutil.copytree(study, d)
    before = {f.name: f.stat().st_mtime_ns for f in d.glob("*.h5")}
    capsys.readouterr()
    assert main(["study", *ARGS[:-1], "-o", str(d)]) == 0
    err = capsys.readouterr().err
    assert err.count("exists, skipped") == 2 and "preparing" not in err
    assert {f.name: f.stat().st_mtime_ns for f in d.glob("*.h5")} == before
    # a killed study: the prepared packing is checkpointed, only the compression is redone
    p0 = load(d / "D_seed1.h5", 0)
    (d / ".checkpoints").mkdir()
    save(d / ".checkpoints" / "D_seed1_prepared.h5", p0)
    (d / "D_seed1.h5").unlink()
    assert main(["study", *ARGS[:-1], "-o", str(d)]) == 0
    err = capsys.readouterr().err
    assert "D_seed1: prepared packing loaded" in err and "preparing" not in err
    np.testing.assert_array_equal(load(d / "D_seed1.h5", 0).positions, p0.positions)


def test_study_makes_the_a_c_assembly_once(tmp_path, capsys):
    d = tmp_path / "ac"
    args = ["--n", "40", "--seeds", "1", "--states", "A,C", "--pressures", "1e4", "-o", str(d)]
    assert main(["study", *args]) == 0
    err = capsys.readouterr().err
    assert "C_seed1: preparing 40 grains at 10000 Pa, from the frictionless assembly" in err
    assert not (d / ".checkpoints").exists()  # the shared stage is dropped once both used it
    c = load(d / "C_seed1.h5", 0)
    from quasistatic.md import prepare_state

    alone = prepare_state("C", n=40, pressure=1e4, seed=1, progress=False)
    np.testing.assert_array_equal(c.positions, alone.positions)


def test_report_errors_name_the_file(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path) in err and "no *.h5" in err and err.count("\n") == 1
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "junk.h5" in err and err.count("\n") == 1


def test_study_rejects_bad_input(tmp_path, capsys):
    assert main(["study", "--states", "E", "-o", str(tmp_path)]) == 2
    assert "unknown state" in capsys.readouterr().err
    assert main(["study", "--pressures", "1e5,1e4", "-o", str(tmp_path)]) == 2
    assert "increase" in capsys.readouterr().err
