"""Studies and reports on Dask (quasistatic.cluster): the same files and report as the serial
run, on a LocalCluster and on a real ``dask scheduler`` with two ``dask worker`` processes,
and after each of the three faults (Ctrl-C; a worker killed with -9; the scheduler killed
with -9) followed by the same command again.

The packings are compared bit for bit (every dataset of the HDF5 files; their metadata but
for the CPU seconds and the folder's name): the MD engine is deterministic for a seed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

pytest.importorskip("distributed")
psutil = pytest.importorskip("psutil")

from quasistatic.cli import main  # noqa: E402
from quasistatic.cluster import LOCAL_CONFIG, WORKER_ENV, connect  # noqa: E402

QUASISTATIC = [sys.executable, "-m", "quasistatic.cli"]
DASK = [sys.executable, "-m", "dask"]  # the `dask` command of this environment
#: A and C of one seed (C continues from A's assembly: chained tasks) and D; two pressures
ARGS = ["--n", "120", "--seeds", "1", "--states", "A,C,D", "--pressures", "1e4,1e5"]
STEMS = ("A_seed1", "C_seed1", "D_seed1")


# ------------------------------------------------------------------ helpers
def _contents(path: Path, folder: Path) -> dict:
    """Every dataset of an HDF5 file and every attribute, the folder's name and the CPU
    seconds (which differ from run to run) taken out of the metadata."""
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
            for k, v in obj.attrs.items():
                out[f"{name}@{k}"] = _meta(v, folder) if k == "metadata" else v
        visit("/", f)
        f.visititems(visit)
    return out


def _meta(value, folder: Path):
    meta = json.loads(value)

    def clean(d):
        return {k: clean(v) if isinstance(v, dict) else str(v).replace(str(folder), "DIR") if k == "assembly" else v
                for k, v in d.items() if "cpu_seconds" not in k}
    return clean(meta)


def assert_same_study(a: Path, b: Path) -> None:
    """The study folders ``a`` and ``b`` hold the same files with the same packings, bit for bit."""
    assert sorted(p.name for p in a.glob("*.h5")) == sorted(p.name for p in b.glob("*.h5")) == \
        sorted(f"{s}.h5" for s in STEMS)
    for name in STEMS:
        x, y = _contents(a / f"{name}.h5", a), _contents(b / f"{name}.h5", b)
        assert sorted(x) == sorted(y), name
        for key in x:
            if isinstance(x[key], np.ndarray):
                assert x[key].dtype == y[key].dtype and np.array_equal(x[key], y[key]), (name, key)
            else:
                assert x[key] == y[key], (name, key)
    assert not (b / ".checkpoints").exists()


def _wait_for(pred, timeout: float, what: str, proc=None):
    t0 = time.monotonic()
    while not pred():
        if proc is not None and proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the process ended (status {proc.returncode}) before {what}:\n{err[-3000:]}")
        if time.monotonic() - t0 > timeout:
            pytest.fail(f"no {what} within {timeout} s")
        time.sleep(0.02)


def _mid_task(d: Path) -> bool:
    """A task has left a checkpoint (A's frictionless assembly, a prepared packing) while no
    file of the study is finished: every task is then still running or waiting."""
    ck = d / ".checkpoints"
    return ck.is_dir() and any(p.suffix in (".ckpt", ".h5") and "lock" not in p.name for p in ck.iterdir()) \
        and not any(d.glob("*.h5"))


def _study(d: Path, *extra, **kw) -> subprocess.Popen:
    return subprocess.Popen([*QUASISTATIC, "study", *ARGS, "-o", str(d), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _worker_processes(pid: int) -> list:
    """The Dask worker processes under ``pid`` (spawned by the LocalCluster's nannies)."""
    return [p for p in psutil.Process(pid).children(recursive=True)
            if "spawn_main" in " ".join(p.cmdline())]


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The reference: the study run serially, uninterrupted, and its report."""
    d = tmp_path_factory.mktemp("serial")
    assert main(["study", *ARGS, "--quiet", "-o", str(d)]) == 0
    assert main(["report", str(d), "--quiet"]) == 0
    return d


# ------------------------------------------------------------------ LocalCluster
def test_local_cluster_gives_the_serial_files_and_report(serial, tmp_path, capsys):
    d = tmp_path / "par"
    assert main(["study", *ARGS, "--workers", "2", "-o", str(d)]) == 0
    err = capsys.readouterr().err
    assert "study: on a LocalCluster of 2 worker process(es) at tcp://" in err
    for j, stem in enumerate(STEMS, 1):  # a line per task: its state, seed, worker and CPU time
        line = next(x for x in err.splitlines() if x.startswith(f"study [{j}/3] {stem}: wrote"))
        assert " (worker tcp://127.0.0.1:" in line and ", CPU " in line
    assert "C_seed1: preparing 120 grains at 10000 Pa, from the frictionless assembly" in err
    assert_same_study(serial, d)
    # the report: the same Markdown; the numbers at full precision the same bit for bit as
    # a serial report with the workers' one BLAS thread (the factorization's sums are
    # grouped by the BLAS thread count: 1 ulp apart from a two-thread run, measured)
    par, one = tmp_path / "par_report" / "report.md", tmp_path / "one_thread" / "report.md"
    assert main(["report", str(serial), "--workers", "2", "--quiet", "-o", str(par)]) == 0
    r = subprocess.run([*QUASISTATIC, "report", str(serial), "--quiet", "-o", str(one)],
                       env={**os.environ, **WORKER_ENV}, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert par.with_suffix(".json").read_bytes() == one.with_suffix(".json").read_bytes()
    assert par.read_text(encoding="utf-8") == (serial / "report.md").read_text(encoding="utf-8")
    for fig in ("speeds_vs_pressure.png", "moduli_vs_zstar.png", "moduli_vs_phi.png"):
        assert (par.parent / "report_figures" / fig).read_bytes() == (one.parent / "report_figures" / fig).read_bytes()


def _worker_settings():
    import dask

    return {k: dask.config.get(k) for k in LOCAL_CONFIG}, {k: os.environ.get(k) for k in WORKER_ENV}


def test_local_cluster_workers_run_with_its_settings_and_the_client_keeps_its_own():
    """The workers get the lean Dask settings and one compute thread; the caller's Dask
    configuration is as it was once the cluster is closed."""
    import dask

    before = {k: dask.config.get(k, None) for k in LOCAL_CONFIG}
    with connect(workers=1, quiet=True) as client:
        got = list(client.run(_worker_settings).values())
    assert len(got) == 1
    config, env = got[0]
    assert config == LOCAL_CONFIG
    assert env == WORKER_ENV
    assert {k: dask.config.get(k, None) for k in LOCAL_CONFIG} == before


def test_an_unanswered_scheduler_is_a_clear_error_within_10_s(tmp_path, capsys):
    """Timed from the call (distributed imported already: on a loaded machine a fresh
    interpreter takes seconds to import it, which is not the wait for the scheduler)."""
    import socket

    with socket.socket() as s:  # a port where nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    code = main(["study", *ARGS, "--scheduler", f"tcp://127.0.0.1:{port}", "-o", str(tmp_path / "s")])
    took = time.monotonic() - t0
    err = capsys.readouterr().err
    assert code == 2 and took < 10, (took, err)
    assert err.count("\n") == 1 and err.startswith(
        f"quasistatic study: error: --scheduler tcp://127.0.0.1:{port}: no Dask scheduler answered within 5 s ("), err
    assert err.rstrip().endswith("start one with `dask scheduler` or check the address")
    assert not (tmp_path / "s").exists()


# ------------------------------------------------------------------ faults on a LocalCluster
def test_ctrl_c_then_the_same_command_finishes_with_the_same_packings(serial, tmp_path):
    d = tmp_path / "int"
    # SIGINT restored to its default in the child: a test run started in the background by a
    # non-interactive shell inherits SIGINT ignored, and Python then keeps ignoring it
    p = _study(d, "--workers", "2", start_new_session=True,
               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    _wait_for(lambda: len(_worker_processes(p.pid)) == 2, 60, "two worker processes", p)
    workers = _worker_processes(p.pid)
    _wait_for(lambda: _mid_task(d), 60, "checkpoint", p)
    os.killpg(p.pid, signal.SIGINT)  # as Ctrl-C in a terminal: to the command and its workers
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "quasistatic study: interrupted" in err and "Traceback" not in err, err
    assert not any(d.glob("*.h5")) or len(list(d.glob("*.h5"))) < 3  # stopped before the end
    _, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, "worker processes left running after Ctrl-C"
    r = subprocess.run([*QUASISTATIC, "study", *ARGS, "-o", str(d), "--workers", "2"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert_same_study(serial, d)


def test_a_worker_killed_mid_task_is_replaced_and_its_task_rerun(serial, tmp_path):
    d = tmp_path / "kill"
    p = _study(d, "--workers", "2")
    _wait_for(lambda: len(_worker_processes(p.pid)) == 2, 60, "two worker processes", p)
    _wait_for(lambda: _mid_task(d), 60, "checkpoint", p)
    victim = _worker_processes(p.pid)[0]
    victim.kill()  # SIGKILL: no clean-up of any kind
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    assert "Traceback" not in err
    # (killed while no file was finished: A and D ran, one on each worker, C waiting for A;
    # so the victim's task was lost, and rerun on the other worker or on its replacement)
    assert_same_study(serial, d)


# ------------------------------------------------------------------ a real scheduler and two workers
class DaskCluster:
    """`dask scheduler` and `dask worker` processes on localhost, as docs/howto.md starts them."""

    def __init__(self, root: Path, workers: int = 2):
        self.file = root / "scheduler.json"
        self.procs = []
        self.scheduler = self._start([*DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                      "--scheduler-file", str(self.file)], root / "scheduler.log")
        _wait_for(lambda: self.file.exists() and self.file.stat().st_size > 0, 60, "scheduler file",
                  self.scheduler)
        self.address = json.loads(self.file.read_text())["address"]
        for k in range(workers):
            self._start([*DASK, "worker", self.address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                        root / f"worker{k}.log", env={**os.environ, **WORKER_ENV})
        from distributed import Client

        with Client(self.address, timeout=30) as c:
            c.wait_for_workers(workers, timeout=60)

    def _start(self, argv, log: Path, env=None) -> subprocess.Popen:
        p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=log.open("w"), env=env)
        self.procs.append(p)
        return p

    def stop(self):
        for p in self.procs:
            if p.poll() is None:
                for child in psutil.Process(p.pid).children(recursive=True):
                    child.kill()
                p.kill()
            p.wait(timeout=30)


@pytest.fixture
def dask_cluster(tmp_path):
    c = DaskCluster(tmp_path)
    yield c
    c.stop()


def test_a_study_through_a_running_scheduler(serial, tmp_path, dask_cluster, capsys):
    d = tmp_path / "sched"
    assert main(["study", *ARGS, "--scheduler", dask_cluster.address, "-o", str(d)]) == 0
    err = capsys.readouterr().err
    assert f"study: on the scheduler at {dask_cluster.address}, 2 worker(s)" in err
    assert_same_study(serial, d)
    assert main(["report", str(d), "--scheduler", dask_cluster.address, "--quiet"]) == 0
    assert main(["report", str(serial), "--workers", "1", "--quiet", "-o", str(tmp_path / "local.md")]) == 0
    assert (d / "report.json").read_text() == (tmp_path / "local.json").read_text()


def test_the_scheduler_killed_mid_study_is_a_clean_error_and_a_rerun_finishes(serial, tmp_path, dask_cluster):
    d = tmp_path / "lost"
    p = _study(d, "--scheduler", dask_cluster.address)
    _wait_for(lambda: _mid_task(d), 60, "checkpoint", p)
    dask_cluster.scheduler.kill()
    t0 = time.monotonic()
    out, err = p.communicate(timeout=120)
    assert p.returncode == 2, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"quasistatic study: error: study: lost the Dask scheduler at {dask_cluster.address}"), err
    assert "run the same command again" in last and time.monotonic() - t0 < 30
    dask_cluster.stop()  # its workers too: they belong to the lost scheduler
    (tmp_path / "fresh").mkdir()
    fresh = DaskCluster(tmp_path / "fresh")
    try:
        r = subprocess.run([*QUASISTATIC, "study", *ARGS, "-o", str(d), "--scheduler", fresh.address],
                           capture_output=True, text=True, timeout=300)
    finally:
        fresh.stop()
    assert r.returncode == 0, r.stderr
    assert_same_study(serial, d)
