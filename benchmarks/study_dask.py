"""The isotropic-state study serial and on a Dask LocalCluster: wall time, CPU, Dask's cost per task.

Usage:
  python benchmarks/study_dask.py [--n 1000] [--seeds 2] [--states A,B,C,D] [--pressures 1e4,1e5,1e6]
                                  [--workers 2] [--repeats 1] [--out results/study_dask]

Each repeat runs ``quasistatic study`` twice in fresh processes and fresh folders, serial
and with ``--workers K``, alternating which goes first.  Recorded per run: the wall time,
the CPU seconds of the process tree (getrusage of the waited-for children: the command, its
LocalCluster's worker processes), the 1-minute load average at start and end; for the Dask
run, the CPU seconds of each task as the worker measured it (its progress line).  Dask's
CPU cost per task: (CPU of the Dask run's tree − CPU of the serial run's tree) / tasks, and
the part outside the tasks (worker start-up and imports, nannies, scheduler, client):
(CPU of the tree − Σ task CPU) / tasks; and the CPU-bound ratio, the busiest worker's Σ task
CPU over the serial CPU (what the wall ratio would be with the cores to ourselves).  The
packings of the two runs are compared bit for bit.  Writes OUT.json (every run, the machine
and versions) and OUT.md; ``--rewrite`` rewrites them from OUT.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import h5py  # noqa: E402
import numpy as np  # noqa: E402
from _common import cpu_model  # noqa: E402

RESULTS = Path(__file__).parent / "results"
TASK_LINE = re.compile(r"^study \[(\d+)/(\d+)\] (\w+)_seed(\d+): .*\(worker (\S+), CPU ([\d.]+) s, wall ([\d.]+) s\)$")


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_study(args, folder: Path, workers: int | None) -> dict:
    argv = [sys.executable, "-m", "quasistatic.cli", "study", "--n", str(args.n), "--seeds", str(args.seeds),
            "--states", args.states, "--pressures", args.pressures, "-o", str(folder)]
    if workers:
        argv += ["--workers", str(workers)]
    load0, cpu0, t0 = os.getloadavg(), _children_cpu(), time.monotonic()
    r = subprocess.run(argv, capture_output=True, text=True)
    wall, cpu = time.monotonic() - t0, _children_cpu() - cpu0
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({r.returncode}):\n{r.stderr[-3000:]}")
    tasks = []
    for line in r.stderr.splitlines():
        m = TASK_LINE.match(line)
        if m:
            tasks.append({"job": int(m[1]), "state": m[3], "seed": int(m[4]), "worker": m[5], "cpu_s": float(m[6]),
                          "wall_s": float(m[7])})
    return {"mode": f"--workers {workers}" if workers else "serial", "wall_s": wall, "cpu_tree_s": cpu,
            "load_start": load0, "load_end": os.getloadavg(), "tasks": tasks,
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def same_packings(a: Path, b: Path) -> bool:
    """Every dataset of every file of ``a`` equal, bit for bit, to that of ``b``."""
    names = sorted(p.name for p in a.glob("*.h5"))
    if names != sorted(p.name for p in b.glob("*.h5")):
        return False
    for name in names:
        with h5py.File(a / name, "r") as fa, h5py.File(b / name, "r") as fb:
            keys = _datasets(fa)
            for k in keys:
                if k not in fb or not np.array_equal(fa[k][()], fb[k][()]):
                    return False
    return True


def _datasets(f) -> list[str]:
    keys = []
    f.visititems(lambda k, o: keys.append(k) if isinstance(o, h5py.Dataset) else None)
    return keys


def versions() -> dict:
    out = {"python": platform.python_version()}
    for mod in ("quasistatic", "numpy", "numba", "dask", "distributed", "h5py"):
        try:
            out[mod] = __import__(mod).__version__
        except ImportError:
            out[mod] = "not installed"
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--states", default="A,B,C,D")
    ap.add_argument("--pressures", default="1e4,1e5,1e6")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--out", default=str(RESULTS / "study_dask"))
    ap.add_argument("--rewrite", action="store_true", help="only rewrite OUT.md (and the pairs of OUT.json) from OUT.json")
    args = ap.parse_args(argv)
    if args.rewrite:
        out = Path(args.out)
        write(json.loads(out.with_suffix(".json").read_text()), out)
        return 0
    n_tasks = len(args.states.split(",")) * args.seeds
    runs, identical = [], []
    root = Path(tempfile.mkdtemp(prefix="study_dask_"))
    try:
        for rep in range(args.repeats):
            order = [None, args.workers] if rep % 2 == 0 else [args.workers, None]
            folders = {}
            for w in order:
                folders[w] = root / f"rep{rep}_{'serial' if w is None else f'workers{w}'}"
                rec = run_study(args, folders[w], w)
                rec["repeat"] = rep
                runs.append(rec)
                print(f"repeat {rep}: {rec['mode']}: wall {rec['wall_s']:.1f} s, CPU {rec['cpu_tree_s']:.1f} s, "
                      f"load {rec['load_start'][0]:.2f} -> {rec['load_end'][0]:.2f}", flush=True)
            identical.append(same_packings(folders[None], folders[args.workers]))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    rec = {"study": {"n": args.n, "seeds": args.seeds, "states": args.states, "pressures": args.pressures,
                     "tasks": n_tasks}, "workers": args.workers, "runs": runs,
           "packings_identical": identical, "machine": platform.node(), "cpu": cpu_model(),
           "cores": os.cpu_count(), "platform": platform.platform(), "versions": versions()}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write(rec, out)
    return 0


def pairs_of(rec: dict) -> list[dict]:
    """Per repeat: the wall ratio, Dask's CPU per task, and the CPU-bound ratio: the busiest
    worker's Σ task CPU over the serial run's CPU (the wall ratio of a machine with nothing
    else running, were wall time CPU time, without the start-up)."""
    n_tasks = rec["study"]["tasks"]
    out = []
    for rep in sorted({r["repeat"] for r in rec["runs"]}):
        s = next(r for r in rec["runs"] if r["repeat"] == rep and r["mode"] == "serial")
        d = next(r for r in rec["runs"] if r["repeat"] == rep and r["mode"] != "serial")
        task_cpu = sum(t["cpu_s"] for t in d["tasks"])
        per_worker = {}
        for t in d["tasks"]:
            per_worker[t["worker"]] = per_worker.get(t["worker"], 0.0) + t["cpu_s"]
        out.append({"repeat": rep, "wall_ratio": d["wall_s"] / s["wall_s"],
                    "dask_cpu_per_task_s": (d["cpu_tree_s"] - s["cpu_tree_s"]) / n_tasks,
                    "outside_tasks_cpu_per_task_s": (d["cpu_tree_s"] - task_cpu) / n_tasks,
                    "task_cpu_sum_s": task_cpu, "tasks_seen": len(d["tasks"]),
                    "busiest_worker_task_cpu_s": max(per_worker.values()),
                    "cpu_bound_ratio": max(per_worker.values()) / s["cpu_tree_s"]})
    return out


def write(rec: dict, out: Path) -> None:
    """OUT.json and OUT.md of a record (``--rewrite``: again from OUT.json)."""
    rec["pairs"] = pairs = pairs_of(rec)
    runs, identical, st = rec["runs"], rec["packings_identical"], rec["study"]
    dask = [r for r in runs if r["mode"] != "serial"]
    out.with_suffix(".json").write_text(json.dumps(rec, indent=1))
    md = ["# The study serial and on Dask (benchmarks/study_dask.py)", "",
          f"`quasistatic study --n {st['n']} --seeds {st['seeds']} --states {st['states']} --pressures "
          f"{st['pressures']}` ({st['tasks']} tasks: one per state × seed, each an MD preparation and its compression "
          f"path), serial and with `--workers {rec['workers']}`, fresh processes and folders, alternating which goes "
          f"first; {rec['cores']} cores ({rec['cpu']}), {rec['platform']}.", "",
          "| repeat | run | wall (s) | CPU of the process tree (s) | load average (1 min) at start → end |",
          "|---:|---|---:|---:|---|"]
    for r in runs:
        md.append(f"| {r['repeat']} | {r['mode']} | {r['wall_s']:.1f} | {r['cpu_tree_s']:.1f} | "
                  f"{r['load_start'][0]:.2f} → {r['load_end'][0]:.2f} |")
    md += ["", "| repeat | wall ratio (Dask / serial) | Dask CPU per task (s): tree − serial tree | "
           "CPU per task outside the tasks (s) | Σ task CPU (s) | busiest worker's Σ task CPU (s) | "
           "CPU-bound ratio | packings bit-identical |", "|---:|---:|---:|---:|---:|---:|---:|---|"]
    for p in pairs:
        md.append(f"| {p['repeat']} | {p['wall_ratio']:.3f} | {p['dask_cpu_per_task_s']:.2f} | "
                  f"{p['outside_tasks_cpu_per_task_s']:.2f} | {p['task_cpu_sum_s']:.1f} | "
                  f"{p['busiest_worker_task_cpu_s']:.1f} | {p['cpu_bound_ratio']:.3f} | {identical[p['repeat']]} |")
    md += ["", "CPU-bound ratio: the busiest worker's Σ task CPU over the serial run's CPU, the wall ratio of a "
           "machine with nothing else running, were wall time CPU time (start-up left out). With other jobs on "
           "the cores (see the load average) the wall ratio measures the share of the cores each run got.", "",
           "Tasks of the Dask run(s) (CPU and wall seconds as the worker measured them):", "",
           "| repeat | job | state | seed | worker | CPU (s) | wall (s) |", "|---:|---:|---|---:|---|---:|---:|"]
    for r in dask:
        for t in sorted(r["tasks"], key=lambda t: t["job"]):
            md.append(f"| {r['repeat']} | {t['job']} | {t['state']} | {t['seed']} | {t['worker']} | "
                      f"{t['cpu_s']:.1f} | {t['wall_s']:.1f} |")
    md += ["", "Versions: " + ", ".join(f"{k} {v}" for k, v in rec["versions"].items()) + ".", ""]
    out.with_suffix(".md").write_text("\n".join(md), encoding="utf-8")
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.md')}")


if __name__ == "__main__":
    sys.exit(main())
