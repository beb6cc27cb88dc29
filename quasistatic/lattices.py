"""Test systems with known answers: FCC, BCC and simple-cubic lattices, random packings.

Lattices are built in a periodic cubic cell of ``cells`` conventional cells per side, with
nearest neighbours at distance d (1 − h/d): every nearest-neighbour pair overlaps by h.
"""

from __future__ import annotations

import numpy as np

from .box import Box
from .errors import InputError
from .packing import Material, Packing

#: basis of the conventional cubic cell (fractions of a) and nearest-neighbour distance / a
LATTICES = {
    "sc": (np.array([[0.0, 0.0, 0.0]]), 1.0),
    "bcc": (np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5]]), np.sqrt(3.0) / 2.0),
    "fcc": (np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]]), 1.0 / np.sqrt(2.0)),
}


#: primitive cell vectors (rows, fractions of a) of the centred lattices
PRIMITIVE = {
    "fcc": np.array([[0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.5, 0.0, 0.5]]),
    "bcc": np.array([[-0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0.5, 0.5, -0.5]]),
    "sc": np.eye(3),
}


def lattice_constant(kind: str, diameter: float, overlap: float) -> float:
    """Cubic cell side a (m) such that nearest neighbours overlap by ``overlap`` × diameter."""
    _, nn = _lattice(kind)
    return diameter * (1.0 - overlap) / nn


def _lattice(kind: str):
    try:
        return LATTICES[kind.lower()]
    except KeyError:
        raise InputError(f"lattice kind must be one of {sorted(LATTICES)}, got {kind!r}") from None


def lattice(kind: str, cells: int = 3, diameter: float = 1e-3, overlap: float = 1e-4,
            material: Material | None = None, primitive: bool = False) -> Packing:
    """FCC, BCC or SC packing of ``cells``³ conventional cells, nearest neighbours overlapping by h/d = ``overlap``.

    ``primitive=True`` tiles ``cells``³ primitive cells instead: one grain per cell in a
    triclinic (rhombohedral) periodic cell — the same crystal, a sheared box.
    """
    basis, _ = _lattice(kind)
    if primitive:
        return _primitive_lattice(kind.lower(), cells, diameter, overlap, material)
    if int(cells) != cells or cells < 2:
        raise InputError(f"cells must be an integer >= 2 (a grain must not touch its own image), got {cells!r}")
    if not (0.0 < overlap < 0.05):
        raise InputError(f"overlap h/d must lie in (0, 0.05), got {overlap!r}")
    if not diameter > 0:
        raise InputError(f"diameter must be positive, got {diameter!r}")
    cells = int(cells)
    a = lattice_constant(kind, diameter, overlap)
    grid = np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), -1).reshape(-1, 3)
    frac = (grid[:, None, :] + basis[None, :, :]).reshape(-1, 3) / cells
    box = Box.cubic(cells * a)
    meta = {"source": {"generator": "quasistatic.lattices.lattice", "kind": kind.lower(), "cells": cells,
                       "diameter": diameter, "overlap": overlap}}
    return Packing(box.cartesian(frac), np.full(len(frac), diameter / 2.0), box,
                   material or Material.glass(), meta)


def random_packing(n: int, packing_fraction: float, rng=None, *, polydispersity: float = 0.0,
                   diameter: float = 1e-3, material: Material | None = None) -> Packing:
    """Grains at uniformly random positions in a cubic cell (overlapping, not in equilibrium).

    Radii uniform in d/2 · [1 − w, 1 + w] with w = ``polydispersity``; the cell is sized for
    ``packing_fraction``.  A starting point for relaxation, not an equilibrium state.
    """
    rng = np.random.default_rng(rng)
    if not (0 < packing_fraction < 1):
        raise InputError(f"packing_fraction must lie in (0, 1), got {packing_fraction!r}")
    r = diameter / 2.0 * (1.0 + polydispersity * (2.0 * rng.random(n) - 1.0))
    length = (4.0 / 3.0 * np.pi * np.sum(r**3) / packing_fraction) ** (1.0 / 3.0)
    box = Box.cubic(length)
    pos = rng.random((n, 3)) * length
    return Packing(pos, r, box, material or Material.glass(), {"source": {"generator": "quasistatic.lattices.random_packing", "n": n,
                                                         "packing_fraction": packing_fraction}})


def _primitive_lattice(kind, cells, diameter, overlap, material):
    if int(cells) != cells or cells < 2:
        raise InputError(f"cells must be an integer >= 2, got {cells!r}")
    cells = int(cells)
    a = lattice_constant(kind, diameter, overlap)
    h = (PRIMITIVE[kind] * a * cells).T  # columns = cell vectors
    box = Box(h if np.linalg.det(h) > 0 else h[:, [1, 0, 2]])
    grid = np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), -1).reshape(-1, 3) / cells
    meta = {"source": {"generator": "quasistatic.lattices.lattice", "kind": kind, "cells": cells, "primitive": True,
                       "diameter": diameter, "overlap": overlap}}
    return Packing(box.cartesian(grid), np.full(len(grid), diameter / 2.0), box, material or Material.glass(), meta)
