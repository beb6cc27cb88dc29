"""Test builders shared by several test modules (imported explicitly, not through conftest)."""

from __future__ import annotations

import numpy as np

import quasistatic as q
from quasistatic.backbone import rattlers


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
