"""Elastic moduli of frictionless Hertz packings: quasistatic against JAX MD and matscipy.

Usage:
    .venv/bin/pip install -r benchmarks/requirements-peers.txt     # the peers, benchmark only
    .venv/bin/python benchmarks/peer_moduli.py [--sizes 256,1000] [--pressures 1e4,1e6]
        [--peers jax,matscipy] [--seed 1]

Packings: recipe A made frictionless to the end (``prepare_state("A", mu=0)``, glass
E = 70 GPa, ν = 0.3, d = 1 mm), cached in benchmarks/.cache/peer/, then *polished* so that
every code sees exactly the same mechanical problem: the carried forces are dropped (the
law gives them), rattlers that still touch a grain are shrunk by 10 % until no rattler
touches anything, and Newton iterations (quasistatic.testing.relax_frictionless) bring the
force residual to 1e-12 ⟨F_N⟩ (the MD tolerance 1e-4 would leave terms of that relative size
times h/d between the force-balance and the energy formulations).

The same Hertz law in the three codes: quasistatic's F_N = (4/3) E* √R* h^{3/2}; JAX MD's
``soft_sphere`` U = ε/α (1 − r/σ)^α with α = 5/2, σ_ab = R_a + R_b and
ε_ab = (4/3) E* √R*_ab σ_ab^{5/2} per pair of species (one species per distinct radius), so
that F = (ε/σ)(h/σ)^{3/2} is the Hertz force; matscipy's PairPotential with the pair energy
U(r) = (2/5) k (σ − r)^{5/2}, k = (4/3) E* √R*.  The peers run in scaled units (length ⟨d⟩,
energy E*⟨d⟩³, so stresses and moduli in units of E*), float64.

JAX MD runs with tether_strength = 0: after the polish no rattler has a contact (zero rows of
the Hessian, zero right-hand sides) and the global translations do not couple to strain,
so CG needs no regularisation; its default tether would shift the softest modes.

Conventions (docs/theory.md §5): quasistatic's C is the tangent of the Cauchy stress against
the small strain (the stress–strain moduli, prestress terms included).  matscipy's
``get_elastic_constants`` (Born + stress contribution + non-affine) is the same tangent
(Wallace's "Birch coefficients"): compared as is.  JAX MD's ``athermal_moduli`` is the
second derivative of the relaxed energy in the displacement gradient (cell I + ε);
with σ the Cauchy stress (tension positive) the two differ by

    C^σ_ijkl = C^U_ijkl + ¼(δ_ik σ_jl + δ_il σ_jk + δ_jl σ_ik + δ_jk σ_il) − σ_ij δ_kl,

i.e. for σ = −P I: +P on C12-type entries, −P/2 on C44-type entries, 0 on C11.  The script
applies this with JAX MD's own stress (``quantity.stress``) and reports the agreement
before and after.  Timings: CPU seconds (time.process_time, all threads of the process),
JAX with and without the compilation of its first call.

Writes benchmarks/results/peer_moduli.json and .md (machine, versions, load average).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
# one thread for XLA too: the comparison is per core (process_time adds all threads anyway)
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import cpu_model  # noqa: E402

CACHE = Path(os.environ.get("QS_BENCH_CACHE", HERE / ".cache")) / "peer"
RESULTS = HERE / "results"
SHRINK = 0.9  # radius factor of a rattler that still touches a grain (overlaps are ~1e-4 d)
POLISH_TOLERANCE = 1e-12
JAX_DEFAULT_CG_TOL = 1e-7  # athermal_moduli's default
ACCEPT = 1e-9  # largest residual accepted when Newton stalls at the round-off floor


# ------------------------------------------------------------------ packings
def prepared(n: int, pressure: float, seed: int, progress: bool = False):
    """Recipe A, frictionless final law, cached. Returns (packing, CPU s of the preparation or None)."""
    from quasistatic import io
    from quasistatic.md import prepare_state

    path = CACHE / f"A_N{n}_P{pressure:g}_seed{seed}.h5"
    if path.exists():
        return io.load(path), None
    path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.process_time()
    pack = prepare_state("A", n=n, mu=0.0, pressure=pressure, seed=seed, progress=progress)
    cpu = time.process_time() - t0
    io.save(path, pack)
    return pack, cpu


def polish(pack, tolerance: float = POLISH_TOLERANCE, max_iterations: int = 60):
    """Same packing with law forces, no rattler touching anything, force residual ≤ tolerance.

    Newton iterations at fixed cell on the backbone (as quasistatic.testing.relax_frictionless,
    whose Newton matrix is the assembled stiffness), shrinking by SHRINK any rattler found
    touching a grain before each step: a rattler's contact forces act on the backbone but its
    own balance is not solved, so one left touching would keep a residual on the pinned grain.
    Returns (packing, info dict).
    """
    from dataclasses import replace

    import scipy.sparse.linalg as spla

    from quasistatic.assembly import assemble
    from quasistatic.backbone import rattlers
    from quasistatic.contacts import find_contacts
    from quasistatic.equilibrium import equilibrium_report, grain_forces
    from quasistatic.laws import is_frictionless

    law = pack.material.law
    if not is_frictionless(law):
        raise ValueError("polish: the packing's law must be frictionless")
    p0 = equilibrium_report(pack).pressure
    p = pack.with_forces(None)
    shrunk = 0
    res = np.inf
    history = []
    for it in range(max_iterations):
        c = find_contacts(p)
        ratt = rattlers(c, p.n, True)
        touch = np.zeros(p.n, bool)
        touch[c.i] = touch[c.j] = True
        bad = ratt & touch
        if bad.any():
            radii = p.radii.copy()
            radii[bad] *= SHRINK
            shrunk += int(bad.sum())
            p = replace(p, radii=radii)
            continue
        force, _ = grain_forces(c, p.radii)
        res = np.linalg.norm(force[~ratt], axis=1).max() / c.normal_force.mean()
        history.append(res)
        # round-off floor: positions carry ε·L, i.e. a relative ε L/h on the overlaps (≈1e-11 at
        # 10 kPa): stop when Newton no longer gains, provided the floor is below ACCEPT
        stalled = len(history) > 3 and res > 0.5 * min(history[:-3])
        if res <= tolerance or (stalled and res <= ACCEPT):
            rep = equilibrium_report(p)
            return p, {"rattlers_shrunk": shrunk, "newton_iterations": it, "force_residual": rep.force_residual,
                       "pressure_before": p0, "pressure_after": rep.pressure,
                       "rattler_fraction": rep.rattler_fraction, "n_contacts": rep.n_contacts}
        k = assemble(p, c, law=law, rotations=False).K
        keep = np.repeat(~ratt, 3)
        first = int(np.argmax(~ratt))
        keep[3 * first: 3 * first + 3] = False  # no global translation
        dx = np.zeros(3 * p.n)
        dx[keep] = spla.spsolve(k[keep][:, keep].tocsc(), force.ravel()[keep])
        step = dx.reshape(-1, 3)
        limit = 0.5 * c.overlap.mean()  # contacts must not jump
        if np.abs(step).max() > limit:
            step *= limit / np.abs(step).max()
        p = replace(p, positions=p.box.wrap(p.positions + step))
    raise RuntimeError(f"polish: force residual {res:.2e} after {max_iterations} Newton iterations")


# ------------------------------------------------------------------ the common problem
def species_tables(pack):
    """Scaled problem shared by the peers.

    Returns dict: ell (m, length unit), estar (Pa, stress unit), frac (N, 3) fractional
    positions in [0, 1), cell (3, 3) scaled (columns = cell vectors), species (N,) int,
    radii (S,) scaled radius of each species, sigma (S, S), k (S, S) Hertz prefactor
    (4/3)√R* (scaled, E* = 1).
    """
    law = pack.material.law
    ell = 2.0 * float(pack.radii.mean())
    rad, species = np.unique(pack.radii, return_inverse=True)
    rad = rad / ell
    sig = rad[:, None] + rad[None, :]
    rstar = rad[:, None] * rad[None, :] / sig
    s = pack.box.fractional(pack.positions)
    s = s - np.floor(s)
    return {"ell": ell, "estar": float(law.e_star), "frac": s, "cell": pack.box.matrix / ell,
            "species": species.astype(np.int32), "radii": rad, "sigma": sig,
            "k": 4.0 / 3.0 * np.sqrt(rstar)}


def reference_energy(pack) -> float:
    """Σ_c (2/5) F_N h of the packing's contacts by quasistatic's law, J."""
    from quasistatic.contacts import find_contacts
    from quasistatic.laws import reduced_radius

    c = find_contacts(pack)
    return float(np.sum(pack.material.law.normal_energy(c.overlap, reduced_radius(pack.radii[c.i], pack.radii[c.j]))))


def cauchy_from_energy(c_u: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Stress–strain tangent (3,3,3,3) from the energy-derivative moduli ``c_u`` and the
    Cauchy stress ``sigma`` (3, 3), tension positive (module docstring)."""
    d = np.eye(3)
    extra = 0.25 * (np.einsum("ik,jl->ijkl", d, sigma) + np.einsum("il,jk->ijkl", d, sigma)
                    + np.einsum("jl,ik->ijkl", d, sigma) + np.einsum("jk,il->ijkl", d, sigma))
    extra -= np.einsum("ij,kl->ijkl", sigma, d)
    return c_u + extra


# ------------------------------------------------------------------ quasistatic
def run_quasistatic(pack, repeats: int = 2) -> dict:
    from quasistatic.elasticity import elastic_tensor

    best, res = np.inf, None
    for _ in range(repeats):
        t0 = time.process_time()
        res = elastic_tensor(pack)
        best = min(best, time.process_time() - t0)
    return {"voigt": res.voigt, "affine": res.affine, "cpu_s": best, "pressure": res.pressure,
            "solver": {k: res.solver[k] for k in ("method", "n_reduced", "relative_residual", "refinement_iterations")},
            "coordination_backbone": res.coordination_backbone, "rattler_fraction": res.rattler_fraction,
            "n_contacts": res.n_contacts, "packing_fraction": res.packing_fraction}


# ------------------------------------------------------------------ JAX MD
def run_jax(pack, *, cg_tol: float = 1e-12, tether: float = 0.0) -> dict:
    """jax_md.elasticity.athermal_moduli on the scaled problem, neighbour list, float64."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from jax_md import elasticity, energy, quantity, space

    from quasistatic.elasticity import tensor_to_voigt

    t = species_tables(pack)
    cell = jnp.asarray(t["cell"])
    R = jnp.asarray(t["frac"])
    disp, _ = space.periodic_general(cell, fractional_coordinates=True)
    eps = t["k"] * t["sigma"] ** 2.5  # ε/σ (h/σ)^{3/2} = k h^{3/2}
    neighbor_fn, energy_fn = energy.soft_sphere_neighbor_list(
        disp, cell, species=jnp.asarray(t["species"]), sigma=jnp.asarray(t["sigma"]),
        epsilon=jnp.asarray(eps), alpha=2.5, fractional_coordinates=True, dr_threshold=0.0,
        # the cell-list build under-counted the pairs of these cells (jax-md 0.2.29, fractional
        # coordinates: 660 of 798 contacts at N = 256, with no overflow flag); the all-pairs build
        # is exact and is done once
        disable_cell_list=True)
    nbrs = neighbor_fn.allocate(R)
    if bool(nbrs.did_buffer_overflow):
        raise RuntimeError("JAX MD neighbour list overflowed")
    # the same energy as quasistatic's Σ (2/5) F_N h, else the comparison is meaningless
    e_ref = reference_energy(pack) / (t["estar"] * t["ell"] ** 3)
    e_jax = float(energy_fn(R, neighbor=nbrs))
    if not abs(e_jax - e_ref) <= 1e-9 * e_ref:
        raise RuntimeError(f"JAX MD energy {e_jax!r} differs from the Hertz energy {e_ref!r} (scaled units)")
    emt = jax.jit(elasticity.athermal_moduli(energy_fn, tether_strength=tether, cg_tol=cg_tol,
                                              check_convergence=True))
    times = []
    for _ in range(2):  # the first call compiles
        t0 = time.process_time()
        c, conv = emt(R, cell, neighbor=nbrs)
        c = np.asarray(c.block_until_ready())
        times.append(time.process_time() - t0)
    sig_c = np.asarray(quantity.stress(energy_fn, R, cell, neighbor=nbrs))  # compression positive
    e_tot = e_jax
    sigma_t = -sig_c  # tension positive
    c_sig = cauchy_from_energy(c, sigma_t)
    es = t["estar"]
    return {"voigt": tensor_to_voigt(c_sig) * es, "voigt_energy": tensor_to_voigt(c) * es,
            "stress": sig_c * es, "energy_J": e_tot * es * t["ell"] ** 3, "converged": bool(conv),
            "cpu_s_first_call": times[0], "cpu_s": times[1], "cg_tol": cg_tol, "tether": tether,
            "n_species": int(len(t["radii"]))}


# ------------------------------------------------------------------ matscipy
def _hertz_interaction(k: float, sigma: float):
    from matscipy.calculators.pair_potential.calculator import CutoffInteraction

    class Hertz(CutoffInteraction):
        """U(r) = (2/5) k (σ − r)^{5/2} for r < σ (Hertz: F = k h^{3/2}), zero beyond."""

        def __init__(self):
            super().__init__(sigma)

        def __call__(self, r, *args):
            return 0.4 * k * np.clip(sigma - r, 0.0, None) ** 2.5

        def first_derivative(self, r, *args):
            return -k * np.clip(sigma - r, 0.0, None) ** 1.5

        def second_derivative(self, r, *args):
            return 1.5 * k * np.clip(sigma - r, 0.0, None) ** 0.5

    return Hertz()


def run_matscipy(pack, *, rtol: float = 1e-12) -> dict:
    """matscipy PairPotential.get_elastic_constants (Born + stress + non-affine, CG)."""
    from ase import Atoms
    from matscipy.calculators.pair_potential import PairPotential

    from quasistatic.elasticity import tensor_to_voigt

    t = species_tables(pack)
    ns = len(t["radii"])
    if ns > 20:
        raise RuntimeError(f"matscipy run: {ns} species (one pair function per pair of species); "
                           "use monodisperse packings")
    cell = t["cell"]
    atoms = Atoms(numbers=t["species"] + 1, scaled_positions=t["frac"], cell=cell.T, pbc=True)
    f = {(a + 1, b + 1): _hertz_interaction(float(t["k"][a, b]), float(t["sigma"][a, b]))
         for a in range(ns) for b in range(a, ns)}
    atoms.calc = PairPotential(f)
    cg = {"x0": None, "rtol": rtol, "atol": 0.0, "maxiter": 100 * 3 * len(atoms), "M": None, "callback": None}
    t0 = time.process_time()
    c = np.asarray(atoms.calc.get_elastic_constants(atoms, cg_parameters=cg))
    cpu = time.process_time() - t0
    stress = -np.asarray(atoms.get_stress(voigt=False))  # ASE: tension positive
    es = t["estar"]
    return {"voigt": tensor_to_voigt(c) * es, "stress": stress * es, "cpu_s": cpu, "cg_rtol": rtol}


# ------------------------------------------------------------------ comparison
def agreement(c_ref: np.ndarray, c: np.ndarray) -> dict:
    from quasistatic.elasticity import isotropic_projection

    b0, g0 = isotropic_projection(c_ref)
    b1, g1 = isotropic_projection(c)
    return {"max_abs_dC_over_max_abs_C": float(np.abs(c - c_ref).max() / np.abs(c_ref).max()),
            "dB_over_B": float((b1 - b0) / b0), "dG_over_G": float((g1 - g0) / g0)}


def compare(pack, label: str, peers, *, cg_tol: float = 1e-12, ms_rtol: float = 1e-12) -> dict:
    from quasistatic.elasticity import isotropic_projection
    from quasistatic.equilibrium import equilibrium_report

    rep = equilibrium_report(pack)
    qs = run_quasistatic(pack)
    b, g = isotropic_projection(qs["voigt"])
    rec = {"label": label, "n": pack.n, "packing_fraction": qs["packing_fraction"], "pressure_Pa": qs["pressure"],
           "coordination_backbone": qs["coordination_backbone"], "rattler_fraction": qs["rattler_fraction"],
           "n_contacts": qs["n_contacts"], "force_residual": rep.force_residual,
           "B_Pa": b, "G_Pa": g, "quasistatic": {"cpu_s": qs["cpu_s"], "solver": qs["solver"],
                                                "voigt_Pa": qs["voigt"].tolist()}}
    scale = np.abs(qs["voigt"]).max()
    if "jax" in peers:
        jx = run_jax(pack, cg_tol=cg_tol)
        rec["jax_md"] = {
            "cpu_s_excluding_compile": jx["cpu_s"], "cpu_s_including_compile": jx["cpu_s_first_call"],
            "cg_tol": jx["cg_tol"], "tether": jx["tether"], "converged": jx["converged"],
            "n_species": jx["n_species"],
            "agreement": agreement(qs["voigt"], jx["voigt"]),
            "agreement_without_conversion": agreement(qs["voigt"], jx["voigt_energy"]),
            "stress_difference_over_P": float(np.abs(jx["stress"] - np.asarray(rep.stress)).max() / rep.pressure),
            "voigt_Pa": jx["voigt"].tolist(),
        }
        if cg_tol != JAX_DEFAULT_CG_TOL:  # what the peer's default tolerance gives
            jd = run_jax(pack, cg_tol=JAX_DEFAULT_CG_TOL)
            rec["jax_md"]["default_cg_tol"] = {"cg_tol": JAX_DEFAULT_CG_TOL, "cpu_s_excluding_compile": jd["cpu_s"],
                                               "agreement": agreement(qs["voigt"], jd["voigt"])}
    if "matscipy" in peers:
        ms = run_matscipy(pack, rtol=ms_rtol)
        rec["matscipy"] = {
            "cpu_s": ms["cpu_s"], "cg_rtol": ms["cg_rtol"],
            "agreement": agreement(qs["voigt"], ms["voigt"]),
            "stress_difference_over_P": float(np.abs(ms["stress"] - np.asarray(rep.stress)).max() / rep.pressure),
            "voigt_Pa": ms["voigt"].tolist(),
        }
    rec["max_abs_C_Pa"] = float(scale)
    rec["affine_over_relaxed"] = float(np.abs(qs["affine"]).max() / scale)
    return rec


# ------------------------------------------------------------------ report
def machine() -> dict:
    import numba
    import scipy

    import quasistatic
    from quasistatic.linalg import backend_versions

    out = {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
           "quasistatic": quasistatic.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
           "numba": numba.__version__, **backend_versions()}
    for _mod, name in (("jax", "jax"), ("jaxlib", "jaxlib"), ("jax_md", "jax-md"), ("matscipy", "matscipy"),
                      ("ase", "ase")):
        try:
            from importlib.metadata import version

            out[name] = version(name)
        except Exception:  # noqa: BLE001 - peer not installed
            out[name] = None
    return out


def markdown(doc: dict) -> str:
    m = doc["machine"]
    lines = [
        "# Elastic moduli: quasistatic against JAX MD and matscipy",
        "",
        f"Made by `benchmarks/peer_moduli.py` on {doc['date']} ({m['cpu']}, {m['cores']} cores shared; "
        f"load average {doc['load_average_start']:.2f} at the start, {doc['load_average_end']:.2f} at the end).",
        f"Versions: quasistatic {m['quasistatic']}, numpy {m['numpy']}, scipy {m['scipy']}, jax {m['jax']}, "
        f"jaxlib {m['jaxlib']}, jax-md {m['jax-md']}, matscipy {m['matscipy']}, ase {m['ase']}.",
        "Peers installed into the project's virtual environment only: "
        "`.venv/bin/pip install -r benchmarks/requirements-peers.txt`.",
        "",
        "Agreement: max over the 6×6 Voigt matrix of |C_peer − C_qs| / max |C_qs|, and the relative differences of "
        "the Voigt-average B and G.  JAX MD's energy-derivative moduli converted to stress–strain moduli with its "
        "own stress (see the script's docstring); the last JAX column is the difference *without* that conversion.  "
        "CPU seconds (process time, one thread each).",
        "",
        "| packing | N | P (Pa) | Φ | z* | B (MPa) | G (MPa) | qs CPU s | JAX CPU s (compile incl.) | "
        "JAX max ΔC/C | JAX ΔB/B | JAX ΔG/G | JAX unconverted max ΔC/C | matscipy CPU s | matscipy max ΔC/C | "
        "matscipy ΔB/B | matscipy ΔG/G |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def f(x, spec=".1e"):
        return "—" if x is None else format(x, spec)

    for r in doc["runs"]:
        jx, ms = r.get("jax_md"), r.get("matscipy")
        ja = jx["agreement"] if jx else {}
        ma = ms["agreement"] if ms else {}
        lines.append(
            f"| {r['label']} | {r['n']} | {r['pressure_Pa']:.4g} | {r['packing_fraction']:.4f} | "
            f"{r['coordination_backbone']:.3f} | "
            f"{r['B_Pa'] / 1e6:.5g} | {r['G_Pa'] / 1e6:.5g} | {r['quasistatic']['cpu_s']:.3f} | "
            + (f"{jx['cpu_s_excluding_compile']:.2f} ({jx['cpu_s_including_compile']:.2f}) | "
               f"{f(ja['max_abs_dC_over_max_abs_C'])} | {f(ja['dB_over_B'])} | {f(ja['dG_over_G'])} | "
               f"{f(jx['agreement_without_conversion']['max_abs_dC_over_max_abs_C'])} | " if jx else "— | — | — | — | — | ")
            + (f"{ms['cpu_s']:.2f} | {f(ma['max_abs_dC_over_max_abs_C'])} | {f(ma['dB_over_B'])} | "
               f"{f(ma['dG_over_G'])} |" if ms else "— | — | — | — |"))
    lines += ["", "Polishing of each packing (see the script): rattlers shrunk, force residual after, pressure "
              "before → after.", "", "| packing | N | rattlers shrunk | force residual | P before (Pa) | P after (Pa) |",
              "|---|---|---|---|---|---|"]
    for r in doc["runs"]:
        p = r.get("polish") or {}
        if p:
            lines.append(f"| {r['label']} | {r['n']} | {p['rattlers_shrunk']} | {p['force_residual']:.1e} | "
                         f"{p['pressure_before']:.6g} | {p['pressure_after']:.6g} |")
    lines += ["", doc.get("notes", ""), ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="256,1000")
    ap.add_argument("--pressures", default="1e4,1e6")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--peers", default="jax,matscipy")
    ap.add_argument("--cg-tol", type=float, default=1e-12,
                    help="JAX MD CG tolerance (its default, 1e-7, is also run and recorded)")
    ap.add_argument("--matscipy-rtol", type=float, default=1e-12)
    ap.add_argument("--out", default=str(RESULTS / "peer_moduli"))
    ap.add_argument("--report", action="store_true", help="rebuild the Markdown from the JSON (and notes) only")
    args = ap.parse_args(argv)
    if args.report:
        from quasistatic.vocabulary import current_names

        # a record of earlier versions names some quantities otherwise (phi, z_backbone)
        write(current_names(json.loads(Path(args.out).with_suffix(".json").read_text())), Path(args.out))
        return 0
    peers = [p.strip() for p in args.peers.split(",") if p.strip()]
    doc = {"benchmark": "peer_moduli", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "machine": machine(), "load_average_start": os.getloadavg()[0], "runs": []}
    jobs = [(int(n), float(p)) for n in args.sizes.split(",") for p in args.pressures.split(",")]
    for n, p in jobs:
        raw, prep_cpu = prepared(n, p, args.seed, progress=True)
        pack, pinfo = polish(raw)
        print(f"N = {n}, P = {p:g}: polished ({pinfo})", flush=True)
        rec = compare(pack, f"A seed {args.seed}", peers, cg_tol=args.cg_tol, ms_rtol=args.matscipy_rtol)
        rec["polish"] = pinfo
        rec["prepare_cpu_s"] = prep_cpu
        rec["load_average"] = os.getloadavg()[0]
        doc["runs"].append(rec)
        print(json.dumps({k: rec.get(k) for k in ("n", "pressure_Pa")}
                         | {k: rec[k]["agreement"] for k in ("jax_md", "matscipy") if k in rec}), flush=True)
        doc["load_average_end"] = os.getloadavg()[0]
        write(doc, Path(args.out))  # partial results survive a later failure
    doc["load_average_end"] = os.getloadavg()[0]
    write(doc, Path(args.out))
    print(f"-> {Path(args.out).with_suffix('.json')}, {Path(args.out).with_suffix('.md')}")
    return 0


def write(doc: dict, out: Path) -> None:
    """JSON and Markdown of ``doc`` (atomic), with the notes file beside them if any."""
    from quasistatic import io

    doc.setdefault("load_average_end", os.getloadavg()[0])
    notes = out.parent / (out.name + "_notes.md")
    if notes.exists():
        doc["notes"] = notes.read_text()
    out.parent.mkdir(parents=True, exist_ok=True)
    with io.atomic_path(out.with_suffix(".json")) as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=1) + "\n")
    with io.atomic_path(out.with_suffix(".md")) as tmp:
        Path(tmp).write_text(markdown(doc))


if __name__ == "__main__":
    sys.exit(main())
