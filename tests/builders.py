"""Test builders shared by several test modules (imported explicitly, not through conftest)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

import quasistatic as q
from quasistatic.backbone import rattlers
from quasistatic.lattices import lattice


def disordered_fcc(seed=0, cells=2, overlap=2e-4, noise=2e-5, poly=2e-5, tangential=0.5, shear=None):
    """FCC with jittered centres and radii and random tangential forces (|F_T| ≤ tangential·μ F_N).

    Every nearest-neighbour pair still overlaps (noise ≪ overlap); not in equilibrium.
    ``shear`` applies a simple shear of that amount to cell and centres (a triclinic cell).
    """
    rng = np.random.default_rng(seed)
    p = lattice("fcc", cells, 1e-3, overlap)
    d = 1e-3
    pos = p.positions + noise * d * rng.standard_normal(p.positions.shape)
    rad = p.radii * (1 + poly * rng.standard_normal(p.n))
    p = replace(p, positions=pos, radii=rad).wrapped()
    if shear:
        f = np.eye(3)
        f[0, 2] = shear
        p = p.deformed(f).wrapped()
    c = q.find_contacts(p)
    t = rng.standard_normal((len(c), 3))
    t -= np.einsum("ca,ca->c", t, c.normal)[:, None] * c.normal
    t *= (tangential * p.material.law.mu * c.normal_force * rng.random(len(c)) / np.linalg.norm(t, axis=1))[:, None]
    cf = q.ContactForces(c.i, c.j, c.image, c.normal_force, t)
    return p.with_forces(cf)


def relaxed_packing(n: int, phi: float, seed: int, steps: int = 600, law=None):
    """Random centres (radii uniform in [0.45, 0.55] mm) in a cube at solid fraction phi,
    relaxed by ``steps`` of steepest descent on the harmonic overlap energy: a disordered
    contact network (near jamming for phi ≈ 0.64, with rattlers and looser parts below).
    Not an exact equilibrium: for network, texture and plotting tests."""
    from scipy.spatial import cKDTree

    d = 1e-3
    rng = np.random.default_rng(seed)
    radii = d / 2 * rng.uniform(0.9, 1.1, n)
    length = (np.sum(4 / 3 * np.pi * radii**3) / phi) ** (1 / 3)
    pos = rng.uniform(0, length, (n, 3))
    for _ in range(steps):
        i, j = cKDTree(pos, boxsize=length).query_pairs(2 * radii.max(), output_type="ndarray").T
        v = pos[j] - pos[i]
        v -= length * np.round(v / length)
        dist = np.linalg.norm(v, axis=1)
        t = radii[i] + radii[j] > dist
        f = ((radii[i] + radii[j] - dist)[t] / dist[t])[:, None] * v[t]
        move = np.zeros_like(pos)
        np.add.at(move, i[t], -f)
        np.add.at(move, j[t], f)
        pos = (pos + 0.25 * move) % length
    return q.Packing(pos, radii, q.Box.cubic(length), q.Material(law or q.Linear(1e4, mu=0.3)))


def interrupting_progress(after: int):
    """An MD progress display (quasistatic.md.Progress, silent) that raises KeyboardInterrupt
    at its ``after``-th call: a run killed at a known point, for checkpoint/resume tests.
    quasistatic.md is imported here, not at the top, so that tests without MD do not load numba."""
    from quasistatic.md import Progress

    class _Kill(Progress):
        def __init__(self):
            super().__init__(False)
            self.calls = 0

        def __call__(self, *args, **kwargs):
            self.calls += 1
            if self.calls == after:
                raise KeyboardInterrupt

    return _Kill()


def _surface_gaps(packing, points):
    """(m, N) distances from ``points`` (m, 3) to the surfaces of the grains (minimum image)."""
    box = packing.box
    d = points[:, None, :] - packing.positions[None, :, :]
    frac = np.linalg.solve(box.matrix, d.reshape(-1, 3).T).T
    frac -= np.round(frac)
    d = (box.matrix @ frac.T).T.reshape(d.shape)
    return np.linalg.norm(d, axis=2) - packing.radii[None, :]


def _append(packing, centre, radius):
    pos = np.vstack([packing.positions, centre[None, :]])
    rad = np.append(packing.radii, radius)
    return q.Packing(pos, rad, packing.box, packing.material, contact_forces=packing.contact_forces,
                     metadata=dict(packing.metadata))


def add_rattlers(packing, singles: int, chains: int = 0, *, overlap: float, rng=0, samples: int = 40000):
    """``packing`` with ``singles`` one-contact rattlers and ``chains`` two-grain rattler chains added.

    Each added grain sits in a void: a single rattler touches one backbone grain (overlap
    ``overlap``, m), the first grain of a chain touches one backbone grain and the second
    touches only the first.  Grains are appended (indices n, n+1, ...), the cell and the
    existing grains are unchanged.  Returns (new packing, number of added contacts).
    """
    rng = np.random.default_rng(rng)
    fr = q.laws.is_frictionless(packing.material.law)
    base_ratt = rattlers(q.find_contacts(packing), packing.n, fr)
    p = packing
    added = 0
    for k in range(singles + chains):
        pts = packing.box.cartesian(rng.random((samples, 3)))
        gaps = _surface_gaps(p, pts)
        order = np.argsort(gaps, axis=1)
        rows = np.arange(len(pts))
        g1, g2 = gaps[rows, order[:, 0]], gaps[rows, order[:, 1]]
        nearest = order[:, 0]
        # the void must be wide enough for the grain, and its nearest grain a backbone grain
        ok = (nearest < packing.n) & ~base_ratt[np.minimum(nearest, packing.n - 1)] & (g2 > g1 + 0.2 * g1)
        ok &= g1 > 0.15 * packing.radii.mean()
        if not ok.any():
            raise RuntimeError("add_rattlers: no void left for a rattler")
        c = int(np.argmax(np.where(ok, g1, -np.inf)))
        radius = g1[c] + overlap
        p = _append(p, pts[c], radius)
        added += 1
        if k >= singles:  # a second grain touching only the first
            r2 = 0.5 * radius
            for _ in range(2000):
                v = rng.standard_normal(3)
                v /= np.linalg.norm(v)
                centre = pts[c] + (radius + r2 - overlap) * v
                gaps2 = _surface_gaps(p, centre[None, :])[0]
                gaps2[-1] = np.inf  # its partner
                if gaps2.min() > r2 + 0.05 * r2:
                    p = _append(p, centre, r2)
                    added += 1
                    break
            else:
                raise RuntimeError("add_rattlers: no room for the second grain of a chain")
    return p, added
