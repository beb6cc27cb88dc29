"""Test systems with known answers: FCC, BCC and simple-cubic lattices, random packings.

Lattices are built in a periodic cubic cell of ``cells`` conventional cells per side, with
nearest neighbours at distance d (1 − h/d): every nearest-neighbour pair overlaps by h.
"""

from __future__ import annotations

import math

import numpy as np

from .box import Box
from .errors import InputError
from .packing import Material, Packing
from .resources import MAX_GRAINS, require_memory

#: peak bytes per grain of building a lattice (measured: 120-145 for SC and FCC, cubic and
#: primitive tilings), the lower side: the memory check must refuse only what would fail
LATTICE_BYTES_PER_GRAIN = 120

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
    cells = _checked(kind.lower(), cells, diameter, overlap, 1 if primitive else len(basis))
    if primitive:
        return _primitive_lattice(kind.lower(), cells, diameter, overlap, material)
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
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 2 <= n <= MAX_GRAINS:
        raise InputError(f"n must be an integer in [2, {MAX_GRAINS:.0e}], got {n!r}")
    require_memory(LATTICE_BYTES_PER_GRAIN * n, f"a random packing of {n} grains")
    r = diameter / 2.0 * (1.0 + polydispersity * (2.0 * rng.random(n) - 1.0))
    length = (4.0 / 3.0 * np.pi * np.sum(r**3) / packing_fraction) ** (1.0 / 3.0)
    box = Box.cubic(length)
    pos = rng.random((n, 3)) * length
    source = {"generator": "quasistatic.lattices.random_packing", "n": n, "packing_fraction": packing_fraction}
    return Packing(pos, r, box, material or Material.glass(), {"source": source})


def _checked(kind: str, cells, diameter, overlap, per_cell: int) -> int:
    """``cells`` as an int, after refusing what cannot make a valid lattice: too few or too
    many cells (MAX_GRAINS, the memory), an overlap outside (0, 0.05), a diameter whose cell
    or grain volume is not a finite positive float (1e300 m: Φ = inf/inf)."""
    if isinstance(cells, bool) or not isinstance(cells, (int, np.integer)) or cells < 2:
        raise InputError(f"cells must be an integer >= 2 (a grain must not touch its own image), got {cells!r}")
    cells = int(cells)
    if not (0.0 < overlap < 0.05):
        raise InputError(f"overlap h/d must lie in (0, 0.05), got {overlap!r}")
    if not (diameter > 0 and math.isfinite(diameter)):
        raise InputError(f"diameter must be positive and finite, got {diameter!r}")
    side = float(cells * lattice_constant(kind, diameter, overlap))
    d = float(diameter)
    cell, grain = side * side * side, d * d * d  # products overflow to inf (a power would raise)
    if not (0.0 < cell < math.inf and 0.0 < grain < math.inf):
        raise InputError(f"diameter {diameter!r} m: the cell volume ({cell:.3g} m^3) or the grain volume "
                         f"({grain:.3g} m^3) is not a finite positive number; give SI units (m)")
    n = per_cell * cells**3
    what = f"a {kind} lattice of {cells}^3 cells ({n} grains)"
    if n > MAX_GRAINS:
        raise InputError(f"cells = {cells}: {what} exceeds the limit of {MAX_GRAINS:.0e} grains")
    require_memory(LATTICE_BYTES_PER_GRAIN * n, what, "use fewer cells")
    return cells


def _primitive_lattice(kind, cells, diameter, overlap, material):
    a = lattice_constant(kind, diameter, overlap)
    h = (PRIMITIVE[kind] * a * cells).T  # columns = cell vectors
    box = Box(h if np.linalg.det(h) > 0 else h[:, [1, 0, 2]])
    grid = np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), -1).reshape(-1, 3) / cells
    meta = {"source": {"generator": "quasistatic.lattices.lattice", "kind": kind, "cells": cells, "primitive": True,
                       "diameter": diameter, "overlap": overlap}}
    return Packing(box.cartesian(grid), np.full(len(grid), diameter / 2.0), box, material or Material.glass(), meta)
