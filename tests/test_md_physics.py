"""Physics of the MD engine: laws, collisions, tangential springs (small systems, fast)."""

import math

import numpy as np
import pytest

from quasistatic import Box, HertzMindlin, Linear
from quasistatic.errors import InputError
from quasistatic.md import Engine, layout
from quasistatic.md.engine import law_constants
from quasistatic.md.forces import compute_forces, law_eval
from quasistatic.md.neighbours import build_pairs

R = 0.5e-3  # m
RHO = 2500.0


def pair(law, gap=0.0, zeta=0.0, side=10e-3, mu_law=None, **options):
    """Two grains of radius R on the x axis, centre distance 2R + gap, in a big cell
    (``options``: the Engine's law experiments)."""
    pos = np.array([[4e-3, 5e-3, 5e-3], [4e-3 + 2 * R + gap, 5e-3, 5e-3]])
    return Engine(pos, [R, R], Box.cubic(side), law, RHO, zeta=zeta, **options)


@pytest.mark.parametrize("law", [HertzMindlin(70e9, 0.3, 0.3), HertzMindlin(1e6, 0.2, 0.5), Linear(1e4, 3e3, 0.3)])
def test_kernel_law_matches_core_law(law):
    code, c1, c2, c3 = law_constants(law)
    for h in [1e-9, 3e-7, 2e-5]:
        for rs in [0.25e-3, 1e-3]:
            fn, kn, kt = law_eval(code, c1, c2, c3, h, rs)
            assert fn == pytest.approx(float(law.normal_force(h, rs)), rel=1e-13)
            assert kn == pytest.approx(float(law.normal_stiffness(h, rs)), rel=1e-13)
            assert kt == pytest.approx(float(law.tangential_stiffness(h, rs)), rel=1e-13)


@pytest.mark.parametrize("zeta", [0.05, 0.3, 0.7])
def test_linear_restitution_matches_formula(zeta):
    """e_N = exp(−πζ/√(1−ζ²)) for the damped linear oscillator.  The damping force uses the
    half-step velocity, an O(dt/τ_c) error: at dt = τ_c/400 it is below 1e-3 (measured
    2e-4 at ζ = 0.3, dt = τ_c/200); tolerance 2e-3."""
    law = Linear(1e4, 5e3, 0.0)
    e = pair(law, gap=0.2e-6, zeta=zeta)
    ms = 0.5 * e.mass[0]
    tc = math.pi * math.sqrt(ms / law.kn)
    e.set_dt(tc / 400)
    v0 = 0.01
    e.v[0, 0], e.v[1, 0] = v0, -v0
    e.run(2000)
    assert e.npair == 1 and not e.contact_mask().any()  # collision over
    en = (e.v[1, 0] - e.v[0, 0]) / (2 * v0)
    expected = math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    assert en == pytest.approx(expected, abs=2e-3)
    # momentum conserved exactly (Newton's third law in the half list)
    assert abs(e.mass[0] * e.v[0, 0] + e.mass[1] * e.v[1, 0]) < 1e-15


def gas(n=40, phi=0.25, seed=3, law=None, zeta=0.0, vscale=1.0):
    from quasistatic.md import random_gas

    law = law or HertzMindlin(70e9, 0.3, 0.0)
    p = random_gas(n, phi, 2 * R, seed, RHO, law)
    e = Engine.from_packing(p, zeta=zeta)
    rng = np.random.default_rng(seed)
    e.v[:] = rng.normal(size=(n, 3)) * vscale
    e.v -= e.v.mean(axis=0)
    e.w[:] = rng.normal(size=(n, 3)) * vscale / R
    return e


def total_energy(e):
    """Kinetic energy at the synchronous velocity v_n = v_{n−1/2} + (dt/2) F/m (leapfrog
    stores half-step velocities) plus the elastic energy of the contacts."""
    dt = e.dt
    v = e.v + 0.5 * dt * e.F / e.mass[:, None]
    w = e.w + 0.5 * dt * e.T / e.inertia[:, None]
    ek = 0.5 * np.sum(e.mass[:, None] * v**2) + 0.5 * np.sum(e.inertia[:, None] * w**2)
    return ek + e.elastic_energy


def test_energy_conservation_hertz_gas():
    """No damping, no friction: a Hertz gas conserves energy over many collisions.

    The step is τ_c/40 for the fastest head-on impact (Hertz τ_c shortens with speed).
    Leapfrog is symplectic for smooth forces; the Hertz force's h^{3/2} onset is not
    smooth, which leaves an O((dt/τ_c)²)-small random error per collision and no systematic
    drift.  Over ~400 collisions the measured relative change is ~1e-5 and the largest
    excursion (mid-collision, synchronous velocities) ~1e-4; tolerances 1e-4 and 1e-3.
    That is ample for a step meant to resolve dissipative collisions (ζ ~ 1 removes
    energy at a rate 1e5 times larger).
    """
    e = gas(vscale=1.0)
    law = e.law
    vmax = 2 * np.abs(e.v).max() * math.sqrt(3)
    ms = 0.5 * e.mass[0]
    rs = 0.5 * R
    # maximum overlap of a head-on impact at vmax: ½ m* v² = (2/5)(4/3) E* √R* h^{5/2}
    hmax = (0.5 * ms * vmax**2 / (0.4 * 4 / 3 * law.e_star * math.sqrt(rs))) ** 0.4
    tc = math.pi * math.sqrt(ms / float(law.normal_stiffness(hmax, rs)))
    e.set_dt(tc / 40)
    e0 = total_energy(e)
    seen = 0
    energies = []
    for _ in range(1000):
        e.run(30)  # a collision lasts ~40 steps: each is seen about once
        seen += int(e.contact_mask().sum())
        energies.append(total_energy(e))
    energies = np.array(energies) / e0 - 1
    assert e.n_rebuilds > 5  # grains did move
    assert seen > 200  # hundreds of collisions
    assert abs(energies[-1]) < 1e-4, energies[-1]
    assert np.abs(energies).max() < 1e-3, np.abs(energies).max()


def test_momentum_and_friction_gas():
    """With friction and damping, linear momentum is conserved and |F_T| ≤ μ F_N (elastic)
    at every evaluation (checked on all stored springs after each step)."""
    law = HertzMindlin(70e9, 0.3, 0.3)
    e = gas(law=law, zeta=0.3, phi=0.3, n=60)
    p0 = (e.mass[:, None] * e.v).sum(axis=0)
    e.set_dt(2e-8)
    worst = 0.0
    sliding = 0
    for _ in range(400):
        e.run(5)
        h = e.hold[:e.npair]  # the overlap the kernel used (recomputing it from the
        m = h > 0  # positions loses ~1e-10 relative to cancellation in 2R − |l|)
        h = h[m]
        fn = law.normal_force(h, 0.5 * R)
        ft = np.linalg.norm(e.ft[:e.npair][m], axis=1)
        if len(ft):
            r = ft / (law.mu * fn)
            worst = max(worst, float(r.max()))
            sliding += int((r > 1 - 1e-9).sum())
    p1 = (e.mass[:, None] * e.v).sum(axis=0)
    assert np.abs(p1 - p0).max() < 1e-12 * np.abs(e.mass[:, None] * e.v).sum()
    assert worst <= 1 + 1e-12
    assert sliding > 0  # the bound was actually reached


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def kinematic(e):
    """Make the grains infinitely heavy: velocities set by the test are not changed by the
    forces (the kick adds F dt / m ≈ 0), so the motion is prescribed."""
    e.mass[:] = 1e30
    e.inertia[:] = 1e30
    return e


SHEAR = 5e-7  # m, tangential displacement of the loaded pair


def loaded_pair(mu=0.9):
    """Two Hertz grains pressed together (h = 2e-6 m, F_N ≈ 2.3 N) and sheared along y by
    SHEAR (|F_T| ≈ 0.7 N < μ F_N): a loaded tangential spring."""
    law = HertzMindlin(70e9, 0.3, mu)
    e = kinematic(pair(law, gap=-2e-6))
    e.set_dt(1e-8)
    e.v[1, 1] = 1e-2  # j slides along +y relative to i
    e.run(5000)
    e.v[:] = 0.0
    e.run(1)
    return e


def test_tangential_force_sign_and_magnitude():
    """dF_T = −K_T δ: j moved +y relative to i, so the force by i on j points −y with
    |F_T| = K_T δ (no sliding at these amplitudes)."""
    e = loaded_pair()
    ft = e.ft[0]
    h = 2e-6
    kt = float(e.law.tangential_stiffness(h, 0.5 * R))
    delta = SHEAR
    # the normal tilted by δ/d = 5e-4 and F_T turned with it: F_T ⊥ n, x-part ~ 5e-4 |F_T|
    n = (e.s[1] - e.s[0]) @ e.H.T
    n /= np.linalg.norm(n)
    assert ft[1] < 0 and abs(ft[2]) < 1e-12 * abs(ft[1]) and abs(ft[0]) < 1e-3 * abs(ft[1])
    assert abs(np.dot(ft, n)) < 1e-12 * abs(ft[1])
    # |F_T| = K_T δ; sliding sideways opens the contact by δ²/(2d), 6e-5 of h, which
    # lowers K_T (and rescales F_T) by 3e-5 relative: tolerance 1e-4
    assert np.linalg.norm(ft) == pytest.approx(kt * delta, rel=1e-4)
    # torques: −ℓ n × F_T on both grains, equal
    ell = R - 0.5 * e.out[layout.O_HMAX]
    tq = -ell * np.cross(n, ft)
    np.testing.assert_allclose(e.T[0], tq, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(e.T[1], tq, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("axis", [(0, 0, 1), (1, 2, 0.5), (1, 0, 0)])
def test_rigid_rotation_turns_tangential_force(axis):
    """A rigidly rotated contacting pair (centres moved on the exact rotation, both grains
    spinning with the pair) keeps |F_T| and F_T turns with it: F_T(θ) = Rot(θ) F_T(0).
    Axis (1, 0, 0) is along the normal: only the spin term of the transport acts.

    Error budget: with the mid-step normal the spurious slip is θ³|l|/12 per step of angle
    θ, i.e. Θ θ² |l| K_T / 12 ≈ 3e-6 |F_T| after Θ = 0.4 rad at θ = 2e-4; tolerance 3e-5."""
    e = loaded_pair()
    ft0 = e.ft[0].copy()
    h0 = e.out[layout.O_HMAX]
    omega = 200.0  # rad/s
    dt = 1e-6
    e.set_dt(dt)
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    rot = rotation(axis, omega * dt)
    c = e.s.mean(axis=0) @ e.H.T
    nsteps = 2000  # θ = 0.4 rad
    for _ in range(nsteps):
        r = e.s @ e.H.T
        e.v[:] = ((r - c) @ rot.T - (r - c)) / dt
        e.w[:] = omega * axis
        e.run(1)
    theta = omega * dt * nsteps
    ft1 = e.ft[0]
    assert e.out[layout.O_HMAX] == pytest.approx(h0, rel=1e-9)
    assert np.linalg.norm(ft1) == pytest.approx(np.linalg.norm(ft0), rel=3e-5)
    np.testing.assert_allclose(ft1, rotation(axis, theta) @ ft0, atol=3e-5 * np.linalg.norm(ft0))


def test_unloading_returns_no_more_energy_than_stored():
    """Closed cycle: press (h1), shear by δ, unload to h2 < h1, shear back, reload to h1.
    The work done on the contact over the cycle must be ≥ 0: the rescaling F_T ×
    K_T(h2)/K_T(h1) makes the returned tangential energy F_T² K2/(2 K1²) ≤ F_T²/(2 K1).
    Without it the cycle would return F_T²/(2 K2) > F_T²/(2 K1): work < 0."""
    ft_loaded, ft_unloaded, h1, h2, work, stored_t, k1, k2 = _unloading_cycle()
    assert ft_unloaded == pytest.approx(ft_loaded * math.sqrt(h2 / h1), rel=1e-2)
    assert work > 0
    assert work == pytest.approx(stored_t * (1 - k2 / k1), rel=0.05)


def test_unloading_without_rescaling_creates_energy():
    """The engine's law experiment unloading_rescale=False keeps F_T on unloading; the
    same cycle then gives back more than was put in: work < 0, by more than 10 % of the
    stored tangential energy (the integration error is far smaller: the rescaled cycle
    matches its closed form within 5 % of the much smaller net work)."""
    ft_loaded, ft_unloaded, h1, h2, work, stored_t, k1, k2 = _unloading_cycle(unloading_rescale=False)
    assert ft_unloaded == pytest.approx(ft_loaded, rel=1e-2)
    assert work < -0.1 * stored_t


def _unloading_cycle(**options):
    law = HertzMindlin(70e9, 0.3, 10.0)  # no sliding: a purely elastic test
    e = kinematic(pair(law, gap=0.0, **options))
    dt = 1e-8
    e.set_dt(dt)
    rs = 0.5 * R
    work = 0.0

    def move(vel, nsteps):
        nonlocal work
        for _ in range(nsteps):
            f_before = e.F[1].copy()  # force on j before the step (elastic only: no damping)
            e.v[:] = 0.0
            e.v[1] = vel
            e.run(1)
            f_after = e.F[1]
            work -= 0.5 * np.dot(f_before + f_after, np.asarray(vel) * dt)  # work done by the outside on j

    v = 1e-2
    move([-v, 0, 0], 300)  # press to h1 = 3e-8 m (300 steps of 1e-10 m)
    h1 = e.out[layout.O_HMAX]
    work = 0.0  # the cycle starts here
    move([0, v, 0], 100)  # shear δ = 1e-8 m
    ft_loaded = np.linalg.norm(e.ft[0])
    stored_t = 0.5 * ft_loaded**2 / float(law.tangential_stiffness(h1, rs))
    move([v, 0, 0], 200)  # unload to h2 = h1/3 (F_T rescaled by √(h2/h1))
    h2 = e.out[layout.O_HMAX]
    ft_unloaded = np.linalg.norm(e.ft[0])
    move([0, -v, 0], 100)  # shear back
    move([-v, 0, 0], 200)  # reload to h1
    assert e.out[layout.O_HMAX] == pytest.approx(h1, rel=1e-6)
    k1 = float(law.tangential_stiffness(h1, rs))
    k2 = float(law.tangential_stiffness(h2, rs))
    # expected net work of the ideal cycle: F_T²/(2K1) (1 − K2/K1) > 0 with the rescaling,
    # plus trapezoid errors O(dt²); compared to the stored tangential energy
    return ft_loaded, ft_unloaded, h1, h2, work, stored_t, k1, k2


# ------------------------------------------------------------------ the force kernel against a reference
def reference_forces(e, update, zeta):
    """The contact law of docs/md.md written plainly with numpy, pair by pair (no blocks,
    no merged divisions, no selects): forces, torques, new springs and the sums of ``out``."""
    law, mu, dt = e.law, e.law.mu, e.dt
    npair = e.npair
    F, T = np.zeros_like(e.F), np.zeros_like(e.T)
    ft, nold, hold = e.ft[:npair].copy(), e.nold[:npair].copy(), e.hold[:npair].copy()
    sig, mod, bm, eel, nc, sfn, hmax = np.zeros((3, 3)), np.zeros(3), 0.0, 0.0, 0, 0.0, 0.0
    for p in range(npair):
        i, j = e.pi[p], e.pj[p]
        lv = e.H @ (e.s[j] + e.pk[p] - e.s[i])
        d = np.linalg.norm(lv)
        ri, rj = e.radii[i], e.radii[j]
        if d >= ri + rj:
            if update:
                ft[p], hold[p] = 0.0, 0.0
            continue
        n = lv / d
        h = ri + rj - d
        rs = ri * rj / (ri + rj)
        fne, kn = float(law.normal_force(h, rs)), float(law.normal_stiffness(h, rs))
        kt = float(law.tangential_stiffness(h, rs))
        li, lj = ri - h / 2, rj - h / 2
        live = update and hold[p] > 0
        mid = (nold[p] + n) / 2 if live else n
        vrel = e.L @ lv + e.v[j] - e.v[i] - np.cross(li * e.w[i] + lj * e.w[j], mid)
        vn = vrel @ n
        ms = e.mass[i] * e.mass[j] / (e.mass[i] + e.mass[j])
        fn = fne - zeta * 2 * math.sqrt(ms * kn) * vn
        t = ft[p].copy()
        if update:
            if live and np.linalg.norm(t) > 0:
                q = nold[p]
                k, c = np.cross(q, n), q @ n
                r = c * t + np.cross(k, t) + k * (k @ t) / (1 + c)  # Rodrigues: n_old -> n
                r = r + 0.5 * dt * ((e.w[i] + e.w[j]) @ n) * np.cross(n, r)  # mean spin about n
                r = r - (r @ n) * n
                scale = np.linalg.norm(t) / np.linalg.norm(r)
                if h < hold[p]:
                    scale *= math.sqrt(h / hold[p])  # K_T(h)/K_T(h_old)
                t = r * scale
            elif not live:
                t = np.zeros(3)
            t = t - kt * dt * (vrel - vn * n)
            if np.linalg.norm(t) > mu * fne:
                t *= mu * fne / np.linalg.norm(t)
            ft[p], nold[p], hold[p] = t, n, h
        f = fn * n + t
        F[j] += f
        F[i] -= f
        T[i] -= li * np.cross(n, t)
        T[j] -= lj * np.cross(n, t)
        sig += np.outer(f, lv)
        mod += kn * (n * lv) ** 2
        bm += kn * d * d
        eel += 0.4 * fne * h + 0.5 * (t @ t) / kt
        nc += 1
        sfn += fne
        hmax = max(hmax, h)
    out = np.concatenate([sig.ravel(), mod, [bm, eel, nc, sfn, hmax]])
    return F, T, ft, nold, hold, out


def sheared_dense_state(n=150, seed=7):
    """A frictional gas squeezed by 12 % (many overlaps, some deep), with random velocities
    and spins, run 30 steps under pressure control: springs loaded, some sliding at the
    Coulomb bound, some unloading, some contacts new — every branch of the law in use."""
    law = HertzMindlin(70e9, 0.3, 0.3)
    e = gas(n=n, phi=0.32, seed=seed, law=law, zeta=0.3, vscale=0.3)
    e.scale_positions(0.88)
    e.set_dt(5e-9)
    e.set_pressure_control(1e7, 1e-4, 50.0)
    e.run(30)
    return e


@pytest.mark.parametrize("update", [1, 0])
def test_force_kernel_matches_reference(update):
    """The blocked, vectorised kernel = the plain formulas, to round-off.

    The kernel merges three divisions into one, computes the Rodrigues rotation scaled by
    (1 + c) and the rescaling under one root, and sums in another order: each contact force
    differs from the reference by a few ulps, so a grain's net force (≤ 12 contacts) by
    ≲ 1e-14 of the largest contact force; tolerance 1e-11 of it.  A missing or wrong term
    (e.g. the spin transport, relative size ω dt ≈ 1e-5 here) would be far above."""
    e = sheared_dense_state()
    zeta = e.zeta if update else 0.0
    F, T, ft, nold, hold, out = reference_forces(e, update, zeta)
    m = e.hold[:e.npair] > 0
    assert m.sum() > 100 and (np.linalg.norm(e.ft[:e.npair][m], axis=1) > 0).all()
    rs = 0.5 * R
    sliding = np.linalg.norm(ft[m], axis=1) >= (1 - 1e-9) * 0.3 * e.law.normal_force(hold[m], rs)
    if update:
        assert sliding.any() and not sliding.all()  # both sticking and sliding contacts
        assert (hold[m] < e.hold[:e.npair][m]).any()  # and some unloading ones
    kF, kT, kcnt, kout = np.zeros_like(e.F), np.zeros_like(e.T), np.zeros_like(e.cnt), e.out.copy()
    kft, knold, khold = e.ft.copy(), e.nold.copy(), e.hold.copy()
    compute_forces(e.s, e.v, e.w, e.radii, e.mass, e.H, e.L, e.pi, e.pj, e.pk, kft, knold, khold, e.npair,
                   e.ipar[layout.I_LAW], e.par[layout.P_C1], e.par[layout.P_C2], e.par[layout.P_C3],
                   e.par[layout.P_MU], zeta, e.dt, update, kF, kT, kcnt, kout)
    fscale = np.abs(out[layout.O_SUMFN]) / out[layout.O_NC] * 10  # ~ the largest contact force
    np.testing.assert_allclose(kF, F, rtol=0, atol=1e-11 * fscale)
    np.testing.assert_allclose(kT, T, rtol=0, atol=1e-11 * fscale * R)
    np.testing.assert_allclose(kft[:e.npair], ft, rtol=0, atol=1e-11 * fscale)
    np.testing.assert_allclose(khold[:e.npair], hold, rtol=1e-11, atol=0)
    if update:
        np.testing.assert_allclose(knold[:e.npair][m], nold[m], rtol=0, atol=1e-13)
    np.testing.assert_allclose(kout[:17], out, rtol=1e-11, atol=1e-11 * np.abs(out[:9]).max())
    assert kcnt.sum() == 2 * out[layout.O_NC]


def test_run_does_not_depend_on_how_it_is_cut():
    """Every step runs the same loop (the last step of a call only adds the contact counts):
    run(40) and four run(10) give the same bits."""
    a, b = sheared_dense_state(n=80), sheared_dense_state(n=80)
    a.run(40)
    for _ in range(4):
        b.run(10)
    for name in ("s", "v", "w", "F", "T", "H", "ft", "hold", "out"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_pair_list_puts_contacts_first():
    """After a rebuild the contacts lead the pair list (the force loop's branch is then
    predictable), and the list holds the same pairs as the cell-list search."""
    e = sheared_dense_state(n=120)
    e.rebuild()
    m = e.contact_mask()
    nc = int(m.sum())
    assert 0 < nc < e.npair and m[:nc].all() and not m[nc:].any()
    pi, pj, pk = np.zeros(e.cap, np.int64), np.zeros(e.cap, np.int64), np.zeros((e.cap, 3), np.int64)
    npair = build_pairs(e.s, e.radii, e.H, e.skin, e._ncell(), pi, pj, pk)
    assert npair == e.npair
    mine = {(a, b, *k) for a, b, k in zip(e.pi[:npair], e.pj[:npair], map(tuple, e.pk[:npair]))}
    assert mine == {(a, b, *k) for a, b, k in zip(pi[:npair], pj[:npair], map(tuple, pk[:npair]))}


@pytest.mark.parametrize("affine", [True, False])
def test_affine_deformation_loads_the_tangential_spring(affine):
    """Two grains at rest in contact along n = (1, 0, 1)/√2, the cell shortened along z at
    the rate ε̇ (all axes prescribed): the contact points move apart with the affine field
    L l, whose tangential part L l − (n·L l) n has the length ε̇ |l| / 2 here, so the spring
    grows by K_T ε̇ |l| dt / 2 per step.  Over a strain of 2e-4 the overlap grows by 5 %, so
    K_T is taken at the mid overlap (error O((Δh/h)²) ≈ 1e-3; the normal turns by 1e-4 rad):
    tolerance 1 %.  With the engine's law experiment affine_contact_velocity=False the
    grains' own velocities (zero: infinitely heavy grains) are used, as a code that deforms
    the cell by remapping positions does: no tangential force (below 1e-20 of it)."""
    law = HertzMindlin(70e9, 0.3, 10.0)  # no sliding
    d = 2 * R - 2e-6
    pos = np.array([[4e-3, 5e-3, 4e-3], [4e-3 + d / math.sqrt(2), 5e-3, 4e-3 + d / math.sqrt(2)]])
    e = kinematic(Engine(pos, [R, R], Box.cubic(10e-3), law, RHO, affine_contact_velocity=affine))
    dt, rate, nsteps = 1e-8, 10.0, 2000

    def overlap():
        return 2 * R - np.linalg.norm((e.s[1] - e.s[0]) @ e.H.T)

    e.set_dt(dt)
    e.set_axis_control((0.0, 0.0, 0.0), (False, False, False), (0.0, 0.0, -rate), tau=1.0, rate_cap=1e3)
    h0 = overlap()
    e.run(nsteps)
    h1 = overlap()
    assert h1 / h0 - 1 == pytest.approx(0.05, abs=0.01)
    kt_mid = 8 * law.g_star * math.sqrt(0.5 * R * 0.5 * (h0 + h1))
    expected = kt_mid * rate * dt * nsteps * d / 2
    ft = np.linalg.norm(e.ft[0])
    if affine:
        assert ft == pytest.approx(expected, rel=1e-2)
    else:
        assert ft < 1e-20 * expected


def test_the_law_experiments_are_one_at_a_time():
    """The two law experiments select separate kernel law codes; both off would silently
    run only one of them, so it is refused."""
    with pytest.raises(InputError, match="one at a time"):
        pair(HertzMindlin(70e9, 0.3, 0.3), unloading_rescale=False, affine_contact_velocity=False)


@pytest.mark.parametrize("option, code", [({}, layout.LAW_HERTZ),
                                          ({"unloading_rescale": False}, layout.LAW_HERTZ_NO_RESCALE),
                                          ({"affine_contact_velocity": False}, layout.LAW_HERTZ_NO_AFFINE)])
def test_the_law_experiment_is_kept_in_the_engine_state(option, code):
    """A law experiment is an engine option: it selects the kernel law code, survives a
    change of law (set_law, as each protocol phase does) and a state round trip (checkpoints,
    triaxial holds); a state saved without the option holds the law."""
    e = pair(HertzMindlin(70e9, 0.3, 0.3), **option)
    assert e.ipar[layout.I_LAW] == code
    e.set_law(HertzMindlin(70e9, 0.3, 0.0))
    assert e.ipar[layout.I_LAW] == code
    d = e.state_dict()
    back = Engine.from_state_dict(d)
    back.set_law(HertzMindlin(70e9, 0.3, 0.3))
    assert back.ipar[layout.I_LAW] == code
    old = {k: v for k, v in d.items() if k not in ("unloading_rescale", "affine_contact_velocity")}
    old_engine = Engine.from_state_dict(old)
    old_engine.set_law(HertzMindlin(70e9, 0.3, 0.3))
    assert old_engine.ipar[layout.I_LAW] == layout.LAW_HERTZ
