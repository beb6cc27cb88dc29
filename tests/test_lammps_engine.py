"""The LAMMPS engine (quasistatic.md.lammps, ``prepare``/``compress --engine lammps``): the input
script says what our Settings say; real LAMMPS runs on 1 and 2 ranks give packings that pass
our equilibrium criteria and record engine, version, ranks and CPU time; a missing binary, a
non-zero exit and a step cap are typed errors quoting the log, and leave no output behind."""

from __future__ import annotations

import math
import os
import re
import shutil
import stat
from pathlib import Path

import pytest

from quasistatic import io
from quasistatic.cli import main
from quasistatic.equilibrium import equilibrium_report
from quasistatic.errors import InputError, LammpsError, MissingDependencyError
from quasistatic.md import Settings
from quasistatic.md import lammps as L
from quasistatic.packing import Material
from quasistatic.vocabulary import FORMER_NAMES

LMP = shutil.which("lmp")
MPIRUN = shutil.which("mpirun")
needs_lmp = pytest.mark.skipif(LMP is None, reason="LAMMPS not installed (Debian package lammps: /usr/bin/lmp); "
                                                   "the README set-up and CI install it")
needs_mpi = pytest.mark.skipif(LMP is None or MPIRUN is None,
                               reason="LAMMPS or mpirun not installed (Debian packages lammps, openmpi-bin)")
N = 100  # grains of the real runs: a few seconds each
FAST = ["--inertia-number", "1e-2", "--dt-fraction", "0.07"]


# ------------------------------------------------------------------ the input script
def _script(state: str, settings=None) -> str:
    s = Settings() if settings is None else settings
    mat = Material.glass()
    law = mat.law.with_friction(0.3)
    mu0 = L.MU0.get(state, 0.3)
    st = L.stage_for("x", 1e4, law.with_friction(mu0), s, 1e-3, mat.density, dump="final")
    return L.lammps_input([st], law, 1e-3, mat.density, s, max_steps=1000), st


def test_input_frictional_matches_settings():
    s = Settings()
    text, st = _script("D")
    law = Material.glass().law
    assert "pair_style granular" in text.splitlines()
    m = re.search(r"^pair_coeff \* \* hertz/material (\S+) (\S+) (\S+) tangential mindlin_rescale/force NULL "
                  r"(\S+) (\S+) damping tsuji$", text, re.M)
    assert m, text
    E, e, nu, td, mu = (float(x) for x in m.groups())
    assert (E, nu, td, mu) == (law.E, law.nu, 0.0, 0.3)
    # LAMMPS's tsuji eta = alpha sqrt(m* k a), k a = (4/3) E* a, is our 2 zeta sqrt(m* K_N), K_N = 2 E* a
    assert L.tsuji_alpha(e) == pytest.approx(2.0 * s.zeta_frictional * math.sqrt(1.5), rel=1e-9)
    # time step: dt_fraction tau_c at the overlap carrying P d^2 (m* = m/2, K_N = 2 E* sqrt(R* h))
    mass = 2500.0 * math.pi / 6.0 * 1e-9
    h = (1e4 * 1e-6 / (4.0 / 3.0 * law.e_star * math.sqrt(2.5e-4))) ** (2.0 / 3.0)
    kn = 2.0 * law.e_star * math.sqrt(2.5e-4 * h)
    dt = float(re.search(r"^timestep (\S+)$", text, re.M).group(1))
    assert dt == pytest.approx(s.dt_fraction * math.pi * math.sqrt(0.5 * mass / kn), rel=1e-12)
    ti = math.sqrt(mass / (1e4 * 1e-3))
    val = {k: float(v) for k, v in re.findall(r"^variable (\w+) equal ([-+0-9.e]+)$", text, re.M)}
    assert val["Pt"] == 1e4
    assert val["rgas"] == pytest.approx(s.inertia_gas / ti) and val["rdense"] == pytest.approx(s.inertia / ti)
    assert val["tset"] == pytest.approx(s.tau_frictional * ti) and val["farP"] == s.far_pressure
    assert f"neighbor {s.skin * 1e-3!r} bin" in text
    # the pressure controller: fix deform driven by the rate of each chunk, capped as ours
    assert re.search(r"^fix def all deform 1 x variable v_dL v_vL y variable v_dL v_vL z variable v_dL v_vL remap x$",
                     text, re.M)
    assert f"run {L.CHUNK} pre no post no" in text
    assert "variable r0 equal (v_Ptot-v_Pt)/(3*(v_Baff+1e-30)*v_tau)" in text
    c = s.criteria
    assert (f"variable done equal (v_Fres<{c.force!r})&&(v_Tres<{c.torque!r})&&(v_Perr<{c.pressure!r})"
            f"&&(v_Kin<{c.kinetic!r})") in text
    # the relaxation: the power quench once compacted
    assert 'then "velocity all set 0.0 0.0 0.0" "set group all omega 0.0 0.0 0.0"' in text
    assert "dump d2 all local 1 final.local c_ids[1] c_ids[2] c_fn" in text


def test_input_frictionless_and_settings_followed():
    s = Settings(zeta=0.5, dt_fraction=0.02)
    text, st = _script("A", s)
    m = re.search(r"^pair_coeff \* \* hertz/material \S+ (\S+) \S+ tangential linear_nohistory 0.0 0.0 damping tsuji$",
                  text, re.M)
    assert m and L.tsuji_alpha(float(m.group(1))) == pytest.approx(2.0 * 0.5 * math.sqrt(1.5), rel=1e-9)
    assert float(re.search(r"^timestep (\S+)$", text, re.M).group(1)) == pytest.approx(st.dt)
    assert st.dt == pytest.approx(_script("A")[1].dt / 2.0)
    # a frictionless stage relaxes by plain damped MD (no quench), a frictional one by the quench
    quench_line = 'then "velocity all set 0.0 0.0 0.0" "set group all omega 0.0 0.0 0.0"'
    assert quench_line not in text and "relaxation none" in text
    assert quench_line in _script("D")[0]
    law = Material.glass().law
    forced = L.lammps_input([st], law, 1e-3, 2500.0, s, max_steps=1000, quench="power")
    assert quench_line in forced and "relaxation power" in forced


def test_input_state_c_mixes_then_recompresses_with_friction():
    s = Settings()
    mat = Material.glass()
    law = mat.law
    a = L.stage_for("a", 1e4, law.with_friction(0.0), s, 1e-3, mat.density)
    from dataclasses import replace
    b = replace(L.stage_for("b", 1e4, law, s, 1e-3, mat.density), mix=1e-3, mix_speed=0.01, dilation=1.005,
                dump="final")
    text = L.lammps_input([a, b], law, 1e-3, mat.density, s, max_steps=1000)
    assert "change_box all x scale 1.005 y scale 1.005 z scale 1.005 remap" in text
    coeffs = re.findall(r"^pair_coeff .*$", text, re.M)
    # a history from the start (the last stage has friction), undamped frictionless mixing, then mu = 0.3
    assert "mindlin_rescale/force NULL 0.0 0.0 damping tsuji" in coeffs[0]
    assert coeffs[1].endswith("mindlin_rescale/force NULL 0.0 0.0 damping velocity")
    assert "mindlin_rescale/force NULL 0.0 0.3 damping tsuji" in coeffs[2]


def test_unknown_quench_and_bad_ranks_refused():
    with pytest.raises(InputError, match="quench must be one of"):
        L.lammps_input([_script("D")[1]], Material.glass().law, 1e-3, 2500.0, Settings(), max_steps=10,
                       quench="fire")
    for bad in (0, -1, 1.5, True):
        with pytest.raises(InputError, match="ranks must be an integer >= 1"):
            L.check_ranks(bad)


def test_compress_refuses_what_the_recipe_cannot_run():
    from dataclasses import replace

    from quasistatic.lattices import lattice
    from quasistatic.laws import Linear

    pack = lattice("fcc", 2, 1e-3, 1e-4)
    with pytest.raises(InputError, match="equal spheres only"):
        L.compress_isotropic(replace(pack, radii=pack.radii * (1.0 + 0.01 * (pack.radii > 0).cumsum() / pack.n)),
                             [1e5], progress=False)
    with pytest.raises(InputError, match="Hertz–Mindlin contacts"):
        L.compress_isotropic(pack.with_material(pack.material.with_law(Linear(1e5))), [1e5], progress=False)
    with pytest.raises(InputError, match="Hertz–Mindlin contacts"):
        L.prepare_state("D", n=50, material=pack.material.with_law(Linear(1e5)), progress=False)


# ------------------------------------------------------------------ real LAMMPS runs
def _check_file(path: Path, ranks: int, pressure: float = 1e4) -> dict:
    pack = io.load(path)
    md = pack.metadata
    assert md["engine"] == "lammps" and md["ranks"] == ranks
    assert md["engine_version"] == L.lammps_version()
    assert md["cpu_seconds"] > 0 and md["wall_seconds"] > 0
    c = Settings().criteria
    rep = equilibrium_report(pack)  # our check on the state as stored
    assert rep.force_residual <= c.force and rep.torque_residual <= c.torque
    assert abs(rep.pressure / pressure - 1.0) <= c.pressure
    assert md["residuals"]["kinetic"] <= c.kinetic
    assert pack.contact_forces is not None and pack.material.law.mu == 0.3
    assert not set(md) & set(FORMER_NAMES), "metadata under former names (docs/concepts.md glossary)"
    return md


@pytest.fixture(scope="module")
def d_state(tmp_path_factory):
    """State D, N grains, made by LAMMPS on 1 rank through the CLI."""
    if LMP is None:
        pytest.skip("LAMMPS not installed (Debian package lammps)")
    out = tmp_path_factory.mktemp("lammps") / "D.h5"
    # a faster dense compaction and a longer step than the defaults: 27 000 steps instead of 137 000
    assert main(["prepare", "--engine", "lammps", "--state", "D", "--n", str(N), "--seed", "1", *FAST, "--quiet",
                 "-o", str(out)]) == 0
    return out


@needs_lmp
def test_real_lammps_d_one_rank(d_state):
    md = _check_file(d_state, 1)
    assert 0.55 < md["packing_fraction"] < 0.62
    assert md["settings"]["inertia"] == 1e-2 and md["settings"]["dt_fraction"] == 0.07  # honoured, recorded
    log = io.load_log(d_state)  # the thermo history under our /log names
    assert len(log["step"]) > 10 and log["step"][-1] <= md["steps"]
    assert abs(log["p_ratio"][-1] - 1.0) < 1e-3 and log["packing_fraction"][-1] == pytest.approx(
        md["packing_fraction"], abs=1e-3)
    assert "pair_style granular" in io.load_results(d_state)["lammps"]["input"]
    assert not [p for p in d_state.parent.iterdir() if p.name.startswith(".")], "run folder left behind"


@needs_mpi
def test_real_lammps_d_two_ranks(d_state, tmp_path):
    """State D relaxed again at its pressure on 2 ranks (its springs restart at zero): a few
    thousand steps, where a whole preparation takes ~1e5, each paying the ranks' exchanges."""
    out = tmp_path / "D2.h5"
    assert main(["compress", str(d_state), "--engine", "lammps", "--ranks", "2", "--pressures", "1e4", "--quiet",
                 "-o", str(out)]) == 0
    _check_file(out, 2)


@needs_mpi
@pytest.mark.slow
def test_real_lammps_prepare_two_ranks(tmp_path):
    out = tmp_path / "D2.h5"
    assert main(["prepare", "--engine", "lammps", "--ranks", "2", "--state", "D", "--n", str(N), "--seed", "2",
                 "--quiet", "-o", str(out)]) == 0
    _check_file(out, 2)


@needs_lmp
def test_real_lammps_compress(d_state, tmp_path):
    out = tmp_path / "path.h5"
    assert main(["compress", str(d_state), "--engine", "lammps", "--pressures", "2e4", "--quiet",
                 "-o", str(out)]) == 0
    pack = io.load(out)
    md = pack.metadata
    assert md["engine"] == "lammps" and md["pressure_target"] == 2e4
    rep = equilibrium_report(pack)
    assert rep.force_residual <= 1e-4 and abs(rep.pressure / 2e4 - 1.0) <= 1e-4
    assert "prepare_cpu_seconds" in md  # the preparation's CPU kept apart from the path's


@needs_lmp
def test_real_lammps_step_cap(tmp_path, capsys):
    """A cap far too short for the compaction: the step-cap error, quoting the log; no output."""
    out = tmp_path / "capped.h5"
    assert main(["prepare", "--engine", "lammps", "--state", "D", "--n", "50", "--max-inertial-times", "0.5",
                 "--quiet", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "hit its step cap at step" in err and err.rstrip().splitlines()[-1].startswith("STEPCAP stage 1 step")
    assert not out.exists() and not list(tmp_path.iterdir())


@needs_lmp
@pytest.mark.slow
def test_real_lammps_state_c(tmp_path):
    """C: A's frictionless assembly dilated, mixed, recompressed with friction, all in one script."""
    pack, lr, log, text = L.prepare_state("C", n=N, seed=1, progress=False, workdir=tmp_path, return_run=True)
    assert "MIXING stage 2" in lr.log and "REACHED stage 2" in lr.log
    rep = equilibrium_report(pack)
    assert rep.force_residual <= 1e-4 and pack.metadata["residuals"]["kinetic"] <= 1e-8
    assert pack.metadata["state"] == "C" and pack.metadata["mu0"] == 0.0


# ------------------------------------------------------------------ failures with a fake lmp
def _fake_lmp(folder: Path, body: str) -> Path:
    exe = folder / "lmp"
    exe.write_text("#!/bin/sh\n" + body)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return exe


LOG_LINES = [f"fake log line {k}" for k in range(30)]


def test_fake_lmp_nonzero_exit(tmp_path, capsys, monkeypatch):
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    lines = "\\n".join(LOG_LINES + ["ERROR: Lost atoms: original 100 current 99"])
    _fake_lmp(bin_, f"printf '{lines}\\n' > log.lammps\nexit 3\n")
    monkeypatch.setenv("PATH", f"{bin_}{os.pathsep}{os.environ['PATH']}")
    work = tmp_path / "work"
    work.mkdir()
    out = work / "D.h5"
    assert main(["prepare", "--engine", "lammps", "--state", "D", "--n", "50", "--quiet", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "LAMMPS exited with status 3" in err and "ERROR: Lost atoms" in err
    assert "fake log line 29" in err and "fake log line 10" not in err  # the last lines only
    assert not list(work.iterdir()), "output or run folder left behind"
    with pytest.raises(LammpsError) as info:
        L.prepare_state("D", n=50, progress=False, workdir=work)
    assert info.value.reason == "exit" and info.value.log_tail.splitlines()[-1].startswith("ERROR: Lost atoms")
    assert not list(work.iterdir())


def test_fake_lmp_step_cap(tmp_path, monkeypatch):
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    _fake_lmp(bin_, "printf 'LAMMPS (29 Sep 2021)\\nSTEPCAP stage 1 step 5000 Fres 1e-2\\nFINISHED\\n' > log.lammps\n")
    monkeypatch.setenv("PATH", f"{bin_}{os.pathsep}{os.environ['PATH']}")
    with pytest.raises(LammpsError, match="hit its step cap at step 5000") as info:
        L.prepare_state("D", n=50, progress=False, workdir=tmp_path / "work")
    assert info.value.reason == "step_cap"
    assert not list((tmp_path / "work").iterdir())


def test_fake_lmp_no_final_state(tmp_path, monkeypatch):
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    _fake_lmp(bin_, "printf 'LAMMPS (29 Sep 2021)\\nFINISHED\\n' > log.lammps\n")
    monkeypatch.setenv("PATH", f"{bin_}{os.pathsep}{os.environ['PATH']}")
    with pytest.raises(LammpsError, match="without writing final.dump"):
        L.prepare_state("D", n=50, progress=False, workdir=tmp_path / "work")


def test_killed_run_leaves_nothing(tmp_path):
    """SIGTERM to a prepare whose LAMMPS runs: LAMMPS stopped, no output, no run folder."""
    import signal
    import subprocess
    import sys
    import time

    bin_ = tmp_path / "bin"
    bin_.mkdir()
    _fake_lmp(bin_, "echo started > started\nexec sleep 60\n")
    work = tmp_path / "work"
    work.mkdir()
    env = dict(os.environ, PATH=f"{bin_}{os.pathsep}{os.environ['PATH']}")
    proc = subprocess.Popen([sys.executable, "-m", "quasistatic", "prepare", "--engine", "lammps", "--n", "50",
                             "--quiet", "-o", str(work / "D.h5")], env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not list(work.glob(".lammps-run-*/started")) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert list(work.glob(".lammps-run-*/started")), "the fake LAMMPS did not start"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err, err
    assert not list(work.iterdir()), list(work.iterdir())


def test_missing_binaries(tmp_path, capsys, monkeypatch):
    out = tmp_path / "D.h5"
    assert main(["prepare", "--engine", "lammps", "--lmp", str(tmp_path / "nowhere" / "lmp"), "--n", "50", "--quiet",
                 "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "not found: install the Debian package lammps" in err and not out.exists()
    with pytest.raises(MissingDependencyError, match="Debian package lammps"):
        L.find_executables(str(tmp_path / "nowhere"), 1)
    # two ranks need mpirun: a PATH with a fake lmp only
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    _fake_lmp(bin_, "exit 0\n")
    monkeypatch.setenv("PATH", str(bin_))
    with pytest.raises(MissingDependencyError, match="openmpi-bin"):
        L.find_executables(None, 2)
    assert main(["prepare", "--engine", "lammps", "--ranks", "2", "--n", "50", "--quiet", "-o", str(out)]) == 2
    assert "mpirun not found" in capsys.readouterr().err and not list(tmp_path.glob("D.h5*"))


@pytest.mark.parametrize("argv, words", [
    (["--ranks", "2"], "--ranks is an option of --engine lammps"),
    (["--lmp", "lmp"], "--lmp is an option of --engine lammps"),
    (["--engine", "lammps", "--ranks", "0"], "--ranks must be an integer >= 1, got 0"),
    (["--engine", "lammps", "--checkpoint", "{tmp}/x.ckpt"], "--checkpoint cannot be used with --engine lammps"),
    (["--engine", "lammps", "--checkpoint-interval", "10"], "--checkpoint-interval cannot be used with --engine"),
])
def test_engine_options_refused(tmp_path, capsys, argv, words):
    out = tmp_path / "o.h5"
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert main(["prepare", "--n", "50", "--quiet", *argv, "-o", str(out)]) == 2
    assert words in capsys.readouterr().err
    assert not out.exists()
