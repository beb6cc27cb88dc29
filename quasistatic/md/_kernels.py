"""numba kernels of the MD engine: the only module of quasistatic that imports numba.

Everything here works on plain arrays and scalars; :mod:`quasistatic.md.engine` validates,
unpacks, calls and repacks.  Conventions (docs/md.md):

* grains carry fractional coordinates ``s`` (N, 3); Cartesian ``r = H s``; the cell
  matrix ``H`` (3, 3) has the cell vectors as columns.  The cell deforms with the velocity
  gradient ``L`` (diagonal here), ``H ← (I + L dt) H``, which moves every grain affinely;
  ``v`` (N, 3) is the velocity *relative to that affine field* (m/s), ``w`` the spin (rad/s).
* pair ``p`` of the (half) neighbour list joins ``pi[p]`` to the image ``pk[p]`` of
  ``pj[p]``: ``l = H (s_j + k − s_i)``; the force ``F_N n + F_T`` is exerted by i on j.
* per-pair history: ``ft`` (P, 3) the tangential spring force (by i on j), ``nold``
  (P, 3) the normal at the previous evaluation, ``hold`` (P,) the overlap there (0 when
  the pair was not in contact).
* integration: leapfrog (kick, cell update, drift, forces); the forces at step n use the
  half-step velocities, so the tangential increment ``K_T v_t dt`` is exactly the relative
  displacement of the contact points between the two positions.
* the force loop (:func:`pair_forces`) runs over blocks of pairs: gather, the contact law
  on the block without branches so that it runs in SIMD (:func:`contact_block`), scatter
  with Newton's third law; after each rebuild the pairs in contact lead the list
  (:func:`contacts_first`).  Every step runs the same loop: a run gives the same bits
  however it is cut into calls.

Laws: ``law = 0`` Hertz–Mindlin, with ``c1 = (4/3) E*``, ``c2 = 2 E*``, ``c3 = 8 G*``
(F_N = c1 a h, K_N = c2 a, K_T = c3 a, a = √(R* h)); ``law = 1`` linear with ``c1 = c2 = kn``,
``c3 = kt``.  These reproduce :class:`quasistatic.laws.HertzMindlin` and ``Linear``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# indices of the scalar output array of compute_forces / run_steps
O_SIG = 0  # 9 entries: Σ_c f ⊗ l (row-major), N·m
O_MOD = 9  # 3 entries: Σ_c K_N (n_a l_a)², affine uniaxial stiffness × V, N·m
O_BMOD = 12  # Σ_c K_N |l|²  (= 9 V B_affine), N·m
O_EEL = 13  # elastic energy of the contacts, J
O_NC = 14  # number of contacts (h > 0)
O_SUMFN = 15  # Σ elastic F_N, N
O_HMAX = 16  # max overlap, m
O_SIGK = 17  # 9 entries: Σ m v ⊗ v, kinetic part × V, J
O_EKIN = 26  # kinetic energy (translation + rotation, peculiar velocities), J
O_POWER = 27  # F·v + T·ω (FIRE), W
N_OUT = 28

# indices of the float parameter array of run_steps
P_DT, P_C1, P_C2, P_C3, P_MU, P_ZETA, P_SKIN, P_RMAX = 0, 1, 2, 3, 4, 5, 6, 7
P_TAU, P_RATECAP, P_VOL = 8, 9, 10  # controller: response time (s), |L_aa| cap (1/s)
P_TARGET = 11  # 3 entries: target stresses (Pa, compression positive)
P_RATE = 14  # 3 entries: prescribed L_aa (1/s) on axes not stress-controlled
P_FIRE = 17  # FIRE: dt_max, dt_min, f_inc, f_dec, alpha0, f_alpha, n_min  (7 entries)
P_TAUC = 24  # response time floor, in sound-crossing times of the cell
P_MTOT = 25  # total mass of the grains, kg
N_PAR = 26
# integer parameter array
I_LAW, I_ISO, I_FIRE = 0, 1, 2
I_AXIS = 3  # 3 entries: 1 = stress-controlled axis, 0 = prescribed rate
N_IPAR = 6


#: law codes: 0 Hertz–Mindlin, 1 linear, 2 Hertz–Mindlin without the rescaling of the
#: tangential spring on unloading (an experiment on the incremental law, docs/triaxial.md),
#: 3 Hertz–Mindlin with the contacts' relative velocity taken without its affine part L l
#: (an experiment: what a code that deforms the cell by remapping positions computes)
LAW_HERTZ, LAW_LINEAR, LAW_HERTZ_NO_RESCALE, LAW_HERTZ_NO_AFFINE = 0, 1, 2, 3


@njit(cache=True, fastmath=True, error_model="numpy")
def law_eval(law, c1, c2, c3, h, rs):
    """(F_N, K_N, K_T) of one contact of overlap h (m) and reduced radius rs (m)."""
    if law != 1:
        a = math.sqrt(rs * h)
        return c1 * a * h, c2 * a, c3 * a
    return c1 * h, c1, c3


# ------------------------------------------------------------------------ neighbour list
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


# ------------------------------------------------------------------------ forces
# The force loop works on blocks of BLOCK pairs in three stages: (1) gather — for each
# pair, the branch vector and the distance test; the contacts' inputs are copied into the
# columns of a scratch block (struct of arrays); (2) the contact law on the block, a loop
# without branches (selects only) that the compiler turns into SIMD instructions (4
# doubles at a time: square roots and divisions included); (3) scatter — forces and
# torques added to both grains (Newton's third law), the springs stored.  The block (39 ×
# BLOCK doubles, 20 kB) stays in the L1 cache.  docs/md.md, *Performance*.
BLOCK = 64
(B_LX, B_LY, B_LZ, B_D2, B_RI, B_RJ, B_MI, B_MJ, B_DVX, B_DVY, B_DVZ, B_WIX, B_WIY, B_WIZ, B_WJX, B_WJY, B_WJZ,
 B_TX, B_TY, B_TZ, B_QX, B_QY, B_QZ, B_HP,  # inputs; outputs:
 B_FX, B_FY, B_FZ, B_CX, B_CY, B_CZ, B_LI, B_LJ, B_NX, B_NY, B_NZ, B_H) = range(36)
N_BLOCK_ROWS = 36
N_ACC = 17  # the sums of out[O_SIG … O_HMAX]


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
    hertz = law != 1
    rescale = law == 0 or law == 3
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
    acc[0] += s00
    acc[4] += s11
    acc[8] += s22
    acc[9] += m0
    acc[10] += m1
    acc[11] += m2
    acc[12] += bm
    acc[1] += s01
    acc[2] += s02
    acc[3] += s10
    acc[5] += s12
    acc[6] += s20
    acc[7] += s21
    acc[O_EEL] += eel
    acc[O_NC] += m
    acc[O_SUMFN] += sfn


@njit(cache=True, fastmath=True, error_model="numpy")
def pair_forces(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair,
                law, c1, c2, c3, mu, zeta, dt, update, full, F, T, cnt, out, blk, idx, acc):
    """Add the contact forces and torques of all pairs to F, T (N, 3); sums into ``out``.

    The hot loop of the engine (see the comment above BLOCK).  ``update`` as in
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
    if law == 3:  # LAW_HERTZ_NO_AFFINE: the relative velocity without L l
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
    for k in range(N_ACC):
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
    receives the contact counts; ``out`` the sums listed at the top of the module
    (entries O_SIG … O_HMAX are reset here).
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


@njit(cache=True, fastmath=True, error_model="numpy")
def kinetic(v, w, mass, inertia, out):
    """Kinetic stress × V (Σ m v⊗v) and kinetic energy into ``out``."""
    k00 = k01 = k02 = k11 = k12 = k22 = 0.0
    ek = 0.0
    for i in range(v.shape[0]):
        m = mass[i]
        vx = v[i, 0]
        vy = v[i, 1]
        vz = v[i, 2]
        k00 += m * vx * vx
        k01 += m * vx * vy
        k02 += m * vx * vz
        k11 += m * vy * vy
        k12 += m * vy * vz
        k22 += m * vz * vz
        ek += inertia[i] * (w[i, 0] ** 2 + w[i, 1] ** 2 + w[i, 2] ** 2)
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


@njit(cache=True, fastmath=True, error_model="numpy")
def control_rates(out, par, ipar, L):
    """Diagonal velocity gradient L (1/s) of the cell from the current stress.

    Stress-controlled axis a: L_aa = (σ_aa − σ*_a) / (M_a τ), M_a the affine stiffness
    estimate (Pa), τ the response time; isotropic mode: the same L for the three axes from
    P and the affine bulk modulus, L = (P − P*) / (3 B τ).  τ = max(τ_set, c T), T =
    V^{1/3} √(ρ/M) the time sound takes to cross the cell at the affine modulus, so the
    loop is never faster than the packing can respond (stable: gain × delay ≤ 1/c).
    |L_aa| ≤ rate cap, which is also the rate when no contact carries load (M = 0).
    Other axes: prescribed L_aa.
    """
    vol = par[P_VOL]
    cap = par[P_RATECAP]
    side = vol ** (1.0 / 3.0)
    rho = par[P_MTOT] / vol
    for a in range(3):
        for b in range(3):
            L[a, b] = 0.0
    if ipar[I_ISO]:
        p = 0.0
        for a in range(3):
            p += (out[O_SIG + 4 * a] + out[O_SIGK + 4 * a]) / (3.0 * vol)
        bmod = out[O_BMOD] / (9.0 * vol)
        err = p - par[P_TARGET]
        if bmod > 0.0:
            tau = max(par[P_TAU], par[P_TAUC] * side * math.sqrt(rho / bmod))
            r = err / (3.0 * bmod * tau)
        else:
            r = -cap if err < 0.0 else cap
        r = max(-cap, min(cap, r))
        for a in range(3):
            L[a, a] = r
        return
    for a in range(3):
        if ipar[I_AXIS + a]:
            sig = (out[O_SIG + 4 * a] + out[O_SIGK + 4 * a]) / vol
            mod = out[O_MOD + a] / vol
            err = sig - par[P_TARGET + a]
            if mod > 0.0:
                tau = max(par[P_TAU], par[P_TAUC] * side * math.sqrt(rho / mod))
                r = err / (mod * tau)
            else:
                r = -cap if err < 0.0 else cap
            L[a, a] = max(-cap, min(cap, r))
        else:
            L[a, a] = par[P_RATE + a]


@njit(cache=True, fastmath=True, error_model="numpy")
def kick(v, w, F, T, mass, inertia, invm, invi, dt, out):
    """v += F dt/m, ω += T dt/I; the kinetic sums of the new velocities into ``out``; F, T
    zeroed for the pair loop (one pass over the grains)."""
    n = v.shape[0]
    k00 = k01 = k02 = k11 = k12 = k22 = 0.0
    ek = 0.0
    for i in range(n):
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


@njit(cache=True, fastmath=True, error_model="numpy")
def drift(s, v, H, Hinv, sref, dt):
    """s += H⁻¹ v dt; returns the largest squared displacement |H (s − s_ref)|² (m²)."""
    dmax2 = 0.0
    for i in range(s.shape[0]):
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
    return dmax2


@njit(cache=True, fastmath=True, error_model="numpy")
def run_steps(nsteps, s, v, w, F, T, rad, mass, inertia, H, Hinv, L, sref, Fref,
              pi, pj, pk, ft, nold, hold, npair, cnt, par, ipar, fire, out):
    """Advance up to ``nsteps`` leapfrog steps; stop early when the neighbour list expires.

    On entry F, T are the forces at the current positions and ``out`` holds their sums.
    ``Fref`` (3, 3) = H_ref⁻¹ of the cell at the last rebuild; ``sref`` the positions then.
    ``fire`` (4,): [dt, alpha, n_positive, active]; with ``ipar[I_FIRE]`` the FIRE rules
    (mass-weighted mixing, quench on negative power, dt adaptation) act on the velocities.
    Returns the number of steps done (a step ends with forces at its new positions, and
    ``out`` complete after the last one) and sets ``fire[3] = 1`` when a rebuild is needed
    before the next step (F, T are then stale: the caller recomputes them).

    A step makes two passes over the grains (kick with the kinetic sums and the zeroing
    of F, T; drift with the largest displacement) and one over the pairs.
    """
    n = s.shape[0]
    law = ipar[I_LAW]
    skin = par[P_SKIN]
    rcut = 2.0 * par[P_RMAX] + skin
    fire[3] = 0.0
    invm = np.empty(n)
    invi = np.empty(n)
    blk, idx, acc = scratch()
    for i in range(n):
        invm[i] = 1.0 / mass[i]
        invi[i] = 1.0 / inertia[i]
    for step in range(nsteps):
        full = step == nsteps - 1
        dt = fire[0]
        if ipar[I_FIRE]:
            pw = 0.0
            vv = 0.0
            ff = 0.0
            for i in range(n):
                for a in range(3):
                    pw += F[i, a] * v[i, a] + T[i, a] * w[i, a]
                    vv += mass[i] * v[i, a] ** 2 + inertia[i] * w[i, a] ** 2
                    ff += F[i, a] ** 2 * invm[i] + T[i, a] ** 2 * invi[i]
            out[O_POWER] = pw
            if pw > 0.0:
                alpha = fire[1]
                c = alpha * math.sqrt(vv / ff) if ff > 0.0 else 0.0
                for i in range(n):
                    for a in range(3):
                        v[i, a] = (1.0 - alpha) * v[i, a] + c * F[i, a] * invm[i]
                        w[i, a] = (1.0 - alpha) * w[i, a] + c * T[i, a] * invi[i]
                fire[2] += 1.0
                if fire[2] > par[P_FIRE + 6]:
                    fire[0] = min(fire[0] * par[P_FIRE + 2], par[P_FIRE + 0])
                    fire[1] = alpha * par[P_FIRE + 5]
            else:
                fire[2] = 0.0
                fire[0] = max(fire[0] * par[P_FIRE + 3], par[P_FIRE + 1])
                fire[1] = par[P_FIRE + 4]
                for i in range(n):
                    for a in range(3):
                        v[i, a] = 0.0
                        w[i, a] = 0.0
            dt = fire[0]
        kick(v, w, F, T, mass, inertia, invm, invi, dt, out)
        # cell: H ← (I + L dt) H, L diagonal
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
        # drift (fractional), and the largest displacement since the last rebuild
        dmax2 = drift(s, v, H, Hinv, sref, dt)
        # affine part: ‖H H_ref⁻¹ − I‖_F bounds the stretch of any pair
        e2 = 0.0
        for a in range(3):
            for b in range(3):
                x = H[a, 0] * Fref[0, b] + H[a, 1] * Fref[1, b] + H[a, 2] * Fref[2, b]
                if a == b:
                    x -= 1.0
                e2 += x * x
        if 2.0 * math.sqrt(dmax2) + math.sqrt(e2) * rcut >= skin:
            fire[3] = 1.0  # forces at these positions need a fresh list
            return step + 1
        c1, c2, c3, mu, zeta = par[P_C1], par[P_C2], par[P_C3], par[P_MU], par[P_ZETA]
        if full:
            pair_forces(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, law, c1, c2, c3, mu, zeta,
                        dt, 1, 1, F, T, cnt, out, blk, idx, acc)
        else:
            pair_forces(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, law, c1, c2, c3, mu, zeta,
                        dt, 1, 0, F, T, cnt, out, blk, idx, acc)
    return nsteps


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
