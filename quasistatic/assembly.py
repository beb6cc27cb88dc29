"""Stiffness matrix of a packing and its coupling to a homogeneous strain of the cell.

Derivation: docs/theory.md.  Summary of the conventions:

* DOFs, grain-major: grain g owns ``x[p*g : p*g+p]`` = (u_g, θ_g) with p = 6 (3
  translations in m, 3 small rotations in rad), or p = 3 (translations only) for
  frictionless contacts, where rotations carry no stiffness.
* Strain ε: small symmetric strain of the cell, contraction positive, engineering Voigt
  vector (ε11, ε22, ε33, 2ε23, 2ε13, 2ε12).  Centres and cell follow r → (I − ε) r, plus
  the grain displacements u.  Stress σ: Cauchy (Love–Weber) stress in the deformed
  configuration, compression positive, Voigt (σ11, σ22, σ33, σ23, σ13, σ12).
* ``K`` (ndof, ndof) gives the external forces and torques needed to hold an increment
  x: ΔF_ext = K x.  At fixed cell, relaxation solves K x = Ξ ε.
* The stress increment is V Δσ = D x + V C_aff ε, so the relaxed tangent tensor is
  C = C_aff + D K⁻¹ Ξ / V (the non-affine correction, negative semidefinite when K is
  symmetric).

Each contact contributes through its 9×9 Jacobian J mapping (Δl, θ_i, θ_j) — relative
displacement of the centres and the two rotations — to the increments of (f, Γ_i, Γ_j):
the force by i on j and the torques on i and j.  The terms proportional to the carried
forces (F_N/|l|, F_T) are the geometric ("prestress") terms, dropped with
``prestress=False`` together with the stress-measure terms σ tr ε and f ⊗ Δl.
The tangential force is incremental: dF_T = −K_T δ_T, transported with the contact frame
(rotation n × dn and the pair's mean spin about n), so the full K is not symmetric when
tangential forces are carried.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .backbone import backbone_contacts
from .backbone import rattlers as find_rattlers
from .contacts import Contacts, find_contacts
from .errors import InputError
from .laws import Law, is_frictionless, reduced_radius
from .packing import Packing

VOIGT_PAIRS = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))
SLIDING_MODES = ("elastic", "free")


def _cross_matrix(v: np.ndarray) -> np.ndarray:
    """[v]_× (n, 3, 3) such that [v]_× w = v × w."""
    z = np.zeros(v.shape[0])
    return np.stack(
        [np.stack([z, -v[:, 2], v[:, 1]], -1), np.stack([v[:, 2], z, -v[:, 0]], -1),
         np.stack([-v[:, 1], v[:, 0], z], -1)], axis=1,
    )


def strain_operator(branch: np.ndarray) -> np.ndarray:
    """L (nc, 3, 6) with (ε l) = L ε_Voigt for engineering Voigt strains."""
    l1, l2, l3 = branch[:, 0], branch[:, 1], branch[:, 2]
    z = np.zeros_like(l1)
    return np.stack(
        [np.stack([l1, z, z, z, 0.5 * l3, 0.5 * l2], -1),
         np.stack([z, l2, z, 0.5 * l3, z, 0.5 * l1], -1),
         np.stack([z, z, l3, 0.5 * l2, 0.5 * l1, z], -1)], axis=1,
    )


def voigt(tensor: np.ndarray) -> np.ndarray:
    """Voigt vector (…, 6) of the symmetric part of (…, 3, 3) tensors."""
    t = 0.5 * (tensor + np.swapaxes(tensor, -1, -2))
    return np.stack([t[..., a, b] for a, b in VOIGT_PAIRS], -1)


def contact_stiffnesses(packing: Packing, contacts: Contacts, law: Law | None = None, sliding: str = "elastic"):
    """K_N, K_T (nc,) in N/m at each contact's overlap; K_T = 0 on sliding contacts if sliding='free'."""
    if sliding not in SLIDING_MODES:
        raise InputError(f"sliding must be one of {SLIDING_MODES}, got {sliding!r}")
    law = packing.material.law if law is None else law
    r = packing.radii
    rstar = reduced_radius(r[contacts.i], r[contacts.j])
    kn = np.asarray(law.normal_stiffness(contacts.overlap, rstar), dtype=float)
    kt = np.asarray(law.tangential_stiffness(contacts.overlap, rstar), dtype=float)
    if is_frictionless(law):
        kt = np.zeros_like(kt)
    elif sliding == "free":
        kt = np.where(contacts.sliding, 0.0, kt)
    return kn, kt


def contact_jacobians(packing: Packing, contacts: Contacts, kn, kt, prestress: bool = True) -> np.ndarray:
    """J (nc, 9, 9): d(f, Γ_i, Γ_j)/d(Δl, θ_i, θ_j) of each contact (see docs/theory.md §3)."""
    nc = len(contacts)
    n = contacts.normal
    length = contacts.length
    li, lj = contacts.lever_arms(packing.radii)
    eye = np.eye(3)
    nn = n[:, :, None] * n[:, None, :]
    proj = eye - nn
    nx = _cross_matrix(n)
    nxnx = nx @ nx
    kn_, kt_ = kn[:, None, None], kt[:, None, None]
    li_, lj_ = li[:, None, None], lj[:, None, None]
    j = np.zeros((nc, 9, 9))
    a = -kn_ * nn - kt_ * proj
    bi = -li_ * kt_ * nx
    bj = -lj_ * kt_ * nx
    gil = li_ * kt_ * nx
    gjl = lj_ * kt_ * nx
    gii, gij = li_ * li_ * kt_ * nxnx, li_ * lj_ * kt_ * nxnx
    gji, gjj = lj_ * li_ * kt_ * nxnx, lj_ * lj_ * kt_ * nxnx
    if prestress:
        fn = contacts.normal_force[:, None, None]
        t = contacts.tangential_force
        inv_l = (1.0 / length)[:, None, None]
        nt = np.cross(n, t)
        nt_n = nt[:, :, None] * n[:, None, :]  # (n×T) nᵀ
        t_n = t[:, :, None] * n[:, None, :]  # T nᵀ
        txp = _cross_matrix(t) @ proj
        a = a + fn * inv_l * proj - inv_l * (n[:, :, None] * t[:, None, :])
        bi = bi + 0.5 * nt_n
        bj = bj + 0.5 * nt_n
        gil = gil - 0.5 * nt_n + li_ * inv_l * txp
        gjl = gjl - 0.5 * nt_n + lj_ * inv_l * txp
        gii, gij = gii + 0.5 * li_ * t_n, gij + 0.5 * li_ * t_n
        gji, gjj = gji + 0.5 * lj_ * t_n, gjj + 0.5 * lj_ * t_n
    j[:, 0:3, 0:3], j[:, 0:3, 3:6], j[:, 0:3, 6:9] = a, bi, bj
    j[:, 3:6, 0:3], j[:, 3:6, 3:6], j[:, 3:6, 6:9] = gil, gii, gij
    j[:, 6:9, 0:3], j[:, 6:9, 3:6], j[:, 6:9, 6:9] = gjl, gji, gjj
    return j


def _expansion(p: int) -> np.ndarray:
    """E (m, 2p): local grain DOFs (u_i, θ_i, u_j, θ_j) → (Δl, θ_i, θ_j); m = 9 or 3."""
    eye = np.eye(3)
    if p == 3:
        return np.hstack([-eye, eye])
    e = np.zeros((9, 12))
    e[0:3, 0:3], e[0:3, 6:9] = -eye, eye
    e[3:6, 3:6] = eye
    e[6:9, 9:12] = eye
    return e


def _block_asymmetry(uniq: np.ndarray, summed: np.ndarray, n: int, rows: np.ndarray | None = None,
                     chunk: int = 200_000) -> tuple[float, float]:
    """(‖K − Kᵀ‖_F², ‖K + Kᵀ‖_F²) from the summed p×p blocks of K (keys I n + J, sorted),
    over the block rows of the grains ``rows`` ((n,) bool; default all).

    The partner of block (I, J) in Kᵀ is block (J, I) transposed, found by a search in the
    sorted keys: no transposed copy of K is made (at 1e6 grains K − Kᵀ alone is 3.7 GB).
    A block without a partner (never made by the scatter, whose pattern is symmetric) counts
    against a zero block."""
    num = den = 0.0
    for a in range(0, len(uniq), chunk):
        keys, blocks = uniq[a:a + chunk], summed[a:a + chunk]
        partner_key = (keys % n) * n + keys // n
        at = np.minimum(np.searchsorted(uniq, partner_key), len(uniq) - 1)
        partner = np.where((uniq[at] == partner_key)[:, None, None], summed[at].transpose(0, 2, 1), 0.0)
        w = 1.0 if rows is None else rows[keys // n][:, None, None]
        num += float(np.sum(w * (blocks - partner) ** 2))
        den += float(np.sum(w * (blocks + partner) ** 2))
    return num, den


#: Contacts assembled at a time: bounds the per-contact temporaries (~3 kB each with rotations).
ASSEMBLY_CHUNK = 100_000


def _block_pattern(i: np.ndarray, j: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(slots (nc, 4), keys (nb,)): the sorted block keys I n + J of K and, for each contact,
    the slots of its four blocks ii, ij, ji, jj."""
    gi, gj = i.astype(np.int64), j.astype(np.int64)
    four = np.stack([gi * n + gi, gi * n + gj, gj * n + gi, gj * n + gj], axis=1)  # (nc, 4)
    keys, inverse = np.unique(four.ravel(), return_inverse=True)
    return inverse.reshape(-1, 4), keys


def _add_blocks(blocks: np.ndarray, slots: np.ndarray, kloc: np.ndarray, p: int) -> None:
    """Add the (m, 2p, 2p) contact matrices ``kloc`` into ``blocks`` (nb, p²) at ``slots`` (m, 4).

    One sparse product sums the contributions that share a block (the diagonal blocks of a
    grain receive one per contact): a C loop, no sort, memory of the chunk only."""
    m = len(kloc)
    if m == 0:
        return
    flat = kloc.reshape(m, 2, p, 2, p).transpose(0, 1, 3, 2, 4).reshape(4 * m, p * p)  # ii, ij, ji, jj
    used, where = np.unique(slots.ravel(), return_inverse=True)
    gather = sp.csr_matrix((np.ones(4 * m), (where.ravel(), np.arange(4 * m))), shape=(len(used), 4 * m))
    blocks[used] += gather @ flat


def _blocks_to_csr(keys: np.ndarray, blocks: np.ndarray, n: int, p: int) -> sp.csr_matrix:
    """The (n p, n p) CSR matrix of the p×p ``blocks`` at sorted ``keys`` I n + J."""
    if len(keys) == 0:
        return sp.csr_matrix((n * p, n * p))
    indptr = np.searchsorted(keys // n, np.arange(n + 1)).astype(np.int32)
    kb = sp.bsr_matrix((blocks, (keys % n).astype(np.int32), indptr), shape=(n * p, n * p))
    return kb.tocsr()


@dataclass(frozen=True, eq=False)
class StiffnessSystem:
    """Linearised statics of a packing (see module docstring for conventions).

    K : (ndof, ndof) scipy CSR, N/m (N and N·m per rad for rotations).
    xi : (ndof, 6) strain coupling Ξ, relaxation K x = Ξ ε.
    stress_coupling : (6, ndof) D, V Δσ = D x + V C_aff ε.
    affine : (6, 6) C_aff in Pa.
    dofs_per_particle : 6 or 3 (no rotations for frictionless contacts).
    """

    K: sp.csr_matrix
    xi: np.ndarray
    stress_coupling: np.ndarray
    affine: np.ndarray
    dofs_per_particle: int
    n_particles: int
    volume: float
    prestress: bool
    stress: np.ndarray  # (3, 3) carried stress, Pa
    xi_scale: np.ndarray  # (6,) norm of the contact contributions to each column of Ξ
    asymmetry_sums: tuple  # (‖K − Kᵀ‖_F², ‖K + Kᵀ‖_F²) over the owned rows, see asymmetry()

    @property
    def ndof(self) -> int:
        return self.dofs_per_particle * self.n_particles

    def asymmetry(self) -> float:
        """‖K − Kᵀ‖_F / ‖K + Kᵀ‖_F: the size of the non-symmetric (tangential prestress) part
        (computed by the assembly from K's blocks, without a transposed copy of K)."""
        num, den = self.asymmetry_sums
        return math.sqrt(num / den) if den else 0.0


def assemble(
    packing: Packing,
    contacts: Contacts | None = None,
    *,
    law: Law | None = None,
    prestress: bool = True,
    sliding: str = "elastic",
    rotations: bool | None = None,
    rattlers: np.ndarray | None = None,
    owned: np.ndarray | None = None,
) -> StiffnessSystem:
    """Stiffness matrix, strain coupling and affine moduli of ``packing``.

    ``law`` overrides the packing's contact law; ``rotations`` defaults to False for
    frictionless laws (the rotations then carry no stiffness) and True otherwise.
    Contacts that touch a rattler are left out: a rattler is free, it follows its neighbours
    at no cost, so its contacts carry no stiffness (docs/theory.md, "Rattlers").
    ``rattlers`` (N,) bool: the grains whose contacts are left out (default:
    :func:`quasistatic.backbone.rattlers` of ``contacts``); ``np.zeros(N, bool)`` assembles
    every contact given (e.g. to check single contacts' Jacobians by finite differences).
    ``owned`` (N,) bool, for an assembly shared among processes (quasistatic.distributed):
    the grains this process owns; each contact then counts its share (½ per owned end) in
    C_aff, the carried stress and the asymmetry sums, so that their sums over processes are
    the global ones, and the rows of K and Ξ and columns of D of the owned grains are exact
    when every contact touching them is given.
    """
    law = packing.material.law if law is None else law
    contacts = find_contacts(packing, law) if contacts is None else contacts
    frictionless = is_frictionless(law)
    if rattlers is None:
        rattlers = find_rattlers(contacts, packing.n, frictionless)
    rattlers = np.asarray(rattlers, dtype=bool)
    if rattlers.shape != (packing.n,):
        raise InputError(f"rattlers: expected a boolean mask of shape ({packing.n},), got {rattlers.shape}")
    back = backbone_contacts(contacts, rattlers)
    if not back.all():
        contacts = contacts.subset(back)
    if rotations is None:
        rotations = not frictionless
    if frictionless and np.any(contacts.tangential_force):
        contacts = Contacts(**{**{f: getattr(contacts, f) for f in contacts.__dataclass_fields__},
                              "tangential_force": np.zeros((len(contacts), 3))})
    p = 6 if rotations else 3
    e = _expansion(p)
    n, nc, volume = packing.n, len(contacts), packing.box.volume
    share = None
    if owned is not None:
        owned = np.asarray(owned, dtype=bool)
        if owned.shape != (n,):
            raise InputError(f"owned: expected a boolean mask of shape ({n},), got {owned.shape}")
        share = 0.5 * (owned[contacts.i].astype(float) + owned[contacts.j])  # (nc,)

    # K = −Σ Eᵀ J E as p×p blocks (ii, ij, ji, jj) of a block-sparse matrix: the block
    # pattern first (from i, j alone), then the contacts in chunks, so the per-contact
    # (2p, 2p) matrices of all contacts never exist at once (3.5 GB at 3e6 contacts)
    slots, keys = _block_pattern(contacts.i, contacts.j, n)
    blocks = np.zeros((len(keys), p * p))
    xi = np.zeros((n * p, 6))
    d = np.zeros((6, n * p))
    xi_scale_sq = np.zeros(6)
    vc_aff = np.zeros((6, 6))
    force_branch = np.zeros((3, 3))  # Σ (share ×) f ⊗ l
    for a in range(0, nc, ASSEMBLY_CHUNK):
        part = slice(a, min(a + ASSEMBLY_CHUNK, nc))
        c = contacts.subset(part)
        w = None if share is None else share[part]
        kn, kt = contact_stiffnesses(packing, c, law, sliding)
        jac = contact_jacobians(packing, c, kn, kt, prestress)
        if p == 3:
            jac = jac[:, 0:3, 0:3]
        kloc = -(e.T @ jac @ e)  # (m, 2p, 2p)
        _add_blocks(blocks, slots[part], kloc, p)
        local = np.arange(2 * p)
        dof = np.where(local < p, c.i[:, None] * p + local, c.j[:, None] * p + local - p)  # (m, 2p)

        # strain coupling Ξ = −Σ Eᵀ J S, S = [L; 0; 0]
        lop = strain_operator(c.branch)  # (m, 3, 6)
        xloc = -(e.T @ (jac[:, :, 0:3] @ lop))  # (m, 2p, 6)
        xi_scale_sq += np.sum(xloc**2, axis=(0, 1))  # size of the contributions before they cancel
        for col in range(6):
            xi[:, col] += np.bincount(dof.ravel(), xloc[:, :, col].ravel(), minlength=n * p)

        # stress increment V dσ = Σ M y, y = (Δl, θ_i, θ_j):  (J_f y) ⊗ l + f ⊗ Δl
        jf = jac[:, 0:3, :]  # (m, 3, mdof)
        mfull = jf[:, :, None, :] * c.branch[:, None, :, None]  # (m, a, b, k)
        f = c.force_vectors()
        if prestress:
            for b in range(3):
                mfull[:, :, b, b] += f
        mfull = 0.5 * (mfull + np.swapaxes(mfull, 1, 2))
        mv = np.stack([mfull[:, a_, b_, :] for a_, b_ in VOIGT_PAIRS], axis=1)  # (m, 6, mdof)
        dloc = mv @ e  # (m, 6, 2p)
        for r in range(6):
            d[r] += np.bincount(dof.ravel(), dloc[:, r, :].ravel(), minlength=n * p)
        caff = mv[:, :, 0:3] @ lop  # (m, 6, 6)
        if w is None:
            vc_aff -= caff.sum(axis=0)
            force_branch += f.T @ c.branch
        else:
            vc_aff -= np.einsum("c,cij->ij", w, caff)
            force_branch += (w[:, None] * f).T @ c.branch
    xi_scale = np.sqrt(xi_scale_sq)
    asymmetry = _block_asymmetry(keys, blocks.reshape(-1, p, p), n, owned)
    k = _blocks_to_csr(keys, blocks.reshape(-1, p, p), n, p)
    sigma = force_branch / volume  # Love–Weber stress of the contacts (their shares), Pa
    if prestress:
        vc_aff += volume * np.outer(voigt(sigma), [1, 1, 1, 0, 0, 0])
    return StiffnessSystem(k, xi, d, vc_aff / volume, p, n, volume, prestress, sigma, xi_scale, asymmetry)


def stiffness_matrix(packing: Packing, contacts: Contacts | None = None, **kwargs) -> sp.csr_matrix:
    """The stiffness matrix K (ndof, ndof) alone; keyword arguments as :func:`assemble`."""
    return assemble(packing, contacts, **kwargs).K
