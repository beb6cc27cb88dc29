"""Progress on stderr (quasistatic.progress): bars with an ETA on a terminal only, silent
with quiet or without a terminal; the MD compilation notice once on a cold cache; stability's
stages; the MD bars (compress over its pressures, triaxial by axial strain) and the triaxial
stress hold that falls back to a strain hold, announced and recorded."""

from __future__ import annotations

import io as _io
import sys

import numpy as np
import pytest

from quasistatic import io, progress
from quasistatic.cli import main
from quasistatic.lattices import lattice


class TTY(_io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self):
        return True


@pytest.fixture(params=["tqdm", "plain"])
def backend(request, monkeypatch):
    """Each test of a bar with tqdm and with the plain bar drawn when tqdm is missing."""
    if request.param == "plain":
        monkeypatch.setattr(progress, "_tqdm", lambda: None)
    return request.param


def test_bar_on_a_terminal_ends_at_100_percent(backend):
    out = TTY()
    with progress.bar(4, "work", unit="file", stream=out) as bar:
        for _ in range(4):
            bar.update()
    text = out.getvalue()
    assert "work" in text and "100%" in text and "4/4" in text


def test_bar_of_a_float_total(backend):
    out = TTY()
    with progress.bar(0.3, "triaxial", unit="eps_a", stream=out) as bar:
        bar.set(0.1)
        bar.set(0.05)  # never goes back
        assert bar.n == 0.1
        bar.set(0.5)  # clipped to the total
        assert bar.n == 0.3
    assert "100%" in out.getvalue()


def test_no_terminal_or_quiet_prints_nothing(backend):
    plain = _io.StringIO()
    with progress.bar(3, "work", stream=plain) as bar:
        bar.update(3)
    tty = TTY()
    with progress.bar(3, "work", stream=tty, quiet=True) as bar:
        bar.update(3)
    progress.note("said", stream=tty, quiet=True)
    assert plain.getvalue() == "" and tty.getvalue() == ""
    progress.note("said", stream=plain)  # a note goes to logs too
    assert plain.getvalue() == "said\n"


def test_compile_notice_once_on_a_cold_cache(tmp_path, monkeypatch):
    monkeypatch.setattr(progress, "_told_compile", False)
    cold = tmp_path / "cold"
    cold.mkdir()
    out = TTY()
    assert progress.compile_notice(stream=out, folder=cold)
    assert not progress.compile_notice(stream=out, folder=cold)  # once per process
    assert out.getvalue().count("compiling the MD kernels, about 20 s, once") == 1
    monkeypatch.setattr(progress, "_told_compile", False)
    assert not progress.compile_notice(stream=_io.StringIO(), folder=cold)  # not a terminal
    assert not progress.compile_notice(stream=out, folder=cold, quiet=True)
    warm = tmp_path / "warm"
    warm.mkdir()
    for m in progress.KERNEL_MODULES:
        (warm / f"{m}.kernel-12.py311.nbi").write_bytes(b"")
    assert progress.kernels_cached(warm) and not progress.kernels_cached(cold)
    assert not progress.compile_notice(stream=out, folder=warm)


@pytest.fixture
def packing_file(tmp_path):
    path = tmp_path / "fcc.h5"
    io.save(path, lattice("fcc", 2, 1e-3, 1e-4))
    return path


def test_stability_shows_its_stages_on_a_terminal(packing_file, monkeypatch, capsys):
    err = TTY()
    monkeypatch.setattr(sys, "stderr", err)
    assert main(["stability", str(packing_file)]) == 0
    text = err.getvalue()
    assert "stability: inertia" in text and "stability: lowest eigenpairs" in text and "100%" in text
    err.seek(0)
    err.truncate()
    assert main(["stability", str(packing_file), "--quiet"]) == 0
    assert err.getvalue() == ""
    monkeypatch.setattr(sys, "stderr", _io.StringIO())  # not a terminal: nothing either
    assert main(["stability", str(packing_file)]) == 0
    assert sys.stderr.getvalue() == ""


@pytest.mark.filterwarnings("ignore::quasistatic.classify.ExtrapolationWarning")  # an fcc lattice is no A-D state
def test_report_bar_over_its_files(tmp_path, monkeypatch):
    from quasistatic.study import analyse

    p = lattice("fcc", 2, 1e-3, 1e-4)
    for name in ("A_seed1", "A_seed2"):
        io.save(tmp_path / f"{name}.h5", p, series=[p, p.deformed(np.eye(3) * (1 - 1e-5))], labels=["1e4", "1e5"])
    err = TTY()
    monkeypatch.setattr(sys, "stderr", err)
    analyse(tmp_path, quiet=False)
    assert "2/2" in err.getvalue() and "100%" in err.getvalue()


# ------------------------------------------------------------------ MD
N, P = 150, 1e5


@pytest.fixture(scope="module")
def sample():
    from quasistatic.md import prepare_state

    return prepare_state("D", n=N, pressure=P, seed=3, progress=False)


def test_compress_bar_over_its_pressures(sample):
    from quasistatic.md import Progress, compress_isotropic

    out = TTY()
    compress_isotropic(sample, [2e5], progress=Progress(True, stream=out))
    text = out.getvalue()
    assert "100%" in text and "1/1" in text and "P/P*" not in text  # the bar, not the status lines
    out = TTY()
    compress_isotropic(sample, [2e5], progress=Progress(True, stream=out, lines=True))
    assert "P/P*" in out.getvalue()  # --md-progress: the lines as well


def test_triaxial_announces_and_records_the_fallback_to_a_strain_hold(sample):
    from quasistatic.md import Progress
    from quasistatic.md.triaxial import triaxial_compression

    out = TTY()
    res = triaxial_compression(sample, P, to=0.005, inertia_number=1e-3, hold="stress", hold_inertial_times=1e-3,
                               progress=Progress(True, stream=out))
    assert res.info["hold_modes"][-1] == "strain"
    assert len(res.info["protocol_changes"]) == 1
    assert "holding the axial strain instead" in res.info["protocol_changes"][0]
    text = out.getvalue()
    assert text.count("triaxial: hold at eps_a = 0.005") == 1 and "100%" in text
    quiet = _io.StringIO()
    again = triaxial_compression(sample, P, to=0.005, inertia_number=1e-3, hold="stress", hold_inertial_times=1e-3,
                                 progress=Progress(False, stream=quiet))
    assert quiet.getvalue() == "" and again.info["protocol_changes"] == res.info["protocol_changes"]


# ------------------------------------------------------------------ python -m quasistatic
def test_python_m_quasistatic_is_the_command(packing_file):
    import os
    import subprocess
    from pathlib import Path

    import quasistatic

    env = {**os.environ, "PYTHONPATH": str(Path(quasistatic.__file__).parents[1])}
    run = subprocess.run([sys.executable, "-m", "quasistatic", "--version"], capture_output=True, text=True, env=env)
    assert run.returncode == 0 and run.stdout.startswith("quasistatic ")
    run = subprocess.run([sys.executable, "-m", "quasistatic", "info", str(packing_file)], capture_output=True,
                         text=True, env=env)
    assert run.returncode == 0 and "fcc.h5" in run.stdout
    run = subprocess.run([sys.executable, "-m", "quasistatic", "moduli", "no-such.h5"], capture_output=True,
                         text=True, env=env)
    assert run.returncode == 2 and "no such file" in run.stderr
