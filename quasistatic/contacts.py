"""Contacts of a packing: detection in periodic cells and the contact data.

Conventions (docs/concepts.md): contact ``c`` joins grain ``i`` to the periodic image
``image`` of grain ``j``; the branch vector ``l = r_j + H·image − r_i`` points from i to j,
``normal = l/|l|``, the overlap is ``h = R_i + R_j − |l| > 0``.  The contact force exerted
*by i on j* is ``F_N·normal + tangential_force``.  Pairs are sorted by (i, j, image) with
i ≤ j; a grain never touches its own image (Packing forbids cells that small).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .laws import Law, reduced_radius
from .packing import Packing
from .validation import frozen_array as _frozen_array

#: Overlap, relative to R_i + R_j, beyond which a pair is taken for a duplicate or a
#: corrupt input rather than a contact (Hertz is meaningless there).
MAX_RELATIVE_OVERLAP = 0.05


@dataclass(frozen=True, eq=False)
class Contacts:
    """Contact data as parallel arrays, one row per contact (nc rows).

    i, j : (nc,) int64, grain indices, i ≤ j.  image : (nc, 3) int64.
    branch : (nc, 3) m, from i to j.  normal : (nc, 3) unit.  overlap : (nc,) m.
    normal_force : (nc,) N.  tangential_force : (nc, 3) N, by i on j, ⊥ normal.
    sliding : (nc,) bool, |F_T| ≥ μ F_N (to a relative 1e-9).
    """

    i: np.ndarray
    j: np.ndarray
    image: np.ndarray
    branch: np.ndarray
    normal: np.ndarray
    overlap: np.ndarray
    normal_force: np.ndarray
    tangential_force: np.ndarray
    sliding: np.ndarray

    def __post_init__(self):
        n = np.asarray(self.i).shape[0]
        for name, shape, dtype in [
            ("i", (n,), np.int64), ("j", (n,), np.int64), ("image", (n, 3), np.int64),
            ("branch", (n, 3), float), ("normal", (n, 3), float), ("overlap", (n,), float),
            ("normal_force", (n,), float), ("tangential_force", (n, 3), float), ("sliding", (n,), bool),
        ]:
            object.__setattr__(self, name, _frozen_array(getattr(self, name), f"contacts.{name}", shape, dtype))

    def __len__(self) -> int:
        return int(self.i.shape[0])

    @property
    def length(self) -> np.ndarray:
        """|l| (nc,), m."""
        return np.linalg.norm(self.branch, axis=1)

    def lever_arms(self, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances from the centres of i and j to the contact point: R − h/2 each (they sum to |l|)."""
        return radii[self.i] - 0.5 * self.overlap, radii[self.j] - 0.5 * self.overlap

    def counts(self, n: int) -> np.ndarray:
        """Number of contacts of each of ``n`` grains (n,)."""
        return np.bincount(self.i, minlength=n) + np.bincount(self.j, minlength=n)

    def subset(self, mask) -> Contacts:
        """Contacts selected by a boolean mask or index array."""
        return Contacts(**{f: getattr(self, f)[mask] for f in self.__dataclass_fields__})

    def force_vectors(self) -> np.ndarray:
        """Total contact force by i on j (nc, 3), N."""
        return self.normal_force[:, None] * self.normal + self.tangential_force


def _candidate_pairs(packing: Packing, cutoff: float):
    """All (i, j, image) with |r_j + H image − r_i| < cutoff, i ≤ j, each once.

    Periodic images are made explicit as ghost points within ``cutoff`` of the cell (in
    fractional coordinates), so sheared cells are handled like rectangular ones; the cost
    is linear in N (a k-d tree over N + ghosts).
    """
    box = packing.box
    s = box.fractional(packing.positions)
    s = s - np.floor(s)
    margin = cutoff / box.widths  # (3,) fraction of the cell
    shells = np.ceil(margin).astype(int)
    pts, idx, img = [], [], []
    rng = [range(-m, m + 1) for m in shells]
    for kx in rng[0]:
        for ky in rng[1]:
            for kz in rng[2]:
                k = np.array([kx, ky, kz])
                sk = s + k
                keep = np.all((sk > -margin) & (sk < 1.0 + margin), axis=1)
                if np.any(keep):
                    pts.append(sk[keep])
                    idx.append(np.nonzero(keep)[0])
                    img.append(np.broadcast_to(k, (int(keep.sum()), 3)))
    pts = box.cartesian(np.concatenate(pts))
    idx = np.concatenate(idx)
    img = np.concatenate(img)
    from scipy.spatial import cKDTree  # here, not at import: the package and its CLI load fast

    pairs = cKDTree(pts).query_pairs(cutoff, output_type="ndarray")
    if pairs.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.int64), s
    a, b = pairs[:, 0], pairs[:, 1]
    i, j = idx[a], idx[b]
    k = img[b] - img[a]
    swap = (i > j) | ((i == j) & (k[:, 0] * 9 + k[:, 1] * 3 + k[:, 2] < 0))
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    k = np.where(swap[:, None], -k, k)
    keep = ~((i == j) & np.all(k == 0, axis=1))
    i, j, k = i[keep], j[keep], k[keep]
    # one int64 key per pair, ordered as the rows (i, j, image): a 1-D unique is much faster
    span = int(2 * shells.max() + 1)  # image differences lie in [-span + 1, span - 1]
    width = 2 * span + 1
    code = ((k[:, 0] + span) * width + (k[:, 1] + span)) * width + (k[:, 2] + span)
    key = (i.astype(np.int64) * packing.n + j) * width**3 + code
    _, first = np.unique(key, return_index=True)  # sorted by (i, j, image)
    return i[first].astype(np.int64), j[first].astype(np.int64), k[first].astype(np.int64), s


def find_contacts(packing: Packing, law: Law | None = None, *, use_carried_forces: bool = True,
                  max_overlap: float = MAX_RELATIVE_OVERLAP) -> Contacts:
    """Contacts (overlapping pairs) of ``packing`` with their forces.

    Normal forces come from the packing's carried forces where it has them (else from
    ``law``, default the packing's material law, at each overlap); tangential forces from
    the carried forces, else zero.  Carried contacts that no longer overlap are dropped
    with a warning.  Raises InputError on duplicate grains or overlaps h/(R_i+R_j) above
    ``max_overlap``.
    """
    law = packing.material.law if law is None else law
    radii = packing.radii
    cutoff = 2.0 * float(radii.max())
    i, j, image, s = _candidate_pairs(packing, cutoff)
    frac_shift = np.floor(packing.box.fractional(packing.positions)).astype(np.int64)
    wrapped = packing.box.cartesian(s)
    branch = wrapped[j] + packing.box.cartesian(image.astype(float)) - wrapped[i]
    dist = np.linalg.norm(branch, axis=1)
    overlap = radii[i] + radii[j] - dist
    touch = overlap > 0
    i, j, image, branch, dist, overlap = i[touch], j[touch], image[touch], branch[touch], dist[touch], overlap[touch]
    # images relative to the stored (unwrapped) positions
    image = image + frac_shift[i] - frac_shift[j]
    rel = overlap / (radii[i] + radii[j])
    if np.any(rel > max_overlap) or np.any(dist <= 0):
        c = int(np.argmax(rel))
        what = "duplicate grains" if dist[c] < 1e-9 * (radii[i[c]] + radii[j[c]]) else "grains overlapping"
        raise InputError(
            f"positions: {what} {i[c]} and {j[c]}: overlap h/(R_i+R_j) = {rel[c]:.3g} exceeds "
            f"{max_overlap}; remove duplicates or check units"
        )
    normal = branch / dist[:, None]
    rstar = reduced_radius(radii[i], radii[j])
    fn = np.asarray(law.normal_force(overlap, rstar), dtype=float)
    ft = np.zeros((len(i), 3))
    cf = packing.contact_forces
    if use_carried_forces and cf is not None and len(cf):
        fn, ft = _join_carried(cf, i, j, image, normal, fn, ft)
    mu = law.mu
    tmag = np.linalg.norm(ft, axis=1)
    sliding = (tmag > 0) & (tmag >= mu * fn * (1.0 - 1e-9))
    return Contacts(i, j, image, branch, normal, overlap, fn, ft, sliding)


def _pair_keys(i, j, image) -> np.ndarray:
    """Rows (i, j, image) as one structured key per contact, for exact matching."""
    key = np.column_stack([i, j, image]).astype(np.int64)
    return np.ascontiguousarray(key).view(np.dtype((np.void, key.dtype.itemsize * 5))).ravel()


def _join_carried(cf, i, j, image, normal, fn, ft):
    """Take forces from the carried ``cf`` for the detected pairs (i, j, image)."""
    # canonical orientation of the carried pairs, i <= j (the force by i on j flips with it)
    ci, cj, ck = cf.i.copy(), cf.j.copy(), cf.image.copy()
    cfn, cft = cf.normal_force, cf.tangential_force.copy()
    flip = (ci > cj) | ((ci == cj) & (ck[:, 0] * 9 + ck[:, 1] * 3 + ck[:, 2] < 0))
    ci[flip], cj[flip] = cj[flip], ci[flip].copy()
    ck[flip] = -ck[flip]
    cft[flip] = -cft[flip]
    found = _pair_keys(i, j, image)
    carried = _pair_keys(ci, cj, ck)
    order = np.argsort(found)
    pos = np.searchsorted(found, carried, sorter=order)
    pos = np.minimum(pos, len(found) - 1) if len(found) else pos
    hit = (len(found) > 0) & (found[order[pos]] == carried) if len(found) else np.zeros(len(carried), bool)
    rows = order[pos[hit]]
    take = hit & np.isfinite(cfn)
    fn[order[pos[take]]] = cfn[take]
    t = cft[hit]
    nr = normal[rows]
    ft[rows] = t - np.einsum("ca,ca->c", t, nr)[:, None] * nr  # keep it tangential
    missing = int((~hit).sum())
    if missing:
        warnings.warn(f"{missing} carried contact force(s) belong to pairs that do not overlap; ignored", stacklevel=3)
    return fn, ft


def coordination(contacts: Contacts, n: int) -> float:
    """Mean number of contacts per grain, z = 2 nc / n."""
    return 2.0 * len(contacts) / n
