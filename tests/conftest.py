"""Shared fixtures: small packings with known properties."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import quasistatic as q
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


@pytest.fixture
def fcc_disordered():
    return disordered_fcc()
