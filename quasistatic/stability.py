"""Stability of an equilibrated packing: definiteness of the stiffness matrix and its zero modes.

The equilibrium is *stable* when the stiffness matrix K, prestress (geometric) terms
included, is positive definite on the subspace left after removing the trivial modes
(docs/stability.md).  When tangential forces are carried K is not symmetric; the verdict is
then Hill's condition (positive second-order work), i.e. the definiteness of the symmetric
part ½(K + Kᵀ).  Everything is done on the reduced matrix of quasistatic.reduction
(K_r = Qᵀ K Q, rotational unknowns scaled by R so that every entry is in N/m):

* trivial modes removed by Q: the 3 global translations, every DOF of the rattlers, the
  rotations of frictionless grains (p = 3: they carry no stiffness), the free spin of
  frictional grains with two contacts;
* zero modes found in K_r and classified: *rolling mechanisms* (pure rotations that deform
  no contact, e.g. the counter-rotating sublattices of frictional BCC: they move no centre
  and change no force; counted as trivial) and *floppy mechanisms* (zero-stiffness motions
  of the centres: the equilibrium is then marginal to second order);
* negative directions: unstable.

The eigenproblem is K_r y = λ M y with the metric M of :func:`translation_metric`, so that
the eigenvalues are those of K on the complement of the trivial modes, independent of which
grain the reduction pinned (M does not change the signs: Sylvester's law).  Two independent
routes are used: the inertia of K_r − σM by a symmetric (diagonal-pivot) LDLᵀ factorization
(spectrum slicing at σ = ±τ, τ = ZERO_TOL·λ_max), and the lowest eigenpairs by shift-invert
Lanczos (``eigsh``) with a shift proven to lie below the spectrum.  docs/stability.md gives
the derivations and the error analysis behind the tolerances.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import progress as _progress
from .contacts import Contacts, find_contacts
from .equilibrium import grain_forces
from .errors import InputError, StiffnessError
from .laws import Law
from .linalg import factorize
from .packing import Packing
from .static import as_static_system
from .units import html_table

#: Eigenvalues with |λ| ≤ ZERO_TOL·λ_max count as zero.  Rounding of the eigenvalues of a
#: symmetric matrix is ~ c·ε·‖K‖ with ε = 2.2e-16 and c ≲ √n (≤ 1e3 for 1e6 unknowns),
#: i.e. ≲ 1e-13·λ_max; physical small eigenvalues come from the prestress terms,
#: ~F_N/(l K_N) ~ h/d ≥ 1e-7 for any confining pressure above 1 Pa on glass.  1e-10 sits
#: three decades above the one and three below the other.
ZERO_TOL = 1e-10

#: A zero mode whose translational part has norm ≤ ROLLING_TOL (unit-norm mode in scaled
#: coordinates) is a rolling mechanism.  Eigenvector errors are ~ε‖K‖/gap ≲ 1e-9 for gaps ≥ 1e-7 λ_max.
ROLLING_TOL = 1e-6

#: Grains listed for a mode: amplitude ≥ INVOLVED_FRACTION × the largest grain amplitude.
INVOLVED_FRACTION = 0.1
MAX_LISTED_GRAINS = 20

#: Sparse LDLᵀ inertia (SuperLU) is used up to this many reduced unknowns; beyond, the
#: definiteness certificate is a CHOLMOD factorization of K_r + τI.
INERTIA_MAX = 60000

#: Up to this many unknowns, the list of eigenvalues is checked complete by one more slicing
#: (an indefinite LDLᵀ); beyond, a margin of extra eigenpairs is computed instead.
COMPLETENESS_MAX = 20000

#: At most this many eigenpairs are computed by shift-invert Lanczos.
MAX_EIGENPAIRS = 300

#: Overlap below which a contact counts as zero-force ("nearly touching"), relative to the
#: mean overlap; and gap (relative to R_i + R_j) under which a non-touching pair is reported.
ZERO_FORCE_FRACTION = 1e-6
NEAR_GAP = 1e-6

VERDICTS = ("stable", "marginal", "unstable")


@dataclass(frozen=True)
class StabilityResult:
    """Outcome of :func:`stability`.  Stiffnesses in N/m (rotations scaled by R).

    verdict : "stable" | "marginal" | "unstable".
    decided_by : which computations gave it ("inertia", "eigsh", "dense") and whether they agree.
    eigenvalues : (k,) lowest non-trivial eigenvalues of the reduced symmetric matrix, N/m.
    mode_kinds : (k,) "unstable", "floppy" or "positive" for each of them.
    modes : (k, N, 6) the modes in the full DOFs, (u in m, θ in rad), unit norm in (u, Rθ).
    mode_grains : for each mode, the grains of largest amplitude (≥ 10 % of the largest).
    zero_modes : counts of trivial and zero modes by nature (see :data:`ZERO_MODE_KINDS`).
    floppy_grains : grains taking part in the floppy subspace (basis independent).
    inertia : (negative, zero, positive) counts of K_r eigenvalues below −τ, within ±τ, above τ,
        τ = ``zero_threshold``; None when the LDLᵀ route was not used.
    margin : lowest non-trivial eigenvalue / typical stiffness (mean diagonal of K_r).
    condition : λ_max / |λ_min| over the non-trivial spectrum (inf if a zero mode remains).
    hyperstaticity : h = N_f − (p N' − n_kin), the dimension of the self-stress space of the
        backbone (N_f force unknowns, n_kin = kinematic zero modes of the prestress-free K).
    isostaticity : frictionless only: ``coordination_backbone`` z*, ``coordination_backbone_minus_6``
        z* − 6, ``contact_excess`` N_c − (3N' − 3).
    """

    verdict: str
    decided_by: str
    reliable: bool
    prestress: bool
    frictionless: bool
    asymmetry: float
    n_particles: int
    n_contacts: int
    n_backbone_contacts: int
    n_rattlers: int
    n_unknowns: int
    inertia: tuple | None
    eigenvalues: np.ndarray
    mode_kinds: tuple
    mode_grains: tuple
    modes: np.ndarray = field(repr=False)
    zero_modes: dict = field(default_factory=dict)
    floppy_grains: tuple = ()
    unstable_grains: tuple = ()
    lowest_eigenvalue: float = float("nan")
    largest_eigenvalue: float = float("nan")
    typical_stiffness: float = float("nan")
    zero_threshold: float = float("nan")
    margin: float = float("nan")
    condition: float = float("nan")
    force_unknowns: int = 0
    equations: int = 0
    kinematic_modes: int = 0
    hyperstaticity: int = 0
    coordination_backbone: float = 0.0
    isostaticity: dict | None = None
    zero_force_contacts: int = 0
    near_contacts: int = 0
    force_residual: float = float("nan")
    notes: tuple = ()
    symmetric: bool = True  # K_r symmetric to rounding (quasistatic.reduction.is_symmetric)

    @property
    def is_stable(self) -> bool:
        return self.verdict == "stable"

    def to_dict(self) -> dict:
        """JSON-ready dict (mode vectors left out: see :func:`save_modes`; inf/nan → None)."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "modes"}
        d["eigenvalues"] = [float(v) for v in self.eigenvalues]
        d["mode_kinds"] = list(self.mode_kinds)
        d["mode_grains"] = [list(g) for g in self.mode_grains]
        d["floppy_grains"] = list(self.floppy_grains)
        d["unstable_grains"] = list(self.unstable_grains)
        d["inertia"] = list(self.inertia) if self.inertia is not None else None
        d["notes"] = list(self.notes)
        # strict JSON has no inf/nan: an undefined condition or margin becomes null
        for k, val in d.items():
            if isinstance(val, float) and not np.isfinite(val):
                d[k] = None
        return d

    def _repr_html_(self) -> str:
        return html_table(f"StabilityResult: {self.n_particles} grains, {self.n_contacts} contacts", [
            ("verdict", self.verdict, None), ("reliable", self.reliable, None), ("decided by", self.decided_by, None),
            ("lowest eigenvalue", self.lowest_eigenvalue, "lowest_eigenvalue"),
            ("margin λ_min/⟨K_ii⟩", self.margin, "margin"), ("condition", self.condition, "condition"),
            ("floppy mechanisms", self.zero_modes.get("floppy", 0), None),
            ("rolling mechanisms", self.zero_modes.get("rolling", 0), None),
            ("rattlers", self.n_rattlers, None), ("hyperstaticity h", self.hyperstaticity, None),
            ("backbone coordination z*", self.coordination_backbone, "coordination_backbone"),
            ("max net force / ⟨F_N⟩", self.force_residual, "force_residual")])

    def __repr__(self) -> str:
        z = self.zero_modes
        return (
            f"StabilityResult({self.verdict}, lowest eigenvalue {self.lowest_eigenvalue:.4g} N/m, "
            f"margin {self.margin:.3g}, floppy {z.get('floppy', 0)}, rolling {z.get('rolling', 0)}, "
            f"rattlers {self.n_rattlers}, h = {self.hyperstaticity}, by {self.decided_by})"
        )


ZERO_MODE_KINDS = ("global_translations", "rattler_dofs", "free_rotations", "two_contact_spins", "rolling",
                   "floppy")


# -- linear algebra on the reduced symmetric matrix ------------------------------------------------
def count_below(a: sp.spmatrix, sigma: float, u: np.ndarray | None = None, n_active: int = 1,
                cache: dict | None = None) -> tuple[int, bool]:
    """Number of eigenvalues below ``sigma`` of the symmetric ``a`` (n, n), by Sylvester's law.

    With ``u`` (n, 3), of the generalized problem a y = λ M y, M = I − u uᵀ/n_active (see
    :func:`translation_metric`): the count is the inertia of a − σM = B + c u uᵀ (B = a − σI,
    c = σ/n_active), obtained from that of B and of the 3×3 matrix −I/c − uᵀB⁻¹u by the
    Haynsworth identity for the bordered matrix [[B, u], [uᵀ, −I/c]].
    B is factorized as LDLᵀ by SuperLU restricted to diagonal pivots (symmetric ordering), so
    its negative pivots count its negative eigenvalues.  Returns (count, ok); ok is False when
    SuperLU had to leave the diagonal (the count is then not an inertia) or met a zero pivot.
    ``cache`` (dict) receives the Cholesky factor of B under the key σ when B is definite.
    """
    n = a.shape[0]
    m = sp.csc_matrix(a - sigma * sp.identity(n, format="csc"))
    try:  # fast path: B positive definite (the common case), no negative pivot to count
        factor = factorize(m)
        count, ok, solve = 0, True, factor.solve
        if cache is not None:
            cache[sigma] = factor
    except StiffnessError:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                lu = spla.splu(m, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                               options={"SymmetricMode": True})
        except RuntimeError:  # exactly singular: sigma is an eigenvalue
            return -1, False
        d = lu.U.diagonal()
        ok = bool(np.array_equal(lu.perm_r, lu.perm_c)) and bool(np.all(d != 0))
        count, solve = int(np.count_nonzero(d < 0)), lu.solve
    if u is not None and sigma != 0.0:
        c = sigma / n_active
        schur = -np.eye(u.shape[1]) / c - u.T @ solve(u)
        count += int(np.count_nonzero(np.linalg.eigvalsh(0.5 * (schur + schur.T)) < 0))
        count -= u.shape[1] if c > 0 else 0
    return count, ok


def translation_metric(q: sp.csr_matrix, radii: np.ndarray, p: int, active: np.ndarray) -> np.ndarray:
    """U (nred, 3) of the metric M = I − U Uᵀ / N' on the reduced unknowns.

    yᵀ M y is the squared norm, in scaled coordinates (u, Rθ), of the representative of
    x = Q y with zero mean translation over the N' non-rattlers (the minimum-norm motion
    modulo a global translation).  With it, the eigenvalues of K_r y = λ M y are those of
    K on the complement of the trivial modes, whichever grain the reduction pinned.
    """
    n = radii.size
    s = np.ones((n, p))
    if p == 6:
        s[:, 3:] = radii[:, None]
    sq = sp.diags(s.reshape(-1)) @ q  # orthonormal columns
    t = np.zeros((n, p, 3))
    for a in range(3):
        t[active, a, a] = 1.0
    return np.asarray(sq.T @ t.reshape(n * p, 3))


def _metric_dense(u: np.ndarray, n_active: int) -> np.ndarray:
    return np.eye(u.shape[0]) - u @ u.T / n_active


def _lowest_pairs(a: sp.csr_matrix, u: np.ndarray, n_active: int, k: int, sigma: float, rng_seed: int = 0,
                  factor=None):
    """The k lowest eigenpairs of K_r y = λ M y (M = I − U Uᵀ/N'), ascending, M-orthonormal.

    Shift-invert Lanczos with a shift ``sigma`` below the spectrum, so that A − σM is positive
    definite; (A − σM)⁻¹ = (B + c U Uᵀ)⁻¹, B = A − σI, c = σ/N', is applied by a CHOLMOD
    factorization of B and the Woodbury identity.  Dense ``eigh`` when n is small.
    """
    import scipy.linalg as sla

    n = a.shape[0]
    if n <= max(2 * k + 2, 60):
        from .resources import require_memory  # matrix, metric, eigenvectors, LAPACK workspace

        require_memory(5 * 8.0 * n * n, f"the dense eigensolution of a {n}-unknown matrix")
        w, v = sla.eigh(a.toarray(), _metric_dense(u, n_active))
        return w[:k], v[:, :k], "dense"
    f = factor if factor is not None else factorize(a - sigma * sp.identity(n, format="csr"))
    c = sigma / n_active
    z = f.solve(u)  # B⁻¹ U (n, 3)
    small = np.linalg.inv(np.eye(u.shape[1]) / c + u.T @ z)

    def opinv(v):
        bv = f.solve(v)
        return bv - z @ (small @ (u.T @ bv))

    def metric(v):
        return v - u @ (u.T @ v) / n_active

    op = spla.LinearOperator((n, n), matvec=opinv, dtype=float)
    mop = spla.LinearOperator((n, n), matvec=metric, dtype=float)
    v0 = np.random.default_rng(rng_seed).standard_normal(n)
    ncv = min(n - 1, max(2 * k + 1, 20))
    while True:
        try:
            w, v = spla.eigsh(a, k=k, M=mop, sigma=sigma, which="LM", OPinv=op, v0=v0, tol=1e-12,
                              ncv=ncv, maxiter=5000)
            break
        except spla.ArpackNoConvergence:
            # a degenerate cluster wider than the Krylov space (the floppy modes of a lattice,
            # many times k) stalls Lanczos: a wider space resolves it, dense as a last resort
            if ncv < n - 1:
                ncv = min(n - 1, 4 * ncv)
                continue
            from .resources import require_memory

            require_memory(5 * 8.0 * n * n, f"the dense eigensolution of a {n}-unknown matrix")
            w, v = sla.eigh(a.toarray(), _metric_dense(u, n_active))
            return w[:k], v[:, :k], "dense"
    order = np.argsort(w)
    return w[order], v[:, order], "eigsh"


def _largest(a: sp.csr_matrix) -> float:
    """λ_max of the symmetric ``a``: Lanczos at the top end, the Gershgorin bound as fallback."""
    bound = float(abs(a).sum(axis=1).max()) if a.shape[0] else 0.0
    if a.shape[0] < 10:
        return float(np.linalg.eigvalsh(a.toarray())[-1]) if a.shape[0] else 0.0
    try:
        # a random start: a uniform one is orthogonal to the top modes of symmetric lattices
        v0 = np.random.default_rng(1).standard_normal(a.shape[0])
        w = spla.eigsh(a, k=1, which="LA", tol=1e-8, v0=v0, maxiter=5000, return_eigenvectors=False)
        return float(w[0])
    except spla.ArpackNoConvergence:
        return bound


# -- helpers ---------------------------------------------------------------------------------------
def _scaled_full(q: sp.csr_matrix, y: np.ndarray, radii: np.ndarray, p: int, active: np.ndarray) -> np.ndarray:
    """Full DOF vectors in scaled coordinates (u, Rθ) (ndof, k) of reduced vectors y (nred, k).

    The reduction pins one grain, so ``Q y`` is one representative of a class of motions
    equal up to a global translation (which costs nothing); the representative returned
    has zero mean translation over the non-rattlers (``active`` (N,) bool), so that a
    motion of a few grains does not show up as "everything else moves the other way".
    """
    n = radii.size
    x = np.asarray(q @ y).reshape(n, p, -1).copy()
    if p == 6:
        x[:, 3:, :] *= radii[:, None, None]
    x[active, :3, :] -= x[active, :3, :].mean(axis=0)
    return x.reshape(n * p, -1)


def _grain_amplitudes(xs: np.ndarray, n: int, p: int) -> np.ndarray:
    """(k, N) norm of each grain's part of each scaled full vector xs (ndof, k)."""
    return np.sqrt(np.sum(xs.T.reshape(xs.shape[1], n, p) ** 2, axis=2))


def _involved(amp: np.ndarray) -> tuple:
    top = amp.max()
    if not top > 0:
        return ()
    idx = np.nonzero(amp >= INVOLVED_FRACTION * top)[0]
    idx = idx[np.argsort(-amp[idx], kind="stable")][:MAX_LISTED_GRAINS]
    return tuple(int(g) for g in idx)


def _to_modes(xs: np.ndarray, radii: np.ndarray, p: int) -> np.ndarray:
    """(k, N, 6) modes in physical units (u m, θ rad) from scaled full vectors (ndof, k)."""
    n = radii.size
    k = xs.shape[1]
    out = np.zeros((k, n, 6))
    out[:, :, :p] = xs.T.reshape(k, n, p)
    if p == 6:
        out[:, :, 3:] /= radii[None, :, None]
    return out


def _near_contacts(packing: Packing, law: Law, n_contacts: int) -> int:
    """Pairs not in contact but within a gap NEAR_GAP·(R_i + R_j): they would touch under an
    infinitesimal compression and carry no force yet."""
    grown = replace(packing, radii=packing.radii * (1.0 + NEAR_GAP), contact_forces=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return len(find_contacts(grown, law, use_carried_forces=False, max_overlap=1.0)) - n_contacts


# -- the analysis ----------------------------------------------------------------------------------
def stability(
    packing,
    *,
    law: Law | None = None,
    contacts: Contacts | None = None,
    prestress: bool | None = None,
    sliding: str | None = None,
    n_modes: int = 6,
    method: str = "auto",
    zero_tol: float = ZERO_TOL,
    progress: bool = False,
) -> StabilityResult:
    """Stability of the equilibrium of ``packing`` (see module docstring and docs/stability.md).

    Parameters
    ----------
    packing : a Packing, or a :class:`quasistatic.static.StaticSystem` (then ``law``,
        ``contacts``, ``prestress``, ``sliding`` are those it was built with).
    law : overrides the packing's contact law (e.g. a frictionless one).
    contacts : precomputed contacts (default: :func:`find_contacts` with ``law``).
    prestress : include the geometric terms of the carried forces (default) or not.
    sliding : "elastic" or "free" (K_T = 0 on contacts at the Coulomb limit).
    n_modes : number of lowest positive eigenpairs reported beyond the unstable and floppy ones.
    method : "auto" (inertia and eigenvalues; inertia skipped above INERTIA_MAX unknowns),
        "both", "inertia" (counts only; eigenvalues still computed for the report when
        n_modes > 0) or "eigsh".
    zero_tol : eigenvalues within ±zero_tol·λ_max are zero.
    progress : show its stages (stiffness matrix, largest eigenvalue, inertia, eigenpairs,
        modes) as a bar on stderr, on a terminal (quasistatic.progress).

    Raises InputError on duplicate grains or unphysical overlaps (from find_contacts), and
    SingularStiffnessError when no grain carries force.
    """
    with _progress.bar(len(STAGES), STAGES[0], unit="stage", quiet=not progress) as bar:
        result = _stability(packing, law=law, contacts=contacts, prestress=prestress, sliding=sliding,
                            n_modes=n_modes, method=method, zero_tol=zero_tol, bar=bar)
        bar.set(len(STAGES))
    return result


#: the stages of :func:`stability`, as its progress bar names them
STAGES = ("stability: stiffness matrix", "stability: largest eigenvalue", "stability: inertia (LDLᵀ)",
          "stability: lowest eigenpairs", "stability: zero modes")


def _stage(bar, k: int) -> None:
    """Stage k of :data:`STAGES` begins (the ones before it are done)."""
    bar.set(k)
    bar.describe(STAGES[k])


def _stability(packing, *, law, contacts, prestress, sliding, n_modes, method, zero_tol, bar) -> StabilityResult:
    if method not in ("auto", "both", "inertia", "eigsh"):
        raise InputError(f"method must be 'auto', 'both', 'inertia' or 'eigsh', got {method!r}")
    if not (isinstance(n_modes, (int, np.integer)) and n_modes >= 0):
        raise InputError(f"n_modes must be a non-negative integer, got {n_modes!r}")
    st = as_static_system(packing, law=law, contacts=contacts, prestress=prestress, sliding=sliding)
    packing, contacts, law, prestress, sliding = st.packing, st.contacts, st.law, st.prestress, st.sliding
    if len(contacts) == 0:
        raise InputError("packing has no contacts: every grain is a rattler, there is no equilibrium to test")
    frictionless = st.frictionless
    n = packing.n
    system = st.stiffness
    p = system.dofs_per_particle
    red = st.reduction
    q = red.Q
    ks = st.symmetric_part  # Hill's condition: the symmetric part
    nred = ks.shape[0]
    notes = []
    asym = system.asymmetry() if prestress else 0.0
    if not st.is_symmetric:  # above rounding: tangential forces are carried
        notes.append(f"K is not symmetric (tangential prestress, asymmetry {asym:.1e}): "
                     "the symmetric part is judged (Hill's condition)")

    active = ~red.rattlers
    n_active = int(active.sum())
    umetric = translation_metric(q, packing.radii, p, active)
    _stage(bar, 1)
    lam_max = _largest(ks) if nred else 0.0
    k_typ = float(np.mean(ks.diagonal())) if nred else 0.0
    tau = zero_tol * lam_max

    # 1. inertia by spectrum slicing: n(λ < −τ) and n(λ < τ)
    _stage(bar, 2)
    use_inertia = method in ("both", "inertia") or (method == "auto" and nred <= INERTIA_MAX)
    inertia = None
    factors = {}
    if use_inertia and nred:
        below_minus, ok1 = count_below(ks, -tau, umetric, n_active, cache=factors)
        below_plus, ok2 = count_below(ks, tau, umetric, n_active)
        inertia_ok = ok1 and ok2
        if inertia_ok:
            inertia = (below_minus, below_plus - below_minus, nred - below_plus)
        else:
            notes.append("the LDLᵀ inertia was not reliable (off-diagonal pivot or exact zero pivot)")
    negative_certified = None
    if inertia is None and nred:  # definiteness certificate: Cholesky of K_r + τI
        try:
            factorize(ks + tau * sp.identity(nred, format="csr"))
            negative_certified = 0
        except StiffnessError:
            negative_certified = 1

    # 2. lowest eigenpairs by shift-invert, with a shift below the whole spectrum
    _stage(bar, 3)
    eig_wanted = method != "inertia" or n_modes > 0
    w = np.zeros(0)
    v = np.zeros((nred, 0))
    eig_route = None
    if eig_wanted and nred:
        if inertia is not None:
            k_eig = inertia[0] + inertia[1] + n_modes
        else:
            k_eig = n_modes + 24
        k_eig = int(min(max(k_eig, 1), MAX_EIGENPAIRS, nred))
        if (inertia is not None and inertia[0] == 0) or negative_certified == 0:
            sigma = -tau  # certified: no eigenvalue below −τ
        else:
            # K = K0 + G with K0 ⪰ 0 (no prestress): in scaled full coordinates λ_min ≥ −‖G‖_∞
            # (Gershgorin), and the spectrum on the complement of the trivial modes lies within
            # that of the full matrix (Cauchy interlacing)
            k0 = st.prestress_free.K
            dsc = np.ones((n, p))
            if p == 6:
                dsc[:, 3:] = 1.0 / packing.radii[:, None]
            dsc = sp.diags(dsc.reshape(-1))
            g = dsc @ (system.K - k0) @ dsc
            g = 0.5 * (g + g.T)
            sigma = -(1.001 * float(abs(g).sum(axis=1).max()) + 10.0 * tau)
        # Lanczos may miss copies of a degenerate eigenvalue (lattices: 12-fold clusters):
        # compute more than needed, then check by slicing that none below the last kept is missing
        k_try = min(nred, k_eig + max(6, k_eig // 2))
        for _ in range(6):
            w, v, eig_route = _lowest_pairs(ks, umetric, n_active, k_try, sigma, factor=factors.get(sigma))
            if eig_route == "dense" or inertia is None or nred > COMPLETENESS_MAX:
                break
            top = w[k_eig - 1] + 1e-8 * lam_max
            expected, ok = count_below(ks, top, umetric, n_active)
            if ok and int(np.count_nonzero(w < top)) >= expected:
                break
            k_try = min(nred, 2 * k_try)
        else:
            notes.append("some eigenvalues may be missing from the list (degenerate clusters)")
        w, v = w[:k_eig], v[:, :k_eig]

    # 3. classify: negative, zero (rolling / floppy), positive
    _stage(bar, 4)
    radii = packing.radii
    neg = w < -tau
    zero = np.abs(w) <= tau
    vz = v[:, zero]
    xs_zero = _scaled_full(q, vz, radii, p, active) if vz.shape[1] else np.zeros((n * p, 0))
    n_rolling = n_floppy = 0
    floppy_vecs = np.zeros((n * p, 0))
    floppy_red = np.zeros((nred, 0))
    if vz.shape[1]:
        if p == 6:
            trans = xs_zero.reshape(n, 6, -1)[:, :3, :].reshape(3 * n, -1)
            _, s, vt = np.linalg.svd(trans, full_matrices=True)
            s_full = np.zeros(vz.shape[1])
            s_full[: s.size] = s
            floppy_idx = s_full > ROLLING_TOL
            basis = vt.T
            floppy_red = vz @ basis[:, floppy_idx]
            n_floppy = int(floppy_idx.sum())
            n_rolling = vz.shape[1] - n_floppy
        else:
            floppy_red = vz
            n_floppy = vz.shape[1]
        floppy_vecs = _scaled_full(q, floppy_red, radii, p, active)
    if inertia is not None and vz.shape[1] < inertia[1]:
        notes.append(f"{inertia[1]} zero modes counted, {vz.shape[1]} computed and classified "
                     f"(MAX_EIGENPAIRS = {MAX_EIGENPAIRS})")
        n_floppy += inertia[1] - vz.shape[1]  # unclassified zero modes are counted as floppy (conservative)

    pos = w > tau
    pos_idx = np.nonzero(pos)[0][:n_modes]
    kept_red = np.hstack([v[:, neg], floppy_red, v[:, pos_idx]])
    kept_w = np.concatenate([w[neg], np.zeros(floppy_red.shape[1]), w[pos_idx]])
    # floppy modes keep their Rayleigh quotients (≈ 0) rather than a nominal zero
    if floppy_red.shape[1]:
        fr = floppy_red
        mfr = fr - umetric @ (umetric.T @ fr) / n_active
        kept_w[int(neg.sum()): int(neg.sum()) + fr.shape[1]] = (np.einsum("ik,ik->k", fr, ks @ fr)
                                                               / np.einsum("ik,ik->k", fr, mfr))
    kinds = ("unstable",) * int(neg.sum()) + ("floppy",) * floppy_red.shape[1] + ("positive",) * pos_idx.size
    xs_kept = _scaled_full(q, kept_red, radii, p, active) if kept_red.shape[1] else np.zeros((n * p, 0))
    amps = _grain_amplitudes(xs_kept, n, p) if kept_red.shape[1] else np.zeros((0, n))
    mode_grains = tuple(_involved(a) for a in amps)
    modes = _to_modes(xs_kept, radii, p) if kept_red.shape[1] else np.zeros((0, n, 6))

    def participation(xs):
        if not xs.shape[1]:
            return ()
        # weight of each grain in the subspace (basis independent: the diagonal of its
        # projector, summed over the grain's DOFs); listed if amplitude ≥ 10 % of the largest
        part = np.sum(_grain_amplitudes(xs, n, p) ** 2, axis=0)
        return tuple(int(g) for g in np.nonzero(part >= INVOLVED_FRACTION**2 * part.max())[0])

    floppy_grains = participation(floppy_vecs)
    unstable_grains = participation(_scaled_full(q, v[:, neg], radii, p, active)) if neg.any() else ()

    # 4. verdict, and agreement of the two routes
    n_neg_eig = int(neg.sum())
    n_neg = inertia[0] if inertia is not None else (n_neg_eig if eig_route else negative_certified)
    if n_neg:
        verdict = "unstable"
    elif n_floppy:
        verdict = "marginal"
    else:
        verdict = "stable"
    routes = []
    agree = True
    if inertia is not None:
        routes.append("inertia (Sylvester slicing)")
    elif negative_certified is not None:
        routes.append("Cholesky certificate")
    if eig_route:
        routes.append("shift-invert eigsh" if eig_route == "eigsh" else "dense eigh")
        if inertia is not None:
            # every negative and zero eigenvalue must have been computed, with the same counts
            agree = n_neg_eig == inertia[0] and int(zero.sum()) == min(inertia[1], vz.shape[1])
            if int(zero.sum()) < inertia[1] and len(w) == k_eig and k_eig < MAX_EIGENPAIRS:
                agree = False
        elif negative_certified is not None:
            agree = (n_neg_eig > 0) == (negative_certified > 0)
    decided_by = " + ".join(routes) + (" (agree)" if agree and len(routes) > 1 else "")
    if not agree:
        decided_by += " (DISAGREE)"
        notes.append("the eigenvalue and inertia routes disagree: the verdict follows the inertia count")

    nontrivial = kept_w
    lam_min = float(nontrivial.min()) if nontrivial.size else float("nan")
    margin = lam_min / k_typ if k_typ else float("nan")
    condition = lam_max / abs(lam_min) if nontrivial.size and abs(lam_min) > tau else float("inf")
    # reliable: the routes agree and the lowest eigenvalue is far from the zero threshold,
    # or the zero modes are exact to rounding (floppy modes: verdict marginal by structure)
    reliable = bool(agree and (verdict == "marginal" or not nontrivial.size or abs(lam_min) > 100.0 * tau))

    # 5. counting: zero modes, hyperstaticity, isostaticity
    back = st.backbone
    n_ratt = int(red.rattlers.sum())
    zero_modes = {
        "global_translations": 3,
        "rattler_dofs": n_ratt * p,
        "free_rotations": 3 * n if p == 3 else 0,
        "two_contact_spins": int(red.spin_modes.size),
        "rolling": int(n_rolling),
        "floppy": int(n_floppy),
    }
    from .assembly import contact_stiffnesses

    _, kt = contact_stiffnesses(packing, st.backbone_contacts, law, sliding)
    unknowns_per_contact = np.where(kt > 0, 3, 1) if p == 6 else np.ones(int(back.sum()), int)
    n_force = int(unknowns_per_contact.sum())
    n_eq = p * n_active
    if prestress:  # kinematic modes are those of the prestress-free matrix
        k0 = st.prestress_free.K
        k0r = (q.T @ k0 @ q).tocsr()
        k0r = (0.5 * (k0r + k0r.T)).tocsr()
        tau0 = zero_tol * _largest(k0r)
        null0, ok = count_below(k0r, tau0) if nred <= INERTIA_MAX else (-1, False)
        if not ok:
            null0 = n_rolling + n_floppy
            notes.append("kinematic zero modes for the hyperstaticity taken from the prestressed matrix")
    else:
        null0 = (inertia[1] if inertia is not None else n_rolling + n_floppy)
    n_kin = 3 + int(red.spin_modes.size) + int(null0)
    h = n_force - (n_eq - n_kin)
    zstar = st.coordination_backbone
    iso = None
    if frictionless:
        nc = int(back.sum())
        iso = {"coordination_backbone": zstar, "coordination_backbone_minus_6": zstar - 6.0,
               "contact_excess": nc - (3 * n_active - 3)}

    # 6. contacts that carry (almost) no force
    mean_h = float(np.mean(contacts.overlap))
    fmean = float(np.mean(np.abs(contacts.normal_force)))
    bc = st.backbone_contacts
    zero_force = int(np.count_nonzero((bc.overlap <= ZERO_FORCE_FRACTION * mean_h)
                                      | (np.abs(bc.normal_force) <= ZERO_FORCE_FRACTION * fmean)))
    near = _near_contacts(packing, law, len(contacts))
    if zero_force:
        notes.append(f"{zero_force} contact(s) carry almost no force (overlap or F_N below "
                     f"{ZERO_FORCE_FRACTION:g} of the mean): they are kept with their tangent stiffness")
    if near:
        notes.append(f"{near} pair(s) are within a gap of {NEAR_GAP:g}(R_i+R_j) without touching: "
                     "not contacts, they would become ones under an infinitesimal compression")
    force, _ = grain_forces(contacts, radii)
    fres = float(np.linalg.norm(force[active], axis=1).max() / fmean) if fmean > 0 else float("inf")

    return StabilityResult(
        verdict=verdict, decided_by=decided_by, reliable=reliable, prestress=prestress, frictionless=frictionless,
        asymmetry=float(asym), n_particles=n, n_contacts=len(contacts), n_backbone_contacts=int(back.sum()),
        n_rattlers=n_ratt, n_unknowns=int(nred), inertia=inertia, eigenvalues=np.asarray(kept_w),
        mode_kinds=kinds, mode_grains=mode_grains, modes=modes, zero_modes=zero_modes,
        floppy_grains=floppy_grains, unstable_grains=unstable_grains, lowest_eigenvalue=lam_min,
        largest_eigenvalue=float(lam_max), typical_stiffness=k_typ, zero_threshold=float(tau), margin=float(margin),
        condition=float(condition), force_unknowns=n_force, equations=n_eq, kinematic_modes=n_kin,
        hyperstaticity=int(h), coordination_backbone=float(zstar), isostaticity=iso,
        zero_force_contacts=zero_force, near_contacts=int(near), force_residual=fres, notes=tuple(notes),
        symmetric=st.is_symmetric,
    )


def reduced_symmetric_matrix(packing, *, law: Law | None = None, contacts: Contacts | None = None,
                             prestress: bool | None = None, sliding: str | None = None):
    """(K_s, Q): the reduced symmetric matrix ½(K_r + K_rᵀ) (nred, nred) CSR, N/m, and the
    reduction Q (ndof, nred) that :func:`stability` judges — to check it independently.
    ``packing``: a Packing or a StaticSystem."""
    st = as_static_system(packing, law=law, contacts=contacts, prestress=prestress, sliding=sliding)
    return st.symmetric_part, st.reduction.Q


def save_modes(result: StabilityResult, packing: Packing, path) -> None:
    """Write the lowest non-trivial modes to ``path`` (.npz), atomically.

    Arrays: eigenvalues (k,) N/m; kinds (k,) str; displacements (k, N, 3) m and rotations
    (k, N, 3) rad (unit norm in (u, Rθ)); positions (N, 3) m; radii (N,) m; box (3, 3) m
    (columns = cell vectors); floppy_grains; verdict.
    """
    from pathlib import Path

    from .io import atomic_path

    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise InputError(f"{path}: modes are written as .npz (numpy archive); give a name ending in .npz")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:  # a file object: np.savez would append ".npz" to a name
            np.savez(
                fh, eigenvalues=result.eigenvalues, kinds=np.array(result.mode_kinds, dtype=str),
                displacements=result.modes[:, :, :3], rotations=result.modes[:, :, 3:],
                positions=packing.positions, radii=packing.radii, box=packing.box.matrix,
                floppy_grains=np.array(result.floppy_grains, dtype=np.int64), verdict=np.array(result.verdict),
            )


from ._verbs import callable_module  # noqa: E402  (qs.stability(...) calls the verb: quasistatic._verbs)

callable_module(__name__, "stability")
