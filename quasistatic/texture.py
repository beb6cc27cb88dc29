"""Texture: the distribution of contact orientations (docs/science.md §5).

For an axis e (by default e₃, the compression axis of a triaxial test) and contact normals n:

* x = cos θ = n·e.  The distribution of x is even (a contact has normals n and −n, one for
  each grain), so the histogram is built from |cos θ| on [0, 1]: bin k counts the contacts
  with x_k ≤ |cos θ| < x_{k+1}.  It is normalised to **sum to the coordination number**: by
  default z* of the backbone (contacts between non-rattlers, per non-rattler grain),
  optionally z = 2 nc / N of all contacts (``which="all"``).
* ⟨n_e²⟩, ⟨n_e⁴⟩ and the Legendre reconstruction of the normalised density of x on [−1, 1],
  f(x) = 1/2 + (5/2)⟨P2⟩P2(x) + (9/2)⟨P4⟩P4(x), with ⟨P2⟩ = (3⟨n²⟩ − 1)/2 and
  ⟨P4⟩ = (35⟨n⁴⟩ − 30⟨n²⟩ + 3)/8; its ∫ f = 1 and ∫ f P_l = ⟨P_l⟩ (l = 2, 4).  On the folded
  histogram the expected height of bin k is z ∫_{x_k}^{x_{k+1}} 2 f(x) dx.
* Fabric tensors F2 = ⟨n⊗n⟩ (3, 3), F4 = ⟨n⊗n⊗n⊗n⟩ (3, 3, 3, 3) in the lab frame, and their
  deviatoric (fully traceless) parts D2 = F2 − I/3,
  D4 = F4 − (6/7) sym(δ⊗F2) + (3/35) sym(δ⊗δ) (Kanatani 1984), whose norms |D2| = √(D2:D2),
  |D4| = √(D4::D4) are rotation invariants (0 for an isotropic texture).
* The orientation density ρ(n) on the unit sphere (∫ ρ dΩ = 1, symmetrised under n → −n so
  odd degrees vanish) expanded in real orthonormal spherical harmonics up to degree 4,
  ρ(n) = Σ c_lm Y_lm(n), c_lm = ⟨Y_lm(n)⟩, with the chosen axis as polar axis.  The invariants
  tie the two descriptions: |D_l|² = (l!/(2l−1)!!) (4π/(2l+1)) Σ_m c_lm².  For a texture that is
  axisymmetric about the axis only the m = 0 terms survive; ``axisymmetry_pvalue`` tests the
  m ≠ 0 power of degree l against the sampling noise of n_c independent isotropic normals
  (Var c_lm = 1/(4π n_c), a χ² with 2l degrees of freedom) — an approximation near isotropy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .backbone import backbone_contacts, rattlers
from .contacts import Contacts, find_contacts
from .errors import InputError
from .laws import is_frictionless
from .units import html_table

__all__ = [
    "Texture", "texture", "texture_from_normals", "fabric_tensors", "deviatoric_fabric",
    "real_sph_harm", "legendre_density", "axis_frame", "sh_degrees",
]

#: Degrees of the spherical-harmonic expansion (odd degrees vanish by the n → −n symmetry).
sh_degrees = (0, 2, 4)

#: p-value below which the texture is called non-axisymmetric about the axis.
AXISYMMETRY_LEVEL = 1e-3


# --------------------------------------------------------------------------- geometry
def axis_frame(axis) -> np.ndarray:
    """Right-handed orthonormal frame (3, 3) whose *rows* are (e_x', e_y', e_z' = axis).

    ``axis``: 1, 2 or 3 (the review's numbering; frames (e2, e3, e1), (e3, e1, e2),
    (e1, e2, e3)), or any non-zero 3-vector.
    """
    if isinstance(axis, (int, np.integer)) and not isinstance(axis, bool):
        if axis not in (1, 2, 3):
            raise InputError(f"axis must be 1, 2 or 3 (3 = the compression axis) or a 3-vector, got {axis}")
        k = int(axis) - 1
        return np.eye(3)[[(k + 1) % 3, (k + 2) % 3, k]]
    try:
        e = np.asarray(axis, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise InputError(f"axis must be 1, 2 or 3 or a 3-vector, got {axis!r}") from None
    norm = float(np.linalg.norm(e))
    if not (np.isfinite(norm) and norm > 0):
        raise InputError(f"axis: a direction vector must be finite and non-zero, got {axis!r}")
    e = e / norm
    helper = np.eye(3)[int(np.argmin(np.abs(e)))]
    ex = np.cross(helper, e)
    ex /= np.linalg.norm(ex)
    ey = np.cross(e, ex)
    return np.array([ex, ey, e])


def _check_normals(normals) -> np.ndarray:
    n = np.asarray(normals, dtype=float)
    if n.ndim != 2 or n.shape[1] != 3:
        raise InputError(f"normals: expected shape (n, 3), got {n.shape}")
    if n.shape[0] == 0:
        raise InputError("no contacts: the texture of an empty contact set is undefined")
    if not np.all(np.isfinite(n)):
        raise InputError("normals: non-finite values")
    norm = np.linalg.norm(n, axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-9):
        raise InputError(f"normals: must be unit vectors (|n| ranges over [{norm.min():.6g}, {norm.max():.6g}])")
    return n


def fabric_tensors(normals) -> tuple[np.ndarray, np.ndarray]:
    """F2 = ⟨n⊗n⟩ (3, 3) and F4 = ⟨n⊗n⊗n⊗n⟩ (3, 3, 3, 3) of unit ``normals`` (n, 3)."""
    n = _check_normals(normals)
    nn = (n[:, :, None] * n[:, None, :]).reshape(-1, 9)
    f2 = (n.T @ n) / n.shape[0]
    f4 = ((nn.T @ nn) / n.shape[0]).reshape(3, 3, 3, 3)
    return f2, f4


def _sym_delta_a(a: np.ndarray) -> np.ndarray:
    """sym(δ⊗A) for a symmetric A (3, 3): mean of the 6 distinct index placements."""
    d = np.eye(3)
    t = (np.einsum("ij,kl->ijkl", d, a) + np.einsum("ik,jl->ijkl", d, a) + np.einsum("il,jk->ijkl", d, a)
         + np.einsum("jk,il->ijkl", d, a) + np.einsum("jl,ik->ijkl", d, a) + np.einsum("kl,ij->ijkl", d, a))
    return t / 6.0


def deviatoric_fabric(f2: np.ndarray, f4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fully traceless parts D2 (3, 3) and D4 (3, 3, 3, 3) of fabric tensors of unit trace."""
    d = np.eye(3)
    d2 = f2 - d / 3.0
    d4 = f4 - (6.0 / 7.0) * _sym_delta_a(f2) + (3.0 / 35.0) * _sym_delta_a(d)
    return d2, d4


# --------------------------------------------------------------------------- harmonics
def real_sph_harm(l: int, m: int, normals) -> np.ndarray:
    """Real orthonormal spherical harmonic Y_lm (n,) at unit vectors ``normals`` (n, 3), l ≤ 4.

    Polar axis z; m > 0 ∝ cos(mφ), m < 0 ∝ sin(|m|φ), ∫ Y_lm Y_l'm' dΩ = δ δ (no
    Condon–Shortley phase).  Explicit Cartesian polynomials.
    """
    n = np.asarray(normals, dtype=float)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    pi = math.pi
    s = math.sqrt
    table = {
        (0, 0): lambda: np.full_like(x, 0.5 * s(1 / pi)),
        (1, -1): lambda: s(3 / (4 * pi)) * y,
        (1, 0): lambda: s(3 / (4 * pi)) * z,
        (1, 1): lambda: s(3 / (4 * pi)) * x,
        (2, -2): lambda: 0.5 * s(15 / pi) * x * y,
        (2, -1): lambda: 0.5 * s(15 / pi) * y * z,
        (2, 0): lambda: 0.25 * s(5 / pi) * (3 * z**2 - 1),
        (2, 1): lambda: 0.5 * s(15 / pi) * x * z,
        (2, 2): lambda: 0.25 * s(15 / pi) * (x**2 - y**2),
        (3, -3): lambda: 0.25 * s(35 / (2 * pi)) * y * (3 * x**2 - y**2),
        (3, -2): lambda: 0.5 * s(105 / pi) * x * y * z,
        (3, -1): lambda: 0.25 * s(21 / (2 * pi)) * y * (5 * z**2 - 1),
        (3, 0): lambda: 0.25 * s(7 / pi) * (5 * z**3 - 3 * z),
        (3, 1): lambda: 0.25 * s(21 / (2 * pi)) * x * (5 * z**2 - 1),
        (3, 2): lambda: 0.25 * s(105 / pi) * (x**2 - y**2) * z,
        (3, 3): lambda: 0.25 * s(35 / (2 * pi)) * x * (x**2 - 3 * y**2),
        (4, -4): lambda: 0.75 * s(35 / pi) * x * y * (x**2 - y**2),
        (4, -3): lambda: 0.75 * s(35 / (2 * pi)) * y * z * (3 * x**2 - y**2),
        (4, -2): lambda: 0.75 * s(5 / pi) * x * y * (7 * z**2 - 1),
        (4, -1): lambda: 0.75 * s(5 / (2 * pi)) * y * z * (7 * z**2 - 3),
        (4, 0): lambda: (3 / 16) * s(1 / pi) * (35 * z**4 - 30 * z**2 + 3),
        (4, 1): lambda: 0.75 * s(5 / (2 * pi)) * x * z * (7 * z**2 - 3),
        (4, 2): lambda: (3 / 8) * s(5 / pi) * (x**2 - y**2) * (7 * z**2 - 1),
        (4, 3): lambda: 0.75 * s(35 / (2 * pi)) * x * z * (x**2 - 3 * y**2),
        (4, 4): lambda: (3 / 16) * s(35 / pi) * (x**2 * (x**2 - 3 * y**2) - y**2 * (3 * x**2 - y**2)),
    }
    try:
        return table[(int(l), int(m))]()
    except KeyError:
        raise InputError(f"real_sph_harm: need 0 ≤ l ≤ 4 and |m| ≤ l, got l={l}, m={m}") from None


def legendre_density(x, p2: float, p4: float):
    """f(x) = 1/2 + (5/2) p2 P2(x) + (9/2) p4 P4(x), the density of x = cos θ on [−1, 1]."""
    x = np.asarray(x, dtype=float)
    P2 = 0.5 * (3 * x**2 - 1)
    P4 = (35 * x**4 - 30 * x**2 + 3) / 8
    return 0.5 + 2.5 * p2 * P2 + 4.5 * p4 * P4


def _legendre_cdf(x, p2: float, p4: float):
    """∫_0^x f(t) dt (f as in :func:`legendre_density`)."""
    x = np.asarray(x, dtype=float)
    i2 = 0.5 * (x**3 - x)
    i4 = (7 * x**5 - 10 * x**3 + 3 * x) / 8
    return 0.5 * x + 2.5 * p2 * i2 + 4.5 * p4 * i4


# --------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class Texture:
    """Contact-orientation statistics (see the module docstring).

    ``axis``: 1, 2, 3 or a unit 3-vector (tuple); ``frame`` (3, 3) rows = (e_x', e_y', axis),
    the frame of the SH expansion.  ``which``: "backbone" or "all"; ``n_contacts`` used;
    ``coordination`` z* or z that the histogram sums to.
    ``bin_edges`` (b+1,) of |cos θ| on [0, 1]; ``histogram`` (b,) sums to ``coordination``.
    ``n2``, ``n4`` = ⟨n_e²⟩, ⟨n_e⁴⟩; ``p2``, ``p4`` = ⟨P2⟩, ⟨P4⟩.
    ``fabric2`` (3, 3), ``fabric4`` (3, 3, 3, 3) lab frame; ``fabric2_eigenvalues`` (3,)
    ascending; ``deviator2_norm`` |D2|, ``deviator4_norm`` |D4|.
    ``sh_coefficients``: {l: (2l+1,) array of c_l,−l … c_l,l} for l in 0, 2, 4.
    ``axisymmetry_pvalue``: {2: p, 4: p}; ``axisymmetric``: both ≥ AXISYMMETRY_LEVEL.
    """

    axis: object
    frame: np.ndarray
    which: str
    n_contacts: int
    coordination: float
    bin_edges: np.ndarray
    histogram: np.ndarray
    n2: float
    n4: float
    p2: float
    p4: float
    fabric2: np.ndarray
    fabric4: np.ndarray
    fabric2_eigenvalues: np.ndarray
    deviator2_norm: float
    deviator4_norm: float
    sh_coefficients: dict
    axisymmetry_pvalue: dict
    axisymmetric: bool

    def legendre(self, x):
        """Reconstructed density f(x) of x = cos θ on [−1, 1] (integrates to 1)."""
        return legendre_density(x, self.p2, self.p4)

    def expected_histogram(self, edges=None) -> np.ndarray:
        """Bin heights of the Legendre reconstruction on the folded histogram's bins.

        z ∫_{x_k}^{x_{k+1}} 2 f(x) dx for bins of |cos θ| (default: this texture's bins);
        they sum to z as the histogram does.
        """
        e = self.bin_edges if edges is None else np.asarray(edges, dtype=float)
        return self.coordination * 2.0 * np.diff(_legendre_cdf(e, self.p2, self.p4))

    def to_dict(self) -> dict:
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, dict):
                v = {str(k): (a.tolist() if isinstance(a, np.ndarray) else a) for k, a in v.items()}
            out[f.name] = v
        return out

    def _repr_html_(self) -> str:
        axis = self.axis if isinstance(self.axis, int) else "(" + ", ".join(f"{a:.3g}" for a in self.axis) + ")"
        return html_table(f"Texture of the {self.which} contacts about axis {axis}", [
            ("contacts", self.n_contacts, None), ("coordination", self.coordination, "coordination"),
            ("⟨n²⟩ (isotropic 1/3)", self.n2, "n2"), ("⟨n⁴⟩ (isotropic 1/5)", self.n4, "n4"),
            ("⟨P2⟩", self.p2, "p2"), ("⟨P4⟩", self.p4, "p4"),
            ("|D2|", self.deviator2_norm, "deviator2_norm"), ("|D4|", self.deviator4_norm, "deviator4_norm"),
            ("axisymmetric", self.axisymmetric, None)])

    def __repr__(self) -> str:
        ax = f"{self.axis}" if isinstance(self.axis, int) else "(" + ", ".join(f"{a:.3g}" for a in self.axis) + ")"
        return (
            f"Texture(axis={ax}, which={self.which!r}, contacts={self.n_contacts}, z={self.coordination:.4f}, "
            f"<n^2>={self.n2:.4f}, <n^4>={self.n4:.4f}, <P2>={self.p2:+.4f}, <P4>={self.p4:+.4f}, "
            f"|D2|={self.deviator2_norm:.4f}, |D4|={self.deviator4_norm:.4f}, "
            f"axisymmetric={self.axisymmetric})"
        )


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


#: most histogram bins of |cos θ|: finer bins resolve nothing (and 1e9 of them exhausted memory)
MAX_BINS = 100_000


def _check_bins(bins) -> None:
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or not 1 <= bins <= MAX_BINS:
        raise InputError(f"bins must be an integer in [1, {MAX_BINS}], got {bins!r}")


def texture_from_normals(normals, coordination: float, *, axis=3, bins: int = 10, which: str = "given") -> Texture:
    """Texture of unit contact ``normals`` (n, 3), the histogram summing to ``coordination``.

    Use this for normals from elsewhere (one row per contact, either sign); :func:`texture`
    takes a packing.
    """
    n = _check_normals(normals)
    frame = axis_frame(axis)
    _check_bins(bins)
    z = float(coordination)
    if not (math.isfinite(z) and z >= 0):
        raise InputError(f"coordination must be finite and non-negative, got {coordination!r}")
    local = n @ frame.T  # components in the frame; last = n·axis
    x = np.abs(local[:, 2])
    edges = np.linspace(0.0, 1.0, int(bins) + 1)
    counts, _ = np.histogram(np.minimum(x, 1.0), bins=edges)  # last bin closed at 1
    hist = z * counts / n.shape[0]
    n2 = float(np.mean(x**2))
    n4 = float(np.mean(x**4))
    p2 = (3 * n2 - 1) / 2
    p4 = (35 * n4 - 30 * n2 + 3) / 8
    f2, f4 = fabric_tensors(n)
    d2, d4 = deviatoric_fabric(f2, f4)
    sh = {l: _ro([np.mean(real_sph_harm(l, m, local)) for m in range(-l, l + 1)]) for l in sh_degrees}
    from scipy.special import gammaincc  # χ² survival function: Q(k/2, x/2)

    var = 1.0 / (4.0 * math.pi * n.shape[0])
    pval = {}
    for l in (2, 4):
        c = sh[l]
        off = float(np.sum(c**2) - c[l] ** 2)  # c[l] is m = 0
        pval[l] = float(gammaincc(l, 0.5 * off / var))  # 2l degrees of freedom
    ax = int(axis) if isinstance(axis, (int, np.integer)) else tuple(float(v) for v in frame[2])
    return Texture(
        axis=ax, frame=_ro(frame), which=which, n_contacts=int(n.shape[0]), coordination=z,
        bin_edges=_ro(edges), histogram=_ro(hist), n2=n2, n4=n4, p2=float(p2), p4=float(p4),
        fabric2=_ro(f2), fabric4=_ro(f4), fabric2_eigenvalues=_ro(np.linalg.eigvalsh(f2)),
        deviator2_norm=float(np.sqrt(np.sum(d2**2))), deviator4_norm=float(np.sqrt(np.sum(d4**2))),
        sh_coefficients=sh, axisymmetry_pvalue=pval, axisymmetric=all(p >= AXISYMMETRY_LEVEL for p in pval.values()),
    )


def texture(
    packing, contacts: Contacts | None = None, *, axis=3, bins: int = 10, which: str = "backbone",
    frictionless: bool | None = None,
) -> Texture:
    """Texture of ``packing`` (a Packing or a StaticSystem) along ``axis`` (1, 2, 3 or a 3-vector).

    ``which="backbone"`` (default): contacts between non-rattlers, histogram summing to z*;
    ``which="all"``: all contacts, summing to z = 2 nc / N.  Rattlers follow
    :func:`quasistatic.backbone.rattlers` with ``frictionless`` (default: from the law).
    Raises InputError if the selected contact set is empty.
    """
    if which not in ("backbone", "all"):
        raise InputError(f"which must be 'backbone' or 'all', got {which!r}")
    from .static import StaticSystem

    axis_frame(axis)  # validate before the (costlier) contact search
    _check_bins(bins)
    ratt = None
    if isinstance(packing, StaticSystem):
        if contacts is not None and contacts is not packing.contacts:
            raise InputError("contacts: a StaticSystem has its own contacts")
        if frictionless is None:
            ratt = packing.rattlers
        packing, contacts = packing.packing, packing.contacts
    contacts = find_contacts(packing) if contacts is None else contacts
    n = packing.n
    if not isinstance(contacts, Contacts):
        raise InputError(f"contacts: expected Contacts, got {type(contacts).__name__}")
    if len(contacts) and max(int(contacts.i.max()), int(contacts.j.max())) >= n:
        raise InputError(f"contacts: grain index out of range [0, {n}); contacts of another packing?")
    if which == "all":
        sel = contacts
        z = 2.0 * len(contacts) / n
    else:
        if ratt is None:
            fr = is_frictionless(packing.material.law) if frictionless is None else bool(frictionless)
            ratt = rattlers(contacts, n, fr)
        sel = contacts.subset(backbone_contacts(contacts, ratt))
        n_act = int((~ratt).sum())
        z = 2.0 * len(sel) / n_act if n_act else 0.0
    if len(sel) == 0:
        what = "no contacts" if len(contacts) == 0 else f"no backbone contacts (all {n} grains are rattlers)"
        raise InputError(f"{what}: the texture is undefined")
    return texture_from_normals(sel.normal, z, axis=axis, bins=bins, which=which)


from ._verbs import callable_module  # noqa: E402  (qs.texture(...) calls the verb: quasistatic._verbs)

callable_module(__name__, "texture")
