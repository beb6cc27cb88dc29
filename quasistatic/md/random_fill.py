"""numba kernel of the random packing: random sequential addition of non-overlapping
spheres in a periodic cell (the gas a compaction starts from, :func:`quasistatic.md.random_gas`)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def rsa_fill(s, rad, H, cand, start, n_target, ncell):
    """Random sequential addition: grains start..n_target−1 of ``rad`` placed at candidate
    fractional positions ``cand`` (M, 3) that overlap no grain already placed.

    Uses a cell grid (``ncell`` per axis, cells at least one diameter wide).  Returns the
    number of grains placed in total (≤ n_target) after trying all candidates.
    """
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    ntot = nx * ny * nz
    head = np.full(ntot, -1, np.int64)
    nxt = np.full(s.shape[0], -1, np.int64)
    for i in range(start):
        a = min(int(s[i, 0] * nx), nx - 1)
        b = min(int(s[i, 1] * ny), ny - 1)
        c = min(int(s[i, 2] * nz), nz - 1)
        cid = (a * ny + b) * nz + c
        nxt[i] = head[cid]
        head[cid] = i
    placed = start
    for q in range(cand.shape[0]):
        if placed >= n_target:
            break
        x = cand[q, 0]
        y = cand[q, 1]
        z = cand[q, 2]
        r = rad[placed]
        a0 = min(int(x * nx), nx - 1)
        b0 = min(int(y * ny), ny - 1)
        c0 = min(int(z * nz), nz - 1)
        ok = True
        for ox in range(-1, 2):
            if not ok:
                break
            for oy in range(-1, 2):
                if not ok:
                    break
                for oz in range(-1, 2):
                    a = (a0 + ox) % nx
                    b = (b0 + oy) % ny
                    c = (c0 + oz) % nz
                    j = head[(a * ny + b) * nz + c]
                    while j >= 0:
                        dx = s[j, 0] - x
                        dy = s[j, 1] - y
                        dz = s[j, 2] - z
                        dx -= round(dx)
                        dy -= round(dy)
                        dz -= round(dz)
                        lx = H[0, 0] * dx + H[0, 1] * dy + H[0, 2] * dz
                        ly = H[1, 0] * dx + H[1, 1] * dy + H[1, 2] * dz
                        lz = H[2, 0] * dx + H[2, 1] * dy + H[2, 2] * dz
                        if lx * lx + ly * ly + lz * lz < (r + rad[j]) ** 2:
                            ok = False
                            break
                        j = nxt[j]
                    if not ok:
                        break
        if ok:
            s[placed, 0] = x
            s[placed, 1] = y
            s[placed, 2] = z
            cid = (a0 * ny + b0) * nz + c0
            nxt[placed] = head[cid]
            head[cid] = placed
            placed += 1
    return placed
