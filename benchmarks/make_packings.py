"""Rigid, equilibrated frictional random packings for the core benchmarks.

Recipe ("direct", one packing per size N, seeded, cached outside git):

1. ``quasistatic.lattices.random_packing(N, PHI, seed, polydispersity=0.2)``: uniform random
   centres, radii uniform in d/2 [0.8, 1.2], d = 1 mm, cell sized for Φ = PHI = 0.67.
2. Energy minimisation with a frictionless Hertz law, Material(HertzMindlin(70e9, 0.3, 0.0)):
   L-BFGS (SciPy) on the Hertz energy with vectorised numpy forces and a Verlet list
   (cKDTree, periodic), to a gradient of 1e-9 in scaled units (lengths in d, E* = 1).
3. Rattlers by the frictionless rule (< 4 contacts, iteratively) are shrunk so that they
   touch nothing (their radii drop by their largest overlap): at an energy minimum they
   carry no force anyway, and this way no unbalanced contact is left on a grain that the
   frictional rule (< 2 contacts) would keep.  (In the packings recorded, none had to be.)
4. Newton iterations on the non-rattlers with the assembled frictionless stiffness matrix
   (quasistatic.assembly + quasistatic.linalg.factorize, a Levenberg shift if it is not
   positive definite, a backtracking line search on the energy), steps capped at half the
   mean overlap, until max |ΣF| / <F_N> <= 1e-10.
5. Material switched to glass (μ = 0.3): with zero tangential forces the packing is still in
   equilibrium, and the tangential springs make it more rigid.  The residual is checked with
   quasistatic.equilibrium.equilibrium_report and stored in the metadata.

Recipe ("tile", N0, m) for the larger sizes (RECIPES): the direct packing of N0 grains
repeated m×m×m times in a cell m times larger.  Copies of an equilibrium are an equilibrium
(checked again by equilibrium_report), with the same local contact structure, which is what
the cost of every stage depends on.  (JITTER > 0 would perturb the radii and re-relax with
Newton; not used.)

Usage::

    python benchmarks/make_packings.py --sizes 1000,4000 [--cache DIR] [--direct | --tiled]

Packings are written to DIR/packing_N{N}_seed{S}[_tile{N0}x{m}].h5 (default
benchmarks/.cache, ignored by git); an existing file is reused.  ``load_or_make(n)`` does
the same from Python.

Near-jamming variants (the hard case of the solvers): recipe ("md", state, P), the MD
preparation ``quasistatic.md.prepare_state(state, n=N, pressure=P, seed=S)`` (states A–D,
docs/md.md), written to DIR/md_{state}_N{N}_P{P}_seed{S}.h5 (``load_or_make_md``); and a
compression path of such a state through PATH_PRESSURES (``quasistatic.md.compress_isotropic``),
an HDF5 series (``quasistatic.io.load_series``) in DIR/path_{state}_N{N}_seed{S}.h5
(``load_or_make_path``)::

    python benchmarks/make_packings.py --md D,A --sizes 1000        # 10 kPa states D and A
    python benchmarks/make_packings.py --path D --sizes 1000        # D compressed 10 kPa -> 1 MPa
    python benchmarks/make_packings.py --path dense --sizes 4000    # benchmark packing, 40 -> 100 MPa
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.optimize as so
import scipy.sparse as sp
from scipy.spatial import cKDTree

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from quasistatic import HertzMindlin, Material  # noqa: E402
from quasistatic.assembly import assemble  # noqa: E402
from quasistatic.backbone import rattlers  # noqa: E402
from quasistatic.contacts import find_contacts  # noqa: E402
from quasistatic.equilibrium import equilibrium_report, grain_forces  # noqa: E402
from quasistatic.io import load, save  # noqa: E402
from quasistatic.lattices import random_packing  # noqa: E402
from quasistatic.linalg import factorize  # noqa: E402

PHI = 0.67
POLYDISPERSITY = 0.2
DIAMETER = 1e-3
FRICTIONLESS = Material(HertzMindlin(70e9, 0.3, 0.0), 2500.0, "glass-frictionless")
DEFAULT_CACHE = Path(os.environ.get("QS_BENCH_CACHE", HERE / ".cache"))
NEWTON_TOLERANCE = 1e-10


# -- step 2: L-BFGS on the Hertz energy (scaled units: lengths in d, E* = 1) -----------
class HertzEnergy:
    """Hertz energy of overlapping spheres in a cubic periodic cell, with a Verlet list."""

    def __init__(self, radii, length, skin=0.15, harmonic=False):
        self.harmonic = harmonic
        self.r = np.asarray(radii, float)
        self.L = float(length)
        self.skin = skin
        self.cut = 2.0 * self.r.max() + skin
        self.ref = None
        self.calls = 0
        self.builds = 0

    def _build(self, x):
        pos = np.mod(x, self.L)
        pos[pos >= self.L] = 0.0
        tree = cKDTree(pos, boxsize=self.L)
        pairs = tree.query_pairs(self.cut, output_type="ndarray")
        self.i, self.j = pairs[:, 0], pairs[:, 1]
        self.sum_r = self.r[self.i] + self.r[self.j]
        self.rstar = self.r[self.i] * self.r[self.j] / self.sum_r
        self.ref = x.copy()
        self.builds += 1

    def __call__(self, xflat):
        self.calls += 1
        x = xflat.reshape(-1, 3)
        if self.ref is None or np.max(np.sum((x - self.ref) ** 2, axis=1)) > (0.5 * self.skin) ** 2:
            self._build(x)
        d = x[self.j] - x[self.i]
        d -= self.L * np.round(d / self.L)
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        h = self.sum_r - dist
        on = h > 0
        h, d, dist, rs = h[on], d[on], dist[on], self.rstar[on]
        i, j = self.i[on], self.j[on]
        sq = np.sqrt(rs)
        if self.harmonic:  # U = h²/2: better conditioned far from the minimum
            energy = float(np.sum(0.5 * h**2))
            fmag = h
        else:
            energy = float(np.sum((8.0 / 15.0) * sq * h**2.5))
            fmag = (4.0 / 3.0) * sq * h**1.5  # repulsive
        fv = (fmag / dist)[:, None] * d  # force on j
        g = np.zeros_like(x)
        for a in range(3):
            g[:, a] = np.bincount(i, fv[:, a], len(x)) - np.bincount(j, fv[:, a], len(x))
        return energy, g.ravel()


def minimise(packing, gtol=1e-9, maxiter=50000, log=print, harmonic=False):
    """L-BFGS from the random start; returns the packing at the approximate minimum."""
    d = DIAMETER
    L = packing.box.matrix[0, 0] / d
    x0 = packing.positions.ravel() / d
    fun = HertzEnergy(packing.radii / d, L, harmonic=harmonic)
    t0 = time.perf_counter()
    out = so.minimize(fun, x0, jac=True, method="L-BFGS-B",
                      options={"maxiter": maxiter, "maxfun": 2 * maxiter, "ftol": 0.0, "gtol": gtol, "maxcor": 20})
    x = out.x.reshape(-1, 3) * d
    log(f"  L-BFGS: {out.nit} iterations, {fun.calls} evaluations, {fun.builds} neighbour builds, "
        f"|g|max = {np.abs(out.jac).max():.2e} (scaled), {time.perf_counter() - t0:.1f} s ({out.message})")
    return replace(packing, positions=packing.box.wrap(x)), {"lbfgs_gtol_scaled": gtol, "lbfgs_iterations": int(out.nit),
                                                              "lbfgs_evaluations": int(fun.calls),
                                                              "lbfgs_seconds": time.perf_counter() - t0}


# -- steps 3-4: rattlers shrunk, Newton on the rest ------------------------------------
def shrink_rattlers(p):
    """Radii of frictionless rattlers reduced so that they overlap nothing; returns (packing, count, max cut/d)."""
    c = find_contacts(p)
    ratt = rattlers(c, p.n, True)
    touching = ratt[c.i] | ratt[c.j]
    if not touching.any():
        return p, 0, 0.0
    cut = np.zeros(p.n)
    for side in (c.i, c.j):
        sel = touching & ratt[side]
        np.maximum.at(cut, side[sel], c.overlap[sel])
    r = p.radii.copy()
    # a pair of touching rattlers is separated by shrinking both (each by its largest overlap)
    r[ratt] -= cut[ratt] * (1.0 + 1e-6) + 1e-12 * r[ratt] * (cut[ratt] > 0)
    return replace(p, radii=r), int((cut > 0).sum()), float(cut.max() / DIAMETER)


def _energy(p):
    c = find_contacts(p, max_overlap=1.0)
    r = p.radii
    return float(np.sum(p.material.law.normal_energy(c.overlap, r[c.i] * r[c.j] / (r[c.i] + r[c.j]))))


def _factor_shifted(kr):
    """Factor of kr, with a Levenberg shift on the diagonal if it is not positive definite."""
    from quasistatic.errors import StiffnessError

    shift, mean = 0.0, float(kr.diagonal().mean())
    while True:
        try:
            a = kr if shift == 0.0 else kr + sp.identity(kr.shape[0]) * shift
            return factorize(a, method="auto"), shift
        except StiffnessError:
            shift = 1e-8 * mean if shift == 0.0 else 10.0 * shift
            if shift > mean:
                raise


def newton(p, tolerance=NEWTON_TOLERANCE, max_iterations=40, log=print):
    """Newton with a backtracking line search on the Hertz energy (non-rattlers, one grain pinned)."""
    law = p.material.law
    res = np.inf
    info = {"newton_iterations": 0, "rattlers_shrunk": 0, "max_shrink_over_d": 0.0}
    for it in range(max_iterations):
        p, k, cut = shrink_rattlers(p)
        info["rattlers_shrunk"] += k
        info["max_shrink_over_d"] = max(info["max_shrink_over_d"], cut)
        c = find_contacts(p)
        force, _ = grain_forces(c, p.radii)
        ratt = rattlers(c, p.n, True)
        res = np.linalg.norm(force[~ratt], axis=1).max() / c.normal_force.mean()
        log(f"  Newton {it}: residual {res:.2e}, {len(c)} contacts, {int(ratt.sum())} rattlers, shrunk {k}")
        if res <= tolerance:
            break
        system = assemble(p, c, law=law, rotations=False)
        keep = np.repeat(~ratt, 3)
        first = int(np.argmax(~ratt))
        keep[3 * first: 3 * first + 3] = False
        idx = np.nonzero(keep)[0]
        kr = system.K[idx][:, idx]
        kr = 0.5 * (kr + kr.T)
        factor, shift = _factor_shifted(kr)
        dx = np.zeros(3 * p.n)
        dx[idx] = factor.solve(force.ravel()[idx])
        step = dx.reshape(-1, 3)
        hmean = c.overlap.mean()
        smax = np.abs(step).max()
        if smax > 0.5 * hmean:
            step *= 0.5 * hmean / smax
        e0 = _energy(p)
        alpha = 1.0
        while alpha > 1e-3:
            trial = replace(p, positions=p.box.wrap(p.positions + alpha * step))
            if _energy(trial) <= e0 or res < 1e-6:  # near the minimum the energy is flat to rounding
                break
            alpha *= 0.5
        p = trial
        if shift or alpha < 1.0:
            log(f"    shift {shift:.2e}, step {alpha:g}")
        info["newton_iterations"] = it + 1
    info["frictionless_residual"] = float(res)
    if res > tolerance:
        raise RuntimeError(f"Newton did not converge: residual {res:.2e}")
    return p, info


def tile(p, m: int, jitter: float, seed: int):
    """The packing ``p`` repeated m×m×m times in a cell m times larger, radii multiplied by
    (1 + jitter·u), u uniform in [-1, 1] (a distinct, disordered state once re-equilibrated)."""
    from quasistatic.box import Box

    L = p.box.matrix[0, 0]
    shifts = np.stack(np.meshgrid(*[np.arange(m)] * 3, indexing="ij"), -1).reshape(-1, 3) * L
    pos = (p.positions[None, :, :] + shifts[:, None, :]).reshape(-1, 3)
    rng = np.random.default_rng(seed + 1000)
    r = np.tile(p.radii, m**3) * (1.0 + jitter * (2.0 * rng.random(p.n * m**3) - 1.0))
    box = Box.cubic(m * L)
    return replace(p, positions=box.wrap(pos), radii=r, box=box, metadata={})


#: how each size is made: ("direct",) from random positions, or ("tile", base N, m): the
#: direct packing of base N repeated m×m×m, radii jittered by JITTER, re-equilibrated.
RECIPES = {
    1000: ("direct",), 4000: ("tile", 500, 2), 16000: ("tile", 2000, 2), 64000: ("tile", 1000, 4),
    100000: ("tile", 800, 5),
}
#: radius jitter of the tiled packings; 0 keeps the tiled packing exactly in equilibrium (no re-relaxation)
JITTER = 0.0


def recipe(n: int, tiled: bool | None = None):
    if tiled is False:
        return ("direct",)
    r = RECIPES.get(n)
    if tiled and (r is None or r[0] != "tile"):
        m = 2
        r = ("tile", n // m**3, m)
    return r or ("direct",)


def cache_path(n: int, seed: int, cache=DEFAULT_CACHE, tiled: bool | None = None) -> Path:
    r = recipe(n, tiled)
    tag = "" if r[0] == "direct" else f"_tile{r[1]}x{r[2]}"
    return Path(cache) / f"packing_N{n}_seed{seed}{tag}.h5"


def _finish(p, n, seed, phi, info, t0, how, log):
    glass = p.with_material(Material.glass())
    rep = equilibrium_report(glass)
    info.update(total_seconds=time.perf_counter() - t0, force_residual=rep.force_residual,
                torque_residual=rep.torque_residual, pressure_pa=rep.pressure, n_contacts=rep.n_contacts,
                rattler_fraction=rep.rattler_fraction, packing_fraction=glass.packing_fraction)
    meta = {"source": "benchmarks/make_packings.py", "n": n, "seed": seed, "phi_target": phi,
            "polydispersity": POLYDISPERSITY, "recipe": list(how), "relaxation": info}
    glass = replace(glass, metadata=meta)
    log(f"  N={n}: {rep}; z = {2 * rep.n_contacts / n:.3f}, rattlers {rep.rattler_fraction:.4f}, "
        f"{info['total_seconds']:.1f} s")
    return glass


def frictionless_direct(n, seed, phi, log=print):
    p = random_packing(n, phi, seed, polydispersity=POLYDISPERSITY, diameter=DIAMETER, material=FRICTIONLESS)
    p, info = minimise(p, gtol=1e-9, log=log)
    t1 = time.perf_counter()
    p, ninfo = newton(p, log=log)
    info.update(ninfo, newton_seconds=time.perf_counter() - t1)
    return p, info


def make_packing(n: int, seed: int = 1, phi: float = PHI, log=print, tiled: bool | None = None, cache=DEFAULT_CACHE):
    t0 = time.perf_counter()
    how = recipe(n, tiled)
    if how[0] == "direct":
        p, info = frictionless_direct(n, seed, phi, log)
    else:
        _, base_n, m = how
        assert base_n * m**3 == n, how
        base = load_or_make(base_n, seed, cache, log, tiled=False).with_material(FRICTIONLESS)
        p = tile(base, m, JITTER, seed)
        t1 = time.perf_counter()
        if JITTER:
            p, info = newton(p, log=log)
        else:  # copies of an equilibrium are in equilibrium: nothing to relax
            info = {"base": base.metadata.get("relaxation", {})}
        info.update(newton_seconds=time.perf_counter() - t1, jitter=JITTER)
    return _finish(p, n, seed, phi, info, t0, how, log)


def load_or_make(n: int, seed: int = 1, cache=DEFAULT_CACHE, log=print, tiled: bool | None = None):
    path = cache_path(n, seed, cache, tiled)
    if path.exists():
        return load(path)
    p = make_packing(n, seed, log=log, tiled=tiled, cache=cache)
    save(path, p)
    return p


# -- near-jamming states and compression paths (MD) -------------------------------------
#: pressure of the near-jamming states (Pa); the benchmark packings above are at ~4e7 Pa
MD_PRESSURE = 1e4
#: the compression path: 11 states, 10 kPa to 1 MPa, each 1.58 times the pressure of the last
PATH_PRESSURES = tuple(float(x) for x in np.geomspace(1e4, 1e6, 11))


def md_cache_path(state: str, n: int, pressure: float = MD_PRESSURE, seed: int = 1, cache=DEFAULT_CACHE) -> Path:
    return Path(cache) / f"md_{state}_N{n}_P{pressure:g}_seed{seed}.h5"


def load_or_make_md(state: str, n: int, pressure: float = MD_PRESSURE, seed: int = 1, cache=DEFAULT_CACHE, log=print):
    """State ``state`` (A–D) of ``n`` glass beads at ``pressure`` made by quasistatic.md.prepare_state (cached)."""
    path = md_cache_path(state, n, pressure, seed, cache)
    if path.exists():
        return load(path)
    from quasistatic.md import prepare_state

    t0 = time.process_time()
    log(f"  prepare_state({state!r}, n={n}, pressure={pressure:g}, seed={seed}) ...")
    p = prepare_state(state, n=n, pressure=pressure, seed=seed, progress=False)
    p = replace(p, metadata={**p.metadata, "source": "benchmarks/make_packings.py", "recipe": ["md", state, pressure],
                             "cpu_seconds": time.process_time() - t0, "load_average": os.getloadavg()})
    save(path, p)
    log(f"  {state}: Phi = {p.metadata['packing_fraction']:.4f}, z* = {p.metadata['coordination_backbone']:.3f}, "
        f"rattlers {p.metadata['rattler_fraction']:.3f}, {time.process_time() - t0:.0f} CPU s")
    return p


def path_cache_path(state: str, n: int, seed: int = 1, cache=DEFAULT_CACHE) -> Path:
    return Path(cache) / f"path_{state}_N{n}_seed{seed}.h5"


def load_or_make_path(state: str, n: int, seed: int = 1, cache=DEFAULT_CACHE, log=print):
    """(packings, labels): state ``state`` compressed through PATH_PRESSURES (cached HDF5 series)."""
    from quasistatic.io import load_series

    path = path_cache_path(state, n, seed, cache)
    if not path.exists():
        from quasistatic.md import compress_isotropic

        start = load_or_make_md(state, n, PATH_PRESSURES[0], seed, cache, log)
        t0 = time.process_time()
        log(f"  compress_isotropic through {len(PATH_PRESSURES) - 1} pressures ...")
        states = [start] + compress_isotropic(start, PATH_PRESSURES[1:], progress=False)
        save(path, states[-1], series=states, labels=[f"{p:.6g}" for p in PATH_PRESSURES])
        log(f"  path: {time.process_time() - t0:.0f} CPU s; z* = "
            + ", ".join(f"{p.metadata['coordination_backbone']:.3f}" for p in states))
    return load_series(path)


#: compression path of a dense benchmark packing (made at P ≈ 4e7 Pa): 40 → 100 MPa in 5 states
DENSE_PATH_PRESSURES = tuple(float(x) for x in np.geomspace(4e7, 1e8, 5))


def load_or_make_dense_path(n: int, seed: int = 1, cache=DEFAULT_CACHE, log=print):
    """(packings, labels): the dense benchmark packing of ``n`` grains compressed through
    DENSE_PATH_PRESSURES (MD, quasistatic.md.compress_isotropic; cached HDF5 series)."""
    from quasistatic.io import load_series

    path = Path(cache) / f"path_dense_N{n}_seed{seed}.h5"
    if not path.exists():
        from quasistatic.md import compress_isotropic

        start = load_or_make(n, seed, cache, log)
        t0 = time.process_time()
        log(f"  compress_isotropic of the dense N={n} packing through {len(DENSE_PATH_PRESSURES)} pressures ...")
        states = compress_isotropic(start, DENSE_PATH_PRESSURES, progress=False)
        save(path, states[-1], series=states, labels=[f"{p:.6g}" for p in DENSE_PATH_PRESSURES])
        log(f"  path: {time.process_time() - t0:.0f} CPU s; z* = "
            + ", ".join(f"{p.metadata['coordination_backbone']:.3f}" for p in states))
    return load_series(path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="1000,4000")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cache", default=str(DEFAULT_CACHE))
    ap.add_argument("--force", action="store_true", help="regenerate even if cached")
    ap.add_argument("--tiled", action="store_true", help="make the tiled variant (control of the tiling recipe)")
    ap.add_argument("--direct", action="store_true", help="make every size directly from random positions")
    ap.add_argument("--md", default=None, metavar="STATES",
                    help=f"make the MD states (e.g. D,A) at {MD_PRESSURE:g} Pa for each size instead")
    ap.add_argument("--path", default=None, metavar="STATES",
                    help="make the compression path of these MD states (or 'dense': of the benchmark packing) "
                         "for each size instead")
    args = ap.parse_args(argv)
    tiled = True if args.tiled else (False if args.direct else None)
    if args.md or args.path:
        for n in [int(float(s)) for s in args.sizes.split(",")]:
            for st in (args.md or "").split(","):
                if st:
                    load_or_make_md(st.strip().upper(), n, seed=args.seed, cache=args.cache)
            for st in (args.path or "").split(","):
                if st.strip().lower() == "dense":
                    load_or_make_dense_path(n, seed=args.seed, cache=args.cache)
                elif st:
                    load_or_make_path(st.strip().upper(), n, seed=args.seed, cache=args.cache)
        return
    for n in [int(float(s)) for s in args.sizes.split(",")]:
        path = cache_path(n, args.seed, args.cache, tiled)
        if path.exists() and not args.force:
            print(f"N={n}: cached {path}")
            continue
        print(f"N={n}: making {recipe(n, tiled)}", flush=True)
        p = make_packing(n, args.seed, tiled=tiled, cache=args.cache)
        save(path, p)
        print(json.dumps(p.metadata["relaxation"]), flush=True)


if __name__ == "__main__":
    main()
