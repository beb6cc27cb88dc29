"""Studies and reports on Dask (extra ``distributed``): the tasks of a study or a report on a
``LocalCluster`` of K worker processes (``--workers K``) or on a running scheduler
(``--scheduler ADDRESS``).

Files stay the only state.  A task is one job of the serial code (``study._study_job``:
the MD preparation of one state × seed, then its compression path; ``study._analysed``:
the numbers of one file), run in a worker with the same arguments, so it writes the same
files; the client only submits, waits and prints.  A task killed with its worker is rerun
by the scheduler (``distributed.scheduler.allowed-failures``) and resumes from its own
checkpoints in ``DIR/.checkpoints``; a study killed as a whole resumes the same way when
its command is run again.  Everything Dask is imported inside the functions: the
command line's ``--help`` does not load it.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import time
import uuid
from pathlib import Path

from . import progress
from .errors import ClusterError, InputError, QuasistaticError

__all__ = ["CONNECT_TIMEOUT", "LOCAL_CONFIG", "WORKER_ENV", "check_options", "connect", "run_calls"]

#: Seconds to wait for a scheduler to answer (``--scheduler``) before ClusterError.
CONNECT_TIMEOUT = 5.0
#: Set in every worker process of a LocalCluster before it starts: one compute thread per
#: worker (numba, OpenMP, BLAS), so that K workers use K cores and no more.  Workers of a
#: cluster of your own need the same (docs/howto.md).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1", "VECLIB_MAXIMUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1"}
#: Dask settings of a LocalCluster: its processes' periodic chores made rarer.  With Dask's
#: defaults (event-loop tick every 20 ms, the statistical profiler every 10 ms, system and
#: memory monitors every 0.1–0.5 s) an idle 2-worker cluster burnt 5.4 CPU s in 30 s, with
#: these 0.7 s: on a machine whose cores all run tasks that CPU is taken from the tasks
#: (benchmarks/results/study_dask.md).  None of them changes what runs or where.
LOCAL_CONFIG = {"distributed.admin.tick.interval": "1s", "distributed.worker.profile.enabled": False,
                "distributed.worker.profile.interval": "1s", "distributed.worker.profile.cycle": "10s",
                "distributed.admin.system-monitor.interval": "5s",
                "distributed.worker.memory.monitor-interval": "1s"}
#: Reruns of a task that raised something other than a QuasistaticError (an OSError of a
#: network file system, a MemoryError on a crowded node).  A task is resumable, so a rerun
#: writes the same files; an error of the study itself is returned, not raised, and is not
#: retried (it would only happen again).
RETRIES = 1


def check_options(workers, scheduler) -> None:
    """InputError for ``--workers`` below 1 or given with ``--scheduler``, or an empty address."""
    if workers is not None and scheduler is not None:
        raise InputError("--workers and --scheduler: give one of them (--workers K starts a cluster on this "
                         "machine, --scheduler ADDRESS uses a running one)")
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers or workers < 1):
        raise InputError(f"--workers: give at least 1 worker process, got {workers}")
    if scheduler is not None and not str(scheduler).strip():
        raise InputError("--scheduler: give the scheduler's address, e.g. tcp://host:8786")


@contextlib.contextmanager
def connect(*, workers: int | None = None, scheduler: str | None = None, what: str = "study",
            quiet: bool = False):
    """A ``distributed.Client`` of a LocalCluster of ``workers`` processes (one thread
    each), or of the scheduler at ``scheduler``; closed (and the LocalCluster with its
    workers stopped) on leaving.  ClusterError naming the address when no scheduler answers
    within CONNECT_TIMEOUT seconds; InputError for an address that is not one."""
    check_options(workers, scheduler)
    from .optional import require

    distributed = require("distributed")
    with contextlib.ExitStack() as stack:
        stack.enter_context(_quiet_logs())  # entered first, left last: after the client has closed
        if scheduler is not None:
            address = _probe(str(scheduler).strip())
            client = distributed.Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
            stack.callback(_quietly, client.close)
            where = f"the scheduler at {client.scheduler.address}"
        else:
            # our own lines say what happens; Dask's log lines (a worker restarted after a
            # kill, the cluster closing) would only repeat them
            import dask

            stack.enter_context(dask.config.set(LOCAL_CONFIG))  # workers get the client's config
            cluster = distributed.LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                               dashboard_address=":0", silence_logs=logging.ERROR,
                                               env=dict(WORKER_ENV), preload=["quasistatic._worker_preload"])
            stack.callback(_quietly, cluster.close)
            client = distributed.Client(cluster, set_as_default=False)
            stack.callback(_quietly, client.close)
            where = f"a LocalCluster of {workers} worker process(es) at {client.scheduler.address}"
        info = client.scheduler_info(n_workers=-1) if _takes_n_workers(client) else client.scheduler_info()
        n = len(info.get("workers", {}))
        dash = ""
        if "dashboard" in info.get("services", {}):
            dash = f"; dashboard {client.dashboard_link}"
            if scheduler is None and importlib.util.find_spec("bokeh") is None:
                dash += " (its pages need the package bokeh, not installed here)"
        progress.note(f"{what}: on {where}, {n} worker(s){dash}", quiet=quiet)
        if n == 0:
            progress.note(f"{what}: the scheduler has no worker yet: the tasks wait for one (`dask worker "
                          f"{client.scheduler.address}`)", quiet=quiet)
        yield client


def _probe(address: str) -> str:
    """The address of the scheduler at ``address``, once it has said it is one; else
    ClusterError within CONNECT_TIMEOUT seconds (InputError for what is not an address).

    Asked with a bare RPC of its own event loop before any Client is made: a Client that
    fails to start leaves a half-made object whose clean-up waits and prints a traceback."""
    import asyncio

    from distributed.comm import parse_address
    from distributed.core import rpc

    try:
        _, location = parse_address(address if "://" in address else f"tcp://{address}", strict=False)
        port = location.rpartition(":")[2] if ":" in location else ""
        if port and not (port.isdigit() and 0 < int(port) < 65536):
            raise ValueError(f"port {port} is not in 1..65535")
    except (ValueError, TypeError) as exc:
        raise InputError(f"--scheduler {address}: not a scheduler address ({_first_line(exc)}); "
                         "give e.g. tcp://host:8786") from None

    async def ask():
        async with rpc(address, timeout=CONNECT_TIMEOUT) as r:
            return await r.identity()

    try:
        who = asyncio.run(asyncio.wait_for(ask(), CONNECT_TIMEOUT + 1))  # the rpc's own timeout says more
    except (ValueError, TypeError) as exc:
        raise InputError(f"--scheduler {address}: not a scheduler address ({_first_line(exc)}); "
                         "give e.g. tcp://host:8786") from None
    except MemoryError:  # a reply read as a frame length of exabytes: not Dask's protocol
        raise ClusterError(f"--scheduler {address}: what answers there is not a Dask scheduler (its reply is not "
                           "Dask's protocol); give the scheduler's address") from None
    except Exception as exc:  # noqa: BLE001 - refused, unreachable, timed out, or not Dask at all
        why = "timed out" if isinstance(exc, (TimeoutError, asyncio.TimeoutError)) else _first_line(exc)
        raise ClusterError(f"--scheduler {address}: no Dask scheduler answered within {CONNECT_TIMEOUT:g} s "
                           f"({why}); start one with `dask scheduler` or check the address") from None
    if not isinstance(who, dict) or who.get("type") != "Scheduler":
        kind = who.get("type") if isinstance(who, dict) else type(who).__name__
        raise ClusterError(f"--scheduler {address}: a Dask {kind}, not a scheduler, answers there; give the "
                           "scheduler's address")
    return address


@contextlib.contextmanager
def _quiet_logs():
    """Dask's own log records in this process held back to CRITICAL: a lost scheduler is
    told by our one error line, not by the client's reconnection tracebacks."""
    names = ["distributed"] + [n for n in logging.root.manager.loggerDict if n.startswith("distributed.")]
    before = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for n, level in before.items():
            logging.getLogger(n).setLevel(level)


def _takes_n_workers(client) -> bool:
    import inspect

    return "n_workers" in inspect.signature(client.scheduler_info).parameters


def _quietly(close) -> None:
    """Close a client or cluster; a scheduler already gone is no news at this point."""
    with contextlib.suppress(Exception):
        close()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


# ------------------------------------------------------------------------ in the worker
def _task(fn, args: tuple, after=None) -> dict:
    """Run ``fn(*args, say=notes.append)`` in a worker: its value (or the QuasistaticError
    it raised), its notes, the worker's address and the CPU and wall seconds of the task.

    ``after``: the result of a task this one waits for (passed by Dask once it is done);
    when that one failed, this one does not run."""
    if after is not None and (after.get("error") is not None or after.get("skipped")):
        return {"skipped": True}
    from distributed import get_worker

    notes: list[str] = []
    cpu0, wall0 = time.process_time(), time.monotonic()
    out = {"value": None, "error": None}
    try:
        out["value"] = fn(*args, say=notes.append)
    except QuasistaticError as exc:
        out["error"] = exc
    try:
        worker = get_worker().address
    except ValueError:  # pragma: no cover - run outside a worker
        worker = f"process {os.getpid()}"
    return {**out, "notes": notes, "worker": worker, "cpu": time.process_time() - cpu0,
            "wall": time.monotonic() - wall0}


# ------------------------------------------------------------------------ in the client
def run_calls(client, calls: list, *, what: str, unit: str, quiet: bool = False) -> list:
    """Run ``calls`` on the cluster of ``client`` and return their values in order.

    ``calls``: (tag, fn, args, after) with ``fn(*args, say=...)`` a module-level function,
    ``tag`` the prefix of its progress line and ``after`` None or the index of an earlier
    call it must wait for.  A line per finished task (its notes; the last one with the
    worker and the task's CPU and wall seconds) and a bar on a terminal.  The first error
    of a task is raised (ClusterError when the scheduler is lost or a task kills its
    workers again and again); closing the client then lets the other tasks go."""
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]  # keys of this run only: a scheduler shared by several runs keeps them apart
    futures = []
    for k, (_tag, fn, args, after) in enumerate(calls):
        dep = futures[after] if after is not None else None
        futures.append(client.submit(_task, fn, args, dep, key=f"quasistatic-{what}-{k}-{token}", pure=False,
                                     retries=RETRIES))
    index = {f.key: k for k, f in enumerate(futures)}
    values: list = [None] * len(calls)
    address = client.scheduler.address
    waiting = sum(after is not None for *_, after in calls)
    progress.note(f"{what}: {len(calls)} task(s) submitted" + (f", {waiting} of them waiting for another one"
                                                                if waiting else ""), quiet=quiet)
    with progress.bar(len(calls), what, unit=unit, quiet=quiet) as bar:
        for fut in as_completed(futures, loop=client.loop):
            k = index[fut.key]
            if fut.status == "cancelled":
                raise ClusterError(f"{what}: lost the Dask scheduler at {address} while {len(calls) - bar.n} "
                                   "task(s) were not finished; the files written so far are kept: run the same "
                                   "command again (with a scheduler, or without --scheduler) to resume")
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - sorted below
                raise _cluster_error(exc, calls[k][0], address) from None
            if res.get("skipped"):
                continue
            if res["error"] is not None:
                raise res["error"]
            lines = res["notes"] or [f"{calls[k][0]}: done"]
            for line in lines[:-1]:
                progress.note(line, quiet=quiet)
            progress.note(f"{lines[-1]} (worker {res['worker']}, CPU {res['cpu']:.1f} s, wall {res['wall']:.1f} s)",
                          quiet=quiet)
            values[k] = res["value"]
            bar.update()
    return values


def _cluster_error(exc: Exception, tag: str, address: str) -> Exception:
    """What a task's failure means, as a quasistatic error where it is the cluster's."""
    from distributed.scheduler import KilledWorker

    if isinstance(exc, KilledWorker):
        return ClusterError(f"{tag}: the task killed its worker process each time it ran (out of memory?): "
                            f"{_first_line(exc)}; the files written so far are kept")
    if isinstance(exc, RuntimeError) and "deserialization" in str(exc):
        return ClusterError(f"{tag}: the Dask scheduler at {address} cannot read the task ({_first_line(exc)}): "
                            "the scheduler and its workers need the environment of this client (quasistatic "
                            "installed, the same versions)")
    if isinstance(exc, (OSError, TimeoutError)) and "connect" in str(exc).lower():
        return ClusterError(f"{tag}: lost the Dask scheduler at {address} ({_first_line(exc)}); the files written "
                            "so far are kept: run the same command again to resume")
    return exc


def study_tasks(out: Path, jobs: list, states: list, n: int, pressures: list, md_progress: bool,
                prepare_options: dict, *, absolute: bool = False) -> list:
    """The calls of :func:`run_calls` for the jobs of a study, in the order of the serial run
    (``absolute``: the folder made absolute, for workers that do not share the client's
    working directory; a LocalCluster's do, and keep the folder as given, as in the files
    of a serial run).

    A and C of one seed share the frictionless assembly, which the first of the two in the
    job order makes and the second continues from (study._shared_assembly): the second
    waits for the first task to finish.  So the assembly is made once, by one task, and
    read when complete, as in the serial run, and the files (the assembly's own life
    included: kept while the partner needs it, then dropped) are those of the serial run;
    a dependency through the scheduler keeps no state beyond the files, because a rerun
    of the study finds the first task's file and skips it.  (Running A then C in one task
    would keep the same files too, but a worker lost during C would then redo A's task as
    well; this way each task is one job of the serial run, with its own line, lock and rerun.)
    """
    from .study import _PARTNER

    where = {job: k for k, job in enumerate(jobs)}
    out = Path(out).resolve() if absolute else Path(out)
    calls = []
    for j, (state, seed) in enumerate(jobs, 1):
        partner = where.get((_PARTNER.get(state), seed))
        after = partner if partner is not None and partner < j - 1 else None
        tag = f"study [{j}/{len(jobs)}] {state}_seed{seed}"
        calls.append((tag, _study_task, (str(out), j, jobs, states, n, pressures, md_progress, prepare_options),
                      after))
    return calls


def _study_task(out: str, j: int, jobs: list, states: list, n: int, pressures: list, md_progress: bool,
                prepare_options: dict, say) -> Path:
    """Job j of a study in a worker: study._study_job under a lock on its file, so that two
    tasks never write the same file (a task rerun while the first copy still runs on a
    worker cut off from the scheduler gets OutputError at once, naming the process)."""
    from .io import output_lock
    from .md import Progress
    from .study import _study_job

    out = Path(out)
    state, seed = jobs[j - 1]
    with output_lock(out / f"{state}_seed{seed}.h5"):
        return _study_job(out, out / ".checkpoints", j, jobs, states, n, pressures, True,
                          Progress(md_progress, lines=True), prepare_options, say=say)


def report_tasks(paths: list, stability_max: int, *, absolute: bool = False) -> list:
    """The calls of :func:`run_calls` for :func:`quasistatic.study.analyse`: one per file
    (``absolute``: as for :func:`study_tasks`)."""
    return [(f"report [{k}/{len(paths)}] {p.name}", _report_task,
             (str(Path(p).resolve() if absolute else p), stability_max), None) for k, p in enumerate(paths, 1)]


def _report_task(path: str, stability_max: int, say):
    from .study import _analysed

    return _analysed(Path(path), True, stability_max, say=say)
