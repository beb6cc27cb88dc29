"""Hostile arguments, impossible physics and resource bombs: refused with exit status 2 and a
one-line message, never a traceback, never an output file, never a changed input.

Each CLI case runs in-process (``quasistatic.cli.main``) on a tiny lattice; the MD limit is
checked on a 108-grain FCC compressed to 1e12 Pa (the law's overlap limit is crossed within a
second) and on the check itself.  The broken-pipe cases run in a subprocess whose stdout
reader closes early.  Every registered subcommand joins the generic cases by default.
"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from quasistatic import resources
from quasistatic.cli import COMMANDS, build_parser, main
from quasistatic.contacts import MAX_RELATIVE_OVERLAP
from quasistatic.errors import InputError, LawValidityError, ResourceError
from quasistatic.lattices import lattice
from quasistatic.laws import parse_law

QUASISTATIC = [sys.executable, "-m", "quasistatic.cli"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """x.h5: FCC 2^3 cells (32 grains); x3.h5: 3^3 cells (108 grains), the MD start."""
    d = tmp_path_factory.mktemp("inputs")
    for name, cells in (("x.h5", "2"), ("x3.h5", "3")):
        assert main(["lattice", "fcc", "--cells", cells, "--diameter", "1e-3", "--overlap", "1e-5",
                     "-o", str(d / name)]) == 0
    return d


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_cli(argv, capsys) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``quasistatic ARGV`` in-process (argparse's errors included)."""
    capsys.readouterr()
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


# ------------------------------------------------------------------- refused CLI invocations
# (id, argv with IN = an input file and OUT = the output path, key words of the message)
CASES = [
    # §3 physics: the contact law's range, non-finite derived quantities
    ("compress-beyond-law", ["compress", "IN3", "--pressures", "1e12", "--quiet", "-o", "OUT"],
     ["md phase 'compress 1e+12'", "target pressure 1e+12 Pa is beyond the contact law", "limit 0.05"]),
    ("compress-at-law-limit", ["compress", "IN3", "--pressures", "1.2e9", "--quiet", "-o", "OUT"],
     ["contact overlap h/(R_i+R_j) = 0.05", "exceeds the validity limit 0.05", "at P = ", "target 1.2e+09 Pa"]),
    ("prepare-beyond-law", ["prepare", "--n", "20", "--pressure", "1e12", "--quiet", "-o", "OUT"],
     ["md phase 'compact'", "target pressure 1e+12 Pa is beyond the contact law"]),
    ("triaxial-beyond-law", ["triaxial", "IN3", "--pressure", "1e11", "--to", "0.1", "--inertia-number", "1e-3",
                             "--quiet", "-o", "OUT"], ["target pressure 1e+11 Pa is beyond the contact law"]),
    ("lattice-diameter-1e300", ["lattice", "fcc", "--diameter", "1e300", "-o", "OUT"],
     ["diameter 1e+300", "not a finite positive number"]),
    ("lattice-diameter-1e-300", ["lattice", "fcc", "--diameter", "1e-300", "-o", "OUT"],
     ["diameter 1e-300", "not a finite positive number"]),
    ("lattice-diameter-nan", ["lattice", "fcc", "--diameter", "nan", "-o", "OUT"], ["diameter", "finite"]),
    ("lattice-primitive-overlap", ["lattice", "bcc", "--primitive", "--overlap", "0.3", "-o", "OUT"],
     ["overlap h/d", "(0, 0.05)"]),
    # §3 options ignored or misrecorded
    ("prepare-D-zeta", ["prepare", "--state", "D", "--zeta", "-1", "--n", "20", "-o", "OUT"],
     ["--zeta", "recipe D", "zeta_frictional"]),
    ("prepare-B-zeta", ["prepare", "--state", "B", "--zeta", "0.5", "--n", "20", "-o", "OUT"],
     ["--zeta", "recipe B"]),
    ("prepare-zeta-range", ["prepare", "--state", "A", "--zeta", "-1", "--n", "20", "-o", "OUT"],
     ["--zeta must lie in [0, 1)", "-1"]),
    ("prepare-zeta-nan", ["prepare", "--zeta", "nan", "--n", "20", "-o", "OUT"], ["--zeta must lie in"]),
    ("prepare-dt-fraction", ["prepare", "--dt-fraction", "0.9", "--n", "20", "-o", "OUT"],
     ["--dt-fraction must lie in (0, 0.5]"]),
    ("prepare-inertia", ["prepare", "--inertia-number", "0", "--n", "20", "-o", "OUT"],
     ["--inertia-number must lie in (0, 1]"]),
    ("prepare-max-inertial-times", ["prepare", "--max-inertial-times", "-3", "--n", "20", "-o", "OUT"],
     ["--max-inertial-times must lie in"]),
    ("prepare-checkpoint-interval", ["prepare", "--checkpoint-interval", "nan", "--n", "20", "-o", "OUT"],
     ["--checkpoint-interval", "seconds >= 0"]),
    ("compress-inertia", ["compress", "IN", "--pressures", "1e6", "--inertia-number", "-1", "-o", "OUT"],
     ["--inertia-number must lie in (0, 1]"]),
    ("law-duplicate-key", ["moduli", "IN", "--law", "hertz-mindlin:E=70e9,E=1e9"], ["--law", "E given twice"]),
    ("moduli-petsc-ordering", ["moduli", "IN", "--solver", "petsc", "--ordering", "amd"],
     ["--ordering amd", "--solver petsc factorizes nothing"]),
    ("moduli-petsc-tolerance", ["moduli", "IN", "--solver", "petsc", "--cg-tolerance", "2"],
     ["--cg-tolerance must lie in (0, 1)"]),
    ("pressures-empty-item", ["compress", "IN", "--pressures", "1e5,,1e6", "-o", "OUT"],
     ["--pressures", "empty item"]),
    ("pressures-trailing-comma", ["compress", "IN", "--pressures", "1e5,", "-o", "OUT"], ["empty item"]),
    ("pressures-decreasing", ["compress", "IN", "--pressures", "1e6,1e5", "-o", "OUT"],
     ["--pressures", "must increase", "1e5 follows 1e6"]),
    ("pressures-repeated", ["compress", "IN", "--pressures", "1e5,1e6,1e6", "-o", "OUT"], ["must increase"]),
    # the LAMMPS engine's options: only with --engine lammps, in range, what it cannot honour refused
    ("prepare-ranks-without-lammps", ["prepare", "--ranks", "2", "--n", "20", "-o", "OUT"],
     ["--ranks is an option of --engine lammps"]),
    ("prepare-lmp-without-lammps", ["prepare", "--lmp", "lmp", "--n", "20", "-o", "OUT"],
     ["--lmp is an option of --engine lammps"]),
    ("prepare-ranks-zero", ["prepare", "--engine", "lammps", "--ranks", "0", "--n", "20", "-o", "OUT"],
     ["--ranks must be an integer >= 1, got 0"]),
    ("prepare-ranks-text", ["prepare", "--engine", "lammps", "--ranks", "two", "--n", "20", "-o", "OUT"],
     ["argument --ranks", "invalid int value: 'two'"]),
    ("prepare-engine-unknown", ["prepare", "--engine", "yade", "--n", "20", "-o", "OUT"],
     ["argument --engine", "invalid choice: 'yade'"]),
    ("prepare-lammps-checkpoint-interval", ["prepare", "--engine", "lammps", "--checkpoint-interval", "5", "--n", "20",
                                            "-o", "OUT"], ["--checkpoint-interval cannot be used with --engine lammps"]),
    ("prepare-lammps-missing-lmp", ["prepare", "--engine", "lammps", "--lmp", "/nonexistent/lmp", "--n", "20",
                                    "-o", "OUT"], ["'/nonexistent/lmp' not found", "Debian package lammps"]),
    ("prepare-lammps-beyond-law", ["prepare", "--engine", "lammps", "--n", "20", "--pressure", "1e12", "--quiet",
                                   "-o", "OUT"], ["target pressure 1e+12 Pa is beyond the contact law"]),
    ("prepare-lammps-n-1e10", ["prepare", "--engine", "lammps", "--n", "10000000000", "-o", "OUT"],
     ["n = 10000000000", "limit"]),
    ("compress-ranks-without-lammps", ["compress", "IN", "--pressures", "1e6", "--ranks", "2", "-o", "OUT"],
     ["--ranks is an option of --engine lammps"]),
    ("compress-lammps-missing-lmp", ["compress", "IN", "--pressures", "1e6", "--engine", "lammps", "--lmp",
                                     "/nonexistent/lmp", "--quiet", "-o", "OUT"], ["Debian package lammps"]),
    ("compress-lammps-beyond-law", ["compress", "IN3", "--pressures", "1e12", "--engine", "lammps", "--quiet",
                                    "-o", "OUT"], ["target pressure 1e+12 Pa is beyond the contact law"]),
    # §4 resources: sane limits (the memory estimate: below)
    ("texture-bins-1e9", ["texture", "IN", "--bins", "1000000000"], ["bins", "[1, 100000]", "1000000000"]),
    ("texture-bins-0", ["texture", "IN", "--bins", "0"], ["bins", "[1, 100000]"]),
    ("lattice-cells-1000", ["lattice", "fcc", "--cells", "1000", "-o", "OUT"],
     ["cells = 1000", "4000000000 grains", "limit"]),
    ("prepare-n-1e10", ["prepare", "--n", "10000000000", "-o", "OUT"], ["n = 10000000000", "limit"]),
    # the frictionless assembly's protocol: a choice, for A and C only, our engine only
    ("prepare-assembly-protocol-unknown", ["prepare", "--assembly-protocol", "minimise", "--n", "20", "-o", "OUT"],
     ["argument --assembly-protocol", "invalid choice: 'minimise'"]),
    ("prepare-assembly-protocol-D", ["prepare", "--state", "D", "--assembly-protocol", "minimisation", "--n", "20",
                                     "-o", "OUT"], ["--assembly-protocol minimisation", "not recipe D"]),
    ("prepare-assembly-protocol-lammps", ["prepare", "--engine", "lammps", "--assembly-protocol", "minimisation",
                                          "--n", "20", "-o", "OUT"],
     ["--assembly-protocol minimisation cannot be used with --engine lammps"]),
    # Dask: --workers, --scheduler (refused before any file or cluster is made)
    ("study-workers-0", ["study", "--n", "20", "--workers", "0", "-o", "OUT"], ["--workers", "at least 1", "got 0"]),
    ("report-workers-negative", ["report", "OUT", "--workers", "-2"], ["--workers", "at least 1", "got -2"]),
    ("study-workers-and-scheduler", ["study", "--n", "20", "--workers", "2", "--scheduler", "tcp://127.0.0.1:9",
                                     "-o", "OUT"], ["--workers and --scheduler: give one of them"]),
    ("report-workers-and-scheduler", ["report", "OUT", "--workers", "1", "--scheduler", "tcp://127.0.0.1:9"],
     ["--workers and --scheduler"]),
    ("study-scheduler-empty", ["study", "--n", "20", "--scheduler", " ", "-o", "OUT"], ["--scheduler", "address"]),
    ("study-scheduler-scheme", ["study", "--n", "20", "--scheduler", "foo://host:1", "-o", "OUT"],
     ["--scheduler foo://host:1: not a scheduler address", "unknown address scheme"]),
    ("study-scheduler-port", ["study", "--n", "20", "--scheduler", "127.0.0.1:99999", "-o", "OUT"],
     ["--scheduler 127.0.0.1:99999", "port 99999 is not in 1..65535"]),
    ("study-scheduler-refused", ["study", "--n", "20", "--scheduler", "tcp://127.0.0.1:9", "-o", "OUT"],
     ["--scheduler tcp://127.0.0.1:9: no Dask scheduler answered within 5 s"]),
    ("study-workers-not-a-number", ["study", "--workers", "two", "-o", "OUT"], ["--workers", "invalid int value"]),
    # §5 tracebacks
    ("prepare-seed-negative", ["prepare", "--seed", "-1", "--n", "20", "-o", "OUT"],
     ["seed must be a non-negative integer", "-1"]),
    ("law-nu-message", ["moduli", "IN", "--law", "hertz-mindlin:E=70e9,nu=0.7,mu=0.3"],
     ["argument --law", "nu must lie in (-1, 0.5)"]),
    ("law-unknown", ["texture", "IN", "--law", "plastic:k=1"], ["argument --law", "unknown law 'plastic'"]),
    ("law-not-a-number", ["info", "IN", "--law", "linear:kn=abc"], ["argument --law", "kn = 'abc' is not a number"]),
]


@pytest.mark.parametrize("argv, words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_refused_invocation(files, tmp_path, capsys, argv, words):
    inputs = {"IN": files / "x.h5", "IN3": files / "x3.h5"}
    before = {k: _digest(p) for k, p in inputs.items()}
    out = tmp_path / "out.h5"
    argv = [inputs.get(a, out if a == "OUT" else a) for a in argv]
    code, stdout, err = run_cli(argv, capsys)
    assert code == 2, err
    for w in words:
        assert w in err, (w, err)
    assert "Traceback" not in err and "invalid law_argument value" not in err and "invalid parse_law" not in err
    # a one-line message (argparse adds its usage lines before it)
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"quasistatic {argv[0]}: error: "), err
    assert list(tmp_path.iterdir()) == []  # no output, no leftover (unconverged state, checkpoint, temp file)
    assert {k: _digest(p) for k, p in inputs.items()} == before


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_refuses_an_unknown_option(capsys, command):
    """Future commands join by default: argparse's exit 2, one message, no traceback."""
    name = command.replace("_", "-")
    code, _, err = run_cli([name, "--no-such-option-anywhere"], capsys)
    assert code == 2 and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith((f"quasistatic {name}: error: ", "quasistatic: error: unrecognized arguments")), last


def test_every_command_is_in_the_parser():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert {c.replace("_", "-") for c in COMMANDS} == set(sub.choices)


# ------------------------------------------------------------------- the contact law's range
def test_md_check_names_pressure_and_strain():
    """The check itself: a state past the limit raises with the overlap, pressure, strain."""
    from quasistatic.md import Engine
    from quasistatic.md.protocol import check_law_validity

    eng = Engine.from_packing(lattice("fcc", 3, 1e-3, 0.04))
    c = eng.check()
    assert c.max_overlap == pytest.approx(0.04, rel=1e-9)
    check_law_validity(eng, c, "load 0.1", 1e6, 0.01)  # within the range: nothing
    eng.scale_positions(0.985)  # overlaps 0.04 -> about 0.054
    c = eng.check()
    assert c.max_overlap > MAX_RELATIVE_OVERLAP
    with pytest.raises(LawValidityError, match=r"md phase 'load 0.1'.*P = .* Pa \(target 1e\+06 Pa\), "
                                               r"axial strain eps_a = 0.01") as err:
        check_law_validity(eng, c, "load 0.1", 1e6, 0.01)
    assert err.value.overlap == c.max_overlap and err.value.strain == 0.01
    assert isinstance(err.value, InputError)


def test_triaxial_stops_at_the_law_limit(monkeypatch):
    """The triaxial loop checks every state: with the limit set just above the start's
    overlaps, the loading crosses it and the error gives the strain."""
    from quasistatic.md import Engine, protocol
    from quasistatic.md.triaxial import triaxial_compression

    p = lattice("fcc", 3, 1e-3, 1e-4)
    c = Engine.from_packing(p).check()
    monkeypatch.setattr(protocol, "MAX_RELATIVE_OVERLAP", 1.02 * c.max_overlap)
    with pytest.raises(LawValidityError, match=r"'load 0.01'.*axial strain eps_a = ") as err:
        triaxial_compression(p, c.pressure, to=0.01, inertia_number=1e-3, progress=False)
    assert 0 < err.value.strain < 0.01


def test_md_overlap_limit_is_the_analysis_limit():
    from quasistatic.md import protocol

    assert protocol.MAX_RELATIVE_OVERLAP is MAX_RELATIVE_OVERLAP


def test_target_pressure_precheck_bound():
    """The up-front refusal is sure: at the bound the mean force's overlap is the limit, and
    an FCC (Φ z = 8.9, the least mean force per P d² of any packing is lower) still fits at
    the pressures it lets through."""
    from quasistatic.laws import HertzMindlin
    from quasistatic.md.protocol import MEAN_FORCE_FLOOR, check_target_pressure

    law, d = HertzMindlin(), 1e-3
    p_max = float(law.normal_force(MAX_RELATIVE_OVERLAP * d, 0.25 * d)) / (MEAN_FORCE_FLOOR * d * d)
    check_target_pressure(law, 0.999 * p_max, d, "x")
    with pytest.raises(LawValidityError, match="target pressure"):
        check_target_pressure(law, 1.001 * p_max, d, "x")
    assert MEAN_FORCE_FLOOR < math.pi / (0.9 * 14)


# ------------------------------------------------------------------- settings, laws, lists
@pytest.mark.parametrize("field, value, words", [
    ("check_every", 2.5, "must be an integer"),
    ("check_every", 0, "must lie in [1, "),
    ("zeta", "0.5", "must be a number"),
    ("phi_gas", 0.5, "(0, 0.35]"),
    ("skin", math.inf, "(0, 1]"),
    ("fire_dt_max", 0.5, "[1, inf)"),
    ("far_pressure", math.nan, "[0, 1]"),
])
def test_md_settings_are_validated(field, value, words):
    from quasistatic.md import Settings

    with pytest.raises(InputError, match=f"Settings.{field} ") as err:
        Settings(**{field: value})
    assert words in str(err.value)


def test_criteria_and_checkpoint_interval_are_validated():
    from quasistatic.md import Criteria, Settings
    from quasistatic.md.protocol import Run

    with pytest.raises(InputError, match="Criteria.kinetic"):
        Criteria(kinetic=-1e-8)
    with pytest.raises(InputError, match="checkpoint_interval"):
        Run(None, Settings(), progress=False, checkpoint_interval=-1.0)


def test_parse_law_duplicates_and_library_messages():
    with pytest.raises(InputError, match="nu given twice"):
        parse_law("hertz:nu=0.3,nu=0.2")
    assert parse_law("linear:kn=1e3,kt=0,mu=0").kn == 1e3  # still parses the valid


# ------------------------------------------------------------------- memory estimates
@pytest.fixture
def little_memory(monkeypatch):
    """The machine has 1 MiB left (every estimate then refuses what it would do)."""
    monkeypatch.setattr(resources, "available_memory", lambda: 2**20)


def test_available_memory_is_known_here():
    avail = resources.available_memory()
    assert avail is None or avail > 0
    if Path("/proc/meminfo").exists():
        assert isinstance(avail, int)


def test_require_memory_message(little_memory):
    with pytest.raises(ResourceError, match=r"a thing needs about 7.45 GiB of memory, more than the 1 MiB "
                                            r"available; do less") as err:
        resources.require_memory(8 * 1000**3, "a thing", "do less")
    assert err.value.needed == 8 * 1000**3 and err.value.available == 2**20
    resources.require_memory(2**19, "a small thing")  # fits: nothing


def test_lattice_memory_refused_by_the_cli(tmp_path, capsys, little_memory):
    out = tmp_path / "big.h5"
    code, _, err = run_cli(["lattice", "fcc", "--cells", "20", "-o", out], capsys)
    assert code == 2 and not out.exists()
    assert "a fcc lattice of 20^3 cells (32000 grains) needs about" in err and "1 MiB available" in err


def test_md_memory_refused(tmp_path, capsys, little_memory):
    code, _, err = run_cli(["prepare", "--n", "4000", "-o", tmp_path / "p.h5"], capsys)
    assert code == 2 and "an MD run of 4000 grains needs about" in err and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("method", ["cholmod", "splu"])
def test_factorization_memory_refused(little_memory, method):
    import scipy.sparse as sp

    from quasistatic.linalg import cholmod_available, factorize

    if method == "cholmod" and not cholmod_available():
        pytest.skip("scikit-sparse not installed")
    a = sp.diags([-1.0, 4.0, -1.0], [-1, 0, 1], shape=(20000, 20000), format="csc")
    with pytest.raises(ResourceError, match=r"the direct factorization of a 20000-unknown matrix \(59998 entries\) "
                                            r"needs about 5.\d+ MiB .* 1 MiB available; use the iterative solver"):
        factorize(a, method=method)


def test_dense_eigen_memory_refused(monkeypatch):
    """The dense eigen path (a small reduced matrix) estimates n x n matrices before eigh."""
    from quasistatic.stability import stability

    asked = []

    def refuse_dense(nbytes, what, hint=""):
        asked.append((nbytes, what))
        if "dense eigensolution" in what:
            raise ResourceError(what, needed=nbytes)

    monkeypatch.setattr(resources, "require_memory", refuse_dense)
    with pytest.raises(ResourceError, match="the dense eigensolution of a 45-unknown matrix"):
        stability(lattice("sc", 2, 1e-3, 1e-4), method="eigsh")
    assert asked[-1][0] == 5 * 8 * 45**2


def test_memory_error_in_a_command_is_one_line(tmp_path, capsys, monkeypatch):
    import quasistatic.cli.lattice as cmd

    def bomb(*args, **kwargs):
        raise MemoryError("Unable to allocate 7.45 GiB for an array with shape (1000, 1000, 1000)")

    monkeypatch.setattr(cmd, "lattice", bomb)
    code, _, err = run_cli(["lattice", "fcc", "-o", tmp_path / "x.h5"], capsys)
    assert code == 2 and "Traceback" not in err
    assert err.strip() == ("quasistatic lattice: error: out of memory (Unable to allocate 7.45 GiB for an array "
                           "with shape (1000, 1000, 1000)); try a smaller input")


def test_address_space_limit_is_seen(tmp_path):
    """A real limit (ulimit -v): the estimate refuses before allocating, no MemoryError."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (3 * 2**30, 3 * 2**30))

    out = tmp_path / "big.h5"
    r = subprocess.run(QUASISTATIC + ["lattice", "fcc", "--cells", "200", "-o", str(out)], preexec_fn=limit,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "a fcc lattice of 200^3 cells (32000000 grains) needs about 3.58 GiB" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


# ------------------------------------------------------------------- | head
def _closed_reader(argv, lines: int) -> subprocess.CompletedProcess:
    """Run ``quasistatic ARGV`` with a stdout whose reader reads ``lines`` lines, then closes."""
    env = {**os.environ, "PYTHONUNBUFFERED": ""}
    p = subprocess.Popen(QUASISTATIC + argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    for _ in range(lines):
        p.stdout.readline()
    p.stdout.close()
    err = p.stderr.read().decode()
    p.stderr.close()
    return subprocess.CompletedProcess(argv, p.wait(timeout=120), "", err)


@pytest.mark.parametrize("argv, lines", [
    (["info", "IN"], 0),  # the whole output still in the buffer: fails at the final flush
    (["texture", "IN", "--bins", "50000"], 1),  # `| head -1` of a long table: fails mid-output
], ids=["at-exit", "mid-output"])
def test_broken_pipe_exits_quietly(files, argv, lines):
    r = _closed_reader([str(files / "x.h5") if a == "IN" else a for a in argv], lines)
    assert r.returncode == 141, r.stderr  # 128 + SIGPIPE, as a process killed by the signal
    assert r.stderr == ""  # no traceback, no "Exception ignored ... BrokenPipeError"


@pytest.mark.filterwarnings("ignore:a warning of other code")  # shown in Python's format, as it should
def test_library_warnings_are_one_line(tmp_path, capsys):
    """A warning of the library (here the classifier extrapolating) reaches the user as one line."""
    import warnings

    from quasistatic import cli
    from quasistatic.classify import ExtrapolationWarning

    def noisy(args):
        warnings.warn("z* beyond the reference range", ExtrapolationWarning, stacklevel=1)
        warnings.warn("a warning of other code", stacklevel=1)  # raised here, in tests/: not ours
        return 0

    class Args:
        command, func = "classify", staticmethod(noisy)

    assert cli._run(Args()) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "quasistatic classify: warning: z* beyond the reference range"
    assert not any("warning: a warning of other code" in e for e in err)  # Python's own format for others
    assert cli._ours("/x/site-packages/quasistatic/md/protocol.py") and cli._ours("/x/loaders/plain.py")
    assert not cli._ours("/x/tests/test_hostile_args.py")


def test_study_pressures_are_checked(tmp_path, capsys):
    from quasistatic.cli import main

    for bad in ("1e4,,1e5", "1e5,1e4", "1e4,-1"):
        assert main(["study", "--n", "10", "--seeds", "1", "--pressures", bad, "-o", str(tmp_path / "s")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--pressures" in err and "Traceback" not in err
    assert not (tmp_path / "s").exists() or not any((tmp_path / "s").glob("*.h5"))
