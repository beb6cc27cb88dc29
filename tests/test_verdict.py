"""One equilibrium verdict for every command, the law used in every result, --traceback after
the command, and tables that fit a 100-column terminal."""

from __future__ import annotations

import json

import numpy as np
import pytest

import quasistatic as q
from quasistatic.cli import main
from quasistatic.equilibrium import equilibrium_report, grain_forces
from quasistatic.errors import EquilibriumError, InputError
from quasistatic.io import save
from quasistatic.lattices import lattice
from quasistatic.laws import HertzMindlin, Linear, describe_law, law_record, parse_law_given
from quasistatic.network import network_summary
from quasistatic.verdict import FAR, IN, NEAR, verdict, verdict_lines

VERDICT_COMMANDS = ("info", "convert", "moduli", "stability", "network", "texture")
LAW_COMMANDS = ("info", "moduli", "stability", "network", "texture", "classify")


def fcc_with_forces(eps: float, tiny_negative: bool = False, seed: int = 0):
    """An FCC packing whose contact forces (as if from a file) are the law's times
    (1 + eps·noise): residual about eps; ``tiny_negative``: one normal force of −1.8e-7 N."""
    p = lattice("fcc", 2, 1e-3, 2e-4)
    c = q.find_contacts(p)
    fn = c.normal_force * (1 + eps * np.random.default_rng(seed).standard_normal(len(c)))
    if tiny_negative:
        fn[0] = -1.8e-7
    return p.with_forces(q.ContactForces(c.i, c.j, c.image, fn, np.zeros((len(c), 3))))


def run(capsys, argv):
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 0, err
    return out, err


def command_args(command, path, tmp_path, far):
    extra = {"convert": ["-o", str(tmp_path / "out.h5")], "moduli": ["--allow-unbalanced"] if far else []}
    return [command, str(path), *extra.get(command, [])]


@pytest.mark.parametrize("eps, level, tiny", [(0.0, IN, False), (1e-3, NEAR, False), (0.1, FAR, True)])
def test_six_commands_give_the_same_verdict(tmp_path, capsys, eps, level, tiny):
    path = tmp_path / "p.h5"
    save(path, fcc_with_forces(eps, tiny))
    verdicts = {}
    for command in VERDICT_COMMANDS:
        args = command_args(command, path, tmp_path, level == FAR)
        out, _ = run(capsys, args + ["--json"])
        verdicts[command] = json.loads(out)["equilibrium_verdict"]
        (tmp_path / "out.h5").unlink(missing_ok=True)
    first = verdicts["info"]
    assert first["level"] == level and first["verdict"].startswith(level)
    assert all(v == first for v in verdicts.values()), verdicts
    assert (first["n_tensile"] == 1 and first["min_normal_force"] == -1.8e-7) if tiny else first["n_tensile"] == 0
    lines = verdict_lines(first)
    assert [k for k, _ in lines][:5] == ["equilibrium", "max net force / <F_N>", "mean net force / <|f_c|>",
                                         "max net torque / (<F_N> d)", "criterion"]
    for command in VERDICT_COMMANDS:
        out, _ = run(capsys, command_args(command, path, tmp_path, level == FAR))
        (tmp_path / "out.h5").unlink(missing_ok=True)
        text = out.splitlines()
        for label, value in lines:  # same words and numbers, label and value on one line
            assert any(label in t and t.rstrip().endswith(value) for t in text), (command, label, value, out)


def test_words_and_thresholds():
    rep = equilibrium_report(fcc_with_forces(1e-3))
    v = verdict(rep)
    r = max(rep.force_residual, rep.torque_residual)
    assert 1e-4 < r <= 1e-2 and v.level == NEAR and v.words == f"near equilibrium: moduli reliable to ~{r:.1e}"
    assert verdict(rep, tolerance=1e-2).words == IN
    assert verdict(equilibrium_report(fcc_with_forces(0.1))).words == "far from equilibrium: relax it first"
    assert "in <= 0.0001 < near <= 0.01 < far" in v.criterion


def test_mean_residual_is_yades_unbalanced_force():
    """YADE Shop::unbalancedForce: mean over bodies of |net force| / mean over contacts of |F_N + F_T|."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from builders import disordered_fcc

    p = disordered_fcc(noise=5e-5)
    c = q.find_contacts(p)
    force, _ = grain_forces(c, p.radii)
    expected = np.linalg.norm(force, axis=1).mean() / np.linalg.norm(c.force_vectors(), axis=1).mean()
    assert equilibrium_report(p).unbalanced_force == pytest.approx(expected, rel=1e-12)


def test_network_takes_a_tiny_negative_normal_force_as_zero():
    p = fcc_with_forces(0.0, tiny_negative=True)
    s = network_summary(p)
    assert s.mean_normal_force > 0 and s.force_density is not None
    c = q.find_contacts(p)
    fn = c.normal_force.copy()
    fn[0] = -0.5 * fn[1]  # a real tension, not round-off: still refused
    bad = p.with_forces(q.ContactForces(c.i, c.j, c.image, fn, np.zeros((len(c), 3))))
    with pytest.raises(InputError, match="negative normal force"):
        network_summary(bad)


def test_moduli_refuses_far_from_equilibrium_in_the_verdicts_words(tmp_path, capsys):
    path = tmp_path / "p.h5"
    save(path, fcc_with_forces(0.1))
    assert main(["moduli", str(path)]) == 2
    assert "far from equilibrium: relax it first" in capsys.readouterr().err


def test_law_provenance():
    law, given = parse_law_given("hertz-mindlin:E=1e9")
    assert law == HertzMindlin(1e9) and given == ("E",)
    rec = law_record(law, given)
    assert rec == {"name": "hertz-mindlin", "parameters": {"E": {"value": 1e9, "source": "given"},
                                                             "nu": {"value": 0.3, "source": "default of glass"},
                                                             "mu": {"value": 0.3, "source": "default of glass"}}}
    assert describe_law(rec) == "hertz-mindlin E=1e+09 (given), nu=0.3, mu=0.3 (defaults of glass)"
    assert describe_law(law_record(Linear(2.0), ("kn",))) == "linear kn=2 (given), kt=1, mu=0.3 (defaults)"
    assert describe_law(law_record(HertzMindlin(), others="file")) == "hertz-mindlin E=7e+10, nu=0.3, mu=0.3 (file)"


def test_partial_law_named_on_stderr_and_in_every_result(tmp_path, capsys):
    path = tmp_path / "p.h5"
    save(path, fcc_with_forces(0.0))
    words = "hertz-mindlin E=1e+09 (given), nu=0.3, mu=0.3 (defaults of glass)"
    for command in LAW_COMMANDS:
        out, err = run(capsys, [command, str(path), "--law", "hertz-mindlin:E=1e9"])
        assert err.splitlines()[0] == f"quasistatic {command}: law: {words}"
        assert any(t.rstrip().endswith(words) and "law" in t for t in out.splitlines()), (command, out)
        out, _ = run(capsys, [command, str(path), "--law", "hertz-mindlin:E=1e9", "--json"])
        law = json.loads(out)["law"]
        assert law["parameters"]["E"] == {"value": 1e9, "source": "given"}
        assert law["parameters"]["mu"] == {"value": 0.3, "source": "default of glass"}
        out, err = run(capsys, [command, str(path), "--json"])  # no --law: the file's law, no stderr line
        assert "law:" not in err
        assert {p["source"] for p in json.loads(out)["law"]["parameters"].values()} == {"file"}
    full = run(capsys, ["info", str(path), "--law", "hertz-mindlin:E=1e9,nu=0.2,mu=0.1"])[1]
    assert "law:" not in full  # nothing taken by default: nothing to say


def test_traceback_after_the_command(tmp_path, capsys):
    path = tmp_path / "p.h5"
    save(path, fcc_with_forces(0.1))
    assert main(["moduli", str(path)]) == 2
    capsys.readouterr()
    with pytest.raises(EquilibriumError):
        main(["moduli", str(path), "--traceback"])
    with pytest.raises(EquilibriumError):
        main(["--traceback", "moduli", str(path)])


def test_info_of_an_md_packing_fits_100_columns(tmp_path, capsys, monkeypatch):
    from quasistatic.md import prepare_state

    p = prepare_state("A", n=40, pressure=1e4, seed=2, progress=False)
    assert max(len(str(v)) for v in p.metadata.values()) > 100  # the MD settings: a long value
    monkeypatch.chdir(tmp_path)  # file names as typed (a long path is the user's own width)
    path = "md.h5"
    save(path, p)
    for argv in (["info", path], ["convert", path, "-o", "md.xyz"]):
        out, _ = run(capsys, argv)
        assert max(map(len, out.splitlines())) <= 100, out
    out, _ = run(capsys, ["info", str(path), "--json"])
    assert json.loads(out)["metadata"] == json.loads(json.dumps(q.load(path).metadata))
