"""Mechanical equilibrium of a packing: net forces and torques on grains, contact stress.

Forces and torques are recomputed from the contacts (their normal and tangential forces),
independently of whatever code made the packing.  Lever arms are R − h/2 (the contact
point sits mid-overlap), as in the stiffness matrix.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .backbone import rattlers
from .contacts import Contacts, find_contacts
from .errors import InputError
from .laws import is_frictionless
from .units import html_table


def grain_forces(contacts: Contacts, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Net contact force (N, 3) in N and torque (N, 3) in N·m on every grain."""
    n = radii.shape[0]
    f = contacts.force_vectors()  # by i on j
    t = contacts.tangential_force
    li, lj = contacts.lever_arms(radii)
    nt = np.cross(contacts.normal, t)
    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    for a in range(3):
        force[:, a] = np.bincount(contacts.j, f[:, a], n) - np.bincount(contacts.i, f[:, a], n)
        torque[:, a] = -np.bincount(contacts.i, li * nt[:, a], n) - np.bincount(contacts.j, lj * nt[:, a], n)
    return force, torque


def contact_stress(contacts: Contacts, volume: float) -> np.ndarray:
    """Love–Weber stress (3, 3) in Pa, compression positive: σ = (1/V) Σ_c f_c ⊗ l_c."""
    return contacts.force_vectors().T @ contacts.branch / volume


@dataclass(frozen=True)
class EquilibriumReport:
    """How far a packing is from equilibrium (non-rattler grains only).

    force_residual: max |ΣF| / ⟨F_N⟩; torque_residual: max |ΣΓ| / (⟨F_N⟩ ⟨d⟩);
    stress (3, 3) Pa; pressure = tr σ / 3 (Pa); n_contacts; rattler_fraction;
    unbalanced_force: YADE's ``unbalancedForce()``, mean over all grains of |ΣF| / mean over
    contacts of |F_N n + F_T| (rattlers included, as YADE counts every dynamic body);
    n_tensile: contacts whose normal force (from a file) is negative, min_normal_force (N).
    The verdict on these numbers is :func:`quasistatic.verdict.verdict`.
    """

    force_residual: float
    torque_residual: float
    mean_normal_force: float
    pressure: float
    stress: tuple
    n_contacts: int
    rattler_fraction: float
    unbalanced_force: float = float("nan")
    n_tensile: int = 0
    min_normal_force: float = float("nan")

    def is_equilibrium(self, tolerance: float = 1e-4) -> bool:
        return self.force_residual <= tolerance and self.torque_residual <= tolerance

    def to_dict(self) -> dict:
        return asdict(self)

    def _repr_html_(self) -> str:
        return html_table("EquilibriumReport (non-rattler grains)", [
            ("max net force / ⟨F_N⟩", self.force_residual, "force_residual"),
            ("max net torque / (⟨F_N⟩ ⟨d⟩)", self.torque_residual, "torque_residual"),
            ("mean normal force ⟨F_N⟩", self.mean_normal_force, "mean_normal_force"),
            ("pressure P", self.pressure, "pressure"), ("contacts", self.n_contacts, None),
            ("rattler fraction x0", self.rattler_fraction, "rattler_fraction")])

    def __str__(self) -> str:
        return (
            f"max net force / <F_N> = {self.force_residual:.2e}, max net torque / (<F_N> d) = "
            f"{self.torque_residual:.2e}, P = {self.pressure:.6g} Pa"
        )


def equilibrium_report(packing, contacts: Contacts | None = None) -> EquilibriumReport:
    """Residual forces and torques of ``packing`` (a Packing or a StaticSystem) relative to the mean normal force.

    Rattlers (which carry no force in equilibrium) are left out of the maxima."""
    from .static import StaticSystem

    if isinstance(packing, StaticSystem):
        if contacts is not None and contacts is not packing.contacts:
            raise InputError("contacts: a StaticSystem has its own contacts")
        packing, contacts, ratt = packing.packing, packing.contacts, packing.rattlers
    else:
        contacts = find_contacts(packing) if contacts is None else contacts
        ratt = rattlers(contacts, packing.n, is_frictionless(packing.material.law))
    force, torque = grain_forces(contacts, packing.radii)
    fmean = float(contacts.normal_force.mean()) if len(contacts) else 0.0
    dmean = 2.0 * float(packing.radii.mean())
    active = ~ratt
    if fmean > 0 and active.any():
        fres = float(np.linalg.norm(force[active], axis=1).max() / fmean)
        tres = float(np.linalg.norm(torque[active], axis=1).max() / (fmean * dmean))
    else:  # no force-carrying grain (a gas, or everything a rattler): not a solid in equilibrium
        fres = tres = float("inf")
    fc = float(np.linalg.norm(contacts.force_vectors(), axis=1).mean()) if len(contacts) else 0.0
    unbalanced = float(np.linalg.norm(force, axis=1).mean() / fc) if fc > 0 else float("inf")
    fn = contacts.normal_force
    sigma = contact_stress(contacts, packing.box.volume)
    return EquilibriumReport(
        fres, tres, fmean, float(np.trace(sigma) / 3.0), tuple(map(tuple, sigma)), len(contacts),
        float(ratt.mean()), unbalanced_force=unbalanced, n_tensile=int((fn < 0).sum()),
        min_normal_force=float(fn.min()) if len(fn) else float("nan"),
    )
