"""numba kernels of the neighbour list: wrapping, the half pair list, the contact test and
the carrying of the tangential springs across a rebuild.

Arrays and their conventions: :mod:`quasistatic.md.layout`.  The list holds the pairs
(i < j, image k) closer than R_i + R_j + skin, from a cell list in fractional coordinates;
the engine rebuilds it when the displacements since the last rebuild could bring a pair
outside it into contact (docs/md.md, *Neighbour list*).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def wrap_fractional(s, shift):
    """Map s (N, 3) into [0, 1) in place; shift (N, 3) int receives the integers removed."""
    n = s.shape[0]
    for i in range(n):
        for a in range(3):
            f = math.floor(s[i, a])
            shift[i, a] = np.int64(f)
            s[i, a] -= f
            if s[i, a] >= 1.0:  # s within an ulp below an integer
                s[i, a] -= 1.0
                shift[i, a] += 1
            elif s[i, a] < 0.0:
                s[i, a] = 0.0


@njit(cache=True, inline="always")
def _wrap_cell(a, n):
    """Cell index a ∈ [−1, n] folded into [0, n), with the image it crossed into (−1, 0, 1)."""
    if a < 0:
        return a + n, -1
    if a >= n:
        return a - n, 1
    return a, 0


@njit(cache=True, fastmath=True, error_model="numpy")
def build_pairs(s, rad, H, skin, ncell, pi, pj, pk):
    """Half neighbour list: pairs (i < j, image k) with |H (s_j + k − s_i)| < R_i + R_j + skin.

    ``s`` must be wrapped into [0, 1).  ``ncell`` (3,) int: cells per axis of the cell list
    (each at least as wide as the largest cutoff), or 0 to use the all-pairs search over the
    27 neighbouring images (small cells).  Returns the number of pairs, or −1 when the
    output arrays are too short (the caller enlarges them and calls again).
    """
    n = s.shape[0]
    cap = pi.shape[0]
    npair = 0
    if ncell[0] == 0:
        for i in range(n):
            for j in range(i + 1, n):
                cut = rad[i] + rad[j] + skin
                for kx in range(-1, 2):
                    for ky in range(-1, 2):
                        for kz in range(-1, 2):
                            dx = s[j, 0] - s[i, 0] + kx
                            dy = s[j, 1] - s[i, 1] + ky
                            dz = s[j, 2] - s[i, 2] + kz
                            lx = H[0, 0] * dx + H[0, 1] * dy + H[0, 2] * dz
                            ly = H[1, 0] * dx + H[1, 1] * dy + H[1, 2] * dz
                            lz = H[2, 0] * dx + H[2, 1] * dy + H[2, 2] * dz
                            if lx * lx + ly * ly + lz * lz < cut * cut:
                                if npair >= cap:
                                    return -1
                                pi[npair] = i
                                pj[npair] = j
                                pk[npair, 0] = kx
                                pk[npair, 1] = ky
                                pk[npair, 2] = kz
                                npair += 1
        return npair
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    ntot = nx * ny * nz
    head = np.full(ntot, -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    cx = np.empty(n, np.int64)
    cy = np.empty(n, np.int64)
    cz = np.empty(n, np.int64)
    for i in range(n):
        a = min(int(s[i, 0] * nx), nx - 1)
        b = min(int(s[i, 1] * ny), ny - 1)
        c = min(int(s[i, 2] * nz), nz - 1)
        cx[i] = a
        cy[i] = b
        cz[i] = c
        cid = (a * ny + b) * nz + c
        nxt[i] = head[cid]
        head[cid] = i
    for i in range(n):
        for ox in range(-1, 2):
            a, kx = _wrap_cell(cx[i] + ox, nx)
            for oy in range(-1, 2):
                b, ky = _wrap_cell(cy[i] + oy, ny)
                for oz in range(-1, 2):
                    c, kz = _wrap_cell(cz[i] + oz, nz)
                    j = head[(a * ny + b) * nz + c]
                    while j >= 0:
                        if j > i:
                            dx = s[j, 0] - s[i, 0] + kx
                            dy = s[j, 1] - s[i, 1] + ky
                            dz = s[j, 2] - s[i, 2] + kz
                            lx = H[0, 0] * dx + H[0, 1] * dy + H[0, 2] * dz
                            ly = H[1, 0] * dx + H[1, 1] * dy + H[1, 2] * dz
                            lz = H[2, 0] * dx + H[2, 1] * dy + H[2, 2] * dz
                            cut = rad[i] + rad[j] + skin
                            if lx * lx + ly * ly + lz * lz < cut * cut:
                                if npair >= cap:
                                    return -1
                                pi[npair] = i
                                pj[npair] = j
                                pk[npair, 0] = kx
                                pk[npair, 1] = ky
                                pk[npair, 2] = kz
                                npair += 1
                        j = nxt[j]
    return npair


@njit(cache=True, fastmath=True, error_model="numpy")
def touching(s, rad, H, pi, pj, pk, npair, flag):
    """flag[p] (P,) bool = pair p overlaps now, |H (s_j + k − s_i)| < R_i + R_j; returns the count."""
    nc = 0
    for p in range(npair):
        i = pi[p]
        j = pj[p]
        dx = s[j, 0] - s[i, 0] + pk[p, 0]
        dy = s[j, 1] - s[i, 1] + pk[p, 1]
        dz = s[j, 2] - s[i, 2] + pk[p, 2]
        lx = H[0, 0] * dx + H[0, 1] * dy + H[0, 2] * dz
        ly = H[1, 0] * dx + H[1, 1] * dy + H[1, 2] * dz
        lz = H[2, 0] * dx + H[2, 1] * dy + H[2, 2] * dz
        rsum = rad[i] + rad[j]
        flag[p] = lx * lx + ly * ly + lz * lz < rsum * rsum
        nc += flag[p]
    return nc


@njit(cache=True)
def contacts_first(s, rad, H, pi, pj, pk, npair):
    """Stable partition of the pair list in place: the pairs overlapping now first.

    The force loop branches on "in contact?" for every pair; with the contacts grouped the
    branch is predicted right almost always until the next rebuild (a random order costs a
    mispredicted branch on about one pair in three).  Returns the number of contacts.
    """
    touch = np.empty(npair, np.bool_)
    nc = touching(s, rad, H, pi, pj, pk, npair, touch)
    ti = pi[:npair].copy()
    tj = pj[:npair].copy()
    tk = pk[:npair].copy()
    a = 0
    b = nc
    for p in range(npair):
        q = a if touch[p] else b
        pi[q] = ti[p]
        pj[q] = tj[p]
        pk[q, 0] = tk[p, 0]
        pk[q, 1] = tk[p, 1]
        pk[q, 2] = tk[p, 2]
        if touch[p]:
            a += 1
        else:
            b += 1
    return nc


@njit(cache=True)
def transfer_history(n, opi, opj, opk, oft, onold, ohold, onp, shift, pi, pj, pk, ft, nold, hold, npair):
    """Carry the tangential history of the old pairs that are in contact onto the new list.

    Old images are first corrected for the wrap ``shift`` (N, 3) applied since: the image
    k of pair (i, j) becomes k + shift_j − shift_i.  Pairs are matched on (i, j, k) through
    a CSR index of the new list by i.  Returns the number of old contacts not found (must
    be 0: a contact always lies within the new cutoff).
    """
    start = np.zeros(n + 1, np.int64)
    for p in range(npair):
        start[pi[p] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    order = np.empty(npair, np.int64)
    for p in range(npair):
        order[fill[pi[p]]] = p
        fill[pi[p]] += 1
    for p in range(npair):
        ft[p, 0] = 0.0
        ft[p, 1] = 0.0
        ft[p, 2] = 0.0
        hold[p] = 0.0
    lost = 0
    for q in range(onp):
        if ohold[q] <= 0.0:
            continue
        i = opi[q]
        j = opj[q]
        k0 = opk[q, 0] + shift[j, 0] - shift[i, 0]
        k1 = opk[q, 1] + shift[j, 1] - shift[i, 1]
        k2 = opk[q, 2] + shift[j, 2] - shift[i, 2]
        found = False
        for r in range(start[i], start[i + 1]):
            p = order[r]
            if pj[p] == j and pk[p, 0] == k0 and pk[p, 1] == k1 and pk[p, 2] == k2:
                for a in range(3):
                    ft[p, a] = oft[q, a]
                    nold[p, a] = onold[q, a]
                hold[p] = ohold[q]
                found = True
                break
        if not found:
            lost += 1
    return lost
