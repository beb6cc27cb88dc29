"""The isotropic-state study end to end: prepare and compress packings, then report on them.

:func:`run_study` prepares, for each state and seed, a packing at the first pressure
(:func:`quasistatic.md.prepare_state`) and compresses it through the others
(:func:`quasistatic.md.compress_isotropic`), writing ``DIR/<state>_seed<k>.h5``: a series
with one packing per pressure, labelled by the target pressure (Pa).  MD checkpoints are
kept in ``DIR/.checkpoints``, so a killed study resumes; finished files are skipped.  C
of a seed continues from the frictionless assembly stored by A of the same seed.

With ``workers`` or ``scheduler`` the jobs are tasks on Dask (:mod:`quasistatic.cluster`),
the same files written by the workers.

:func:`analyse` computes, for every packing of every file of a folder, Φ, z*, x0, B, G,
V_P, V_S (:func:`quasistatic.elasticity.elastic_tensor` with its defaults, as
``quasistatic moduli``, under the names of its JSON: ``packing_fraction``,
``coordination_backbone``, ``rattler_fraction``, ``bulk_modulus``, ``shear_modulus``,
``wave_speed_p``, ``wave_speed_s``), ⟨n3²⟩, ⟨n3⁴⟩ (``n2``, ``n4``,
:func:`quasistatic.texture.texture`), and per file the stability verdict at the lowest
pressure and the classification near 10 kPa.
:func:`write_report` turns that into a Markdown report with PNG figures (docs/report.md).
"""

from __future__ import annotations

import json
import math
import platform
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import progress
from .errors import InputError, QuasistaticError, StiffnessError
from .io import atomic_path, load, load_series, save

__all__ = ["STATES", "STABILITY_MAX_GRAINS", "CLASSIFY_PRESSURE", "PowerLaw", "power_law_fit", "run_study",
           "analyse", "write_report", "plot_study"]

STATES = ("A", "B", "C", "D")
#: Above this number of grains the stability analysis is skipped (its cost grows fast:
#: 12 CPU s and 0.5 GB for a D packing of 4000 grains, 21 318 unknowns, measured).
STABILITY_MAX_GRAINS = 5000
#: Pressure (Pa) at which samples are classified (the reference table's lowest level).
CLASSIFY_PRESSURE = 1e4
#: Reference pressure (Pa) of the power-law prefactors: V = a (P / P_REF)^b.
P_REF = 1e4
#: The moduli and wave speeds of a report row (NaN for a packing without moduli), under the
#: names of ``quasistatic moduli --json`` as all its quantities.
MODULI = ("bulk_modulus", "shear_modulus", "wave_speed_p", "wave_speed_s")
SPEEDS = ("wave_speed_p", "wave_speed_s")


def _say(msg: str, quiet: bool) -> None:
    progress.note(msg, quiet=quiet)


# ============================================================================== running
def run_study(out, *, n: int, seeds, states=STATES, pressures, quiet: bool = False, md_progress: bool = False,
              workers: int | None = None, scheduler: str | None = None, **prepare_options) -> list[Path]:
    """Prepare and compress every (state, seed); return the files written or found.

    ``seeds``: iterable of integer seeds; ``pressures``: increasing target pressures (Pa),
    the first is the preparation pressure.  Files already present are loaded, not recomputed.
    ``workers`` (a Dask LocalCluster of that many processes) or ``scheduler`` (the address
    of a running Dask scheduler): the jobs run there as tasks (quasistatic.cluster), writing
    the same files; neither: one after the other in this process.
    """
    states = [str(s).strip().upper() for s in states]
    bad = [s for s in states if s not in STATES]
    if bad or not states:
        raise InputError(f"states: unknown state(s) {', '.join(bad) or '(none)'}; choose among A, B, C, D")
    pressures = [float(p) for p in pressures]
    if not pressures or any(not (p > 0 and math.isfinite(p)) for p in pressures):
        raise InputError(f"pressures must be positive numbers, got {pressures}")
    if any(b <= a for a, b in zip(pressures, pressures[1:])):
        raise InputError(f"pressures must increase, got {pressures}")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise InputError("seeds: give at least one seed")
    on_cluster = workers is not None or scheduler is not None
    if on_cluster:
        from . import cluster

        cluster.check_options(workers, scheduler)
    from .md import Progress  # imports numba: only here

    out = Path(out)
    ckdir = out / ".checkpoints"
    jobs = [(s, k) for s in states for k in seeds]
    files = []
    progress.compile_notice(quiet=quiet)
    if on_cluster:
        with cluster.connect(workers=workers, scheduler=scheduler, what="study", quiet=quiet) as client:
            ckdir.mkdir(parents=True, exist_ok=True)  # once connected: a scheduler not found leaves no folder
            calls = cluster.study_tasks(out, jobs, states, n, pressures, bool(md_progress), prepare_options,
                                        absolute=scheduler is not None)
            files = [Path(out) / Path(f).name for f in
                     cluster.run_calls(client, calls, what="study", unit="packing", quiet=quiet)]
    else:
        ckdir.mkdir(parents=True, exist_ok=True)
        md_progress = Progress(md_progress, lines=True)  # the MD status lines, on a terminal too
        with progress.bar(len(jobs), "study", unit="packing", quiet=quiet) as bar:
            for j, (state, seed) in enumerate(jobs, 1):
                bar.describe(f"study {state}_seed{seed}")
                files.append(_study_job(out, ckdir, j, jobs, states, n, pressures, quiet, md_progress,
                                        prepare_options))
                bar.update()
    if ckdir.exists() and not any(ckdir.iterdir()):
        ckdir.rmdir()
    return files


def _study_job(out: Path, ckdir: Path, j: int, jobs: list, states: list, n: int, pressures: list, quiet: bool,
               md_progress, prepare_options: dict, say=None) -> Path:
    """Job j (from 1) of :func:`run_study`: the file of its (state, seed), made or found.
    ``say``: where its progress lines go (default: stderr unless ``quiet``)."""
    from .md import compress_isotropic, prepare_state

    if say is None:
        def say(msg):
            _say(msg, quiet)
    state, seed = jobs[j - 1]
    stem = f"{state}_seed{seed}"
    path = out / f"{stem}.h5"
    tag = f"study [{j}/{len(jobs)}] {stem}"
    if path.exists():
        load_series(path)  # a present file must be readable
        say(f"{tag}: {path} exists, skipped")
        return path
    first = ckdir / f"{stem}_prepared.h5"
    if first.exists():
        packing = load(first)
        say(f"{tag}: prepared packing loaded from {first}")
    else:
        shared = _shared_assembly(out, state, seed, states)
        since = f", from the frictionless assembly in {shared}" if shared is not None and shared.exists() else ""
        say(f"{tag}: preparing {n} grains at {pressures[0]:g} Pa{since} ...")
        packing = prepare_state(state, n=n, pressure=pressures[0], seed=seed, progress=md_progress,
                                checkpoint=ckdir / f"{stem}_prepare.ckpt", assembly=shared,
                                **prepare_options)
        save(first, packing)
        _drop_assembly(out, state, seed, states)
    series = [packing]
    if len(pressures) > 1:
        say(f"{tag}: compressing through {', '.join(f'{p:g}' for p in pressures[1:])} Pa ...")
        series += compress_isotropic(packing, pressures[1:], progress=md_progress,
                                     checkpoint=ckdir / f"{stem}_compress.ckpt")
    save(path, series[0], series=series, labels=[f"{p:g}" for p in pressures])
    for p in ckdir.glob(f"{stem}_*"):
        p.unlink()
    say(f"{tag}: wrote {path}")
    return path


# A and C of one seed start from the same frictionless assembly (docs/md.md): the study
# makes it once and keeps it in the checkpoint folder until both have used it.
_PARTNER = {"A": "C", "C": "A"}


def _assembly_path(out: Path, seed: int) -> Path:
    return out / ".checkpoints" / f"assembly_seed{seed}.ckpt"


def _partner_pending(out: Path, state: str, seed: int, states) -> bool:
    partner = _PARTNER.get(state)
    return partner in states and not (out / f"{partner}_seed{seed}.h5").exists() and \
        not (out / ".checkpoints" / f"{partner}_seed{seed}_prepared.h5").exists()


def _shared_assembly(out: Path, state: str, seed: int, states) -> Path | None:
    """The assembly file for A or C when the other one still needs it or has left it."""
    if state not in _PARTNER:
        return None
    path = _assembly_path(out, seed)
    return path if path.exists() or _partner_pending(out, state, seed, states) else None


def _drop_assembly(out: Path, state: str, seed: int, states) -> None:
    path = _assembly_path(out, seed)
    if state in _PARTNER and path.exists() and not _partner_pending(out, state, seed, states):
        path.unlink()


# ============================================================================== fits
@dataclass(frozen=True)
class PowerLaw:
    """Least-squares fit of ln y = ln a + b ln(x / x_ref): y = a (x/x_ref)^b.

    ``exponent`` b and ``prefactor`` a with standard errors from the covariance of the fit
    (residual variance × (XᵀX)⁻¹; NaN when there are no degrees of freedom), ``n_points`` points.
    """

    exponent: float
    exponent_err: float
    prefactor: float
    prefactor_err: float
    x_ref: float
    n_points: int

    def __call__(self, x):
        return self.prefactor * (np.asarray(x, float) / self.x_ref) ** self.exponent


def power_law_fit(x, y, x_ref: float = 1.0) -> PowerLaw:
    """Fit y = a (x/x_ref)^b to positive data by linear least squares in log–log."""
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    if x.shape != y.shape or x.size < 2:
        raise InputError(f"power_law_fit: need at least two (x, y) pairs of equal length, got {x.size}, {y.size}")
    if np.any(~(x > 0)) or np.any(~(y > 0)) or not np.all(np.isfinite(x) & np.isfinite(y)):
        raise InputError("power_law_fit: x and y must be positive and finite")
    lx = np.log(x / x_ref)
    if np.ptp(lx) == 0:
        raise InputError("power_law_fit: all x are equal")
    X = np.column_stack([np.ones_like(lx), lx])
    coef, *_ = np.linalg.lstsq(X, np.log(y), rcond=None)
    dof = x.size - 2
    rss = float(np.sum((np.log(y) - X @ coef) ** 2))
    cov = (rss / dof) * np.linalg.inv(X.T @ X) if dof > 0 else np.full((2, 2), np.nan)
    a = math.exp(coef[0])
    return PowerLaw(float(coef[1]), float(math.sqrt(cov[1, 1])), a, float(a * math.sqrt(cov[0, 0])),
                    float(x_ref), int(x.size))


# ============================================================================== analysis
@dataclass
class Sample:
    """One file of a study: its packings' numbers, one row per pressure."""

    path: Path
    state: str
    seed: object
    n_particles: int
    rows: list = field(default_factory=list)
    stability: str = ""
    classification: dict | None = None
    classification_note: str = ""
    metadata: dict = field(default_factory=dict)
    library_version: str = ""


def _read(path: Path):
    try:
        packs, labels = load_series(path)
        if not packs:
            packs, labels = [load(path)], [None]
    except QuasistaticError as exc:
        raise InputError(f"{path}: cannot read: {str(exc).splitlines()[0]}") from None
    except Exception as exc:  # noqa: BLE001 - any failure to read is reported the same way
        raise InputError(f"{path}: cannot read: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                         ) from None
    try:
        import h5py

        with h5py.File(path, "r") as f:
            version = str(f.attrs.get("library_version", ""))
    except OSError:  # pragma: no cover - read above
        version = ""
    return packs, labels, version


def analyse(folder, *, quiet: bool = True, stability_max: int = STABILITY_MAX_GRAINS, workers: int | None = None,
            scheduler: str | None = None) -> list[Sample]:
    """Numbers of every ``*.h5`` file of ``folder`` (module docstring), sorted by state and seed.
    ``workers`` or ``scheduler``: the files are analysed in parallel on Dask, as in
    :func:`run_study`; the numbers are those of a serial run with the workers' one BLAS
    thread (another thread count sums the factorization in another order: last bits)."""
    folder = Path(folder)
    if workers is not None or scheduler is not None:
        from . import cluster

        cluster.check_options(workers, scheduler)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    paths = sorted(folder.glob("*.h5"))
    if not paths:
        raise InputError(f"{folder}: no *.h5 files to report on")
    samples = []
    if workers is not None or scheduler is not None:
        with cluster.connect(workers=workers, scheduler=scheduler, what="report", quiet=quiet) as client:
            samples = cluster.run_calls(client, cluster.report_tasks(paths, stability_max,
                                                                     absolute=scheduler is not None),
                                        what="report", unit="file", quiet=quiet)
            for s, p in zip(samples, paths):
                s.path = p  # as the serial run names it
    else:
        with progress.bar(len(paths), "report", unit="file", quiet=quiet) as bar:
            for path in paths:
                bar.describe(f"report {path.name}")
                samples.append(_analysed(path, quiet, stability_max))
                bar.update()
    samples.sort(key=lambda s: (s.state, str(s.seed), s.path.name))
    return samples


def _analysed(path: Path, quiet: bool, stability_max: int, say=None) -> Sample:
    """The :class:`Sample` of one file of :func:`analyse`; ``say``: where its progress lines go
    (default: stderr unless ``quiet``)."""
    from .classify import classify
    from .elasticity import elastic_tensor
    from .equilibrium import equilibrium_report
    from .stability import stability
    from .static import static_system
    from .texture import texture

    if say is None:
        def say(msg):
            _say(msg, quiet)
    packs, labels, version = _read(path)
    meta = dict(packs[0].metadata)
    s = Sample(path, str(meta.get("state", path.stem)), meta.get("seed"), packs[0].n, metadata=meta,
               library_version=version)
    say(f"report: {path.name}: {len(packs)} packing(s) of {packs[0].n} grains")
    results, systems = [], []
    for k, (pk, label) in enumerate(zip(packs, labels)):
        st = static_system(pk)  # contacts, rattlers and K once per packing, for every question below
        systems.append(st)
        tex = texture(st)
        eq = equilibrium_report(st)
        try:
            res = elastic_tensor(st)
            row = {q: getattr(res, q) for q in ("pressure", "packing_fraction", "coordination_backbone",
                                                "rattler_fraction", *MODULI)} | {"moduli_note": ""}
        except StiffnessError as exc:
            # an unstable or floppy equilibrium has no tangent moduli: say so, go on
            res = None
            row = {"pressure": eq.pressure, "packing_fraction": pk.packing_fraction,
                   "coordination_backbone": st.coordination_backbone, "rattler_fraction": eq.rattler_fraction,
                   **dict.fromkeys(MODULI, math.nan),
                   "moduli_note": f"{type(exc).__name__}: {_first_sentence(exc)}"}
            say(f"report: {path.name} [{k}]: no moduli ({row['moduli_note']})")
        target = float(label) if label not in (None, "") else float(pk.metadata.get("pressure_target", row["pressure"]))
        s.rows.append({"index": k, "pressure_target": target, **row, "n2": tex.n2, "n4": tex.n4,
                       "force_residual": eq.force_residual})
        results.append(res)
    low = int(np.argmin([r["pressure_target"] for r in s.rows]))
    if s.n_particles > stability_max:
        s.stability = f"skipped ({s.n_particles} grains > {stability_max}: the eigenvalue analysis is too costly)"
    else:
        st = stability(systems[low])
        s.stability = f"{st.verdict} (at {s.rows[low]['pressure_target']:g} Pa; lowest eigenvalue/stiffness {st.margin:.3g})"
    usable = [k for k, r in enumerate(results) if r is not None]
    if not usable:
        s.classification_note = "not classified: no packing of the file has moduli"
    else:
        near = min(usable, key=lambda k: abs(math.log(s.rows[k]["pressure_target"] / CLASSIFY_PRESSURE)))
        c = classify(results[near])
        s.classification = {"label": c.label, "confidence": c.confidence, "p_value": c.p_value,
                            "route": c.route, "pressure": s.rows[near]["pressure_target"],
                            "flags": list(c.flags)}
        if abs(math.log(s.rows[near]["pressure_target"] / CLASSIFY_PRESSURE)) > 1e-6:
            s.classification_note = (f"no packing with moduli at {CLASSIFY_PRESSURE:g} Pa; classified at the "
                                     "nearest pressure")
    return s


def _first_sentence(exc: Exception) -> str:
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text.split(": ../")[0].split(" (code")[0]


def fits(samples) -> dict:
    """Power-law fits of V_P and V_S against the measured pressure, per state (≥ 2 pressures
    with moduli; packings without moduli are left out)."""
    out = {}
    for state in sorted({s.state for s in samples}):
        rows = [r for s in samples if s.state == state for r in s.rows if math.isfinite(r["wave_speed_p"])]
        if len({r["pressure_target"] for r in rows}) < 2:
            continue
        p = [r["pressure"] for r in rows]
        out[state] = {w: power_law_fit(p, [r[w] for r in rows], P_REF) for w in SPEEDS}
    return out


# ============================================================================== figures
_COLORS = {"A": "tab:blue", "B": "tab:orange", "C": "tab:green", "D": "tab:red"}


def plot_study(samples, fit, folder) -> dict:
    """Write the report's PNG figures into ``folder``; return {name: path}."""
    from .plots import _figure, _save  # matplotlib (Agg canvas), imported lazily there

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    states = sorted({s.state for s in samples})
    col = {st: _COLORS.get(st, f"C{k}") for k, st in enumerate(states)}
    figs = {}

    fig = _figure(6.0, 4.5)
    ax = fig.add_subplot()
    for st in states:
        rows = [r for s in samples if s.state == st for r in s.rows]
        p = np.array([r["pressure"] for r in rows])
        for w, mk, name in (("wave_speed_p", "o", "V_P"), ("wave_speed_s", "s", "V_S")):
            v = np.array([r[w] for r in rows])
            ax.plot(p, v, mk, color=col[st], mfc="none" if w == "wave_speed_s" else col[st],
                    label=f"{st} ${name[0]}_{name[2]}$")
            if st in fit:
                f = fit[st][w]
                pp = np.geomspace(p.min(), p.max(), 50)
                ax.plot(pp, f(pp), "-" if w == "wave_speed_p" else "--", color=col[st], lw=1,
                        label=f"  fit: exponent {f.exponent:.3f}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("pressure P (Pa)")
    ax.set_ylabel("wave speed (m/s)")
    ax.set_title("Wave speeds against pressure (filled: $V_P$, open: $V_S$)")
    ax.legend(fontsize=7, ncol=2)
    figs["speeds"] = _save(fig, folder / "speeds_vs_pressure.png")

    for key, xname, xlabel in (("coordination_backbone", "moduli_vs_zstar.png", "backbone coordination z*"),
                               ("packing_fraction", "moduli_vs_phi.png", "packing fraction Φ")):
        fig = _figure(6.0, 4.5)
        ax = fig.add_subplot()
        for st in states:
            rows = [min(s.rows, key=lambda r: r["pressure_target"]) for s in samples if s.state == st]
            x = [r[key] for r in rows]
            ax.plot(x, [r["bulk_modulus"] / 1e6 for r in rows], "o", color=col[st], label=f"{st}: B")
            ax.plot(x, [r["shear_modulus"] / 1e6 for r in rows], "s", color=col[st], mfc="none", label=f"{st}: G")
        p0 = min(r["pressure_target"] for s in samples for r in s.rows)
        ax.set_ylim(bottom=0)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("modulus (MPa)")
        ax.set_title(f"Bulk B (filled) and shear G (open) moduli at P = {p0:g} Pa")
        ax.legend(fontsize=7, ncol=2)
        figs[key] = _save(fig, folder / xname)
    return figs


# ============================================================================== report
def _quantities(r: dict, moduli: str) -> list[str]:
    """Φ, z*, x0 (%), B, G (MPa, as ``moduli``), V_P, V_S (m/s), ⟨n3²⟩, ⟨n3⁴⟩ of a row, formatted."""
    return [f"{r['packing_fraction']:.4f}", f"{r['coordination_backbone']:.3f}", f"{100 * r['rattler_fraction']:.2f}",
            _f(r["bulk_modulus"], moduli, 1e6), _f(r["shear_modulus"], moduli, 1e6), _f(r["wave_speed_p"], ".1f"),
            _f(r["wave_speed_s"], ".1f"), f"{r['n2']:.4f}", f"{r['n4']:.4f}"]


def _fmt_err(v: float, e: float, digits: int = 3) -> str:
    return f"{v:.{digits}g} ± {e:.2g}" if math.isfinite(e) else f"{v:.{digits}g} (± n/a: no residual degrees of freedom)"


def _f(v: float, spec: str, scale: float = 1.0) -> str:
    """v / scale formatted, or "n/a" where there is no value (a packing without moduli)."""
    return format(v / scale, spec) if math.isfinite(v) else "n/a"


def table_rows(samples) -> list[list[str]]:
    """The report's table at each sample's lowest pressure, as formatted strings."""
    out = []
    for s in samples:
        r = min(s.rows, key=lambda r: r["pressure_target"])
        out.append([s.state, str(s.seed), str(s.n_particles), f"{r['pressure_target']:g}", *_quantities(r, ".3f"),
                    f"{r['force_residual']:.1e}"])
    return out


TABLE_HEADERS = ["state", "seed", "N", "P (Pa)", "Φ", "z*", "x0 (%)", "B (MPa)", "G (MPa)", "V_P (m/s)",
                 "V_S (m/s)", "⟨n3²⟩", "⟨n3⁴⟩", "force residual"]


def _md_table(headers, rows) -> list[str]:
    return ["| " + " | ".join(headers) + " |", "|" + "|".join("---:" for _ in headers) + "|"] + \
        ["| " + " | ".join(r) + " |" for r in rows]


def _versions() -> dict:
    from . import __version__

    v = {"quasistatic": __version__, "python": platform.python_version(), "numpy": np.__version__}
    for mod in ("scipy", "h5py", "matplotlib"):
        try:
            v[mod] = __import__(mod).__version__
        except ImportError:  # pragma: no cover
            v[mod] = "not installed"
    return v


def write_report(folder, out=None, *, quiet: bool = True, workers: int | None = None,
                 scheduler: str | None = None) -> Path:
    """Analyse ``folder`` and write the Markdown report (default ``folder/report.md``) with
    its figures in ``<report stem>_figures/`` and all numbers in ``<report stem>.json``
    (``workers``, ``scheduler``: the analysis on Dask, :func:`analyse`)."""
    folder = Path(folder)
    out = folder / "report.md" if out is None else Path(out)
    samples = analyse(folder, quiet=quiet, workers=workers, scheduler=scheduler)
    fit = fits(samples)
    figdir = out.parent / f"{out.stem}_figures"
    figs = plot_study(samples, fit, figdir)
    rel = {k: Path(p).relative_to(out.parent).as_posix() for k, p in figs.items()}
    L = [f"# Isotropic-state study: {folder}", "",
         f"{len(samples)} sample(s) in {folder}; moduli from the tangent stiffness matrix "
         "(`elastic_tensor` with its defaults: prestress terms on, contacts at the Coulomb limit elastic), "
         "as `quasistatic moduli` gives them. Units: Pa, MPa, m/s; x0 is the rattler fraction; "
         "⟨n3²⟩, ⟨n3⁴⟩ are moments of the backbone contact normals along axis 3 (1/3 and 1/5 if isotropic); "
         "force residual: max net force on a grain / ⟨F_N⟩.", "",
         "## Table at the lowest pressure", ""]
    L += _md_table(TABLE_HEADERS, table_rows(samples))
    L += ["", "## Wave speeds against pressure", "", f"![V_P and V_S against P]({rel['speeds']})", ""]
    if fit:
        L += [f"Fits V = a (P / {P_REF:g} Pa)^b by least squares on ln V against ln P (all seeds of a state); "
              "standard errors from the covariance of the fit.", ""]
        rows = []
        for st, f in fit.items():
            for w, name in zip(SPEEDS, ("V_P", "V_S")):
                rows.append([st, name, str(f[w].n_points), _fmt_err(f[w].exponent, f[w].exponent_err, 4),
                             _fmt_err(f[w].prefactor, f[w].prefactor_err, 4)])
        L += _md_table(["state", "speed", "points", "exponent b", f"prefactor a (m/s at {P_REF:g} Pa)"], rows)
    else:
        L += ["No fit: every state has a single pressure."]
    L += ["", "## Moduli against z* and Φ", "", f"![moduli against z*]({rel['coordination_backbone']})", "",
          f"![moduli against Φ]({rel['packing_fraction']})", "", "## All pressures", ""]
    rows = [[s.state, str(s.seed), f"{r['pressure_target']:g}", f"{r['pressure']:.5e}", *_quantities(r, ".4g")]
            for s in samples for r in s.rows]
    L += _md_table(["state", "seed", "P target (Pa)", "P (Pa)", "Φ", "z*", "x0 (%)", "B (MPa)", "G (MPa)",
                    "V_P (m/s)", "V_S (m/s)", "⟨n3²⟩", "⟨n3⁴⟩"], rows)
    missing = [(s, r) for s in samples for r in s.rows if r["moduli_note"]]
    if missing:
        L += ["", "Packings without moduli (n/a above; left out of the fits and figures): the stiffness matrix "
              "is not positive definite, so the equilibrium is unstable or floppy and has no tangent moduli "
              "(`quasistatic stability FILE --index i` finds the mode):", ""]
        L += _md_table(["file", "index", "P target (Pa)", "reason"],
                       [[s.path.name, str(r["index"]), f"{r['pressure_target']:g}", r["moduli_note"]]
                        for s, r in missing])
    L += ["", "## Stability and classification", "",
          f"Stability (`stability`) at the lowest pressure, for packings of at most {STABILITY_MAX_GRAINS} grains; "
          f"classification (`classify` against the shipped reference table) at {CLASSIFY_PRESSURE:g} Pa.", ""]
    rows = []
    for s in samples:
        c = s.classification
        if c is None:
            rows.append([s.state, str(s.seed), s.stability, "-", "-", "-", "-", s.classification_note])
            continue
        note = "; ".join([*c["flags"], *([s.classification_note] if s.classification_note else [])]) or "-"
        rows.append([s.state, str(s.seed), s.stability, f"{c['label']} ({c['route']})", f"{c['confidence']:.2f}",
                     f"{c['p_value']:.3g}", f"{c['pressure']:g}", note])
    L += _md_table(["state", "seed", "stability", "classified as", "confidence", "p-value", "at P (Pa)", "notes"],
                   rows)
    L += ["", "## Provenance", "", "Versions used for this report: " +
          ", ".join(f"{k} {v}" for k, v in _versions().items()) + ".", ""]
    rows = []
    for s in samples:
        m = s.metadata
        rows.append([s.path.name, s.library_version or "?", str(m.get("state", "?")), str(m.get("seed", "?")),
                     str(s.n_particles), str(m.get("mu", "?")), str(m.get("made_by", "?")),
                     str(m.get("path", [r["pressure_target"] for r in s.rows]))])
    L += _md_table(["file", "written by quasistatic", "state", "seed", "N", "μ", "first packing made by", "pressures (Pa)"], rows)
    settings = {json.dumps(s.metadata.get("settings"), sort_keys=True) for s in samples}
    L += [""]
    for js in sorted(settings):
        who = [s.path.name for s in samples if json.dumps(s.metadata.get("settings"), sort_keys=True) == js]
        L += [f"MD settings of {', '.join(who)}:", "", "```json", json.dumps(json.loads(js), indent=1), "```", ""]
    data = {"samples": [{"file": s.path.name, "state": s.state, "seed": s.seed, "n_particles": s.n_particles,
                         "rows": s.rows,
                         "stability": s.stability, "classification": s.classification} for s in samples],
            "fits": {st: {w: vars(f[w]) for w in f} for st, f in fit.items()}, "versions": _versions()}
    L += [f"All numbers at full precision: `{out.stem}.json`.", ""]
    from .io import strict_dumps

    with atomic_path(out.parent / f"{out.stem}.json") as tmp:
        Path(tmp).write_text(strict_dumps(data))
    with atomic_path(out) as tmp:
        Path(tmp).write_text("\n".join(L), encoding="utf-8")
    return out
