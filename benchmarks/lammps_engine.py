"""The LAMMPS engine (quasistatic.md.lammps) against ours: relaxation methods, N = 4000, N = 32 000.

Usage:
    .venv/bin/python benchmarks/lammps_engine.py relaxation [--n 1000] [--methods power,viscous,power+td]
        [--states D] [--max-steps 400000]
    .venv/bin/python benchmarks/lammps_engine.py validate --states A,D --n 4000 [--ranks 1]
        [--ours-from /work/study4000]
    .venv/bin/python benchmarks/lammps_engine.py big --n 32000 --ranks 2 [--deadline 22:15]
    .venv/bin/python benchmarks/lammps_engine.py partial --log LOG --states A --n 4000 [--load 4.9,3.8]
    .venv/bin/python benchmarks/lammps_engine.py ours --states D --n 32000   # our engine, CPU and wall
    .venv/bin/python benchmarks/lammps_engine.py report      # rebuild json/md from the recorded runs

Every run goes through :func:`quasistatic.md.lammps.prepare_state` (the recipe of
``quasistatic prepare --engine lammps``): the same gas as ours (seed 1), glass beads,
d = 1 mm, P* = 10 kPa; the state read back is judged by quasistatic's criteria (force,
torque, pressure: equilibrium_report; kinetic: E_kin of the non-rattlers from the dumped
velocities over the stored elastic energy).  CPU seconds: the children's rusage (all ranks),
wall seconds, load average (1 min) at the start and end.  Our side: the study files'
metadata (``cpu_seconds`` of the preparation; no wall time recorded), Φ and z* recomputed.
``--deadline HH:MM`` (UTC) stops a LAMMPS run then and records how far it got.  Runs are
appended to ``--out``_runs.jsonl; json and md are rebuilt from all of them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import cpu_model  # noqa: E402

RESULTS = HERE / "results"
PRESSURE = 1e4
SEED = 1
#: relaxation methods compared: name -> (quench, tangential damping as a factor of the normal one)
METHODS = {"auto": ("auto", 0.0), "power": ("power", 0.0), "power+td": ("power", 1.0), "viscous": ("viscous", 0.0),
           "none": ("none", 0.0), "none+td": ("none", 1.0)}


def _seconds_until(hhmm: str) -> float:
    """Seconds from now to HH:MM UTC today."""
    h, m = (int(x) for x in hhmm.split(":"))
    now = time.gmtime()
    return (h * 3600 + m * 60) - (now.tm_hour * 3600 + now.tm_min * 60 + now.tm_sec)


def run_lammps(state: str, n: int, ranks: int, method: str = "power", purpose: str = "", deadline=None,
               max_steps=None, lmp=None) -> dict:
    """One LAMMPS preparation: the record (a stopped or failed run records how far it got)."""
    from quasistatic.errors import ConvergenceError, LammpsError
    from quasistatic.md import Settings
    from quasistatic.md import lammps as L

    quench, td = METHODS[method]
    s = Settings()
    if max_steps is not None:  # a cap in steps, as max_inertial_times (the script's cap per stage)
        from quasistatic.packing import Material
        m = Material.glass().density * math.pi / 6.0 * 1e-9
        st = L.stage_for("x", PRESSURE, Material.glass().law, s, 1e-3, Material.glass().density)
        s = Settings(max_inertial_times=max_steps * st.dt / math.sqrt(m / (PRESSURE * 1e-3)))
    rec = {"code": "lammps", "state": state, "n": n, "seed": SEED, "ranks": ranks, "method": method,
           "quench": quench, "tangential_damping": td, "purpose": purpose,
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "load_average_start": os.getloadavg()[0]}
    wall_limit = _seconds_until(deadline) if deadline else None
    t0 = time.perf_counter()
    try:
        pack, lr, log, text = L.prepare_state(state, n=n, pressure=PRESSURE, seed=SEED, settings=s, ranks=ranks,
                                              lmp=lmp, quench=quench, tangential_damping=td, progress=True,
                                              wall_limit=wall_limit, return_run=True)
    except (LammpsError, ConvergenceError) as err:
        rec.update(outcome=getattr(err, "reason", "not_our_criteria"), message=str(err)[:3000],
                   wall_s=time.perf_counter() - t0, load_average_end=os.getloadavg()[0])
        tail = getattr(err, "log_tail", "")
        h = L.thermo_history(tail)
        if len(h):
            last = dict(zip(L.THERMO, h[-1]))
            rec["last"] = {"step": int(last["step"]), "cpu_s_rank0": last["cpu"], "packing_fraction": last["phi"],
                           "force_residual": last["Fres"], "torque_residual": last["Tres"],
                           "pressure_error": last["P"] / PRESSURE - 1.0, "kinetic": last["Kin"]}
        run = getattr(err, "run", None)  # a run that hit its cap: its times
        if run is not None:
            rec.update(cpu_s=run.cpu_seconds, wall_s=run.wall_seconds, lammps=run.version)
        pk = getattr(err, "packing", None)
        if pk is not None:
            rec["metadata"] = _clean(pk.metadata)
        return rec
    md = pack.metadata
    stages = [int(x) for x in re.findall(r"^COMPACTED stage \d+ step (\d+)", lr.log, re.M)]
    rec.update(outcome="equilibrium", lammps=md["engine_version"], cpu_s=md["cpu_seconds"], wall_s=md["wall_seconds"],
               steps=md["steps"], compacted_step=stages[0] if stages else None,
               packing_fraction=md["packing_fraction"], coordination_backbone=md["coordination_backbone"],
               rattler_fraction=md["rattler_fraction"], residuals=md["residuals"],
               us_per_particle_step_cpu=md["cpu_seconds"] / (md["steps"] * n) * 1e6,
               load_average_end=os.getloadavg()[0], input=text)
    return rec


def partial_run(log: Path, state: str, n: int, ranks: int, purpose: str, load: str | None) -> dict:
    """The record of a LAMMPS run stopped by hand, from its log (kept before it was stopped):
    the last thermo line (LAMMPS's estimates of our criteria), the compaction step, and the
    wall seconds inside its runs (sum of the "Loop time" lines; the CPU seconds of a killed
    run are not known)."""
    from quasistatic.md import lammps as L

    text = Path(log).read_text(errors="replace")
    h = L.thermo_history(text)
    last = dict(zip(L.THERMO, h[-1]))
    cm = re.search(r"^COMPACTED stage \d+ step (\d+)", text, re.M)
    loops = sum(float(x) for x in re.findall(r"^Loop time of (\S+) on", text, re.M))
    ver = re.search(r"^LAMMPS \((.*)\)", text, re.M)
    lo = [float(x) for x in load.split(",")] if load else [None, None]
    # chunks after the compaction and those ending with a negative power (a quench); each chunk
    # prints its first and last step, the last ones are the odd rows
    ends = h[1::2] if len(h) > 1 else h
    after = ends[ends[:, 0] > (int(cm.group(1)) if cm else math.inf)]
    quench = {"chunks_after_compaction": int(len(after)), "negative_power": int((after[:, 10] < 0).sum())}
    return {"code": "lammps", "state": state, "n": n, "seed": SEED, "ranks": ranks, "method": "power",
            "quench": "power", "tangential_damping": 0.0, "purpose": purpose, "outcome": "stopped",
            "lammps": ver.group(1) if ver else "unknown", "log": Path(log).name,
            "compacted_step": int(cm.group(1)) if cm else None, "wall_s": loops, "wall_field": "sum of Loop times",
            "quench_events": quench,
            "last": {"step": int(last["step"]), "packing_fraction": last["phi"], "force_residual": last["Fres"],
                     "torque_residual": last["Tres"], "pressure_error": last["P"] / PRESSURE - 1.0,
                     "kinetic": last["Kin"]},
            "load_average_start": lo[0], "load_average_end": lo[1],
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def _clean(meta: dict) -> dict:
    return {k: meta[k] for k in ("steps", "packing_fraction", "coordination_backbone", "residuals", "cpu_seconds",
                                 "wall_seconds") if k in meta}


def ours_from_study(folder: Path, state: str) -> dict:
    """Our side from a study file: its first packing and the CPU seconds its preparation recorded."""
    from quasistatic.io import load
    from quasistatic.md import lammps as L

    path = Path(folder) / f"{state}_seed{SEED}.h5"
    pack = load(path, 0)
    m = pack.metadata
    res = L.check_state(pack, None, None, PRESSURE)  # velocities are not stored: kinetic from the metadata
    res["kinetic"] = m["residuals"]["kinetic"]
    return {"code": "quasistatic", "state": state, "n": pack.n, "seed": SEED, "ranks": 1, "source_file": str(path),
            "outcome": "equilibrium", "cpu_s": float(m["cpu_seconds"]), "wall_s": m.get("wall_seconds"),
            "steps": int(m["steps"]), "packing_fraction": res["packing_fraction"],
            "coordination_backbone": res["coordination_backbone"], "rattler_fraction": res["rattler_fraction"],
            "residuals": {k: res[k] for k in ("force", "torque", "pressure", "kinetic")},
            "us_per_particle_step_cpu": float(m["cpu_seconds"]) / (int(m["steps"]) * pack.n) * 1e6,
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def ours_run(state: str, n: int) -> dict:
    """Our engine on the same gas (seed 1), in this process: CPU and wall seconds, the state."""
    from quasistatic.md import lammps as L
    from quasistatic.md import prepare_state

    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    pack = prepare_state(state, n=n, pressure=PRESSURE, seed=SEED, progress=True)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    m = pack.metadata
    res = L.check_state(pack, None, None, PRESSURE)
    res["kinetic"] = m["residuals"]["kinetic"]
    return {"code": "quasistatic", "state": state, "n": n, "seed": SEED, "ranks": 1, "outcome": "equilibrium",
            "cpu_s": cpu, "wall_s": wall, "steps": int(m["steps"]), "packing_fraction": res["packing_fraction"],
            "coordination_backbone": res["coordination_backbone"], "rattler_fraction": res["rattler_fraction"],
            "residuals": {k: res[k] for k in ("force", "torque", "pressure", "kinetic")},
            "us_per_particle_step_cpu": cpu / (int(m["steps"]) * n) * 1e6, "load_average_start": load0,
            "load_average_end": os.getloadavg()[0], "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def ours_estimate(n: int, runs: list) -> dict | None:
    """Our D at ``n`` estimated from our D at N = 4000 (study file): CPU per particle-step times
    the steps, both scaled with N by md_scaling's fits (step cost ∝ N^b; steps as at 4000)."""
    scal = RESULTS / "md_scaling.json"
    base = next((r for r in runs if r["code"] == "quasistatic" and r["state"] == "D" and r["n"] == 4000), None)
    if base is None or not scal.exists():
        return None
    doc = json.loads(scal.read_text())
    b = None
    for k in ("fits", "fit"):
        f = doc.get(k)
        if isinstance(f, dict):
            st = f.get("step")
            b = st.get("exponent") if isinstance(st, dict) else st
    if b is None:
        return None
    cpu = base["cpu_s"] * (n / 4000.0) ** b
    return {"code": "quasistatic (estimate)", "state": "D", "n": n, "cpu_s": cpu, "exponent": b,
            "basis": f"our D at N = 4000 ({base['cpu_s']:.0f} CPU s, {base['steps']} steps) x (N/4000)^{b:.3f} "
                     "(md_scaling's fit of the step cost), the same number of steps"}


# ------------------------------------------------------------------ report
def machine(lmp=None) -> dict:
    import numpy as np

    import quasistatic
    from quasistatic.md import lammps as L

    return {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "quasistatic": quasistatic.__version__, "lammps": L.lammps_version(lmp)}


def _row(r: dict) -> str:
    load = (f"{r['load_average_start']:.1f}–{r['load_average_end']:.1f}"
            if r.get("load_average_start") is not None and r.get("load_average_end") is not None else "-")
    code = r["code"] + (" (study file)" if r.get("source_file") else "")
    wall = f"{r['wall_s']:.0f}" if r.get("wall_s") is not None else "-"
    if r.get("outcome") != "equilibrium":
        last = r.get("last") or {}
        q = r.get("quench_events") or {}
        what = {"stopped": f"stopped by hand, not converged (compacted at step {r.get('compacted_step')}; "
                           f"negative power in {q.get('negative_power')} of the {q.get('chunks_after_compaction')} "
                           "chunks since)",
                "wall_limit": "stopped at the deadline", "step_cap": "step cap", "exit": "LAMMPS error",
                "not_our_criteria": "missed our criteria"}.get(r.get("outcome"), r.get("outcome"))
        if r.get("outcome") == "exit" and "exited with status -15" in r.get("message", ""):
            what = "stopped by hand (SIGTERM to LAMMPS): not converged"
        cpu = f"{r['cpu_s']:.0f}" if r.get("cpu_s") is not None else "-"
        return (f"| {code} | {r['state']} | {r['n']} | {r.get('ranks', 1)} | {r.get('method', '-')} | {cpu} | {wall} | "
                f"{last.get('step', '-')} | {_f(last.get('packing_fraction'), '.4f')} | - | "
                f"{_f(last.get('force_residual'), '.1e')} | {_f(last.get('torque_residual'), '.1e')} | "
                f"{_f(last.get('pressure_error'), '.1e')} | {_f(last.get('kinetic'), '.1e')} | {what} | {load} |")
    res = r["residuals"]
    return (f"| {code} | {r['state']} | {r['n']} | {r.get('ranks', 1)} | {r.get('method', '-')} | {r['cpu_s']:.0f} | "
            f"{wall} | {r['steps']} | {r['packing_fraction']:.4f} | {r['coordination_backbone']:.3f} | "
            f"{res['force']:.1e} | {res['torque']:.1e} | {res['pressure']:.1e} | {res['kinetic']:.1e} | "
            f"yes | {load} |")


def _ranges(runs: list) -> list[str]:
    """Each finished state against the ranges our engine's states meet at N = 4000
    (benchmarks/md_validation.py, the issue's ranges)."""
    from md_validation import RANGES

    out = []
    for r in runs:
        if r.get("outcome") != "equilibrium" or r["state"] not in RANGES:
            continue
        pr, zr = RANGES[r["state"]]
        ok = [(pr is None or pr[0] <= r["packing_fraction"] <= pr[1]), zr[0] <= r["coordination_backbone"] <= zr[1]]
        prs = f"Φ = {r['packing_fraction']:.4f} in [{pr[0]}, {pr[1]}]: {'yes' if ok[0] else 'no'}" if pr else ""
        out.append(f"* {r['code']} {r['state']} (N = {r['n']}): {prs}{'; ' if prs else ''}"
                   f"z* = {r['coordination_backbone']:.3f} in [{zr[0]}, {zr[1]}]: {'yes' if ok[1] else 'no'}")
    if out:
        out = ["", "Against the ranges of the states at N = 4000 (benchmarks/md_validation.py):", ""] + out
    return out


def _f(x, spec):
    return "-" if x is None else format(x, spec)


HEAD = ["| code | state | N | ranks | relaxation | CPU s | wall s | steps | Φ | z* | force res. | torque res. | "
        "P/P* − 1 | E_kin/E_el | our criteria met | load avg |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]


def markdown(doc: dict) -> str:
    m = doc["machine"]
    lines = ["# The LAMMPS engine against ours", "",
             f"Made by `benchmarks/lammps_engine.py` ({m['cpu']}, {m['cores']} cores shared with other jobs; "
             f"LAMMPS {m['lammps']}, OMP_NUM_THREADS=1; quasistatic {m['quasistatic']}).  Glass beads, d = 1 mm, "
             "P* = 10 kPa, seed 1, the same initial gas on both sides; each LAMMPS state read back and judged by "
             "quasistatic's criteria (force, torque, pressure 1e-4, E_kin/E_el 1e-8).  CPU seconds: all LAMMPS "
             "ranks (children's rusage); ours: the `cpu_seconds` its preparation recorded in the study file "
             "(\"study file\": no wall time recorded), or a run of `lammps_engine.py ours` (CPU and wall seconds of "
             "the process).  Load average (1 min) at start and end: the cores are shared.", ""]
    runs = doc["runs"]
    rel = [r for r in runs if r.get("purpose") == "relaxation"]
    if rel:
        lines += ["## Relaxation: which quench reaches our criteria fastest (LAMMPS, 1 rank)", "",
                  "power: every 50 steps after the compaction, all velocities and angular velocities zeroed when "
                  "Σ F·v + Γ·ω < 0; +td: LAMMPS's tangential damping equal to the normal one; viscous: `fix "
                  "viscous` with damping time half the cell's sound-crossing time; none: plain damped MD.", ""] + HEAD
        lines += [_row(r) for r in rel]
        parts = [f"{r['state']} {r['method']}: compacted at step {r['compacted_step']}, then {r['steps'] - r['compacted_step']} "
                 f"steps to our criteria ({r['cpu_s'] * (r['steps'] - r['compacted_step']) / r['steps']:.0f} CPU s "
                 "in proportion)" for r in rel if r.get("compacted_step") and r.get("outcome") == "equilibrium"]
        parts += [f"{r['state']} {r['method']}: not there at its cap of {r['last']['step']} steps" for r in rel
                  if r.get("outcome") == "step_cap" and r.get("last")]
        if parts:
            lines += ["", "The relaxation alone (the compaction, the same rule for all, ends when |P/P* − 1| < 0.02 "
                      "and E_kin/E_el < 1e-2): " + "; ".join(parts) + "."]
        prior = doc.get("prior")
        if prior:
            lines += ["", prior]
    for title, purpose in (("## N = 4000: A and D", "validate"), ("## N = 32 000: D on 2 ranks", "big")):
        sel = [r for r in runs if r.get("purpose") == purpose]
        if not sel:
            continue
        ns = {r["n"] for r in sel}
        ours = [r for r in runs if r["code"] == "quasistatic" and r["n"] in ns]
        lines += ["", title, ""] + HEAD + [_row(r) for r in sel + ours]
        lines += _ranges(sel + ours)
        for e in doc.get("estimates", []):
            if e["n"] in ns and not any(r["state"] == e["state"] and r["n"] == e["n"] for r in ours):
                lines += ["", f"Ours at N = {e['n']} (not run: an estimate): {e['cpu_s']:.0f} CPU s — {e['basis']}."]
    for r in runs:
        if r.get("purpose") == "validate" and r.get("input"):
            lines += ["", f"LAMMPS input (state {r['state']}, N = {r['n']}):", "", "```", r["input"].rstrip(), "```"]
            break
    notes = doc.get("notes")
    if notes:
        lines += ["", notes.strip()]
    return "\n".join(lines) + "\n"


def rebuild(out: Path, lmp=None) -> None:
    from quasistatic import io

    runs_file = out.parent / (out.name + "_runs.jsonl")
    runs = [json.loads(x) for x in runs_file.read_text().splitlines() if x.strip()] if runs_file.exists() else []
    ests = [e for e in (ours_estimate(n, runs) for n in sorted({r["n"] for r in runs if r.get("purpose") == "big"}))
            if e is not None]
    doc = {"benchmark": "lammps_engine", "machine": machine(lmp), "runs": runs, "estimates": ests}
    prior = HERE / "results" / "md_lammps_compaction.json"
    if prior.exists():
        pr = [r for r in json.loads(prior.read_text())["runs"] if r["code"] == "lammps" and r["state"] == "D"
              and r["n"] == 1000]
        if pr:
            r = pr[0]
            doc["prior"] = (f"Recorded before (benchmarks/results/md_lammps_compaction.md, same gas, N = 1000, D): "
                            f"plain damped MD with tangential damping ×1 ran its {r['steps']} steps "
                            f"({r['cpu_s']:.0f} CPU s) without reaching E_kin/E_el < 1e-8; without tangential "
                            "damping E_kin/E_el levelled off near 1e-5 (stopped run in that file).")
    notes = out.parent / (out.name + "_notes.md")
    if notes.exists():
        doc["notes"] = notes.read_text()
    with io.atomic_path(out.with_suffix(".json")) as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=1) + "\n")
    with io.atomic_path(out.with_suffix(".md")) as tmp:
        Path(tmp).write_text(markdown(doc))
    print(f"-> {out.with_suffix('.json')}, {out.with_suffix('.md')}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["relaxation", "validate", "big", "ours", "report", "partial"])
    ap.add_argument("--log", default=None, help="partial: the log of a LAMMPS run stopped by hand")
    ap.add_argument("--purpose", default="validate", help="partial: the table it belongs to (validate, big)")
    ap.add_argument("--load", default=None, metavar="START,END", help="partial: load average at start and end")
    ap.add_argument("--n", type=int, default=None)
    ap.add_argument("--states", default="A,D")
    ap.add_argument("--ranks", type=int, default=None)
    ap.add_argument("--methods", default="power,viscous,power+td")
    ap.add_argument("--max-steps", type=int, default=None, help="step cap per stage (relaxation runs)")
    ap.add_argument("--ours-from", default="/work/study4000")
    ap.add_argument("--deadline", default=None, metavar="HH:MM", help="UTC time at which a LAMMPS run is stopped")
    ap.add_argument("--lmp", default=None)
    ap.add_argument("--out", default=str(RESULTS / "lammps_engine"))
    args = ap.parse_args(argv)
    args.states_given = any(a == "--states" or a.startswith("--states=") for a in (argv or sys.argv[1:]))
    out = Path(args.out)
    runs_file = out.parent / (out.name + "_runs.jsonl")
    recs = []
    if args.what == "relaxation":
        for meth in [x.strip() for x in args.methods.split(",") if x.strip()]:
            for st in [x.strip().upper() for x in (args.states if args.states_given else "D").split(",")]:
                recs.append(run_lammps(st, args.n or 1000, args.ranks or 1, meth, "relaxation", args.deadline,
                                       args.max_steps, args.lmp))
            _append(runs_file, recs[-1])
    elif args.what == "validate":
        for st in [x.strip().upper() for x in args.states.split(",") if x.strip()]:
            recs.append(run_lammps(st, args.n or 4000, args.ranks or 1, "auto", "validate", args.deadline,
                                   lmp=args.lmp))
            _append(runs_file, recs[-1])
            if args.ours_from:
                recs.append(ours_from_study(Path(args.ours_from), st))
                _append(runs_file, recs[-1])
    elif args.what == "partial":
        st = [x.strip().upper() for x in args.states.split(",") if x.strip()][0]
        recs.append(partial_run(Path(args.log), st, args.n or 4000, args.ranks or 1, args.purpose, args.load))
        _append(runs_file, recs[-1])
        if args.ours_from and args.purpose == "validate":
            recs.append(ours_from_study(Path(args.ours_from), st))
            _append(runs_file, recs[-1])
    elif args.what == "ours":
        for st in [x.strip().upper() for x in args.states.split(",") if x.strip()]:
            recs.append(ours_run(st, args.n or 4000))
            _append(runs_file, recs[-1])
    elif args.what == "big":
        recs.append(run_lammps("D", args.n or 32000, args.ranks or 2, "auto", "big", args.deadline, lmp=args.lmp))
        _append(runs_file, recs[-1])
    rebuild(out, args.lmp)
    return 0


def _append(runs_file: Path, rec: dict) -> None:
    """One run more in the runs file (a line appended and flushed: a later run's failure keeps it)."""
    r = {k: v for k, v in rec.items()}
    print(f"{r['code']} {r['state']} N={r['n']} {r.get('method', '')}: {r.get('outcome')} "
          f"CPU {r.get('cpu_s')} wall {r.get('wall_s')} steps {r.get('steps')} residuals {r.get('residuals')}",
          flush=True)
    runs_file.parent.mkdir(parents=True, exist_ok=True)
    with open(runs_file, "a") as f:
        f.write(json.dumps(r) + "\n")


if __name__ == "__main__":
    sys.exit(main())
