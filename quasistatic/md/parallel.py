"""numba kernels of the MD step on K threads: the serial kernels, split into K fixed parts.

Used by :class:`quasistatic.md.engine.Engine` only when it is asked for more than one
thread (``Engine(..., threads=K)``); with one thread the engine calls the serial kernels of
:mod:`~quasistatic.md.forces` and :mod:`~quasistatic.md.integrate` and nothing here runs.

The work is cut into K parts that depend on K and on the state alone, never on which thread
runs which part, and every sum over the parts is taken in the part order: a run gives the
same bits for a given K whatever the scheduling (and however it is cut into calls).  Against
one thread the sums are grouped differently, so the results agree to rounding only.

* Pairs: the list holds the pairs in contact at the last rebuild first (``nfirst`` of them,
  :func:`quasistatic.md.neighbours.contacts_first`), then the others; each of the two runs is
  cut into K ranges of whole blocks, and part t takes range t of both (the costly contacts
  shared evenly, and the grains a part touches are roughly its own slab of the cell-sorted
  grains).  Each range is the serial loop :func:`~quasistatic.md.forces.pair_forces` on the
  slices of the pair arrays.  Part 0 adds its forces into F, T; part t > 0 into its own
  buffer, added into F, T (and zeroed again) in the order of the parts by the next pass over
  the grains (the kick of the next step, or :func:`reduce_par` at the end of a call: three
  parallel regions a step, not four).  Contact counts and the sums of ``out`` per range,
  combined in range order.
* Grains (kick with the kinetic sums, FIRE's sums and mixing, drift with the largest
  displacement): K contiguous slices of the grains, partial sums combined in slice order
  (a maximum is exact anyway).

Scratch (:func:`buffers`): the force buffers (K − 1, N, 3) twice, counts (2K, N), the sums
per range (2K, N_ACC), blocks and indices per part, partial sums per slice.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .forces import pair_forces
from .integrate import control_rates
from .layout import (
    BLOCK,
    D_ALPHA,
    D_DT,
    D_NPOS,
    D_REBUILD,
    I_FIRE,
    I_LAW,
    N_ACC,
    N_BLOCK_ROWS,
    N_PART,
    O_EKIN,
    O_HMAX,
    O_POWER,
    O_SIGK,
    P_C1,
    P_C2,
    P_C3,
    P_FIRE_ALPHA0,
    P_FIRE_DEC,
    P_FIRE_DTMAX,
    P_FIRE_DTMIN,
    P_FIRE_FALPHA,
    P_FIRE_INC,
    P_FIRE_NMIN,
    P_MU,
    P_RMAX,
    P_SKIN,
    P_VOL,
    P_ZETA,
)


@njit(cache=True)
def buffers(n, k):
    """Scratch of the K-part kernels for N grains (allocated once per engine, zero)."""
    return (np.zeros((k - 1, n, 3)), np.zeros((k - 1, n, 3)), np.zeros((2 * k, n), np.int64),
            np.zeros((2 * k, N_ACC)), np.empty((k, N_BLOCK_ROWS * BLOCK)), np.empty((k, BLOCK), np.int64),
            np.empty((k, N_ACC)), np.zeros((k, N_PART)))


@njit(cache=True, inline="always")
def _cut(a, b, t, k):
    """Start of range t of K of [a, b), in whole blocks from a (range K ends at b)."""
    nb = (b - a + BLOCK - 1) // BLOCK
    return min(b, a + ((nb * t) // k) * BLOCK)


@njit(cache=True, inline="always")
def _slice(n, t, k):
    return (n * t) // k, (n * (t + 1)) // k


@njit(cache=True, fastmath=True, error_model="numpy", parallel=True)
def pair_forces_par(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, nfirst,
                    law, c1, c2, c3, mu, zeta, dt, update, full, F, T, cnt, out,
                    FB, TB, CB, OB, blk, idx, acc):
    """:func:`~quasistatic.md.forces.pair_forces` in K parts (module docstring).

    F, T, FB, TB must hold zeros on entry.  Leaves part 0's forces in F, T and part t's in
    FB[t − 1], TB[t − 1], the contact counts per range in CB (with ``full``): the caller
    sums them (:func:`reduce_par`, or the next kick).  ``update``, ``full`` as for the serial
    loop (``update = 0`` counts the contacts whatever ``full``).
    """
    k = blk.shape[0]
    nf = min(max(nfirst, 0), npair)
    for t in prange(k):
        for r in range(2):
            a = 0 if r == 0 else nf
            b = nf if r == 0 else npair
            p0 = _cut(a, b, t, k)
            p1 = _cut(a, b, t + 1, k) if t + 1 < k else b
            q = 2 * t + r
            Ft = F if t == 0 else FB[t - 1]
            Tt = T if t == 0 else TB[t - 1]
            # the flags as literal constants at each call (inside the parallel loop they are
            # plain integers): numba then compiles the serial loop with the unused branches
            # removed, as when run_steps calls it (with the flags as variables: 2x slower)
            if update and full:
                pair_forces(s, v, w, rad, mass, H, L, pi[p0:p1], pj[p0:p1], pk[p0:p1], ft[p0:p1], nold[p0:p1],
                            hold[p0:p1], p1 - p0, law, c1, c2, c3, mu, zeta, dt, 1, 1, Ft, Tt, CB[q], OB[q],
                            blk[t], idx[t], acc[t])
            elif update:
                pair_forces(s, v, w, rad, mass, H, L, pi[p0:p1], pj[p0:p1], pk[p0:p1], ft[p0:p1], nold[p0:p1],
                            hold[p0:p1], p1 - p0, law, c1, c2, c3, mu, zeta, dt, 1, 0, Ft, Tt, CB[q], OB[q],
                            blk[t], idx[t], acc[t])
            else:  # a static evaluation (always with the counts)
                pair_forces(s, v, w, rad, mass, H, L, pi[p0:p1], pj[p0:p1], pk[p0:p1], ft[p0:p1], nold[p0:p1],
                            hold[p0:p1], p1 - p0, law, c1, c2, c3, mu, zeta, dt, 0, 1, Ft, Tt, CB[q], OB[q],
                            blk[t], idx[t], acc[t])
    for e in range(N_ACC):
        if e == O_HMAX:
            x = 0.0
            for q in range(2 * k):
                x = max(x, OB[q, e])
        else:
            x = OB[0, e]
            for q in range(1, 2 * k):
                x += OB[q, e]
        out[e] = x


@njit(cache=True, fastmath=True, error_model="numpy", parallel=True)
def reduce_par(F, T, cnt, FB, TB, CB, full):
    """F, T += the parts' buffers, in part order (the buffers zeroed); with ``full`` the
    contact counts of the ranges into ``cnt``."""
    k = CB.shape[0] // 2
    n = F.shape[0]
    for t in prange(k):
        i0, i1 = _slice(n, t, k)
        for i in range(i0, i1):
            for u in range(k - 1):
                for a in range(3):
                    F[i, a] += FB[u, i, a]
                    T[i, a] += TB[u, i, a]
                    FB[u, i, a] = 0.0
                    TB[u, i, a] = 0.0
            if full:
                c = 0
                for q in range(2 * k):
                    c += CB[q, i]
                cnt[i] = c


@njit(cache=True, fastmath=True, error_model="numpy")
def compute_forces_par(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, nfirst,
                       law, c1, c2, c3, mu, zeta, dt, update, F, T, cnt, out, FB, TB, CB, OB, blk, idx, acc):
    """:func:`~quasistatic.md.forces.compute_forces` in K parts."""
    for i in range(s.shape[0]):
        for a in range(3):
            F[i, a] = 0.0
            T[i, a] = 0.0
    if update:
        pair_forces_par(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, nfirst, law, c1, c2, c3, mu,
                        zeta, dt, 1, 1, F, T, cnt, out, FB, TB, CB, OB, blk, idx, acc)
    else:
        pair_forces_par(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, nfirst, law, c1, c2, c3, mu,
                        zeta, dt, 0, 1, F, T, cnt, out, FB, TB, CB, OB, blk, idx, acc)
    reduce_par(F, T, cnt, FB, TB, CB, 1)


@njit(cache=True, fastmath=True, error_model="numpy", parallel=True)
def kick_par(v, w, F, T, FB, TB, mass, inertia, invm, invi, dt, out, part):
    """:func:`~quasistatic.md.integrate.kick` over K slices of the grains, the parts' force
    buffers first added into F, T as :func:`reduce_par` does (F, T and the buffers zeroed)."""
    k = part.shape[0]
    n = v.shape[0]
    for t in prange(k):
        i0, i1 = _slice(n, t, k)
        k00 = k01 = k02 = k11 = k12 = k22 = 0.0
        ek = 0.0
        for i in range(i0, i1):
            for u in range(FB.shape[0]):
                for a in range(3):
                    F[i, a] += FB[u, i, a]
                    T[i, a] += TB[u, i, a]
                    FB[u, i, a] = 0.0
                    TB[u, i, a] = 0.0
            im = dt * invm[i]
            ii = dt * invi[i]
            vx = v[i, 0] + F[i, 0] * im
            vy = v[i, 1] + F[i, 1] * im
            vz = v[i, 2] + F[i, 2] * im
            wx = w[i, 0] + T[i, 0] * ii
            wy = w[i, 1] + T[i, 1] * ii
            wz = w[i, 2] + T[i, 2] * ii
            v[i, 0] = vx
            v[i, 1] = vy
            v[i, 2] = vz
            w[i, 0] = wx
            w[i, 1] = wy
            w[i, 2] = wz
            for a in range(3):
                F[i, a] = 0.0
                T[i, a] = 0.0
            m = mass[i]
            k00 += m * vx * vx
            k01 += m * vx * vy
            k02 += m * vx * vz
            k11 += m * vy * vy
            k12 += m * vy * vz
            k22 += m * vz * vz
            ek += inertia[i] * (wx * wx + wy * wy + wz * wz)
        part[t, 0] = k00
        part[t, 1] = k01
        part[t, 2] = k02
        part[t, 3] = k11
        part[t, 4] = k12
        part[t, 5] = k22
        part[t, 6] = ek
    k00, k01, k02, k11, k12, k22, ek = part[0, 0], part[0, 1], part[0, 2], part[0, 3], part[0, 4], part[0, 5], \
        part[0, 6]
    for t in range(1, k):
        k00 += part[t, 0]
        k01 += part[t, 1]
        k02 += part[t, 2]
        k11 += part[t, 3]
        k12 += part[t, 4]
        k22 += part[t, 5]
        ek += part[t, 6]
    out[O_SIGK + 0] = k00
    out[O_SIGK + 1] = k01
    out[O_SIGK + 2] = k02
    out[O_SIGK + 3] = k01
    out[O_SIGK + 4] = k11
    out[O_SIGK + 5] = k12
    out[O_SIGK + 6] = k02
    out[O_SIGK + 7] = k12
    out[O_SIGK + 8] = k22
    out[O_EKIN] = 0.5 * (ek + k00 + k11 + k22)


@njit(cache=True, fastmath=True, error_model="numpy", parallel=True)
def drift_par(s, v, H, Hinv, sref, dt, part):
    """:func:`~quasistatic.md.integrate.drift` over K slices of the grains (the maximum is exact)."""
    k = part.shape[0]
    n = s.shape[0]
    for t in prange(k):
        i0, i1 = _slice(n, t, k)
        dmax2 = 0.0
        for i in range(i0, i1):
            for a in range(3):
                s[i, a] += (Hinv[a, 0] * v[i, 0] + Hinv[a, 1] * v[i, 1] + Hinv[a, 2] * v[i, 2]) * dt
            ex = s[i, 0] - sref[i, 0]
            ey = s[i, 1] - sref[i, 1]
            ez = s[i, 2] - sref[i, 2]
            ux = H[0, 0] * ex + H[0, 1] * ey + H[0, 2] * ez
            uy = H[1, 0] * ex + H[1, 1] * ey + H[1, 2] * ez
            uz = H[2, 0] * ex + H[2, 1] * ey + H[2, 2] * ez
            u2 = ux * ux + uy * uy + uz * uz
            if u2 > dmax2:
                dmax2 = u2
        part[t, 0] = dmax2
    dmax2 = 0.0
    for t in range(k):
        dmax2 = max(dmax2, part[t, 0])
    return dmax2


@njit(cache=True, fastmath=True, error_model="numpy", parallel=True)
def fire_sums_par(v, w, F, T, mass, inertia, invm, invi, part):
    """FIRE's F·v + T·ω, Σ m v² + I ω², Σ F²/m + T²/I over K slices of the grains."""
    k = part.shape[0]
    n = v.shape[0]
    for t in prange(k):
        i0, i1 = _slice(n, t, k)
        pw = 0.0
        vv = 0.0
        ff = 0.0
        for i in range(i0, i1):
            for a in range(3):
                pw += F[i, a] * v[i, a] + T[i, a] * w[i, a]
                vv += mass[i] * v[i, a] ** 2 + inertia[i] * w[i, a] ** 2
                ff += F[i, a] ** 2 * invm[i] + T[i, a] ** 2 * invi[i]
        part[t, 0] = pw
        part[t, 1] = vv
        part[t, 2] = ff
    pw, vv, ff = part[0, 0], part[0, 1], part[0, 2]
    for t in range(1, k):
        pw += part[t, 0]
        vv += part[t, 1]
        ff += part[t, 2]
    return pw, vv, ff


@njit(cache=True, fastmath=True, error_model="numpy", parallel=True)
def fire_mix_par(v, w, F, T, invm, invi, alpha, c, part):
    """v ← (1 − α) v + c F/m, ω likewise (element by element: as the serial loop)."""
    k = part.shape[0]
    n = v.shape[0]
    for t in prange(k):
        i0, i1 = _slice(n, t, k)
        for i in range(i0, i1):
            for a in range(3):
                v[i, a] = (1.0 - alpha) * v[i, a] + c * F[i, a] * invm[i]
                w[i, a] = (1.0 - alpha) * w[i, a] + c * T[i, a] * invi[i]


@njit(cache=True, fastmath=True, error_model="numpy")
def run_steps_par(nsteps, s, v, w, F, T, rad, mass, inertia, H, Hinv, L, sref, Fref,
                  pi, pj, pk, ft, nold, hold, npair, nfirst, cnt, par, ipar, dyn, out,
                  FB, TB, CB, OB, blk, idx, acc, part):
    """:func:`~quasistatic.md.integrate.run_steps` with the passes over grains and pairs in
    K parts (the same step, line for line; the scratch of :func:`buffers`).  Three parallel
    regions a step: the kick (which first sums the parts' forces of the last step), the
    drift, the pairs; FIRE adds three.  On return F, T hold the whole forces."""
    n = s.shape[0]
    law = ipar[I_LAW]
    skin = par[P_SKIN]
    rcut = 2.0 * par[P_RMAX] + skin
    dyn[D_REBUILD] = 0.0
    invm = np.empty(n)
    invi = np.empty(n)
    for i in range(n):
        invm[i] = 1.0 / mass[i]
        invi[i] = 1.0 / inertia[i]
    for step in range(nsteps):
        full = step == nsteps - 1
        dt = dyn[D_DT]
        if ipar[I_FIRE]:
            if step > 0:  # FIRE reads the whole forces: the parts' of the last step summed
                reduce_par(F, T, cnt, FB, TB, CB, 0)
            pw, vv, ff = fire_sums_par(v, w, F, T, mass, inertia, invm, invi, part)
            out[O_POWER] = pw
            if pw > 0.0:
                alpha = dyn[D_ALPHA]
                c = alpha * math.sqrt(vv / ff) if ff > 0.0 else 0.0
                fire_mix_par(v, w, F, T, invm, invi, alpha, c, part)
                dyn[D_NPOS] += 1.0
                if dyn[D_NPOS] > par[P_FIRE_NMIN]:
                    dyn[D_DT] = min(dyn[D_DT] * par[P_FIRE_INC], par[P_FIRE_DTMAX])
                    dyn[D_ALPHA] = alpha * par[P_FIRE_FALPHA]
            else:
                dyn[D_NPOS] = 0.0
                dyn[D_DT] = max(dyn[D_DT] * par[P_FIRE_DEC], par[P_FIRE_DTMIN])
                dyn[D_ALPHA] = par[P_FIRE_ALPHA0]
                for i in range(n):
                    for a in range(3):
                        v[i, a] = 0.0
                        w[i, a] = 0.0
            dt = dyn[D_DT]
        kick_par(v, w, F, T, FB, TB, mass, inertia, invm, invi, dt, out, part)
        control_rates(out, par, ipar, L)
        for a in range(3):
            g = 1.0 + L[a, a] * dt
            for b in range(3):
                H[a, b] *= g
            for b in range(3):
                Hinv[b, a] /= g
        par[P_VOL] = (H[0, 0] * (H[1, 1] * H[2, 2] - H[1, 2] * H[2, 1])
                      - H[0, 1] * (H[1, 0] * H[2, 2] - H[1, 2] * H[2, 0])
                      + H[0, 2] * (H[1, 0] * H[2, 1] - H[1, 1] * H[2, 0]))
        dmax2 = drift_par(s, v, H, Hinv, sref, dt, part)
        e2 = 0.0
        for a in range(3):
            for b in range(3):
                x = H[a, 0] * Fref[0, b] + H[a, 1] * Fref[1, b] + H[a, 2] * Fref[2, b]
                if a == b:
                    x -= 1.0
                e2 += x * x
        if 2.0 * math.sqrt(dmax2) + math.sqrt(e2) * rcut >= skin:
            dyn[D_REBUILD] = 1.0  # (the kick left F, T and the buffers zero)
            return step + 1
        c1, c2, c3, mu, zeta = par[P_C1], par[P_C2], par[P_C3], par[P_MU], par[P_ZETA]
        if full:
            pair_forces_par(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, nfirst, law, c1, c2, c3,
                            mu, zeta, dt, 1, 1, F, T, cnt, out, FB, TB, CB, OB, blk, idx, acc)
        else:
            pair_forces_par(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, nfirst, law, c1, c2, c3,
                            mu, zeta, dt, 1, 0, F, T, cnt, out, FB, TB, CB, OB, blk, idx, acc)
    # the forces at the new positions whole (the next kick would have summed the parts)
    if nsteps > 0:
        reduce_par(F, T, cnt, FB, TB, CB, 1)
    return nsteps
