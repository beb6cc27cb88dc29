"""numba kernels of the contact forces: the contact law and the loop over the pairs.

Arrays, law codes and the scratch block: :mod:`quasistatic.md.layout`.  The laws reproduce
:class:`quasistatic.laws.HertzMindlin` and ``Linear`` (constants c1, c2, c3 as in
:data:`~quasistatic.md.layout.LAW_HERTZ`).

The force loop (:func:`pair_forces`) works on blocks of BLOCK pairs in three stages: (1)
gather — for each pair, the branch vector and the distance test; the contacts' inputs are
copied into the columns of a scratch block (struct of arrays); (2) the contact law on the
block (:func:`contact_block`), a loop without branches (selects only) that the compiler turns
into SIMD instructions (4 doubles at a time: square roots and divisions included); (3)
scatter — forces and torques added to both grains (Newton's third law), the springs stored.
The block (N_BLOCK_ROWS × BLOCK doubles, 18 kB) stays in the L1 cache.  After each rebuild
the pairs in contact lead the list (:func:`quasistatic.md.neighbours.contacts_first`).  Every
step runs the same loop: a run gives the same bits however it is cut into calls.
docs/md.md, *Performance*.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .layout import (
    B_CX,
    B_CY,
    B_CZ,
    B_D2,
    B_DVX,
    B_DVY,
    B_DVZ,
    B_FX,
    B_FY,
    B_FZ,
    B_H,
    B_HP,
    B_LI,
    B_LJ,
    B_LX,
    B_LY,
    B_LZ,
    B_MI,
    B_MJ,
    B_NX,
    B_NY,
    B_NZ,
    B_QX,
    B_QY,
    B_QZ,
    B_RI,
    B_RJ,
    B_TX,
    B_TY,
    B_TZ,
    B_WIX,
    B_WIY,
    B_WIZ,
    B_WJX,
    B_WJY,
    B_WJZ,
    BLOCK,
    LAW_HERTZ,
    LAW_HERTZ_NO_AFFINE,
    LAW_LINEAR,
    N_ACC,
    N_BLOCK_ROWS,
    O_BMOD,
    O_EEL,
    O_HMAX,
    O_MOD,
    O_NC,
    O_SIG,
    O_SUMFN,
)


@njit(cache=True, fastmath=True, error_model="numpy")
def law_eval(law, c1, c2, c3, h, rs):
    """(F_N, K_N, K_T) of one contact of overlap h (m) and reduced radius rs (m)."""
    if law != LAW_LINEAR:
        a = math.sqrt(rs * h)
        return c1 * a * h, c2 * a, c3 * a
    return c1 * h, c1, c3


@njit(cache=True, fastmath=True, error_model="numpy")
def is_diagonal(H, L):
    """True when the cell H and its velocity gradient L (3, 3) are both diagonal."""
    for a in range(3):
        for b in range(3):
            if a != b and (H[a, b] != 0.0 or L[a, b] != 0.0):
                return False
    return True


@njit(cache=True, fastmath=True, error_model="numpy")
def contact_block(blk, m, law, c1, c2, c3, mu, zz, dt, update, acc):
    """The contact law for the ``m`` contacts gathered in ``blk`` (stage 2 of the force loop).

    Inputs per column: branch vector l, |l|², radii, masses, v_j − v_i + L l, ω_i, ω_j,
    the stored spring F_T, normal n_old and overlap h_old.  Outputs: the force by i on j,
    n × F_T, the lever arms ℓ_i, ℓ_j, the normal and overlap (and, with ``update``, the new
    spring in the F_T rows).  Adds the sums of ``out`` (entries O_SIG … O_HMAX) to ``acc``.
    Branch-free (selects only) so that it vectorises; ``update`` is a constant.
    """
    hertz = law != LAW_LINEAR
    rescale = law == LAW_HERTZ or law == LAW_HERTZ_NO_AFFINE
    s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
    m0 = m1 = m2 = bm = eel = sfn = 0.0
    for c in range(m):
        lx = blk[B_LX * BLOCK + c]
        ly = blk[B_LY * BLOCK + c]
        lz = blk[B_LZ * BLOCK + c]
        d2 = blk[B_D2 * BLOCK + c]
        ri = blk[B_RI * BLOCK + c]
        rj = blk[B_RJ * BLOCK + c]
        mi = blk[B_MI * BLOCK + c]
        mj = blk[B_MJ * BLOCK + c]
        wix = blk[B_WIX * BLOCK + c]
        wiy = blk[B_WIY * BLOCK + c]
        wiz = blk[B_WIZ * BLOCK + c]
        wjx = blk[B_WJX * BLOCK + c]
        wjy = blk[B_WJY * BLOCK + c]
        wjz = blk[B_WJZ * BLOCK + c]
        tx = blk[B_TX * BLOCK + c]
        ty = blk[B_TY * BLOCK + c]
        tz = blk[B_TZ * BLOCK + c]
        rsum = ri + rj
        d = math.sqrt(d2)
        h = rsum - d
        msum = mi + mj
        # one division for three reciprocals: 1/d, 1/(R_i + R_j), 1/(m_i + m_j)
        x = 1.0 / (d * rsum * msum)
        inv = rsum * msum * x
        nx = lx * inv
        ny = ly * inv
        nz = lz * inv
        rs = ri * rj * (d * msum * x)
        fne, kn, kt = law_eval(law, c1, c2, c3, h, rs)
        li = ri - 0.5 * h
        lj = rj - 0.5 * h
        # relative velocity of the contact point on j with respect to that on i
        ox = li * wix + lj * wjx
        oy = li * wiy + lj * wjy
        oz = li * wiz + lj * wjz
        # the rotation term uses the mid-step normal (n_old + n)/2: the increment is then
        # second-order accurate and a rigid rotation gives δ = O(θ³) per step, not O(θ²)
        if update:
            qx = blk[B_QX * BLOCK + c]
            qy = blk[B_QY * BLOCK + c]
            qz = blk[B_QZ * BLOCK + c]
            hp = blk[B_HP * BLOCK + c]
            live = hp > 0.0
            mx = 0.5 * (qx + nx) if live else nx
            my = 0.5 * (qy + ny) if live else ny
            mz = 0.5 * (qz + nz) if live else nz
        else:
            mx = nx
            my = ny
            mz = nz
        vx = blk[B_DVX * BLOCK + c] - (oy * mz - oz * my)
        vy = blk[B_DVY * BLOCK + c] - (oz * mx - ox * mz)
        vz = blk[B_DVZ * BLOCK + c] - (ox * my - oy * mx)
        vn = vx * nx + vy * ny + vz * nz  # = −dh/dt
        fn = fne - zz * math.sqrt(mi * mj * (d * rsum * x) * kn) * vn  # zz = 2ζ (0: exactly fne)
        if update:
            # transport with the contact frame: the rotation taking n_old to n (Rodrigues,
            # exact: t' = c t + k × t + k (k·t)/(1 + c), k = n_old × n, c = n_old·n), then
            # the pair's mean spin about n, ½((ω_i + ω_j)·n) dt; i.e. Ω = n × dn +
            # ½((ω_i + ω_j)·n) n dt to first order.  Computed as (1 + c) t' (no division):
            # the length is restored below anyway
            t0 = tx * tx + ty * ty + tz * tz  # |F_T|², kept by the transport
            kx = qy * nz - qz * ny
            ky = qz * nx - qx * nz
            kz = qx * ny - qy * nx
            cc = qx * nx + qy * ny + qz * nz
            c1p = 1.0 + cc
            kdt_ = kx * tx + ky * ty + kz * tz
            rx = c1p * (cc * tx + (ky * tz - kz * ty)) + kx * kdt_
            ry = c1p * (cc * ty + (kz * tx - kx * tz)) + ky * kdt_
            rz = c1p * (cc * tz + (kx * ty - ky * tx)) + kz * kdt_
            sp = 0.5 * dt * ((wix + wjx) * nx + (wiy + wjy) * ny + (wiz + wjz) * nz)
            ux = rx + sp * (ny * rz - nz * ry)
            uy = ry + sp * (nz * rx - nx * rz)
            uz = rz + sp * (nx * ry - ny * rx)
            # re-project on the tangent plane (round-off) and keep |F_T| (a rigid rotation)
            # times, on unloading, K_T(h)/K_T(h_old) = √(h/h_old): unloading creates no
            # energy.  A new contact (h_old = 0) starts from zero.
            tn = ux * nx + uy * ny + uz * nz
            rx = ux - tn * nx
            ry = uy - tn * ny
            rz = uz - tn * nz
            t1 = rx * rx + ry * ry + rz * rz
            hh = min(h, hp) if rescale else hp
            ok = live and t0 > 0.0 and t1 > 0.0
            sc = math.sqrt((t0 * hh if ok else 0.0) / (t1 * hp if ok else 1.0))
            # dF_T = −K_T δ_T: the force by i on j opposes the sliding of j relative to i
            kdt = kt * dt
            tx = rx * sc - kdt * (vx - vn * nx)
            ty = ry * sc - kdt * (vy - vn * ny)
            tz = rz * sc - kdt * (vz - vn * nz)
            # Coulomb, compared squared; the scale is exactly 1 for a sticking contact
            tm = tx * tx + ty * ty + tz * tz
            lim = mu * fne
            slide = tm > lim * lim
            sc = lim / math.sqrt(tm if slide else 1.0) if slide else 1.0
            tx *= sc
            ty *= sc
            tz *= sc
            blk[B_TX * BLOCK + c] = tx
            blk[B_TY * BLOCK + c] = ty
            blk[B_TZ * BLOCK + c] = tz
        fx = fn * nx + tx
        fy = fn * ny + ty
        fz = fn * nz + tz
        blk[B_FX * BLOCK + c] = fx
        blk[B_FY * BLOCK + c] = fy
        blk[B_FZ * BLOCK + c] = fz
        blk[B_CX * BLOCK + c] = ny * tz - nz * ty
        blk[B_CY * BLOCK + c] = nz * tx - nx * tz
        blk[B_CZ * BLOCK + c] = nx * ty - ny * tx
        blk[B_LI * BLOCK + c] = li
        blk[B_LJ * BLOCK + c] = lj
        blk[B_NX * BLOCK + c] = nx
        blk[B_NY * BLOCK + c] = ny
        blk[B_NZ * BLOCK + c] = nz
        blk[B_H * BLOCK + c] = h
        # stress (elastic + viscous force, the force actually carried), the affine stiffness
        # sums the controller reads, energy, Σ F_N (the largest overlap is taken in stage 3:
        # a max reduction would keep this loop from vectorising).  All computed at every
        # step (a few SIMD flops): the loop is then the same code whatever is asked of it,
        # so a run gives the same bits however it is cut into calls
        s00 += fx * lx
        s11 += fy * ly
        s22 += fz * lz
        m0 += kn * (nx * lx) ** 2
        m1 += kn * (ny * ly) ** 2
        m2 += kn * (nz * lz) ** 2
        bm += kn * d2
        s01 += fx * ly
        s02 += fx * lz
        s10 += fy * lx
        s12 += fy * lz
        s20 += fz * lx
        s21 += fz * ly
        # normal (2/5 F_N h Hertz, 1/2 F_N h linear) plus tangential |F_T|²/(2 K_T)
        hk = 0.5 / (kt if kt > 0.0 else 1.0) if kt > 0.0 else 0.0
        eel += (0.4 if hertz else 0.5) * fne * h + hk * (tx * tx + ty * ty + tz * tz)
        sfn += fne
    acc[O_SIG + 0] += s00
    acc[O_SIG + 4] += s11
    acc[O_SIG + 8] += s22
    acc[O_MOD + 0] += m0
    acc[O_MOD + 1] += m1
    acc[O_MOD + 2] += m2
    acc[O_BMOD] += bm
    acc[O_SIG + 1] += s01
    acc[O_SIG + 2] += s02
    acc[O_SIG + 3] += s10
    acc[O_SIG + 5] += s12
    acc[O_SIG + 6] += s20
    acc[O_SIG + 7] += s21
    acc[O_EEL] += eel
    acc[O_NC] += m
    acc[O_SUMFN] += sfn


@njit(cache=True, fastmath=True, error_model="numpy")
def pair_forces(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair,
                law, c1, c2, c3, mu, zeta, dt, update, full, F, T, cnt, out, blk, idx, acc):
    """Add the contact forces and torques of all pairs to F, T (N, 3); sums into ``out``.

    The hot loop of the engine (the module docstring).  ``update`` as in
    :func:`compute_forces`; ``full = 1`` also counts the contacts of each grain into
    ``cnt`` (zeroed here), which only the last step of a call needs.  Callers pass both
    flags as constants, so that numba compiles one loop per combination with the unused
    branches removed.
    Scratch (:func:`scratch`): ``blk`` (N_BLOCK_ROWS × BLOCK,), ``idx`` (BLOCK,) int, ``acc`` (N_ACC,).
    """
    # the cell and its velocity gradient are diagonal in every protocol: their zero entries
    # are then skipped (multiplying by an exact zero adds nothing: same result, fewer flops)
    diag = is_diagonal(H, L)
    h00, h01, h02 = H[0, 0], H[0, 1], H[0, 2]
    h10, h11, h12 = H[1, 0], H[1, 1], H[1, 2]
    h20, h21, h22 = H[2, 0], H[2, 1], H[2, 2]
    g00, g01, g02 = L[0, 0], L[0, 1], L[0, 2]
    g10, g11, g12 = L[1, 0], L[1, 1], L[1, 2]
    g20, g21, g22 = L[2, 0], L[2, 1], L[2, 2]
    if law == LAW_HERTZ_NO_AFFINE:  # the relative velocity without L l
        g00 = g01 = g02 = g10 = g11 = g12 = g20 = g21 = g22 = 0.0
    if full:
        for i in range(cnt.shape[0]):
            cnt[i] = 0
    zz = 2.0 * zeta
    for k in range(acc.shape[0]):
        acc[k] = 0.0
    for p0 in range(0, npair, BLOCK):
        # stage 1: gather the contacts of this block
        m = 0
        for p in range(p0, min(p0 + BLOCK, npair)):
            # unsigned indices: numba then drops its negative-index wraparound arithmetic
            i = np.uint64(pi[p])
            j = np.uint64(pj[p])
            dx = s[j, 0] - s[i, 0] + pk[p, 0]
            dy = s[j, 1] - s[i, 1] + pk[p, 1]
            dz = s[j, 2] - s[i, 2] + pk[p, 2]
            if diag:
                lx = h00 * dx
                ly = h11 * dy
                lz = h22 * dz
            else:
                lx = h00 * dx + h01 * dy + h02 * dz
                ly = h10 * dx + h11 * dy + h12 * dz
                lz = h20 * dx + h21 * dy + h22 * dz
            d2 = lx * lx + ly * ly + lz * lz
            ri = rad[i]
            rj = rad[j]
            rsum = ri + rj
            if d2 >= rsum * rsum:  # not touching (contacts come first in the list: predictable)
                if update:
                    hold[p] = 0.0  # contact lost: the spring is forgotten
                    ft[p, 0] = 0.0
                    ft[p, 1] = 0.0
                    ft[p, 2] = 0.0
                continue
            if diag:
                ax = g00 * lx
                ay = g11 * ly
                az = g22 * lz
            else:
                ax = g00 * lx + g01 * ly + g02 * lz
                ay = g10 * lx + g11 * ly + g12 * lz
                az = g20 * lx + g21 * ly + g22 * lz
            idx[m] = p
            blk[B_LX * BLOCK + m] = lx
            blk[B_LY * BLOCK + m] = ly
            blk[B_LZ * BLOCK + m] = lz
            blk[B_D2 * BLOCK + m] = d2
            blk[B_RI * BLOCK + m] = ri
            blk[B_RJ * BLOCK + m] = rj
            blk[B_MI * BLOCK + m] = mass[i]
            blk[B_MJ * BLOCK + m] = mass[j]
            blk[B_DVX * BLOCK + m] = ax + v[j, 0] - v[i, 0]
            blk[B_DVY * BLOCK + m] = ay + v[j, 1] - v[i, 1]
            blk[B_DVZ * BLOCK + m] = az + v[j, 2] - v[i, 2]
            blk[B_WIX * BLOCK + m] = w[i, 0]
            blk[B_WIY * BLOCK + m] = w[i, 1]
            blk[B_WIZ * BLOCK + m] = w[i, 2]
            blk[B_WJX * BLOCK + m] = w[j, 0]
            blk[B_WJY * BLOCK + m] = w[j, 1]
            blk[B_WJZ * BLOCK + m] = w[j, 2]
            blk[B_TX * BLOCK + m] = ft[p, 0]
            blk[B_TY * BLOCK + m] = ft[p, 1]
            blk[B_TZ * BLOCK + m] = ft[p, 2]
            if update:
                blk[B_QX * BLOCK + m] = nold[p, 0]
                blk[B_QY * BLOCK + m] = nold[p, 1]
                blk[B_QZ * BLOCK + m] = nold[p, 2]
                blk[B_HP * BLOCK + m] = hold[p]
            m += 1
        # stage 2: the contact law, vectorised
        contact_block(blk, m, law, c1, c2, c3, mu, zz, dt, update, acc)
        # stage 3: scatter (Newton's third law) and store the springs
        hmax = acc[O_HMAX]
        for c in range(m):
            p = idx[c]
            i = np.uint64(pi[p])
            j = np.uint64(pj[p])
            fx = blk[B_FX * BLOCK + c]
            fy = blk[B_FY * BLOCK + c]
            fz = blk[B_FZ * BLOCK + c]
            F[j, 0] += fx
            F[j, 1] += fy
            F[j, 2] += fz
            F[i, 0] -= fx
            F[i, 1] -= fy
            F[i, 2] -= fz
            cx = blk[B_CX * BLOCK + c]
            cy = blk[B_CY * BLOCK + c]
            cz = blk[B_CZ * BLOCK + c]
            li = blk[B_LI * BLOCK + c]
            lj = blk[B_LJ * BLOCK + c]
            T[i, 0] -= li * cx
            T[i, 1] -= li * cy
            T[i, 2] -= li * cz
            T[j, 0] -= lj * cx
            T[j, 1] -= lj * cy
            T[j, 2] -= lj * cz
            if update:
                ft[p, 0] = blk[B_TX * BLOCK + c]
                ft[p, 1] = blk[B_TY * BLOCK + c]
                ft[p, 2] = blk[B_TZ * BLOCK + c]
                nold[p, 0] = blk[B_NX * BLOCK + c]
                nold[p, 1] = blk[B_NY * BLOCK + c]
                nold[p, 2] = blk[B_NZ * BLOCK + c]
                hold[p] = blk[B_H * BLOCK + c]
            if full:
                cnt[i] += 1
                cnt[j] += 1
            h = blk[B_H * BLOCK + c]
            hmax = h if h > hmax else hmax
        acc[O_HMAX] = hmax
    for k in range(N_ACC):  # acc holds out[:N_ACC]
        out[k] = acc[k]


@njit(cache=True)
def scratch():
    """Scratch arrays of :func:`pair_forces` (allocated once per call of a stepping loop)."""
    return np.empty(N_BLOCK_ROWS * BLOCK), np.empty(BLOCK, np.int64), np.empty(N_ACC)


@njit(cache=True, fastmath=True, error_model="numpy")
def compute_forces(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair,
                   law, c1, c2, c3, mu, zeta, dt, update, F, T, cnt, out):
    """Contact forces F (N, 3) N and torques T (N, 3) N·m on all grains.

    ``update = 1``: advance the tangential springs by the relative displacement of the
    contact points during ``dt`` (transport with the contact frame, rescaling on unloading,
    Coulomb projection with the elastic F_N) and store the new frame; ``update = 0``: a
    static evaluation with the stored springs (no damping if zeta = 0).  ``cnt`` (N,)
    receives the contact counts; ``out`` the sums O_SIG … O_HMAX of :mod:`~quasistatic.md.layout`
    (reset here).
    """
    for i in range(s.shape[0]):
        for a in range(3):
            F[i, a] = 0.0
            T[i, a] = 0.0
    blk, idx, acc = scratch()
    # the flags are literal constants at each call: numba compiles one loop for each
    if update:
        pair_forces(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, law, c1, c2, c3, mu, zeta, dt,
                    1, 1, F, T, cnt, out, blk, idx, acc)
    else:
        pair_forces(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, law, c1, c2, c3, mu, zeta, dt,
                    0, 1, F, T, cnt, out, blk, idx, acc)
