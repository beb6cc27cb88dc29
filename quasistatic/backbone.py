"""Rattlers and the force-carrying backbone, from contact counts alone (no graph library).

Rule (docs/concepts.md): a grain is a rattler if, once the rattlers found so far are
removed, it keeps fewer contacts than it needs to carry force in a stable way: fewer than
2 with friction (one contact cannot be balanced), fewer than 4 (d + 1) without friction
(three central forces are coplanar: the grain is free to move off their plane).  The
removal is repeated until nothing changes; the result does not depend on the order.
"""

from __future__ import annotations

import numpy as np

from .contacts import Contacts


def minimum_contacts(frictionless: bool) -> int:
    """Contacts a non-rattler needs: 4 without friction, 2 with."""
    return 4 if frictionless else 2


def rattlers(contacts: Contacts, n: int, frictionless: bool) -> np.ndarray:
    """Boolean mask (n,) of rattlers, by iterative removal (see module docstring)."""
    need = minimum_contacts(frictionless)
    i, j = contacts.i, contacts.j
    alive_c = np.ones(len(contacts), dtype=bool)
    rattler = np.zeros(n, dtype=bool)
    while True:
        counts = np.bincount(i[alive_c], minlength=n) + np.bincount(j[alive_c], minlength=n)
        new = (~rattler) & (counts < need)
        if not new.any():
            return rattler
        rattler |= new
        alive_c &= ~(rattler[i] | rattler[j])


def backbone_contacts(contacts: Contacts, rattler: np.ndarray) -> np.ndarray:
    """Mask (nc,) of the contacts joining two non-rattlers."""
    return ~(rattler[contacts.i] | rattler[contacts.j])


def coordination_backbone(contacts: Contacts, rattler: np.ndarray) -> float:
    """z*: mean number of contacts per non-rattler grain, counting backbone contacts only."""
    n_active = int((~rattler).sum())
    if n_active == 0:
        return 0.0
    return 2.0 * int(backbone_contacts(contacts, rattler).sum()) / n_active
