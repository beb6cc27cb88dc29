"""Packings of spheres in a periodic cell, and the material they are made of."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace

import numpy as np

from .box import Box
from .errors import InputError
from .laws import HertzMindlin, Law, law_from_dict
from .validation import frozen_array as _frozen_array


@dataclass(frozen=True)
class Material:
    """A grain material: its contact law and solid density ``density`` (kg/m³)."""

    law: Law = field(default_factory=HertzMindlin)
    density: float = 2500.0
    name: str = "glass"

    def __post_init__(self):
        d = float(self.density)
        if not (math.isfinite(d) and d > 0):
            raise InputError(f"material.density must be positive, got {self.density!r}")
        object.__setattr__(self, "density", d)

    @classmethod
    def glass(cls) -> Material:
        """Glass beads: E = 70 GPa, ν = 0.3, μ = 0.3, ρ_s = 2500 kg/m³."""
        return cls(HertzMindlin(70e9, 0.3, 0.3), 2500.0, "glass")

    def with_law(self, law: Law) -> Material:
        return replace(self, law=law)

    def to_dict(self) -> dict:
        return {"name": self.name, "density": self.density, "law": self.law.to_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> Material:
        try:
            return cls(law_from_dict(d["law"]), float(d["density"]), str(d.get("name", "")))
        except KeyError as exc:
            raise InputError(f"material: missing field {exc}") from None


@dataclass(frozen=True, eq=False)
class ContactForces:
    """Contact forces carried by a packing (made by MD or read from a file).

    Contact ``c`` joins grain ``i[c]`` to the image ``image[c]`` of grain ``j[c]``: its branch
    vector is ``r[j] + H @ image − r[i]``.  ``normal_force`` (nc,) N, repulsive positive;
    ``tangential_force`` (nc, 3) N is the tangential force exerted *by i on j*
    (perpendicular to the normal, for Mindlin laws the state of the tangential spring).
    ``normal_force`` may be NaN where the source gave only tangential data: the law fills it.
    """

    i: np.ndarray
    j: np.ndarray
    image: np.ndarray
    normal_force: np.ndarray
    tangential_force: np.ndarray

    def __post_init__(self):
        i = _frozen_array(self.i, "contact_forces.i", (None,), np.int64)
        n = i.shape[0]
        object.__setattr__(self, "i", i)
        object.__setattr__(self, "j", _frozen_array(self.j, "contact_forces.j", (n,), np.int64))
        object.__setattr__(self, "image", _frozen_array(self.image, "contact_forces.image", (n, 3), np.int64))
        fn = np.array(self.normal_force, dtype=float)
        if fn.shape != (n,):
            raise InputError(f"contact_forces.normal_force: expected shape ({n},), got {fn.shape}")
        fn.setflags(write=False)
        object.__setattr__(self, "normal_force", fn)
        object.__setattr__(
            self, "tangential_force", _frozen_array(self.tangential_force, "contact_forces.tangential_force", (n, 3))
        )

    def __len__(self) -> int:
        return int(self.i.shape[0])


@dataclass(frozen=True, eq=False)
class Packing:
    """Spheres in a periodic cell.

    Parameters
    ----------
    positions : (N, 3) float, m
        Centres.  Must lie within half a cell of the primary cell (fractional coordinates in
        [-0.5, 1.5)); :meth:`wrapped` maps them into it.
    radii : (N,) float, m
        Positive radii.
    box : Box
    material : Material
        Contact law and solid density (glass by default).
    metadata : dict
        Provenance (JSON-serialisable): who made it, from what, with which parameters.
    contact_forces : ContactForces or None
        Forces the packing carries (MD states, imported files).  ``None`` for a purely
        geometric packing: the law then gives the normal forces and no tangential force.
    """

    positions: np.ndarray
    radii: np.ndarray
    box: Box
    material: Material = field(default_factory=Material.glass)
    metadata: dict = field(default_factory=dict)
    contact_forces: ContactForces | None = None

    def __post_init__(self):
        pos = _frozen_array(self.positions, "positions", (None, 3))
        n = pos.shape[0]
        if n == 0:
            raise InputError("positions: a packing needs at least one grain")
        rad = _frozen_array(self.radii, "radii", (n,))
        if np.any(rad <= 0):
            k = int(np.argmax(rad <= 0))
            raise InputError(f"radii: must be positive; radii[{k}] = {rad[k]!r}")
        if not isinstance(self.box, Box):
            raise InputError(f"box: expected a Box, got {type(self.box).__name__}")
        s = self.box.fractional(pos)
        out = np.any((s < -0.5) | (s >= 1.5), axis=1)
        if np.any(out):
            k = int(np.argmax(out))
            raise InputError(
                f"positions: grain {k} at {pos[k].tolist()} lies outside the box (fractional coordinates "
                f"{s[k].round(3).tolist()}); the box is inconsistent with the positions, or wrap them first"
            )
        if 2.0 * rad.max() >= self.box.widths.min():
            raise InputError(
                f"box: smallest width {self.box.widths.min():.4g} m is not larger than the largest diameter "
                f"{2 * rad.max():.4g} m; a grain would touch itself"
            )
        if not isinstance(self.material, Material):
            raise InputError(f"material: expected a Material, got {type(self.material).__name__}")
        if self.contact_forces is not None:
            cf = self.contact_forces
            if len(cf) and (cf.i.min() < 0 or cf.j.min() < 0 or max(cf.i.max(), cf.j.max()) >= n):
                raise InputError(f"contact_forces: grain index out of range [0, {n})")
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "radii", rad)
        object.__setattr__(self, "metadata", copy.deepcopy(dict(self.metadata)))

    # derived quantities ---------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of grains."""
        return int(self.positions.shape[0])

    def __len__(self) -> int:
        return self.n

    @property
    def solid_volume(self) -> float:
        return float(4.0 / 3.0 * np.pi * np.sum(self.radii**3))

    @property
    def packing_fraction(self) -> float:
        """Φ = solid volume / cell volume (overlaps not subtracted)."""
        return self.solid_volume / self.box.volume

    @property
    def masses(self) -> np.ndarray:
        """Grain masses (N,), kg."""
        return self.material.density * 4.0 / 3.0 * np.pi * self.radii**3

    @property
    def density(self) -> float:
        """Bulk density ρ = Φ ρ_s (kg/m³)."""
        return self.packing_fraction * self.material.density

    # transformations ------------------------------------------------------------------
    def wrapped(self) -> Packing:
        """Same packing with positions mapped into the primary cell (contact images adjusted)."""
        s = self.box.fractional(self.positions)
        shift = np.floor(s).astype(np.int64)
        cf = self.contact_forces
        if cf is not None and len(cf):
            cf = replace(cf, image=cf.image + shift[cf.j] - shift[cf.i])
        return replace(self, positions=self.box.cartesian(s - shift), contact_forces=cf)

    def deformed(self, gradient) -> Packing:
        """Packing under an affine deformation gradient ``gradient`` (3, 3) of cell and centres."""
        f = np.asarray(gradient, dtype=float)
        return replace(self, positions=self.positions @ f.T, box=self.box.deformed(f))

    def scaled(self, factor: float) -> Packing:
        """Centres and cell scaled by ``factor`` (radii unchanged), e.g. the 1.005 dilation of state C."""
        return self.deformed(np.eye(3) * float(factor))

    def tiled(self, times) -> Packing:
        """The packing repeated ``times`` = (m1, m2, m3) times along its cell vectors (a cell m_k
        times longer along a_k), contact forces included: contact (i, j, image k) of copy c joins
        copy (c + k) mod m of j through the image ⌊(c + k)/m⌋.  Still an exact equilibrium, with the
        same stress and the same tangent moduli (the response of the copies is periodic), for size
        studies and big-system timings.  Grain g of copy c is grain c·N + g, copies ordered
        (c1, c2, c3) with c3 fastest; ``metadata`` records ``tiled`` and ``tiled_from_n``."""
        from .resources import MAX_GRAINS, require_memory

        try:
            m = np.array([int(t) for t in np.atleast_1d(times)], dtype=np.int64)
        except (TypeError, ValueError):
            raise InputError(f"times: expected three positive integers, got {times!r}") from None
        if m.shape != (3,) or np.any(m < 1) or np.any(np.asarray(np.atleast_1d(times), dtype=float) != m):
            raise InputError(f"times: expected three positive integers, got {times!r}")
        copies_n = int(np.prod(m))
        n2 = self.n * copies_n
        if n2 > MAX_GRAINS:
            raise InputError(f"times {tuple(m.tolist())}: {n2} grains exceed the limit of {MAX_GRAINS:.0e}")
        nc = len(self.contact_forces) if self.contact_forces is not None else 0
        require_memory(n2 * 8 * 8 + nc * copies_n * 8 * 12, f"tiling {self.n} grains {tuple(m.tolist())} times")
        p = self.wrapped()
        copies = np.stack(np.meshgrid(*[np.arange(k) for k in m], indexing="ij"), -1).reshape(-1, 3)
        h2 = p.box.matrix * m[None, :]
        s = p.box.fractional(p.positions)
        s2 = ((s[None, :, :] + copies[:, None, :]) / m).reshape(-1, 3)

        def copy_id(c):
            return (c[..., 0] * m[1] + c[..., 1]) * m[2] + c[..., 2]

        cf = p.contact_forces
        if cf is not None:
            t = copies[:, None, :] + cf.image[None, :, :]  # (copies, nc, 3) image of j seen from each copy
            i2 = (copy_id(copies)[:, None] * p.n + cf.i[None, :]).ravel()
            j2 = (copy_id(np.mod(t, m)) * p.n + cf.j[None, :]).ravel()
            cf = ContactForces(i2, j2, np.floor_divide(t, m).reshape(-1, 3), np.tile(cf.normal_force, copies_n),
                               np.tile(cf.tangential_force, (copies_n, 1)))
        meta = dict(p.metadata, tiled=[int(k) for k in m], tiled_from_n=p.n)
        return replace(p, positions=s2 @ h2.T, radii=np.tile(p.radii, copies_n), box=Box(h2), contact_forces=cf,
                       metadata=meta)

    def with_material(self, material: Material) -> Packing:
        return replace(self, material=material)

    def with_forces(self, contact_forces: ContactForces | None) -> Packing:
        return replace(self, contact_forces=contact_forces)

    def __repr__(self) -> str:
        return (
            f"Packing(n={self.n}, phi={self.packing_fraction:.4f}, box={self.box!r}, "
            f"material={self.material.name or self.material.law.name}, "
            f"forces={'yes' if self.contact_forces is not None else 'from law'})"
        )
