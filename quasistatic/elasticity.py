"""Elastic moduli and wave speeds of an equilibrated packing (the static method).

``elastic_tensor(packing)`` assembles the stiffness matrix, removes the trivial modes,
solves for the non-affine relaxation under the six unit strains and returns the tangent
tensor C (6×6 Voigt, Pa: Cauchy stress increment, compression positive, against the
engineering small strain of the cell, contraction positive) with its affine part and
non-affine correction, the isotropic (Voigt-average) B and G, the Reuss and Hill
averages, the wave speeds with ρ = Φ ρ_s, and the coordination data.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .assembly import contact_stiffnesses
from .contacts import Contacts
from .equilibrium import contact_stress
from .errors import InputError
from .laws import Law
from .linalg import backend_versions
from .static import as_static_system
from .units import html_table


# -- tensor utilities ----------------------------------------------------------------
def isotropic_projection(c: np.ndarray) -> tuple[float, float]:
    """(B, G) of the isotropic tensor nearest to C (6×6 Voigt) — the Voigt average."""
    c = 0.5 * (np.asarray(c) + np.asarray(c).T)
    a = c[0, 0] + c[1, 1] + c[2, 2]
    b = c[0, 1] + c[0, 2] + c[1, 2]
    s = c[3, 3] + c[4, 4] + c[5, 5]
    return float((a + 2 * b) / 9.0), float((a - b + 3 * s) / 15.0)


def reuss_average(c: np.ndarray) -> tuple[float, float]:
    """(B_R, G_R): Reuss (uniform stress) averages from the compliance S = C⁻¹."""
    c = 0.5 * (np.asarray(c) + np.asarray(c).T)
    try:
        s = np.linalg.inv(c)
    except np.linalg.LinAlgError:
        return 0.0, 0.0
    a = s[0, 0] + s[1, 1] + s[2, 2]
    b = s[0, 1] + s[0, 2] + s[1, 2]
    t = s[3, 3] + s[4, 4] + s[5, 5]
    return float(1.0 / (a + 2 * b)), float(15.0 / (4 * a - 4 * b + 3 * t))


def voigt_to_tensor(c: np.ndarray) -> np.ndarray:
    """C_ijkl (3,3,3,3) from the 6×6 Voigt matrix (engineering strains)."""
    idx = {(0, 0): 0, (1, 1): 1, (2, 2): 2, (1, 2): 3, (2, 1): 3, (0, 2): 4, (2, 0): 4, (0, 1): 5, (1, 0): 5}
    t = np.empty((3, 3, 3, 3))
    for (i, j), a in idx.items():
        for (k, l), b in idx.items():
            t[i, j, k, l] = c[a, b]
    return t


def tensor_to_voigt(t: np.ndarray) -> np.ndarray:
    pairs = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))
    return np.array([[t[i, j, k, l] for (k, l) in pairs] for (i, j) in pairs])


def rotate_voigt(c: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Voigt matrix of C rotated by the orthogonal ``rotation`` (3, 3): C'_ijkl = R_ia R_jb R_kc R_ld C_abcd."""
    t = voigt_to_tensor(c)
    r = np.asarray(rotation)
    return tensor_to_voigt(np.einsum("ia,jb,kc,ld,abcd->ijkl", r, r, r, r, t))


def christoffel_speeds(c: np.ndarray, density: float, direction) -> tuple[float, float, float]:
    """Phase speeds (m/s) along ``direction``: the quasi-P speed and the two quasi-S speeds.

    Eigenvalues of the Christoffel matrix Γ_ik = C_ijkl n_j n_l, ρ v² = λ.
    """
    n = np.asarray(direction, dtype=float)
    norm = np.linalg.norm(n)
    if n.shape != (3,) or not norm > 0:
        raise InputError(f"direction must be a non-zero 3-vector, got {direction!r}")
    n = n / norm
    t = voigt_to_tensor(0.5 * (c + np.asarray(c).T))
    gamma = np.einsum("ijkl,j,l->ik", t, n, n)
    lam = np.linalg.eigvalsh(0.5 * (gamma + gamma.T))
    v = np.sqrt(np.clip(lam, 0.0, None) / density)
    return float(v[2]), float(v[1]), float(v[0])


def wave_speeds(bulk: float, shear: float, density: float) -> tuple[float, float]:
    """Isotropic V_P = √((B + 4G/3)/ρ), V_S = √(G/ρ), m/s."""
    return float(np.sqrt(max(bulk + 4.0 * shear / 3.0, 0.0) / density)), float(np.sqrt(max(shear, 0.0) / density))


def triaxial_response(c: np.ndarray, axis: int = 2) -> tuple[float, float]:
    """Static prediction of a triaxial test: (dq/dε_a in Pa, dε_v/dε_a).

    Boundary conditions of the MD triaxial test: rectangular cell (no shear strain), lateral
    stresses held (dσ = 0 on the two other axes), axial strain ε_a imposed on ``axis``
    (0-based, default 2 = axis 3).  Solves C Δε = Δσ for the two lateral strains; then
    dq = dσ_axial − dσ_lateral = dσ_axial and ε_v = Σ ε_ii (small strains, contraction
    positive).  For an isotropic C this is (E, 1 − 2ν).
    """
    c = np.asarray(c, dtype=float)
    lat = [k for k in range(3) if k != axis]
    a = c[np.ix_(lat, lat)]
    e_lat = np.linalg.solve(a, -c[lat, axis])
    dsig_axial = c[axis, axis] + c[axis, lat] @ e_lat
    return float(dsig_axial), float(1.0 + e_lat.sum())


# -- results -------------------------------------------------------------------------
@dataclass(frozen=True)
class ElasticResult:
    """Tangent elastic properties of a packing.  Moduli in Pa, speeds in m/s."""

    voigt: np.ndarray
    affine: np.ndarray
    nonaffine: np.ndarray
    bulk_modulus: float
    shear_modulus: float
    bulk_reuss: float
    shear_reuss: float
    bulk_affine: float
    shear_affine: float
    wave_speed_p: float
    wave_speed_s: float
    density: float
    packing_fraction: float
    pressure: float
    coordination: float
    coordination_backbone: float
    rattler_fraction: float
    n_particles: int
    n_contacts: int
    n_sliding: int
    prestress: bool
    prestress_ratio: float
    asymmetry: float
    solver: dict = field(default_factory=dict)
    n_backbone_contacts: int = -1  # contacts joining two non-rattlers: the ones in the stiffness matrix

    @property
    def bulk_hill(self) -> float:
        return 0.5 * (self.bulk_modulus + self.bulk_reuss)

    @property
    def shear_hill(self) -> float:
        return 0.5 * (self.shear_modulus + self.shear_reuss)

    @property
    def poisson_ratio(self) -> float:
        b, g = self.bulk_modulus, self.shear_modulus
        return float((3 * b - 2 * g) / (2 * (3 * b + g)))

    @property
    def young_modulus(self) -> float:
        b, g = self.bulk_modulus, self.shear_modulus
        return float(9 * b * g / (3 * b + g))

    def speeds(self, direction) -> tuple[float, float, float]:
        """(V_P, V_S1, V_S2) along ``direction`` from the Christoffel equation, m/s."""
        return christoffel_speeds(self.voigt, self.density, direction)

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("voigt", "affine", "nonaffine"):
            d[k] = np.asarray(d[k]).tolist()
        d.update(bulk_hill=self.bulk_hill, shear_hill=self.shear_hill, poisson_ratio=self.poisson_ratio,
                 young_modulus=self.young_modulus)
        return d

    def _repr_html_(self) -> str:
        return html_table(f"ElasticResult: {self.n_particles} grains, {self.n_contacts} contacts", [
            ("bulk modulus B", self.bulk_modulus, "bulk_modulus"), ("shear modulus G", self.shear_modulus,
                                                                    "shear_modulus"),
            ("P-wave speed V_P", self.wave_speed_p, "wave_speed_p"), ("S-wave speed V_S", self.wave_speed_s,
                                                                      "wave_speed_s"),
            ("Poisson ratio", self.poisson_ratio, "poisson_ratio"), ("pressure P", self.pressure, "pressure"),
            ("packing fraction Φ", self.packing_fraction, "packing_fraction"),
            ("coordination z", self.coordination, "coordination"),
            ("backbone coordination z*", self.coordination_backbone, "coordination_backbone"),
            ("rattler fraction x0", self.rattler_fraction, "rattler_fraction"),
            ("density", self.density, "density")])

    def __repr__(self) -> str:
        return (
            f"ElasticResult(B={self.bulk_modulus:.4g} Pa, G={self.shear_modulus:.4g} Pa, "
            f"V_P={self.wave_speed_p:.4g} m/s, V_S={self.wave_speed_s:.4g} m/s, "
            f"phi={self.packing_fraction:.4f}, z*={self.coordination_backbone:.3f}, n={self.n_particles})"
        )


def elastic_tensor(
    packing,
    *,
    law: Law | None = None,
    contacts: Contacts | None = None,
    prestress: bool | None = None,
    sliding: str | None = None,
    method: str = "auto",
    ordering: str = "default",
    tolerance: float | None = None,
    solver=None,
) -> ElasticResult:
    """Tangent elastic tensor of ``packing`` and everything derived from it.

    Parameters
    ----------
    packing : a Packing, or a :class:`quasistatic.static.StaticSystem` built from one (then
        ``law``, ``contacts``, ``prestress`` and ``sliding`` are those it was built with).
    law : overrides the packing's contact law (e.g. a frictionless one).
    prestress : include the geometric terms of the carried forces (default) or not.
    sliding : "elastic" (contacts at the Coulomb limit keep K_T, default) or "free" (K_T = 0 there).
    method, ordering : linear solver backend and fill-reducing ordering (quasistatic.linalg).
    tolerance : relative residual of the iterative solves (default quasistatic.reduction.ITERATIVE_TOLERANCE).
    solver : a callable (system, reduction, packing=...) -> ReducedSolver used instead of
        quasistatic.reduction.reduced_solver, e.g. a quasistatic.pathsolve.PathSolver.

    Only backbone contacts enter the stiffness (rattlers are free: quasistatic.static).
    """
    st = as_static_system(packing, law=law, contacts=contacts, prestress=prestress, sliding=sliding)
    packing, contacts = st.packing, st.contacts
    if len(contacts) == 0:
        raise InputError("packing has no contacts: nothing carries stress (is it compressed? check the radii)")
    system = st.stiffness
    t0 = time.perf_counter()
    red = st.reduction
    if solver is None:
        solver = st.solver(method=method, ordering=ordering, tolerance=tolerance)
    else:
        solver = solver(system, red, packing=packing)
    timings = {"contacts": st.timings_s["contacts"], "assembly": st.timings_s["assembly"],
               "factorization": time.perf_counter() - t0}
    t0 = time.perf_counter()
    x = solver.solve(system.xi, system.xi_scale)  # (ndof, 6)
    c_na = system.stress_coupling @ x / system.volume
    timings["solve"] = time.perf_counter() - t0
    info = {
        "method": solver.factor.method, "ordering": solver.factor.ordering, "nnz_factor": solver.factor.nnz_factor,
        "n_dof": int(system.ndof), "n_reduced": int(red.size), "refinement_iterations": int(solver.iterations),
        "mechanism_shift": solver.shift, "relative_residual": solver.residual,
        "pinned_grain": red.pinned, "two_contact_spins_removed": int(red.spin_modes.size),
        "rotations": system.dofs_per_particle == 6, "sliding": st.sliding, "timings_s": timings,
        **backend_versions(),
    }
    return elastic_result(st, system.affine, c_na, system.asymmetry() if st.prestress else 0.0, info)


def elastic_result(st, c_aff: np.ndarray, c_na: np.ndarray, asymmetry: float, info: dict) -> ElasticResult:
    """The ElasticResult of the StaticSystem ``st`` from C_aff and the non-affine part C_na
    ((6, 6) Pa each), K's ``asymmetry`` and the solver's ``info`` (also used by
    quasistatic.distributed, whose solve is spread over processes)."""
    packing, contacts = st.packing, st.contacts
    c = c_aff + c_na
    b, g = isotropic_projection(c)
    br, gr = reuss_average(c)
    ba, ga = isotropic_projection(c_aff)
    rho = packing.density
    vp, vs = wave_speeds(b, g, rho)
    back = st.backbone_contacts
    if st.prestress:
        kn, _ = contact_stiffnesses(packing, back, st.law)
        ratio = float(np.mean(back.normal_force / back.length) / np.mean(kn))
    else:
        ratio = 0.0
    return ElasticResult(
        voigt=c, affine=c_aff, nonaffine=c_na, bulk_modulus=b, shear_modulus=g, bulk_reuss=br, shear_reuss=gr,
        bulk_affine=ba, shear_affine=ga, wave_speed_p=vp, wave_speed_s=vs, density=rho,
        packing_fraction=packing.packing_fraction,
        pressure=float(np.trace(contact_stress(contacts, packing.box.volume)) / 3.0),
        coordination=2.0 * len(contacts) / packing.n,
        coordination_backbone=st.coordination_backbone, rattler_fraction=st.rattler_fraction,
        n_particles=packing.n, n_contacts=len(contacts), n_sliding=int(contacts.sliding.sum()),
        prestress=st.prestress, prestress_ratio=ratio, asymmetry=asymmetry,
        solver=info, n_backbone_contacts=len(back),
    )


elastic_moduli = elastic_tensor
