"""numba kernels of the time stepping: the leapfrog loop with FIRE, the stress controller
of the cell, and the kinetic sums.

Arrays and the packed parameters: :mod:`quasistatic.md.layout`.  Integration: leapfrog
(kick, cell update, drift, forces); the forces at step n use the half-step velocities, so
the tangential increment ``K_T v_t dt`` is exactly the relative displacement of the contact
points between the two positions (docs/md.md, *Integration*).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .forces import pair_forces, scratch
from .layout import (
    D_ALPHA,
    D_DT,
    D_NPOS,
    D_REBUILD,
    I_AXIS,
    I_FIRE,
    I_ISO,
    I_LAW,
    O_BMOD,
    O_EKIN,
    O_MOD,
    O_POWER,
    O_SIG,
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
    P_MTOT,
    P_MU,
    P_RATE,
    P_RATECAP,
    P_RMAX,
    P_SKIN,
    P_TARGET,
    P_TAU,
    P_TAUC,
    P_VOL,
    P_ZETA,
)


@njit(cache=True, inline="always")
def _store_kinetic(sums, out):
    """The kinetic sums (Σ m v⊗v: xx, xy, xz, yy, yz, zz; Σ I ω²) into ``out``: the kinetic
    stress × V (symmetric, row-major) and the kinetic energy."""
    k00, k01, k02, k11, k12, k22, ek = sums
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
    _store_kinetic((k00, k01, k02, k11, k12, k22, ek), out)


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
    """v += F dt/m, ω += T dt/I; the kinetic sums of the new velocities into ``out`` (as
    :func:`kinetic`); F, T zeroed for the pair loop (one pass over the grains)."""
    # the sums are written out as in kinetic, not passed through a tuple-valued helper:
    # inside run_steps that form rounds Σ I ω² differently in the last bit (fastmath)
    k00 = k01 = k02 = k11 = k12 = k22 = 0.0
    ek = 0.0
    for i in range(v.shape[0]):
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
    _store_kinetic((k00, k01, k02, k11, k12, k22, ek), out)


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
              pi, pj, pk, ft, nold, hold, npair, cnt, par, ipar, dyn, out):
    """Advance up to ``nsteps`` leapfrog steps; stop early when the neighbour list expires.

    On entry F, T are the forces at the current positions and ``out`` holds their sums.
    ``Fref`` (3, 3) = H_ref⁻¹ of the cell at the last rebuild; ``sref`` the positions then.
    ``dyn`` (N_DYN,): the step and the FIRE variables (layout D_*); with ``ipar[I_FIRE]``
    the FIRE rules (mass-weighted mixing, quench on negative power, dt adaptation) act on
    the velocities.  Returns the number of steps done (a step ends with forces at its new
    positions, and ``out`` complete after the last one) and sets ``dyn[D_REBUILD] = 1`` when
    a rebuild is needed before the next step (F, T are then stale: the caller recomputes them).

    A step makes two passes over the grains (kick with the kinetic sums and the zeroing
    of F, T; drift with the largest displacement) and one over the pairs.
    """
    n = s.shape[0]
    law = ipar[I_LAW]
    skin = par[P_SKIN]
    rcut = 2.0 * par[P_RMAX] + skin
    dyn[D_REBUILD] = 0.0
    invm = np.empty(n)
    invi = np.empty(n)
    blk, idx, acc = scratch()
    for i in range(n):
        invm[i] = 1.0 / mass[i]
        invi[i] = 1.0 / inertia[i]
    for step in range(nsteps):
        full = step == nsteps - 1
        dt = dyn[D_DT]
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
                alpha = dyn[D_ALPHA]
                c = alpha * math.sqrt(vv / ff) if ff > 0.0 else 0.0
                for i in range(n):
                    for a in range(3):
                        v[i, a] = (1.0 - alpha) * v[i, a] + c * F[i, a] * invm[i]
                        w[i, a] = (1.0 - alpha) * w[i, a] + c * T[i, a] * invi[i]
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
            dyn[D_REBUILD] = 1.0  # forces at these positions need a fresh list
            return step + 1
        c1, c2, c3, mu, zeta = par[P_C1], par[P_C2], par[P_C3], par[P_MU], par[P_ZETA]
        if full:
            pair_forces(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, law, c1, c2, c3, mu, zeta,
                        dt, 1, 1, F, T, cnt, out, blk, idx, acc)
        else:
            pair_forces(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, law, c1, c2, c3, mu, zeta,
                        dt, 1, 0, F, T, cnt, out, blk, idx, acc)
    return nsteps
