"""Finite-difference references, shipped with the library (independent of quasistatic.assembly).

* :func:`incremental_response` applies a finite increment (grain displacements u,
  rotations θ, cell strain ε) to a packing with the contact law's incremental rule and
  returns the new grain forces, torques and stress, computed directly from the geometry.
* :func:`finite_difference_system` differentiates it by central differences, giving K, Ξ,
  D and C_aff to compare with :func:`quasistatic.assembly.assemble`.
* :func:`relax_frictionless` brings a frictionless packing to force balance at fixed cell
  (Newton iterations on the directly computed forces), for stress–strain probes.
"""

from __future__ import annotations

import numpy as np

from .contacts import Contacts, find_contacts
from .errors import ConvergenceError
from .laws import Law, reduced_radius
from .packing import Packing

_VOIGT = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def strain_tensor(voigt_strain) -> np.ndarray:
    """Symmetric strain tensor (3, 3) from engineering Voigt components (6,)."""
    e = np.asarray(voigt_strain, dtype=float)
    return np.array([[e[0], e[5] / 2, e[4] / 2], [e[5] / 2, e[1], e[3] / 2], [e[4] / 2, e[3] / 2, e[2]]])


def incremental_response(packing: Packing, contacts: Contacts, law: Law, u, theta, strain, *,
                         prestress: bool = True, kt=None, release: bool = False, contact_forces: bool = False):
    """Forces (N, 3), torques (N, 3) and stress (3, 3) after an increment.

    ``u`` (N, 3) m, ``theta`` (N, 3) rad, ``strain`` (3, 3) symmetric, contraction positive
    (centres and cell map by I − ε).  F_N follows the law's change with overlap; F_T is
    transported (normal rotation and mean spin) and incremented by −K_T δ_T.  With
    ``prestress=False`` the carried forces are set to zero first, so only the stiffness
    terms remain (to compare with ``assemble(prestress=False)``).  With ``release`` a contact
    whose overlap is no longer positive carries no force (grains that leave each other).
    ``contact_forces``: also return F_N (nc,), F_T (nc, 3) and the overlaps h (nc,) after the increment.
    """
    r = packing.radii
    i, j = contacts.i, contacts.j
    rstar = reduced_radius(r[i], r[j])
    grad = np.eye(3) - np.asarray(strain)
    l0 = contacts.branch
    n0 = contacts.normal
    h0 = contacts.overlap
    l1 = l0 @ grad.T + u[j] - u[i]
    d1 = np.linalg.norm(l1, axis=1)
    n1 = l1 / d1[:, None]
    h1 = r[i] + r[j] - d1
    fn_law = law.normal_force(np.maximum(h1, 0.0) if release else h1, rstar) - law.normal_force(h0, rstar)
    fn0 = contacts.normal_force if prestress else np.zeros(len(contacts))
    t0 = contacts.tangential_force if prestress else np.zeros((len(contacts), 3))
    fn1 = fn0 + fn_law
    kt = law.tangential_stiffness(h0, rstar) if kt is None else kt
    li0, lj0 = r[i] - 0.5 * h0, r[j] - 0.5 * h0
    spin = 0.5 * np.einsum("ca,ca->c", n0, theta[i] + theta[j])
    omega = np.cross(n0, n1) + spin[:, None] * n0
    trot = t0 + np.cross(omega, t0)
    trot -= np.einsum("ca,ca->c", trot, n1)[:, None] * n1
    delta = (l1 - l0) + np.cross(n0, li0[:, None] * theta[i] + lj0[:, None] * theta[j])
    delta_t = delta - np.einsum("ca,ca->c", delta, n1)[:, None] * n1
    t1 = trot - kt[:, None] * delta_t
    f1 = fn1[:, None] * n1 + t1
    if release:
        f1[h1 <= 0] = 0.0
        t1 = np.where((h1 <= 0)[:, None], 0.0, t1)
    li1, lj1 = r[i] - 0.5 * h1, r[j] - 0.5 * h1
    n = packing.n
    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    nt = np.cross(n1, t1)
    np.add.at(force, i, -f1)
    np.add.at(force, j, f1)
    np.add.at(torque, i, -li1[:, None] * nt)
    np.add.at(torque, j, -lj1[:, None] * nt)
    volume = packing.box.volume * np.linalg.det(grad)
    stress = f1.T @ l1 / volume
    if contact_forces:
        return force, torque, stress, np.where(f1.any(axis=1), fn1, 0.0), t1, h1
    return force, torque, stress


def finite_difference_system(packing: Packing, contacts: Contacts | None = None, law: Law | None = None, *,
                             step: float | None = None, strain_step: float | None = None,
                             prestress: bool = True, rotations: bool = True, kt=None):
    """Central-difference K (ndof, ndof), Ξ (ndof, 6), D (6, ndof), C_aff (6, 6).

    Same conventions as assemble(); ``step`` (m) defaults to 1e-4 × the smallest overlap
    (the truncation error of central differences on Hertz's h^{3/2} is then ~1e-8 relative),
    rotation steps are step / R.
    """
    law = packing.material.law if law is None else law
    contacts = find_contacts(packing, law) if contacts is None else contacts
    n = packing.n
    p = 6 if rotations else 3
    step = 1e-4 * float(contacts.overlap.min()) if step is None else step
    strain_step = step / float(contacts.length.max()) if strain_step is None else strain_step
    volume = packing.box.volume

    def response(x, eps):
        x = x.reshape(n, p)
        u = x[:, :3]
        th = x[:, 3:] if p == 6 else np.zeros((n, 3))
        f, t, s = incremental_response(packing, contacts, law, u, th, strain_tensor(eps), prestress=prestress, kt=kt)
        g = np.hstack([f, t]) if p == 6 else f
        sv = np.array([0.5 * (s[a, b] + s[b, a]) for a, b in _VOIGT])
        return g.ravel(), sv

    ndof = n * p
    k = np.zeros((ndof, ndof))
    d = np.zeros((6, ndof))
    zero6 = np.zeros(6)
    for col in range(ndof):
        h = step if (col % p) < 3 else step / packing.radii[col // p]
        x = np.zeros(ndof)
        x[col] = h
        gp, sp_ = response(x, zero6)
        gm, sm = response(-x, zero6)
        k[:, col] = -(gp - gm) / (2 * h)
        d[:, col] = volume * (sp_ - sm) / (2 * h)
    xi = np.zeros((ndof, 6))
    c_aff = np.zeros((6, 6))
    for col in range(6):
        e = np.zeros(6)
        e[col] = strain_step
        gp, sp_ = response(np.zeros(ndof), e)
        gm, sm = response(np.zeros(ndof), -e)
        xi[:, col] = (gp - gm) / (2 * strain_step)
        c_aff[:, col] = (sp_ - sm) / (2 * strain_step)
    return k, xi, d, c_aff


class _Balancer:
    """Force and torque balance of every grain (rattlers included) at a fixed cell strain.

    Forces come directly from :func:`incremental_response` on the contacts of ``packing``
    (released when they open); chord iterations use the pseudo-inverse of the full assembled
    matrix (every contact, no DOF removed, unknowns y = (u, Rθ) so every entry is in N/m),
    which sets the convergence rate, not the fixed point."""

    def __init__(self, packing: Packing, tolerance: float, max_iterations: int):
        from .assembly import assemble

        self.packing, self.law = packing, packing.material.law
        self.contacts = find_contacts(packing, self.law)
        n, radii = packing.n, packing.radii
        system = assemble(packing, self.contacts, law=self.law, rattlers=np.zeros(n, bool), rotations=True)
        scale = np.ones((n, 6))
        scale[:, 3:] = radii[:, None]
        self.s = scale.ravel()
        self.pinv = np.linalg.pinv((system.K.toarray() / self.s[None, :]) / self.s[:, None], rcond=1e-12)
        self.fmax = tolerance * float(np.mean(np.abs(self.contacts.normal_force)))
        self.tmax = self.fmax * 2.0 * float(radii.mean())
        self.max_iterations = max_iterations

    def __call__(self, strain: np.ndarray):
        """(u (N, 3), θ (N, 3), stress (3, 3), F_N (nc,), F_T (nc, 3), h (nc,)) in balance at ``strain``."""
        n = self.packing.n
        y = np.zeros(6 * n)
        for _ in range(self.max_iterations):
            x = (y / self.s).reshape(n, 6)
            f, t, stress, fn, ft, h = incremental_response(self.packing, self.contacts, self.law, x[:, :3], x[:, 3:],
                                                           strain, release=True, contact_forces=True)
            if np.abs(f).max() <= self.fmax and np.abs(t).max() <= self.tmax:
                return x[:, :3], x[:, 3:], stress, fn, ft, h
            y = y + self.pinv @ (np.hstack([f, t]).ravel() / self.s)
        raise ConvergenceError(f"no force balance after {self.max_iterations} iterations "
                               f"(max |F| = {np.abs(f).max():.2e} N, asked {self.fmax:.2e} N)")


def balanced(packing: Packing, *, tolerance: float = 1e-12, max_iterations: int = 400) -> Packing:
    """``packing`` brought to force and torque balance of every grain (max |ΣF| ≤ ``tolerance``
    ⟨F_N⟩) at fixed cell, with the contact forces of the balanced state as its carried forces
    (contacts that opened are dropped).  See :class:`_Balancer`."""
    from dataclasses import replace

    from .packing import ContactForces

    bal = _Balancer(packing, tolerance, max_iterations)
    u, _, _, fn, ft, h = bal(np.zeros((3, 3)))
    c, keep = bal.contacts, h > 0
    forces = ContactForces(c.i[keep], c.j[keep], c.image[keep], fn[keep], ft[keep])
    return replace(packing, positions=packing.positions + u, contact_forces=forces)


def relaxed_strain_probe(packing: Packing, strain_step: float = 1e-7, *, tolerance: float = 1e-12,
                         max_iterations: int = 400) -> np.ndarray:
    """C (6, 6) Pa from relaxed stress–strain probes, every grain free (rattlers included).

    For each Voigt strain ±``strain_step`` the grains are brought to force and torque balance
    (:class:`_Balancer`: forces computed directly from the incremental contact law, contacts
    released when they open, so a rattler may leave its neighbour); C column k is the central
    difference of the Cauchy stress.  The packing should be balanced to the same tolerance
    (:func:`balanced`): its residual shifts the reference state.
    """
    bal = _Balancer(packing, tolerance, max_iterations)
    out = np.zeros((6, 6))
    for k in range(6):
        sig = []
        for sign in (1.0, -1.0):
            e = np.zeros(6)
            e[k] = sign * strain_step
            stress = bal(strain_tensor(e))[2]
            sig.append([0.5 * (stress[a, b] + stress[b, a]) for a, b in _VOIGT])
        out[:, k] = (np.array(sig[0]) - np.array(sig[1])) / (2 * strain_step)
    return out


def relax_frictionless(packing: Packing, *, tolerance: float = 1e-12, max_iterations: int = 100,
                       minimize_first: bool = True) -> Packing:
    """Force balance of a frictionless packing at fixed cell.

    First (``minimize_first``) L-BFGS on the elastic energy Σ W(h) from any start, then
    Newton iterations.  Forces always come directly from the
    overlaps (find_contacts + law); the Newton matrix is the assembled stiffness, which only
    sets the convergence rate, not the fixed point.  Converged when max |ΣF| ≤ ``tolerance``
    × ⟨F_N⟩ on non-rattlers.
    """
    from dataclasses import replace

    import scipy.optimize as so
    import scipy.sparse.linalg as spla

    from .assembly import assemble
    from .backbone import rattlers
    from .equilibrium import grain_forces

    law = packing.material.law
    n = packing.n
    scale = float(packing.radii.mean())

    def energy(xflat):
        p = replace(packing, positions=packing.box.wrap(xflat.reshape(n, 3) * scale))
        c = find_contacts(p, max_overlap=1.0)
        rs = reduced_radius(p.radii[c.i], p.radii[c.j])
        force, _ = grain_forces(c, p.radii)
        return float(np.sum(law.normal_energy(c.overlap, rs))), -force.ravel() * scale

    p = packing
    if minimize_first:  # from far away (overlaps of any size): L-BFGS on the energy
        e0 = energy(packing.positions.ravel() / scale)[0]
        out = so.minimize(energy, packing.positions.ravel() / scale, jac=True, method="L-BFGS-B",
                          options={"maxiter": 20000, "ftol": 1e-15 * max(e0, 1e-300), "gtol": 1e-30, "maxcor": 30})
        p = replace(packing, positions=packing.box.wrap(out.x.reshape(n, 3) * scale))
    res = np.inf
    for _ in range(max_iterations):
        c = find_contacts(p)
        force, _ = grain_forces(c, p.radii)
        ratt = rattlers(c, p.n, True)
        fmean = c.normal_force.mean()
        res = np.linalg.norm(force[~ratt], axis=1).max() / fmean
        if res <= tolerance:
            return replace(p, metadata={**p.metadata, "relaxed_force_residual": float(res)})
        system = assemble(p, c, law=law, rotations=False)
        keep = np.repeat(~ratt, 3)
        first = int(np.argmax(~ratt))
        keep[3 * first: 3 * first + 3] = False  # pin one grain: no global translation
        dx = np.zeros(3 * n)
        dx[keep] = spla.spsolve(system.K[keep][:, keep].tocsc(), force.ravel()[keep])
        step = dx.reshape(-1, 3)
        hmean = c.overlap.mean()
        smax = np.abs(step).max()
        if smax > 0.5 * hmean:  # keep the step within the overlaps so contacts do not jump
            step *= 0.5 * hmean / smax
        p = replace(p, positions=p.box.wrap(p.positions + step))
    raise ConvergenceError(f"relax_frictionless: force residual {res:.2e} after {max_iterations} Newton iterations")
