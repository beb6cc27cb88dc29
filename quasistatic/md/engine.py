"""The MD engine: spheres in a deformable periodic cell, state held in arrays.

:class:`Engine` owns the mutable state (fractional positions, peculiar velocities, spins,
the cell, the neighbour list with the tangential springs) and calls the numba kernels of
:mod:`~quasistatic.md.neighbours`, :mod:`~quasistatic.md.forces` and
:mod:`~quasistatic.md.integrate` on it (array layout: :mod:`quasistatic.md.layout`), or
their K-part variants of :mod:`~quasistatic.md.parallel` when asked for K > 1 threads.  It
knows nothing of protocols: those live in :mod:`quasistatic.md.protocol`.  Conventions:
docs/md.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..backbone import coordination_backbone, rattlers
from ..box import Box
from ..errors import InputError
from ..laws import HertzMindlin, Law, Linear, is_frictionless
from ..packing import ContactForces, Material, Packing
from ..resources import MAX_GRAINS, require_memory
from .forces import compute_forces
from .integrate import kinetic, run_steps
from .layout import (
    D_ALPHA,
    D_DT,
    D_NPOS,
    D_REBUILD,
    I_AXIS,
    I_FIRE,
    I_ISO,
    I_LAW,
    LAW_HERTZ,
    LAW_HERTZ_NO_AFFINE,
    LAW_HERTZ_NO_RESCALE,
    N_DYN,
    N_IPAR,
    N_OUT,
    N_PAR,
    O_EEL,
    O_HMAX,
    O_SIG,
    O_SIGK,
    O_SUMFN,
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
from .neighbours import build_pairs, contacts_first, touching, transfer_history, wrap_fractional
from .parallel import buffers, compute_forces_par, run_steps_par

#: bytes per grain of an MD engine, the lower side: a neighbour list of 12 N pairs (96 B
#: each: indices, images, springs), built next to the old one at each rebuild, and the
#: per-grain arrays (measured: about 10 kB per grain in all)
MD_BYTES_PER_GRAIN = 4000


def require_md_memory(n: int) -> None:
    """Refuse an MD system of ``n`` grains beyond MAX_GRAINS or the available memory."""
    if n > MAX_GRAINS:
        raise InputError(f"n = {n}: more than the limit of {MAX_GRAINS:.0e} grains")
    require_memory(MD_BYTES_PER_GRAIN * n, f"an MD run of {n} grains", "use fewer grains")


def check_threads(threads) -> int:
    """The thread count of an MD engine: an integer from 1 to numba's NUMBA_NUM_THREADS."""
    import numba

    top = int(numba.config.NUMBA_NUM_THREADS)
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)):
        raise InputError(f"md: threads must be an integer from 1 to {top} (NUMBA_NUM_THREADS), got {threads!r}")
    k = int(threads)
    if not 1 <= k <= top:
        raise InputError(f"md: threads must lie in [1, {top}] (NUMBA_NUM_THREADS = {top}), got {k}")
    return k


class _numba_threads:
    """numba's thread count set to ``k`` for the calls inside (restored after)."""

    def __init__(self, k: int):
        self.k = k

    def __enter__(self):
        import numba

        self.old = numba.get_num_threads()
        if self.old != self.k:
            numba.set_num_threads(self.k)

    def __exit__(self, *exc):
        import numba

        if self.old != self.k:
            numba.set_num_threads(self.old)


def law_constants(law: Law) -> tuple[int, float, float, float]:
    """(law code, c1, c2, c3) of the kernels for a core law (layout.LAW_HERTZ)."""
    if isinstance(law, HertzMindlin):
        return 0, 4.0 / 3.0 * law.e_star, 2.0 * law.e_star, 8.0 * law.g_star
    if isinstance(law, Linear):
        return 1, float(law.kn), float(law.kn), float(law.kt)
    raise InputError(f"md: unsupported contact law {type(law).__name__}")


def _times_matrix(x, m):
    """x (n, 3) @ m.T for a 3 × 3 matrix, without BLAS: for long arrays a threaded BLAS call
    on a loaded machine costs far more CPU than this loop-free sum."""
    return x[:, :1] * m[:, 0] + x[:, 1:2] * m[:, 1] + x[:, 2:] * m[:, 2]


class _Pairs:
    """Duck-typed (i, j) contact list for quasistatic.backbone.rattlers."""

    def __init__(self, i, j):
        self.i, self.j = i, j

    def __len__(self):
        return int(self.i.shape[0])


@dataclass(frozen=True)
class Check:
    """Static state of the engine (elastic forces only, no damping).

    force_residual: max |ΣF| over non-rattlers / ⟨F_N⟩; torque_residual: max |ΣΓ| /
    (⟨F_N⟩ ⟨d⟩); stress (3, 3) Pa contact part, compression positive; pressure Pa;
    kinetic: E_kin (non-rattlers) / E_elastic; z = 2 N_c / N; zstar (backbone); rattler_fraction; phi.
    """

    force_residual: float
    torque_residual: float
    stress: np.ndarray
    pressure: float
    kinetic: float
    mean_normal_force: float
    z: float
    zstar: float
    rattler_fraction: float
    phi: float
    n_contacts: int
    #: largest relative overlap h/(R_i+R_j) of the contacts (the contact law's validity measure)
    max_overlap: float = 0.0


class Engine:
    """Mutable MD state of N spheres in a periodic cell.

    Parameters
    ----------
    positions : (N, 3) m;  radii : (N,) m;  box : Box;  law : HertzMindlin or Linear;
    density : kg/m³;  zeta : normal damping, fraction of critical;  skin : neighbour-list
    skin (m, default 0.15 × mean diameter);  contact_forces : optional tangential springs;
    sort : reorder grains by cell at rebuilds (default: N ≥ 256).  Outputs (to_packing,
    contact_forces) always use the original grain order.

    Two experiments on the Hertz–Mindlin law, off by default (the law), one at a time,
    recorded in the engine state (docs/triaxial.md, benchmarks/md_triaxial_rate.py):
    ``unloading_rescale=False`` keeps the springs as they are when a contact unloads instead
    of rescaling them by K_T(h)/K_T(h_old) (docs/science.md §1; unloading may then release
    more energy than was stored); ``affine_contact_velocity=False`` leaves the affine part
    L l of the cell's deformation out of the contacts' relative velocity, as a code that
    deforms the cell by remapping positions and uses the grains' own velocities.

    ``threads``: the step on that many threads (default 1: the serial kernels, whose results
    do not depend on it; more: :mod:`quasistatic.md.parallel`, the same bits for the same
    count, agreeing with one thread to rounding; at most numba's NUMBA_NUM_THREADS).  Also a
    property, settable between calls; kept in the engine state.
    """

    #: default floor of the stress-control response time, in sound-crossing times of the
    #: cell: a faster feedback would drive the cell faster than the stress can follow
    CONTROL_FLOOR = 2.0

    def __init__(self, positions, radii, box: Box, law: Law, density: float = 2500.0, *,
                 zeta: float = 0.0, skin: float | None = None, contact_forces: ContactForces | None = None,
                 sort: bool | None = None, unloading_rescale: bool = True, affine_contact_velocity: bool = True,
                 threads: int = 1):
        pos = np.ascontiguousarray(positions, dtype=float)
        rad = np.ascontiguousarray(radii, dtype=float)
        n = rad.shape[0]
        if pos.shape != (n, 3):
            raise InputError(f"md: positions must have shape ({n}, 3), got {pos.shape}")
        if n < 2:
            raise InputError("md: need at least two grains")
        require_md_memory(n)
        if not (unloading_rescale or affine_contact_velocity):
            raise InputError("Engine: unloading_rescale=False and affine_contact_velocity=False are separate "
                             "experiments; switch off one at a time")
        self.unloading_rescale = bool(unloading_rescale)
        self.affine_contact_velocity = bool(affine_contact_velocity)
        self.n = n
        self.threads = threads
        # sort grains by cell at rebuilds (cache locality); pointless below a few hundred
        self.sort = n >= 256 if sort is None else bool(sort)
        self.order = np.arange(n)  # original index of each engine slot
        self.radii = rad.copy()
        self.density = float(density)
        self.mass = self.density * 4.0 / 3.0 * math.pi * rad**3
        self.inertia = 0.4 * self.mass * rad**2
        self.H = np.array(box.matrix, dtype=float)
        self.Hinv = np.linalg.inv(self.H)
        self.L = np.zeros((3, 3))
        self.s = np.ascontiguousarray(_times_matrix(pos, self.Hinv))
        self.v = np.zeros((n, 3))
        self.w = np.zeros((n, 3))
        self.F = np.zeros((n, 3))
        self.T = np.zeros((n, 3))
        self.cnt = np.zeros(n, np.int64)
        self.out = np.zeros(N_OUT)
        self.par = np.zeros(N_PAR)
        self.ipar = np.zeros(N_IPAR, np.int64)
        self.dyn = np.zeros(N_DYN)  # time step, FIRE variables, rebuild flag
        d = 2.0 * float(rad.mean())
        self.skin = 0.15 * d if skin is None else float(skin)
        if not self.skin > 0:
            raise InputError(f"md: skin must be positive, got {skin!r}")
        self.par[P_SKIN] = self.skin
        self.par[P_RMAX] = float(rad.max())
        self.par[P_VOL] = float(np.linalg.det(self.H))
        # the FIRE constants (dt_max and dt_min are set by set_fire)
        self.par[[P_FIRE_INC, P_FIRE_DEC, P_FIRE_ALPHA0, P_FIRE_FALPHA, P_FIRE_NMIN]] = [1.1, 0.5, 0.1, 0.99, 5]
        self.par[P_TAUC] = self.CONTROL_FLOOR
        self.par[P_MTOT] = float(self.mass.sum())
        self.set_law(law)
        self.set_damping(zeta)
        self.step = 0
        self.time = 0.0
        self.n_rebuilds = 0
        self.cap = max(64, 12 * n)
        self._alloc_pairs(self.cap)
        self.npair = 0
        self.set_fixed_cell()
        self._rebuild(initial_forces=contact_forces, update=0)

    # ------------------------------------------------------------------ settings
    @property
    def threads(self) -> int:
        """Threads of the step (1: the serial kernels)."""
        return self._threads

    @threads.setter
    def threads(self, k: int) -> None:
        self._threads = check_threads(k)
        self._scratch = None  # the K-part buffers, made at the first call

    def _par(self):
        """The scratch of the K-part kernels (:func:`quasistatic.md.parallel.buffers`)."""
        if self._scratch is None or self._scratch[0].shape[1] != self.n:
            self._scratch = buffers(self.n, self._threads)
        return self._scratch

    def set_law(self, law: Law) -> None:
        """Contact law of the next steps (with the engine's law experiment, if any)."""
        code, c1, c2, c3 = law_constants(law)
        if code == LAW_HERTZ and not self.unloading_rescale:
            code = LAW_HERTZ_NO_RESCALE
        if code == LAW_HERTZ and not self.affine_contact_velocity:
            code = LAW_HERTZ_NO_AFFINE
        self.law = law
        self.ipar[I_LAW] = code
        self.par[[P_C1, P_C2, P_C3, P_MU]] = [c1, c2, c3, law.mu]

    def set_damping(self, zeta: float) -> None:
        zeta = float(zeta)
        if not 0.0 <= zeta < 1.0:
            raise InputError(f"md: damping zeta must lie in [0, 1), got {zeta!r}")
        self.zeta = zeta
        self.par[P_ZETA] = zeta

    def set_dt(self, dt: float) -> None:
        if not dt > 0:
            raise InputError(f"md: time step must be positive, got {dt!r}")
        self.dt = float(dt)
        self.dyn[D_DT] = self.dt

    def set_fixed_cell(self) -> None:
        """No cell motion (constant volume and shape)."""
        self.ipar[I_ISO] = 0
        self.ipar[I_AXIS:I_AXIS + 3] = 0
        self.par[P_RATE:P_RATE + 3] = 0.0
        self.par[P_TAU] = 1.0
        self.par[P_RATECAP] = 0.0

    def set_pressure_control(self, pressure: float, tau: float, rate_cap: float) -> None:
        """Isotropic control: L = (P − P*) / (3 B_aff τ'), |L| ≤ rate_cap (1/s), τ' = max(τ,
        control_floor × the sound-crossing time of the cell at B_aff) (s)."""
        self.ipar[I_ISO] = 1
        self.par[P_TARGET:P_TARGET + 3] = float(pressure)
        self.par[P_TAU] = float(tau)
        self.par[P_RATECAP] = float(rate_cap)

    @property
    def control_floor(self) -> float:
        """Floor of the control response time τ', in sound-crossing times of the cell (0 = none)."""
        return float(self.par[P_TAUC])

    @control_floor.setter
    def control_floor(self, crossings: float) -> None:
        crossings = float(crossings)
        if not crossings >= 0.0:
            raise InputError(f"md: control floor must be >= 0 sound-crossing times, got {crossings!r}")
        self.par[P_TAUC] = crossings

    def set_axis_control(self, stress, controlled, rates, tau: float, rate_cap: float) -> None:
        """Per-axis control: stress-controlled axes (bool (3,)) follow targets ``stress`` (3,) Pa
        with L_aa = (σ_aa − σ*_a)/(M_a τ); the others get the prescribed ``rates`` (3,) 1/s."""
        self.ipar[I_ISO] = 0
        self.ipar[I_AXIS:I_AXIS + 3] = np.asarray(controlled, dtype=bool).astype(np.int64)
        self.par[P_TARGET:P_TARGET + 3] = np.asarray(stress, dtype=float)
        self.par[P_RATE:P_RATE + 3] = np.asarray(rates, dtype=float)
        self.par[P_TAU] = float(tau)
        self.par[P_RATECAP] = float(rate_cap)

    def set_fire(self, active: bool, dt_max_factor: float = 2.0) -> None:
        """FIRE velocity rules on (True) or plain damped MD (False); dt bounded by
        [0.02, dt_max_factor] × the reference step."""
        self.ipar[I_FIRE] = int(bool(active))
        self.par[P_FIRE_DTMAX] = dt_max_factor * self.dt
        self.par[P_FIRE_DTMIN] = 0.02 * self.dt
        self.dyn[D_DT] = self.dt
        self.dyn[D_ALPHA] = self.par[P_FIRE_ALPHA0]
        self.dyn[D_NPOS] = 0.0

    # ------------------------------------------------------------------ derived
    @property
    def box(self) -> Box:
        return Box(self.H.copy())

    @property
    def volume(self) -> float:
        return float(np.linalg.det(self.H))

    @property
    def phi(self) -> float:
        return float(4.0 / 3.0 * math.pi * np.sum(self.radii**3)) / self.volume

    @property
    def mean_diameter(self) -> float:
        return 2.0 * float(self.radii.mean())

    def inertial_time(self, pressure: float) -> float:
        """√(m/(P d)) with the mean mass and diameter, s."""
        return math.sqrt(float(self.mass.mean()) / (pressure * self.mean_diameter))

    def collision_time(self, pressure: float) -> float:
        """τ_c = π √(m*/K_N): m* = half the smallest mass; K_N the tangent stiffness of the
        largest of (the current overlaps, the overlap carrying P ⟨d⟩²), s."""
        ms = 0.5 * float(self.mass.min())
        law = self.law
        if isinstance(law, Linear):
            kn = law.kn
        else:
            rs = 0.5 * float(self.radii.min())
            h = float(law.overlap_for_force(pressure * self.mean_diameter**2, rs))
            h = max(h, float(self.out[O_HMAX]))
            kn = float(law.normal_stiffness(h, rs))
        return math.pi * math.sqrt(ms / kn)

    def stress(self, kinetic: bool = True) -> np.ndarray:
        """Current stress (3, 3) Pa, compression positive (contact + kinetic part)."""
        sig = self.out[O_SIG:O_SIG + 9].reshape(3, 3).copy()
        if kinetic:
            sig += self.out[O_SIGK:O_SIGK + 9].reshape(3, 3)
        return sig / self.volume

    @property
    def kinetic_energy(self) -> float:
        return float(0.5 * np.sum(self.mass[:, None] * self.v**2) + 0.5 * np.sum(self.inertia[:, None] * self.w**2))

    @property
    def elastic_energy(self) -> float:
        return float(self.out[O_EEL])

    # ------------------------------------------------------------------ neighbour list
    def _alloc_pairs(self, cap: int) -> None:
        self.pi = np.zeros(cap, np.int64)
        self.pj = np.zeros(cap, np.int64)
        self.pk = np.zeros((cap, 3), np.int64)
        self.ft = np.zeros((cap, 3))
        self.nold = np.zeros((cap, 3))
        self.hold = np.zeros(cap)

    def _ncell(self) -> np.ndarray:
        widths = 1.0 / np.linalg.norm(self.Hinv, axis=1)
        rc = 2.0 * self.radii.max() + self.skin
        if widths.min() <= rc:
            raise InputError(
                f"md: cell width {widths.min():.4g} m is not larger than the cutoff 2 R_max + skin = {rc:.4g} m; "
                "use a larger cell or a smaller skin"
            )
        nc = np.floor(widths / rc).astype(np.int64)
        if nc.min() < 3:
            return np.zeros(3, np.int64)  # all-pairs search over 27 images
        return nc

    def _rebuild(self, initial_forces: ContactForces | None = None, update: int = 1) -> None:
        """Wrap positions, sort grains by cell (large systems), rebuild the neighbour list,
        carry the springs, recompute forces (``update = 1``: the force evaluation of a step;
        0: a static evaluation)."""
        shift = np.zeros((self.n, 3), np.int64)
        wrap_fractional(self.s, shift)
        # springs to carry, as an "old pair list" in the wrapped frame, current indices
        if initial_forces is not None:
            oi, oj, ok, oft, onold, ohold = self._carried(initial_forces, shift)
        else:
            live = self.hold[:self.npair] > 0
            oi, oj = self.pi[:self.npair][live], self.pj[:self.npair][live]
            ok = self.pk[:self.npair][live] + shift[oj] - shift[oi]
            oft, onold, ohold = self.ft[:self.npair][live], self.nold[:self.npair][live], self.hold[:self.npair][live]
        ncell = self._ncell()
        if self.sort and ncell[0] > 0:
            oi, oj, ok, oft, onold = self._sort_by_cell(ncell, oi, oj, ok, oft, onold)
        while True:
            pi = np.zeros(self.cap, np.int64)
            pj = np.zeros(self.cap, np.int64)
            pk = np.zeros((self.cap, 3), np.int64)
            npair = build_pairs(self.s, self.radii, self.H, self.skin, ncell, pi, pj, pk)
            if npair >= 0:
                break
            self.cap *= 2
        # contacts first: a predictable branch in the force loop (and what the K parts share out)
        self.nfirst = int(contacts_first(self.s, self.radii, self.H, pi, pj, pk, npair))
        ft = np.zeros((self.cap, 3))
        nold = np.zeros((self.cap, 3))
        hold = np.zeros(self.cap)
        old = [np.ascontiguousarray(a) for a in (oi, oj, ok, oft, onold, ohold)]
        lost = transfer_history(self.n, *old, len(oi), np.zeros((self.n, 3), np.int64),
                                pi, pj, pk, ft, nold, hold, npair)
        if lost and initial_forces is None:  # pragma: no cover - would be a bug of the list
            raise RuntimeError(f"md: {lost} contacts lost at a neighbour-list rebuild")
        self.pi, self.pj, self.pk, self.ft, self.nold, self.hold, self.npair = pi, pj, pk, ft, nold, hold, npair
        self.sref = self.s.copy()
        self.Fref = self.Hinv.copy()
        self.n_rebuilds += 1
        self._forces(update)

    _PER_GRAIN = ("s", "v", "w", "F", "T", "radii", "mass", "inertia", "cnt", "order")

    def _sort_by_cell(self, ncell, oi, oj, ok, oft, onold):
        """Reorder the grains by cell-list cell (neighbours close in memory: the force loop
        then reads mostly from L1/L2 cache); remap the carried pairs (i < j kept: a pair
        whose order flips has its image, spring and normal negated)."""
        c = np.minimum((self.s * ncell).astype(np.int64), ncell - 1)
        cid = (c[:, 0] * ncell[1] + c[:, 1]) * ncell[2] + c[:, 2]
        perm = np.argsort(cid, kind="stable")
        if np.array_equal(perm, np.arange(self.n)):
            return oi, oj, ok, oft, onold
        for name in self._PER_GRAIN:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[perm]))
        inv = np.empty_like(perm)
        inv[perm] = np.arange(self.n)
        oi, oj = inv[oi], inv[oj]
        flip = oi > oj
        oi, oj = np.where(flip, oj, oi), np.where(flip, oi, oj)
        sign = np.where(flip, -1, 1)[:, None]
        return oi, oj, ok * sign, oft * sign, onold * sign

    def _carried(self, cf: ContactForces, shift):
        """Carried contact forces as an 'old pair list' in the wrapped frame (i < j)."""
        i, j, k = cf.i.copy(), cf.j.copy(), cf.image.copy()
        k = k + shift[j] - shift[i]
        t = np.array(cf.tangential_force, dtype=float)
        flip = i > j
        i[flip], j[flip] = j[flip], i[flip].copy()
        k[flip] = -k[flip]
        t[flip] = -t[flip]
        l = _times_matrix(self.s[j] - self.s[i] + k, self.H)
        d = np.linalg.norm(l, axis=1)
        h = self.radii[i] + self.radii[j] - d
        nrm = l / d[:, None]
        t = t - np.sum(t * nrm, axis=1)[:, None] * nrm
        return i, j, k, t, nrm, h

    def _forces(self, update: int) -> None:
        if self._threads > 1:
            with _numba_threads(self._threads):
                compute_forces_par(self.s, self.v, self.w, self.radii, self.mass, self.H, self.L, self.pi, self.pj,
                                   self.pk, self.ft, self.nold, self.hold, self.npair, self.nfirst,
                                   self.ipar[I_LAW], self.par[P_C1], self.par[P_C2], self.par[P_C3],
                                   self.par[P_MU], self.par[P_ZETA], self.dyn[D_DT], update, self.F, self.T,
                                   self.cnt, self.out, *self._par()[:7])
            kinetic(self.v, self.w, self.mass, self.inertia, self.out)
            return
        compute_forces(self.s, self.v, self.w, self.radii, self.mass, self.H, self.L, self.pi, self.pj, self.pk,
                       self.ft, self.nold, self.hold, self.npair, self.ipar[I_LAW], self.par[P_C1],
                       self.par[P_C2], self.par[P_C3], self.par[P_MU], self.par[P_ZETA], self.dyn[D_DT],
                       update, self.F, self.T, self.cnt, self.out)
        kinetic(self.v, self.w, self.mass, self.inertia, self.out)

    # ------------------------------------------------------------------ dynamics
    def run(self, nsteps: int) -> None:
        """Advance ``nsteps`` steps (rebuilding the neighbour list whenever it expires)."""
        if not hasattr(self, "dt"):
            raise InputError("md: set the time step (set_dt) before running")
        done = 0
        nsteps = int(nsteps)
        while done < nsteps:
            t0 = self.dyn[D_DT]
            if self._threads > 1:
                with _numba_threads(self._threads):
                    k = run_steps_par(nsteps - done, self.s, self.v, self.w, self.F, self.T, self.radii, self.mass,
                                      self.inertia, self.H, self.Hinv, self.L, self.sref, self.Fref, self.pi,
                                      self.pj, self.pk, self.ft, self.nold, self.hold, self.npair, self.nfirst,
                                      self.cnt, self.par, self.ipar, self.dyn, self.out, *self._par())
            else:
                k = run_steps(nsteps - done, self.s, self.v, self.w, self.F, self.T, self.radii, self.mass,
                              self.inertia, self.H, self.Hinv, self.L, self.sref, self.Fref, self.pi, self.pj,
                              self.pk, self.ft, self.nold, self.hold, self.npair, self.cnt, self.par, self.ipar,
                              self.dyn, self.out)
            done += k
            self.step += k
            # time: exact without FIRE; with FIRE the step varies (sum is approximate to the last call)
            self.time += k * (t0 if not self.ipar[I_FIRE] else 0.5 * (t0 + self.dyn[D_DT]))
            if self.dyn[D_REBUILD]:
                self._rebuild()

    def rebuild(self) -> None:
        """Force a neighbour-list rebuild (forces are recomputed statically)."""
        self._rebuild(update=0)

    def scale_positions(self, factor: float) -> None:
        """Homothety of centres and cell by ``factor`` (radii unchanged); springs of the
        contacts that open are dropped at the next force evaluation."""
        self.H *= float(factor)
        self.Hinv = np.linalg.inv(self.H)
        self.par[P_VOL] = self.volume
        self._rebuild(update=0)
        opened = ~self.contact_mask()  # contacts that opened forget their springs
        self.hold[:self.npair][opened] = 0.0
        self.ft[:self.npair][opened] = 0.0

    # ------------------------------------------------------------------ measurements
    def contact_mask(self) -> np.ndarray:
        """Boolean mask over the pair list: pairs overlapping now."""
        flag = np.empty(self.npair, bool)
        touching(self.s, self.radii, self.H, self.pi, self.pj, self.pk, self.npair, flag)
        return flag

    def check(self, frictionless: bool | None = None) -> Check:
        """Static equilibrium measures (elastic forces, springs unchanged, no damping).

        ``frictionless`` selects the rattler rule (default: that of the current law); give
        that of the final law when the assembly law differs.
        """
        fr = is_frictionless(self.law) if frictionless is None else frictionless
        F = np.zeros_like(self.F)
        T = np.zeros_like(self.T)
        cnt = np.zeros_like(self.cnt)
        out = self.out.copy()
        compute_forces(self.s, self.v, self.w, self.radii, self.mass, self.H, self.L, self.pi, self.pj, self.pk,
                       self.ft, self.nold, self.hold, self.npair, self.ipar[I_LAW], self.par[P_C1],
                       self.par[P_C2], self.par[P_C3], self.par[P_MU], 0.0, self.dyn[D_DT], 0, F, T, cnt, out)
        mask = self.contact_mask()
        pairs = _Pairs(self.pi[:self.npair][mask], self.pj[:self.npair][mask])
        ratt = rattlers(pairs, self.n, fr)
        nc = len(pairs)
        fmean = out[O_SUMFN] / nc if nc else 0.0
        active = ~ratt
        if fmean > 0 and active.any():
            fres = float(np.sqrt(np.einsum("ij,ij->i", F[active], F[active])).max() / fmean)
            tres = float(np.sqrt(np.einsum("ij,ij->i", T[active], T[active])).max() / (fmean * self.mean_diameter))
        else:
            fres = tres = math.inf
        sig = out[O_SIG:O_SIG + 9].reshape(3, 3) / self.volume
        eel = out[O_EEL]
        # kinetic energy of the non-rattlers only: a rattler may keep spinning or flying in
        # its cage without affecting the static state (its velocity is dropped on output)
        ek = float(0.5 * np.sum(self.mass[active, None] * self.v[active] ** 2)
                   + 0.5 * np.sum(self.inertia[active, None] * self.w[active] ** 2))
        kin = ek / eel if eel > 0 else (0.0 if ek == 0 else math.inf)
        zs = coordination_backbone(pairs, ratt) if nc else 0.0
        return Check(fres, tres, sig, float(np.trace(sig) / 3.0), kin, float(fmean), 2.0 * nc / self.n, zs,
                     float(ratt.mean()), self.phi, nc, self._max_overlap(mask))

    def _max_overlap(self, mask) -> float:
        """Largest h/(R_i+R_j) over the pairs of ``mask`` (0 without contacts)."""
        if not mask.any():
            return 0.0
        i, j = self.pi[:self.npair][mask], self.pj[:self.npair][mask]
        l = _times_matrix(self.s[j] - self.s[i] + self.pk[:self.npair][mask], self.H)
        rsum = self.radii[i] + self.radii[j]
        return float(np.max(1.0 - np.sqrt(np.einsum("ij,ij->i", l, l)) / rsum))

    def contact_forces(self) -> ContactForces:
        """The contacts now overlapping with their elastic normal force and spring force
        (original grain indices, i < j, sorted by (i, j, image))."""
        mask = self.contact_mask()
        i = self.pi[:self.npair][mask]
        j = self.pj[:self.npair][mask]
        k = self.pk[:self.npair][mask]
        l = _times_matrix(self.s[j] - self.s[i] + k, self.H)
        d = np.linalg.norm(l, axis=1)
        h = self.radii[i] + self.radii[j] - d
        rs = self.radii[i] * self.radii[j] / (self.radii[i] + self.radii[j])
        fn = np.asarray(self.law.normal_force(h, rs), dtype=float)
        ft = np.where((self.hold[:self.npair][mask] > 0)[:, None], self.ft[:self.npair][mask], 0.0)
        i, j = self.order[i], self.order[j]
        flip = i > j
        i, j = np.where(flip, j, i), np.where(flip, i, j)
        sign = np.where(flip, -1, 1)[:, None]
        k, ft = k * sign, ft * sign
        order = np.lexsort((k[:, 2], k[:, 1], k[:, 0], j, i))
        return ContactForces(i[order], j[order], k[order], fn[order], ft[order])

    def positions(self) -> np.ndarray:
        """Cartesian positions (N, 3) in the original grain order, m."""
        pos = np.empty((self.n, 3))
        pos[self.order] = _times_matrix(self.s, self.H)
        return pos

    def to_packing(self, material: Material | None = None, metadata: dict | None = None) -> Packing:
        """The current state as a Packing (positions H s, fractional coordinates near [0, 1))."""
        material = Material(self.law, self.density, "glass") if material is None else material
        rad = np.empty(self.n)
        rad[self.order] = self.radii
        return Packing(self.positions(), rad, self.box, material, metadata or {}, self.contact_forces())

    @classmethod
    def from_packing(cls, packing: Packing, law: Law | None = None, **kwargs) -> Engine:
        """Engine started from ``packing`` (its carried tangential springs included)."""
        law = packing.material.law if law is None else law
        p = packing.wrapped()
        return cls(p.positions, p.radii, p.box, law, packing.material.density,
                   contact_forces=p.contact_forces, **kwargs)

    # ------------------------------------------------------------------ checkpoints
    _STATE = ("s", "v", "w", "F", "T", "H", "Hinv", "L", "sref", "Fref", "pi", "pj", "pk", "ft", "nold", "hold",
              "cnt", "out", "par", "ipar", "dyn", "radii", "mass", "inertia", "order")

    def state_dict(self) -> dict:
        """Everything needed to continue bit-for-bit (arrays copied)."""
        d = {name: np.array(getattr(self, name)) for name in self._STATE}
        d.update(npair=self.npair, step=self.step, time=self.time, n_rebuilds=self.n_rebuilds, cap=self.cap,
                 skin=self.skin, density=self.density, zeta=self.zeta, dt=getattr(self, "dt", 0.0),
                 law=self.law.to_dict(), sort=self.sort, unloading_rescale=self.unloading_rescale,
                 affine_contact_velocity=self.affine_contact_velocity, threads=self._threads, nfirst=self.nfirst)
        return d

    @classmethod
    def from_state_dict(cls, d: dict) -> Engine:
        from ..laws import law_from_dict

        self = cls.__new__(cls)
        for name in cls._STATE:
            setattr(self, name, np.array(d[name]))
        self.n = int(self.radii.shape[0])
        self.sort = bool(d["sort"])
        # states saved before the law experiments were engine options hold the law
        self.unloading_rescale = bool(d.get("unloading_rescale", True))
        self.affine_contact_velocity = bool(d.get("affine_contact_velocity", True))
        for name in ("npair", "step", "n_rebuilds", "cap"):
            setattr(self, name, int(d[name]))
        for name in ("time", "skin", "density", "zeta", "dt"):
            setattr(self, name, float(d[name]))
        self.law = law_from_dict(dict(d["law"]))
        # states saved before the engine had threads: one thread; the split of the pairs
        # between threads from the springs then (any fixed value gives the same bits again)
        self.threads = int(d.get("threads", 1))
        self.nfirst = int(d["nfirst"]) if "nfirst" in d else int(np.count_nonzero(self.hold[:self.npair] > 0))
        return self
