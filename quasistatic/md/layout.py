"""The data layout shared by the MD kernels and the engine: the one place of its indices.

The kernels (:mod:`~quasistatic.md.neighbours`, :mod:`~quasistatic.md.forces`,
:mod:`~quasistatic.md.integrate`, :mod:`~quasistatic.md.random_fill`) work on plain arrays
and scalars; :mod:`quasistatic.md.engine` validates, unpacks, calls and repacks.  Besides the
per-grain and per-pair arrays below, their state travels in four small packed arrays whose
entries are named here: ``out`` (the sums a force evaluation returns), ``par`` (float
parameters), ``ipar`` (integer parameters) and ``dyn`` (the variables of the time stepping),
plus the scratch block of the force loop.  The numbers are part of the checkpoint format (the
engine state is saved as these arrays): a new entry goes at the end, an old one keeps its place.
tests/test_md_layout.py checks that they tile their arrays and agree with what the kernels
compute.  Conventions (docs/md.md):

* grains carry fractional coordinates ``s`` (N, 3); Cartesian ``r = H s``; the cell
  matrix ``H`` (3, 3) has the cell vectors as columns.  The cell deforms with the velocity
  gradient ``L`` (diagonal here), ``H ← (I + L dt) H``, which moves every grain affinely;
  ``v`` (N, 3) is the velocity *relative to that affine field* (m/s), ``w`` the spin (rad/s).
* pair ``p`` of the (half) neighbour list joins ``pi[p]`` to the image ``pk[p]`` of
  ``pj[p]``: ``l = H (s_j + k − s_i)``; the force ``F_N n + F_T`` is exerted by i on j.
* per-pair history: ``ft`` (P, 3) the tangential spring force (by i on j), ``nold``
  (P, 3) the normal at the previous evaluation, ``hold`` (P,) the overlap there (0 when
  the pair was not in contact).

numba caches the machine code of each kernel module keyed by that module's file alone: a
kernel compiled into a caller of another module (and these constants, compiled in as
literals) are not seen to change.  After editing a kernel module or this one, delete
``quasistatic/md/__pycache__`` (a fresh checkout compiles everything anew).
"""

from __future__ import annotations

# ---------------------------------------------------------------- out: sums of a force evaluation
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
#: the sums the pair loop accumulates: out[O_SIG … O_HMAX]
N_ACC = O_HMAX + 1

# ---------------------------------------------------------------- par: float parameters
P_DT = 0  # not read: the current step is dyn[D_DT] (the slot keeps the checkpoint layout)
P_C1, P_C2, P_C3, P_MU, P_ZETA, P_SKIN, P_RMAX = 1, 2, 3, 4, 5, 6, 7  # law (LAW_* codes), damping, list
P_TAU, P_RATECAP, P_VOL = 8, 9, 10  # controller: response time (s), |L_aa| cap (1/s); cell volume (m³)
P_TARGET = 11  # 3 entries: target stresses (Pa, compression positive)
P_RATE = 14  # 3 entries: prescribed L_aa (1/s) on axes not stress-controlled
P_FIRE = 17  # FIRE, 7 entries: dt_max, dt_min, f_inc, f_dec, alpha0, f_alpha, n_min
P_FIRE_DTMAX, P_FIRE_DTMIN, P_FIRE_INC, P_FIRE_DEC, P_FIRE_ALPHA0, P_FIRE_FALPHA, P_FIRE_NMIN = range(17, 24)
P_TAUC = 24  # response time floor, in sound-crossing times of the cell
P_MTOT = 25  # total mass of the grains, kg
N_PAR = 26

# ---------------------------------------------------------------- ipar: integer parameters
I_LAW, I_ISO, I_FIRE = 0, 1, 2  # law code; isotropic control (1) or per axis (0); FIRE on (1)
I_AXIS = 3  # 3 entries: 1 = stress-controlled axis, 0 = prescribed rate
N_IPAR = 6

# ---------------------------------------------------------------- dyn: time stepping
D_DT = 0  # the current time step, s (varies under FIRE)
D_ALPHA = 1  # FIRE mixing parameter
D_NPOS = 2  # FIRE: steps since the power was last negative
D_REBUILD = 3  # 1 when the neighbour list must be rebuilt before the next step
N_DYN = 4

#: law codes (ipar[I_LAW]): 0 Hertz–Mindlin, 1 linear, 2 Hertz–Mindlin without the
#: rescaling of the tangential spring on unloading (an experiment on the incremental law,
#: docs/triaxial.md), 3 Hertz–Mindlin with the contacts' relative velocity taken without its
#: affine part L l (an experiment: what a code that deforms the cell by remapping positions
#: computes).  Hertz–Mindlin: ``c1 = (4/3) E*``, ``c2 = 2 E*``, ``c3 = 8 G*`` (F_N = c1 a h,
#: K_N = c2 a, K_T = c3 a, a = √(R* h)); linear: ``c1 = c2 = kn``, ``c3 = kt``.
LAW_HERTZ, LAW_LINEAR, LAW_HERTZ_NO_RESCALE, LAW_HERTZ_NO_AFFINE = 0, 1, 2, 3

# ---------------------------------------------------------------- scratch block of the force loop
#: pairs per block of the force loop (:func:`quasistatic.md.forces.pair_forces`)
BLOCK = 64
#: rows of the block (each BLOCK doubles, struct of arrays): the inputs gathered per contact,
#: then the outputs of the contact law
(B_LX, B_LY, B_LZ, B_D2, B_RI, B_RJ, B_MI, B_MJ, B_DVX, B_DVY, B_DVZ, B_WIX, B_WIY, B_WIZ, B_WJX, B_WJY, B_WJZ,
 B_TX, B_TY, B_TZ, B_QX, B_QY, B_QZ, B_HP,  # inputs; outputs:
 B_FX, B_FY, B_FZ, B_CX, B_CY, B_CZ, B_LI, B_LJ, B_NX, B_NY, B_NZ, B_H) = range(36)
N_BLOCK_ROWS = 36

# ---------------------------------------------------------------- scratch of the K-part kernels
#: partial sums per grain slice (:mod:`quasistatic.md.parallel`): the 7 kinetic sums, FIRE's 3, or
#: the largest displacement
N_PART = 8
