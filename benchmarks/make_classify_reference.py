"""Regenerate quasistatic/data/classify_reference.json: the reference table of the state
classifier (quasistatic.classify), from packings the toolkit itself prepares.

For every state (A–D) and seed, ``quasistatic.md.prepare_state`` makes an equilibrated
packing of N glass beads at P = 10 kPa; with ``--pressures 1e4,1e5`` it is then compressed
isotropically (``quasistatic.md.compress_isotropic``) to the higher pressures.  Each packing
goes through ``quasistatic.elastic_tensor`` and one row is kept: state, seed, N, P, Φ, z*,
x0, B, G, V_P, V_S (SI units).  Packings are cached as HDF5 files outside the repository
(``--cache``), rows are appended to ``rows.jsonl`` there, so that several workers can run at
once and an interrupted run resumes; ``--assemble`` writes the table with its provenance.
States A and C of a seed share their frictionless assembly (``prepare_state(assembly=...)``,
a checkpoint in the cache, removed once both have their 10 kPa packing).

Usage:
    python benchmarks/make_classify_reference.py run --states A,B,C,D --seeds 1,2,3 --n 500
    python benchmarks/make_classify_reference.py assemble --n 500 [--out PATH]
    python benchmarks/make_classify_reference.py validate     # leave-one-seed-out numbers
    python benchmarks/make_classify_reference.py check --cache-key HASH [--seeds 101,102]  # other samples
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import os
import platform
import subprocess
import sys
import time
import traceback
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "quasistatic" / "data" / "classify_reference.json"
DEFAULT_CACHE = Path("/tmp/classify_cache")


def _packing_path(cache: Path, state: str, n: int, seed: int, pressure: float) -> Path:
    return cache / f"{state}_n{n}_s{seed}_p{pressure:.0e}.h5"


def _assembly_path(cache: Path, n: int, seed: int) -> Path:
    """The frictionless assembly states A and C of one seed share (a prepare_state checkpoint)."""
    return cache / f"assembly_n{n}_seed{seed}.ckpt"


#: The quantities of a sample, under the names of ``quasistatic moduli --json``.
QUANTITIES = ("pressure", "packing_fraction", "coordination_backbone", "coordination", "rattler_fraction",
              "bulk_modulus", "shear_modulus", "wave_speed_p", "wave_speed_s", "density")


def _row(state, seed, n, pressure_target, packing, res, cpu) -> dict:
    return {
        "state": state, "seed": int(seed), "n_particles": int(n), "pressure_target": float(pressure_target),
        **{q: float(getattr(res, q)) for q in QUANTITIES}, "young_grain": float(packing.material.law.E),
        "poisson_grain": float(packing.material.law.nu), "md_cpu_s": float(cpu),
    }


def _rows(rows_path: Path) -> list[dict]:
    """The samples of a cache's rows.jsonl under today's names (those of older caches renamed:
    quasistatic.vocabulary; ``n``, the number of grains, is ``n_particles``)."""
    from quasistatic.vocabulary import current_names

    rows = [current_names(json.loads(line)) for line in rows_path.read_text().splitlines() if line.strip()]
    return [{("n_particles" if k == "n" else k): v for k, v in r.items()} for r in rows]


def _done(rows_path: Path) -> set:
    return {(r["state"], r["seed"], r["n_particles"], r["pressure_target"])
            for r in (_rows(rows_path) if rows_path.exists() else [])}


def _claim(lock: Path) -> Path | None:
    """Take the sample's lock file (several workers share a cache); None if a live worker holds it."""
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        try:
            pid = int(lock.read_text() or 0)
            os.kill(pid, 0)
            return None
        except (ValueError, ProcessLookupError):  # stale lock of a dead worker: take it over
            lock.write_text(str(os.getpid()))
            return lock
        except PermissionError:
            return None
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    return lock


def run(args) -> int:
    from quasistatic import io
    from quasistatic.elasticity import elastic_tensor
    from quasistatic.md import compress_isotropic, prepare_state

    md_hash = _md_source_hash()  # the MD code this process runs (loaded just above)
    # packings made by other MD code are never mixed in, unless --cache-key says so explicitly
    cache = Path(args.cache) / (args.cache_key or md_hash)
    cache.mkdir(parents=True, exist_ok=True)
    rows_path = cache / "rows.jsonl"
    print(f"MD source {md_hash}: cache {cache}", flush=True)
    pressures = [float(p) for p in args.pressures.split(",")]
    if pressures[0] != 1e4:
        raise SystemExit("the first pressure must be 1e4 (the states are defined at 10 kPa)")
    done = _done(rows_path)
    for seed in (int(s) for s in args.seeds.split(",")):
        for state in args.states.split(","):
            done |= _done(rows_path)
            if all((state, seed, args.n, p) in done for p in pressures):
                continue
            lock = _claim(cache / f"{_packing_path(cache, state, args.n, seed, 1e4).stem}.lock")
            if lock is None:  # another worker is on this sample
                continue
            t0 = time.time()
            c0 = time.process_time()
            try:
                base_path = _packing_path(cache, state, args.n, seed, 1e4)
                if base_path.exists():
                    base = io.load(base_path)
                else:
                    # A and C share their frictionless assembly (same packing bit for bit, C skips it)
                    shared = _assembly_path(cache, args.n, seed) if state in ("A", "C") else None
                    base = prepare_state(state, n=args.n, pressure=1e4, seed=seed, progress=False,
                                         checkpoint=cache / f"{base_path.stem}.ckpt", assembly=shared)
                    io.save(base_path, base)
                    if all(_packing_path(cache, s, args.n, seed, 1e4).exists() for s in ("A", "C")):
                        _assembly_path(cache, args.n, seed).unlink(missing_ok=True)  # no recipe needs it now
                packs = {1e4: base}
                higher = [p for p in pressures[1:]]
                if higher:
                    paths = [_packing_path(cache, state, args.n, seed, p) for p in higher]
                    if all(p.exists() for p in paths):
                        packs.update({p: io.load(q) for p, q in zip(higher, paths)})
                    else:
                        out = compress_isotropic(base, higher, progress=False,
                                                 checkpoint=cache / f"{base_path.stem}_compress.ckpt")
                        for p, q, pk in zip(higher, paths, out):
                            io.save(q, pk)
                            packs[p] = pk
                cpu = time.process_time() - c0
                for p, pk in packs.items():
                    if (state, seed, args.n, p) in done:
                        continue
                    res = elastic_tensor(pk)
                    row = _row(state, seed, args.n, p, pk, res, cpu)
                    row["md_source_sha256_16"] = md_hash
                    row["md_settings"] = pk.metadata.get("settings")
                    with open(rows_path, "a") as f:
                        f.write(json.dumps(row) + "\n")
                    done.add((state, seed, args.n, p))
                    print(f"{state} seed {seed} P {p:.0e}: Phi={row['packing_fraction']:.4f} "
                          f"z*={row['coordination_backbone']:.3f} x0={row['rattler_fraction']:.3f} "
                          f"B={row['bulk_modulus']:.3e} G={row['shear_modulus']:.3e} "
                          f"wall {time.time() - t0:.0f} s", flush=True)
            except Exception as exc:  # keep going with the other samples, record the failure
                print(f"{state} seed {seed}: FAILED {type(exc).__name__}: {exc}", flush=True)
                traceback.print_exc()
                with open(cache / "failures.jsonl", "a") as f:
                    f.write(json.dumps({"state": state, "seed": seed, "n": args.n,
                                        "error": f"{type(exc).__name__}: {exc}"}) + "\n")
            finally:
                lock.unlink(missing_ok=True)
    return 0


def _git(*a) -> str:
    try:
        return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except Exception:  # pragma: no cover - not a checkout
        return ""


def _md_source_hash() -> str:
    h = hashlib.sha256()
    for p in sorted((ROOT / "quasistatic" / "md").glob("*.py")):
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def assemble(args) -> int:
    import quasistatic

    key = args.cache_key or _md_source_hash()
    rows_path = Path(args.cache) / key / "rows.jsonl"
    if not rows_path.exists():
        raise SystemExit(f"{rows_path}: no samples made with MD source {key} (pass --cache-key)")
    rows = [r for r in _rows(rows_path) if r["n_particles"] == args.n]
    if args.seeds:
        rows = [r for r in rows if r["seed"] in {int(x) for x in args.seeds.split(",")}]
    rows.sort(key=lambda r: (r["pressure_target"], r["state"], r["seed"]))
    columns = {"state": "recipe A/B/C/D", "seed": "prepare_state seed", "n_particles": "number of grains",
               "pressure": "measured pressure, Pa", "packing_fraction": "packing fraction Phi",
               "coordination_backbone": "backbone coordination z*", "rattler_fraction": "rattler fraction x0",
               "bulk_modulus": "bulk modulus B, Pa", "shear_modulus": "shear modulus G, Pa",
               "wave_speed_p": "P-wave speed, m/s", "wave_speed_s": "S-wave speed, m/s",
               "density": "packing density, kg/m^3"}
    table = {
        "description": "Reference samples of the isotropic states A-D (docs/science.md section 3) for "
                       "quasistatic.classify; SI units (Pa, m/s, kg/m^3).",
        "columns": columns,
        "material": {"young": rows[0]["young_grain"], "poisson": rows[0]["poisson_grain"], "solid_density": 2500.0},
        "provenance": {
            "script": "benchmarks/make_classify_reference.py",
            "command": list(args.commands) if args.commands else ["see the script docstring"],
            "n": args.n, "seeds": sorted({r["seed"] for r in rows}),
            "pressures_target": sorted({r["pressure_target"] for r in rows}),
            "protocol": "quasistatic.md.prepare_state (default Settings), then compress_isotropic for P > 10 kPa; "
                        "moduli from quasistatic.elastic_tensor (prestress on, sliding='elastic')",
            "quasistatic_version": quasistatic.__version__, "git_commit": _git("rev-parse", "HEAD"),
            "git_dirty": bool(_git("status", "--porcelain", "quasistatic")),
            "md_source_sha256_16": sorted({r.get("md_source_sha256_16", key) for r in rows}),
            "md_settings": rows[0].get("md_settings"), "notes": args.note or "",
            "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "python": platform.python_version(),
            # CPU of the MD at 10 kPa; a resumed run counts its last process only, hence a lower bound
            "md_cpu_s_lower_bound": round(sum(r["md_cpu_s"] for r in rows if r["pressure_target"] == 1e4), 1),
        },
        "samples": [{k: (round(r[k], 8) if isinstance(r[k], float) else r[k]) for k in columns} for r in rows],
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(table, indent=1) + "\n")
    tmp.replace(out)
    print(f"{out}: {len(rows)} samples")
    return 0


def validate(args) -> int:
    """Leave-one-seed-out validation of the shipped (or given) table, as quoted in docs/classify.md."""
    from quasistatic.classify import STATES, ReferenceTable, SpeedModel, leave_one_seed_out

    t = ReferenceTable.load(args.table)
    print(repr(t))
    sm = SpeedModel.fit(t)
    print(repr(sm))
    zs, phi = t["coordination_backbone"], t["packing_fraction"]
    dz, dphi = zs.max() - zs.min(), phi.max() - phi.min()
    print(f"residual correlation {sm.cov[0, 1] / (sm.rmse[0] * sm.rmse[1]):.2f}; over the table's ranges "
          f"(z* {dz:.2f}, Phi {dphi:.3f}) z* moves ln g by {sm.coef[1, 0] * dz:+.2f}, "
          f"Phi by {sm.coef[2, 0] * dphi:+.3f}")
    for lv in t.pressure_levels:
        m = t.level_mask(lv)
        for s in STATES:
            k = m & (t["state"] == s)
            print(f"P {lv:8.3g} Pa  {s}: n={int(k.sum())}  Phi={phi[k].mean():.4f}+-{phi[k].std(ddof=1):.4f}  "
                  f"z*={zs[k].mean():.3f}+-{zs[k].std(ddof=1):.3f}  x0={t['rattler_fraction'][k].mean():.3f}  "
                  f"B={t['bulk_modulus'][k].mean():.3e}  G={t['shear_modulus'][k].mean():.3e}  "
                  f"V_P={t['wave_speed_p'][k].mean():.1f}  V_S={t['wave_speed_s'][k].mean():.1f}")
    cv = leave_one_seed_out(t)
    print(repr(cv))
    import numpy as np

    err = np.array([r["coordination_backbone_inferred"] - r["coordination_backbone"] for r in cv.rows])
    print(f"max |z*(speeds) - z*| = {np.abs(err).max():.3f}; per state (mean +- sd): " + ", ".join(
        f"{s} {err[[r['state'] == s for r in cv.rows]].mean():+.3f} +- {err[[r['state'] == s for r in cv.rows]].std(ddof=1):.3f}"
        for s in STATES))
    for r in cv.rows:
        print(f"  {r['state']} seed {r['seed']} P {r['pressure']:.3g}: phi-z -> {r['label_phi_z']}, speeds -> "
              f"{r['label_speeds']}, z* {r['coordination_backbone']:.3f}, from speeds "
              f"{r['coordination_backbone_inferred']:.3f} +- {r['coordination_backbone_sigma']:.3f}")
    return 0


def check(args) -> int:
    """Classify the samples of a cache folder (e.g. other seeds, or another version of the MD
    code) with the shipped table: labels by both routes, z* from the speeds against z*."""
    import warnings

    import numpy as np

    from quasistatic.classify import ReferenceTable, classify

    t = ReferenceTable.load(args.table)
    rows = _rows(Path(args.cache) / args.cache_key / "rows.jsonl")

    def in_table(r) -> bool:  # the table's own sample (same state, seed, Φ and P)
        m = (t["state"] == r["state"]) & (t["seed"] == r["seed"]) & \
            (np.abs(t["packing_fraction"] - r["packing_fraction"]) < 1e-7)
        return bool(np.any(m & (np.abs(t["pressure"] / r["pressure"] - 1) < 1e-6)))

    rows = [r for r in rows if not in_table(r)]
    if args.seeds:
        rows = [r for r in rows if r["seed"] in {int(x) for x in args.seeds.split(",")}]
    if not rows:
        print(f"{args.cache_key}: no samples besides the table's own")
        return 1
    print(f"{len(rows)} samples of {args.cache_key} against {t!r}")
    err, ok_pz, ok_sp, outl = [], 0, 0, 0
    for r in sorted(rows, key=lambda r: (r["pressure_target"], r["seed"], r["state"])):
        m = {k: r[k] for k in ("packing_fraction", "pressure", "coordination_backbone", "wave_speed_p", "wave_speed_s",
                               "density")}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            c = classify(m, table=t, route="both")
        a = c.alternative
        err.append(a.coordination_backbone_inferred - r["coordination_backbone"])
        ok_pz += c.label == r["state"]
        ok_sp += a.label == r["state"]
        outl += c.outlier
        print(f"  {r['state']} seed {r['seed']} P {r['pressure']:.3g}: Phi={r['packing_fraction']:.4f} "
              f"z*={r['coordination_backbone']:.3f} | phi-z -> {c.label} (d={c.distances[c.label]:.2f}, "
              f"p={c.p_value:.2g}) | speeds -> {a.label} (p={a.p_value:.2g}), "
              f"z*={a.coordination_backbone_inferred:.3f}+-{a.coordination_backbone_sigma:.3f} | flags {list(c.flags)}")
    err = np.array(err)
    print(f"labels correct: phi-z {ok_pz}/{len(rows)}, speeds {ok_sp}/{len(rows)}; outliers (phi-z) {outl}; "
          f"z* from speeds: rms error {np.sqrt(np.mean(err**2)):.3f}, max {np.abs(err).max():.3f}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--states", default="A,B,C,D")
    r.add_argument("--seeds", default="1,2,3")
    r.add_argument("--n", type=int, default=500)
    r.add_argument("--pressures", default="1e4", help="comma-separated, first 1e4 (e.g. 1e4,1e5)")
    r.add_argument("--cache", default=str(DEFAULT_CACHE))
    r.add_argument("--cache-key", default=None,
                   help="cache folder (default: the MD source hash of the running code, so code versions never mix)")
    a = sub.add_parser("assemble")
    a.add_argument("--n", type=int, default=500)
    a.add_argument("--cache", default=str(DEFAULT_CACHE))
    a.add_argument("--out", default=str(DEFAULT_OUT))
    a.add_argument("--cache-key", default=None,
                   help="cache folder of the samples (default: the MD source hash of the current code)")
    a.add_argument("--seeds", default=None, help="only these seeds (comma-separated; default all in the cache)")
    a.add_argument("--note", default=None, help="free text recorded in the provenance")
    a.add_argument("--commands", nargs="*", default=None, help="the run commands, recorded in the provenance")
    v = sub.add_parser("validate")
    v.add_argument("--table", default=None, help="reference table (default: the shipped one)")
    k = sub.add_parser("check")
    k.add_argument("--cache", default=str(DEFAULT_CACHE))
    k.add_argument("--cache-key", required=True, help="cache folder of the samples to classify")
    k.add_argument("--table", default=None, help="reference table (default: the shipped one)")
    k.add_argument("--seeds", default=None, help="only these seeds (comma-separated)")
    args = ap.parse_args(argv)
    return {"run": run, "assemble": assemble, "validate": validate, "check": check}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
