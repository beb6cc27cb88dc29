"""The static method's set-up of one packing, built once: :class:`StaticSystem`.

Every question the static method answers (moduli, stability, the tangent along a path, the
texture of the backbone) starts from the same chain

    law → contacts → rattlers → backbone contacts → stiffness system → reduction
        → reduced matrix K_r = Qᵀ K Q → factor (on first use)

A :class:`StaticSystem` holds that chain for one packing and one choice of stiffness
(``prestress``, ``sliding``).  The verbs (:func:`quasistatic.elasticity.elastic_tensor`,
:func:`quasistatic.stability.stability`, :func:`quasistatic.texture.texture`,
:func:`quasistatic.equilibrium.equilibrium_report`) accept it in place of a packing, so a
caller that asks several questions pays for the contact search and the assembly once.

Rattlers (:func:`quasistatic.backbone.rattlers`) are free grains: in the linear response a
rattler follows its neighbours at no cost, so the contacts that touch one contribute
nothing to K, Ξ, D or C_aff.  The stiffness system is therefore assembled from the
backbone contacts only (docs/theory.md, "Rattlers"); holding the rattlers fixed while
keeping their contacts would tie backbone grains to fixed points and stiffen the packing.

The object is immutable: its arrays are read-only and every derived quantity is computed
on first use and kept (``functools.cached_property``).
"""

from __future__ import annotations

import time
from functools import cached_property

import scipy.sparse as sp

from .assembly import SLIDING_MODES, StiffnessSystem, assemble
from .backbone import backbone_contacts, coordination_backbone
from .backbone import rattlers as find_rattlers
from .contacts import Contacts, find_contacts
from .errors import InputError
from .laws import Law, is_frictionless
from .packing import Packing
from .reduction import ReducedSolver, Reduction, is_symmetric, reduce_dofs, reduced_solver
from .units import html_table

__all__ = ["StaticSystem", "static_system", "as_static_system"]


class StaticSystem:
    """Contacts, rattlers, stiffness system and reduction of one packing (module docstring).

    packing : the packing.  law : the contact law used (the packing's, or an override).
    contacts : every contact found (nc rows).  rattlers : (N,) bool.
    backbone : (nc,) bool, contacts joining two non-rattlers.
    prestress, sliding : which stiffness matrix (quasistatic.assembly.assemble).
    timings_s : wall seconds spent on each stage so far ("contacts", "assembly", "reduction").
    """

    def __init__(self, packing: Packing, *, law: Law | None = None, contacts: Contacts | None = None,
                 prestress: bool = True, sliding: str = "elastic"):
        if not isinstance(packing, Packing):
            raise InputError(f"expected a Packing, got {type(packing).__name__}")
        if sliding not in SLIDING_MODES:
            raise InputError(f"sliding must be one of {SLIDING_MODES}, got {sliding!r}")
        self.packing = packing
        self.law = packing.material.law if law is None else law
        self.prestress = bool(prestress)
        self.sliding = sliding
        self.timings_s: dict[str, float] = {}
        t0 = time.perf_counter()
        self.contacts = find_contacts(packing, self.law) if contacts is None else contacts
        if not isinstance(self.contacts, Contacts):
            raise InputError(f"contacts: expected Contacts, got {type(self.contacts).__name__}")
        if len(self.contacts) and max(int(self.contacts.i.max()), int(self.contacts.j.max())) >= packing.n:
            raise InputError(f"contacts: grain index out of range [0, {packing.n}); contacts of another packing?")
        self.timings_s["contacts"] = time.perf_counter() - t0
        rat = find_rattlers(self.contacts, packing.n, self.frictionless)
        rat.setflags(write=False)
        self.rattlers = rat
        back = backbone_contacts(self.contacts, rat)
        back.setflags(write=False)
        self.backbone = back

    # -- what the set-up was built with ----------------------------------------------------
    @property
    def frictionless(self) -> bool:
        return is_frictionless(self.law)

    @property
    def n_particles(self) -> int:
        return self.packing.n

    def check(self, *, law: Law | None = None, contacts: Contacts | None = None, prestress: bool | None = None,
              sliding: str | None = None) -> None:
        """InputError if an option given to a verb differs from what this system was built with."""
        wrong = []
        if law is not None and law != self.law:
            wrong.append(f"law {law!r} (built with {self.law!r})")
        if contacts is not None and contacts is not self.contacts:
            wrong.append("contacts (the system has its own)")
        if prestress is not None and bool(prestress) != self.prestress:
            wrong.append(f"prestress={prestress} (built with prestress={self.prestress})")
        if sliding is not None and sliding != self.sliding:
            wrong.append(f"sliding={sliding!r} (built with sliding={self.sliding!r})")
        if wrong:
            raise InputError("a StaticSystem answers for the options it was built with; got " + ", ".join(wrong)
                             + ": build another one (quasistatic.static_system(packing, ...))")

    # -- the chain, each link on first use ----------------------------------------------------
    @cached_property
    def backbone_contacts(self) -> Contacts:
        """The contacts joining two non-rattlers: the only ones the stiffness system sees."""
        return self.contacts if self.backbone.all() else self.contacts.subset(self.backbone)

    @property
    def coordination_backbone(self) -> float:
        """z*: backbone contacts per non-rattler grain."""
        return coordination_backbone(self.contacts, self.rattlers)

    @property
    def rattler_fraction(self) -> float:
        return float(self.rattlers.mean()) if self.packing.n else 0.0

    @cached_property
    def stiffness(self) -> StiffnessSystem:
        """K, Ξ, D, C_aff of the backbone contacts (quasistatic.assembly.assemble)."""
        if len(self.contacts) == 0:
            raise InputError("packing has no contacts: nothing carries stress (is it compressed? check the radii)")
        t0 = time.perf_counter()
        out = assemble(self.packing, self.backbone_contacts, law=self.law, prestress=self.prestress,
                       sliding=self.sliding, rattlers=self.rattlers)
        self.timings_s["assembly"] = time.perf_counter() - t0
        return out

    @cached_property
    def prestress_free(self) -> StiffnessSystem:
        """The same system without the geometric terms (this one if it has none already)."""
        if not self.prestress:
            return self.stiffness
        t0 = time.perf_counter()
        out = assemble(self.packing, self.backbone_contacts, law=self.law, prestress=False, sliding=self.sliding,
                       rattlers=self.rattlers)
        self.timings_s["assembly_prestress_free"] = time.perf_counter() - t0
        return out

    @cached_property
    def reduction(self) -> Reduction:
        """x = Q y: rattlers, global translations, two-contact spins removed (quasistatic.reduction)."""
        t0 = time.perf_counter()
        out = reduce_dofs(self.packing, self.contacts, self.stiffness, self.frictionless, rattlers=self.rattlers)
        self.timings_s["reduction"] = time.perf_counter() - t0
        return out

    @cached_property
    def reduced_matrix(self) -> sp.csr_matrix:
        """K_r = Qᵀ K Q (nred, nred), N/m."""
        q = self.reduction.Q
        return (q.T @ self.stiffness.K @ q).tocsr()

    @cached_property
    def is_symmetric(self) -> bool:
        """K_r symmetric to rounding (quasistatic.reduction.is_symmetric): no tangential prestress."""
        return is_symmetric(self.reduced_matrix)

    @cached_property
    def symmetric_part(self) -> sp.csr_matrix:
        """½ (K_r + K_rᵀ): what factorizations and the stability verdict (Hill's condition) use."""
        kr = self.reduced_matrix
        return kr if self.is_symmetric else (0.5 * (kr + kr.T)).tocsr()

    def solver(self, method: str = "auto", ordering: str = "default", tolerance: float | None = None) -> ReducedSolver:
        """The factorized reduced system (quasistatic.reduction.reduced_solver), built once per options."""
        key = (method, ordering, tolerance)
        cache = self.__dict__.setdefault("_solvers", {})
        if key not in cache:
            opts = {} if tolerance is None else {"tolerance": tolerance}
            cache[key] = reduced_solver(self.stiffness, self.reduction, method=method, ordering=ordering,
                                        packing=self.packing, matrix=self.reduced_matrix, **opts)
        return cache[key]

    def _repr_html_(self) -> str:
        return html_table("StaticSystem", [
            ("grains", self.packing.n, None), ("contacts", len(self.contacts), None),
            ("backbone contacts", int(self.backbone.sum()), None), ("rattlers", int(self.rattlers.sum()), None),
            ("backbone coordination z*", self.coordination_backbone, "coordination_backbone"),
            ("prestress terms", self.prestress, None), ("sliding contacts", self.sliding, None)])

    def __repr__(self) -> str:
        return (f"StaticSystem(n={self.packing.n}, contacts={len(self.contacts)}, "
                f"backbone contacts={int(self.backbone.sum())}, rattlers={int(self.rattlers.sum())}, "
                f"prestress={self.prestress}, sliding={self.sliding!r})")


def static_system(packing: Packing, *, law: Law | None = None, contacts: Contacts | None = None,
                  prestress: bool = True, sliding: str = "elastic") -> StaticSystem:
    """Build the static set-up of ``packing`` once (see :class:`StaticSystem`)."""
    return StaticSystem(packing, law=law, contacts=contacts, prestress=prestress, sliding=sliding)


def as_static_system(target, *, law: Law | None = None, contacts: Contacts | None = None,
                     prestress: bool | None = None, sliding: str | None = None) -> StaticSystem:
    """``target`` if it is a StaticSystem (the options must agree with it), else one built from the packing."""
    if isinstance(target, StaticSystem):
        target.check(law=law, contacts=contacts, prestress=prestress, sliding=sliding)
        return target
    if not isinstance(target, Packing):
        raise InputError(f"expected a Packing or a StaticSystem, got {type(target).__name__}")
    return StaticSystem(target, law=law, contacts=contacts, prestress=True if prestress is None else prestress,
                        sliding="elastic" if sliding is None else sliding)
