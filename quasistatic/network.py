"""The contact network: graph, rattlers, backbone, coordination, components, force statistics.

The only module that imports networkx.

Conventions (as in :mod:`quasistatic.contacts`): contact ``c`` joins grain ``i`` to the
periodic image ``image`` (3 ints) of grain ``j``; its branch vector ``r_j + H·image − r_i``
points from i to j.  In the graph (a :class:`networkx.MultiGraph`, so that two grains touching
through two different periodic images give two edges) every edge keeps ``source = i`` and
``image`` so that the direction of the branch vector can always be recovered.

Rattlers follow :func:`quasistatic.backbone.rattlers` (iterative removal of grains with fewer
than 2 contacts with friction, fewer than 4 without); :func:`graph_rattlers` is an
independent, graph-based implementation of the same rule (one grain at a time, from a queue)
used to cross-check it.

Statistics of forces (⟨F⟩, P(F/⟨F⟩), strong and weak sub-networks) are taken over the
backbone contacts (both grains non-rattlers), the contacts that carry force in equilibrium.
The strong sub-network is the set of backbone contacts with F_N > ⟨F_N⟩ (by a relative margin
:data:`STRONG_TOLERANCE`, so that forces equal up to rounding are all weak), the weak one the
rest.
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from .backbone import backbone_contacts, coordination_backbone, minimum_contacts, rattlers
from .contacts import Contacts, find_contacts
from .errors import FileFormatError, InputError
from .io import atomic_path
from .laws import is_frictionless
from .optional import require
from .packing import Packing
from .verdict import TENSILE_TOLERANCE

nx = require("networkx")  # the only importer of networkx; a clear error naming the extra without it

__all__ = [
    "NetworkSummary", "contact_graph", "backbone_graph", "graph_rattlers", "components",
    "network_summary", "write_graphml", "read_graphml",
]


# --------------------------------------------------------------------------- the graph
def contact_graph(packing: Packing, contacts: Contacts | None = None, *, frictionless: bool | None = None) -> nx.MultiGraph:
    """Contact graph of ``packing`` as a :class:`networkx.MultiGraph`.

    Nodes ``0..N−1`` (grains) carry ``radius`` (m), ``x, y, z`` (m, the stored centre) and
    ``rattler`` (bool).  Edge key ``c`` is the row of the contact in ``contacts``; edges carry
    ``source`` (= i, the grain the branch vector starts from), ``image`` (tuple of 3 ints),
    ``normal_force`` (N), ``tangential_force`` (|F_T|, N), ``overlap`` (m), ``sliding``
    (bool).  Graph attributes: ``box`` (3×3 nested list, m, columns = cell vectors),
    ``frictionless`` and ``min_contacts`` (the rattler rule used).

    ``contacts`` defaults to :func:`quasistatic.find_contacts` (packing); ``frictionless`` to
    :func:`quasistatic.laws.is_frictionless` of the packing's law.
    """
    contacts = find_contacts(packing) if contacts is None else contacts
    fr = is_frictionless(packing.material.law) if frictionless is None else bool(frictionless)
    _check_contacts(contacts, packing.n)
    ratt = rattlers(contacts, packing.n, fr)
    g = nx.MultiGraph(box=packing.box.matrix.tolist(), frictionless=fr, min_contacts=minimum_contacts(fr))
    pos, rad = packing.positions, packing.radii
    g.add_nodes_from(
        (k, {"radius": float(rad[k]), "x": float(pos[k, 0]), "y": float(pos[k, 1]), "z": float(pos[k, 2]),
             "rattler": bool(ratt[k])})
        for k in range(packing.n)
    )
    ft = np.linalg.norm(contacts.tangential_force, axis=1)
    g.add_edges_from(
        (int(contacts.i[c]), int(contacts.j[c]), c,
         {"source": int(contacts.i[c]), "image": tuple(int(v) for v in contacts.image[c]),
          "normal_force": float(contacts.normal_force[c]), "tangential_force": float(ft[c]),
          "overlap": float(contacts.overlap[c]), "sliding": bool(contacts.sliding[c])})
        for c in range(len(contacts))
    )
    return g


def backbone_graph(graph: nx.MultiGraph) -> nx.MultiGraph:
    """Subgraph (a copy) of the non-rattler grains of a :func:`contact_graph`."""
    keep = {k for k, r in graph.nodes(data="rattler") if not r}
    out = nx.MultiGraph(**graph.graph)
    out.add_nodes_from((k, d) for k, d in graph.nodes(data=True) if k in keep)
    out.add_edges_from((u, v, key, d) for u, v, key, d in graph.edges(keys=True, data=True) if u in keep and v in keep)
    return out


def graph_rattlers(graph: nx.MultiGraph, min_contacts: int) -> set:
    """Rattlers of ``graph`` by one-at-a-time removal of grains of degree < ``min_contacts``.

    Independent of :func:`quasistatic.backbone.rattlers` (which removes all deficient grains
    of a round together): a queue of deficient grains is drained, each removal lowering its
    neighbours' degrees (parallel edges count once each).  Returns the set of rattler nodes.
    """
    if int(min_contacts) < 1:
        raise InputError(f"min_contacts must be at least 1, got {min_contacts!r}")
    degree = dict(graph.degree())
    removed: set = set()
    queue = deque(k for k, d in degree.items() if d < min_contacts)
    queued = set(queue)
    while queue:
        k = queue.popleft()
        removed.add(k)
        for _, nb, _key in graph.edges(k, keys=True):
            if nb in removed or nb == k:
                continue
            degree[nb] -= 1
            if degree[nb] < min_contacts and nb not in queued:
                queue.append(nb)
                queued.add(nb)
    return removed


@dataclass(frozen=True)
class Component:
    """A connected component of the backbone.

    ``size`` grains, ``n_contacts`` contacts; ``wrapping_dimension`` (0..3) is the rank of the
    lattice of net periodic images of its cycles: 0 for a finite cluster, 1 for a component
    that wraps the cell along one direction (percolates), 3 for one percolating in all
    directions.  ``wrapping_vectors``: that many linearly independent net images (in cell
    vectors) of cycles of the component, spanning the directions it wraps along.
    """

    size: int
    n_contacts: int
    wrapping_dimension: int
    wrapping_vectors: tuple

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def components(graph: nx.MultiGraph) -> list[Component]:
    """Connected components of ``graph`` (largest first) with their periodic wrapping.

    Each component is unwrapped from one grain by breadth-first search (grain v placed at the
    image ``offset[v]`` of the cell); every edge then closes a cycle of net image
    ``offset[i] + image − offset[j]`` (zero for a cycle inside one copy of the cell).
    """
    out = []
    for nodes in nx.connected_components(graph):
        nodes = sorted(nodes)
        offset = {nodes[0]: np.zeros(3, np.int64)}
        queue = deque([nodes[0]])
        windings = []
        while queue:
            u = queue.popleft()
            for _, v, data in graph.edges(u, data=True):
                k = np.asarray(data["image"], np.int64)
                # edge from source i to the image k of j: offset[j] = offset[i] + k
                step = k if data["source"] == u else -k
                if v == u:  # a grain touching its own image (not possible in a valid Packing)
                    windings.append(k)
                    continue
                if v not in offset:
                    offset[v] = offset[u] + step
                    queue.append(v)
                else:
                    w = offset[u] + step - offset[v]
                    if np.any(w):
                        windings.append(w)
        n_edges = sum(d for _, d in graph.degree(nodes)) // 2
        basis = _lattice_basis(windings)
        out.append(Component(len(nodes), int(n_edges), len(basis), tuple(tuple(int(x) for x in b) for b in basis)))
    out.sort(key=lambda c: (-c.size, -c.n_contacts))
    return out


def _lattice_basis(vectors) -> list:
    """A maximal linearly independent subset of integer 3-vectors (greedy, in order)."""
    basis: list = []
    for v in vectors:
        trial = np.array(basis + [v], dtype=float)
        if np.linalg.matrix_rank(trial) > len(basis):
            basis.append(np.asarray(v))
            if len(basis) == 3:
                break
    return basis


# --------------------------------------------------------------------------- summary
#: Relative margin above ⟨F⟩ for a contact to count as strong, so that forces equal to ⟨F⟩
#: up to rounding (a lattice) all count as weak.
STRONG_TOLERANCE = 1e-9

@dataclass(frozen=True, eq=False)
class NetworkSummary:
    """Statistics of a packing's contact network (see the module docstring for conventions).

    Counts: ``n_particles`` N (grains), ``n_contacts`` nc, ``n_rattlers``, ``n_backbone_grains``,
    ``n_backbone_contacts``, ``n_boundary_contacts`` (contacts through a periodic image,
    image ≠ 0).  ``frictionless`` and ``min_contacts``: the rattler rule.
    Coordination: ``coordination`` z = 2 nc / N (all grains and contacts),
    ``coordination_backbone`` z* (backbone), ``rattler_fraction`` x0.
    ``components``: backbone components (:class:`Component`), largest first.
    ``count_values`` (k,) = 0, 1, 2…; ``count_histogram_all`` (k,) number of grains with that
    many contacts; ``count_histogram_backbone`` (k,) number of non-rattlers with that many
    backbone contacts.
    Forces (backbone contacts; ``None`` if there are none): ``mean_normal_force`` ⟨F⟩ (N),
    ``force_bin_edges`` (b+1,) in units of ⟨F⟩, ``force_density`` (b,) P(F/⟨F⟩) normalised as a
    probability density (Σ P·Δ = 1), ``max_force_ratio`` max F/⟨F⟩, ``strong_fraction`` of
    backbone contacts with F > ⟨F⟩, ``coordination_strong`` and ``coordination_weak`` (per
    non-rattler, they sum to z*), ``strong_force_share`` Σ_strong F / Σ F, ``strong_pressure_share`` the strong
    contacts' part of the mean stress Σ F_N |l| (the Love–Weber trace).
    """

    n_particles: int
    n_contacts: int
    frictionless: bool
    min_contacts: int
    n_rattlers: int
    n_backbone_grains: int
    n_backbone_contacts: int
    n_boundary_contacts: int
    coordination: float
    coordination_backbone: float
    rattler_fraction: float
    components: tuple
    count_values: np.ndarray
    count_histogram_all: np.ndarray
    count_histogram_backbone: np.ndarray
    mean_normal_force: float | None
    force_bin_edges: np.ndarray | None
    force_density: np.ndarray | None
    max_force_ratio: float | None
    strong_fraction: float | None
    coordination_strong: float | None
    coordination_weak: float | None
    strong_force_share: float | None
    strong_pressure_share: float | None

    @property
    def n_components(self) -> int:
        return len(self.components)

    @property
    def component_sizes(self) -> tuple:
        return tuple(c.size for c in self.components)

    def to_dict(self) -> dict:
        d = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif f.name == "components":
                v = [c.to_dict() for c in v]
            d[f.name] = v
        d["n_components"] = self.n_components
        return d

    def rows(self) -> list:
        """(quantity, value, note) rows for a table."""
        def fmt(v, spec=".4f"):
            return "—" if v is None else format(v, spec)
        comp = ", ".join(f"{c.size} grains/{c.n_contacts} contacts (wraps {c.wrapping_dimension}D)"
                         for c in self.components[:3])
        if self.n_components > 3:
            comp += f", … ({self.n_components - 3} more)"
        rule = f"< {self.min_contacts} contacts ({'frictionless' if self.frictionless else 'with friction'})"
        return [
            ("grains N", str(self.n_particles), ""),
            ("contacts", str(self.n_contacts), f"{self.n_boundary_contacts} through periodic images"),
            ("z = 2 nc / N", fmt(self.coordination), "all grains"),
            ("rattlers", str(self.n_rattlers), f"iterative rule: {rule}"),
            ("x0", fmt(self.rattler_fraction), "rattler fraction"),
            ("z*", fmt(self.coordination_backbone),
             f"{self.n_backbone_contacts} contacts / {self.n_backbone_grains} grains"),
            ("backbone components", str(self.n_components), comp),
            ("<F_N>", fmt(self.mean_normal_force, ".4g"), "N, backbone contacts"),
            ("max F_N/<F_N>", fmt(self.max_force_ratio), ""),
            ("strong fraction", fmt(self.strong_fraction), "contacts with F_N > <F_N>"),
            ("z strong / weak", f"{fmt(self.coordination_strong)} / {fmt(self.coordination_weak)}", "sum to z*"),
            ("strong force share", fmt(self.strong_force_share), "sum F_N (strong) / sum F_N"),
            ("strong pressure share", fmt(self.strong_pressure_share), "sum F_N|l| (strong) / sum F_N|l|"),
        ]

    def __repr__(self) -> str:
        sizes = self.component_sizes
        s = (f"NetworkSummary(N={self.n_particles}, contacts={self.n_contacts}, z={self.coordination:.4f}, "
             f"z*={self.coordination_backbone:.4f}, x0={self.rattler_fraction:.4f}, components={self.n_components}"
             f"{' ' + str(list(sizes[:3])) if sizes else ''}")
        if self.strong_fraction is not None:
            s += f", strong={self.strong_fraction:.3f}"
        return s + ")"


def network_summary(
    packing: Packing, contacts: Contacts | None = None, *, frictionless: bool | None = None,
    force_bins: int | np.ndarray = 20, graph: nx.MultiGraph | None = None,
) -> NetworkSummary:
    """Statistics of the contact network of ``packing``.

    ``force_bins``: number of equal bins of F/⟨F⟩ on [0, max F/⟨F⟩], or bin edges (in units
    of ⟨F⟩).  ``graph``: a :func:`contact_graph` of the same contacts, if already built.
    Raises InputError if there are no contacts at all.
    """
    contacts = find_contacts(packing) if contacts is None else contacts
    fr = is_frictionless(packing.material.law) if frictionless is None else bool(frictionless)
    n = packing.n
    _check_contacts(contacts, n)
    if len(contacts) == 0:
        raise InputError("the packing has no contacts: no contact network to analyse (a gas? check radii and units)")
    ratt = rattlers(contacts, n, fr)
    bb = backbone_contacts(contacts, ratt)
    n_act = int((~ratt).sum())
    z_star = coordination_backbone(contacts, ratt)

    counts_all = contacts.counts(n)
    counts_bb = contacts.subset(bb).counts(n)[~ratt]
    kmax = int(counts_all.max())
    values = np.arange(kmax + 1)
    hist_all = np.bincount(counts_all, minlength=kmax + 1)
    hist_bb = np.bincount(counts_bb, minlength=kmax + 1) if n_act else np.zeros(kmax + 1, np.int64)

    if graph is None:
        graph = contact_graph(packing, contacts, frictionless=fr)
    elif graph.graph.get("frictionless") != fr or graph.number_of_edges() != len(contacts):
        raise InputError("graph: not the contact graph of these contacts with this rattler rule (frictionless="
                         f"{fr}); build it with contact_graph(packing, contacts, frictionless={fr})")
    comps = tuple(components(backbone_graph(graph)))

    force = _force_statistics(contacts.subset(bb), n_act, force_bins)
    return NetworkSummary(
        n_particles=n, n_contacts=len(contacts), frictionless=fr, min_contacts=minimum_contacts(fr),
        n_rattlers=int(ratt.sum()), n_backbone_grains=n_act, n_backbone_contacts=int(bb.sum()),
        n_boundary_contacts=int(np.any(contacts.image != 0, axis=1).sum()),
        coordination=2.0 * len(contacts) / n, coordination_backbone=float(z_star), rattler_fraction=float(ratt.mean()),
        components=comps,
        count_values=_ro(values), count_histogram_all=_ro(hist_all), count_histogram_backbone=_ro(hist_bb),
        **force,
    )


def _force_statistics(bb: Contacts, n_act: int, force_bins) -> dict:
    none = dict(mean_normal_force=None, force_bin_edges=None, force_density=None, max_force_ratio=None,
                strong_fraction=None, coordination_strong=None, coordination_weak=None, strong_force_share=None,
                strong_pressure_share=None)
    if len(bb) == 0:
        return none
    f = bb.normal_force
    if np.any(f < 0):
        # a writer's round-off (−1.8e-7 N among newtons) is no tension: zero here, and every
        # command's equilibrium verdict reports it (quasistatic.verdict)
        if f.min() < -TENSILE_TOLERANCE * float(np.abs(f).mean()):
            raise InputError(f"contacts: negative normal force {f.min():.3g} N (repulsive forces are positive)")
        f = np.maximum(f, 0.0)
    fmean = float(f.mean())
    if not fmean > 0:
        return {**none, "mean_normal_force": fmean}
    ratio = f / fmean
    if np.ndim(force_bins) == 0:
        nb = int(force_bins)
        if nb < 1:
            raise InputError(f"force_bins must be a positive number of bins, got {force_bins!r}")
        edges = np.linspace(0.0, float(ratio.max()), nb + 1)
    else:
        edges = np.asarray(force_bins, dtype=float)
        if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
            raise InputError("force_bins: bin edges must be an increasing 1-D array of at least 2 values")
    counts, edges = np.histogram(ratio, bins=edges)
    density = counts / (len(f) * np.diff(edges))
    strong = f > fmean * (1.0 + STRONG_TOLERANCE)
    lf = f * bb.length
    return dict(
        mean_normal_force=fmean, force_bin_edges=_ro(edges), force_density=_ro(density),
        max_force_ratio=float(ratio.max()), strong_fraction=float(strong.mean()),
        coordination_strong=2.0 * int(strong.sum()) / n_act, coordination_weak=2.0 * int((~strong).sum()) / n_act,
        strong_force_share=float(f[strong].sum() / f.sum()), strong_pressure_share=float(lf[strong].sum() / lf.sum()),
    )


def _ro(a) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


def _check_contacts(contacts: Contacts, n: int) -> None:
    if not isinstance(contacts, Contacts):
        raise InputError(f"contacts: expected Contacts, got {type(contacts).__name__}")
    if len(contacts) and (min(contacts.i.min(), contacts.j.min()) < 0 or max(contacts.i.max(), contacts.j.max()) >= n):
        raise InputError(f"contacts: grain index out of range [0, {n}); contacts of another packing?")


# --------------------------------------------------------------------------- GraphML
_IMAGE_KEYS = ("image_x", "image_y", "image_z")


def write_graphml(graph: nx.MultiGraph, path) -> None:
    """Write a :func:`contact_graph` to GraphML (atomically).

    GraphML holds scalars only: ``image`` is written as ``image_x, image_y, image_z`` and the
    box as JSON text; :func:`read_graphml` restores both.
    """
    g = nx.MultiGraph()
    g.graph.update({k: (json.dumps(v) if isinstance(v, (list, tuple)) else v) for k, v in graph.graph.items()})
    g.add_nodes_from(graph.nodes(data=True))
    for u, v, key, data in graph.edges(keys=True, data=True):
        d = {k: val for k, val in data.items() if k != "image"}
        if "image" in data:
            d.update(zip(_IMAGE_KEYS, (int(x) for x in data["image"])))
        g.add_edge(u, v, key=key, **d)
    with atomic_path(path) as tmp:
        nx.write_graphml(g, tmp)


def read_graphml(path) -> nx.MultiGraph:
    """Read a GraphML file written by :func:`write_graphml` back into a contact graph."""
    try:
        g = nx.read_graphml(path, node_type=int, edge_key_type=int, force_multigraph=True)
    except FileNotFoundError:
        raise
    except Exception as exc:  # networkx raises a variety of parser errors
        raise FileFormatError(f"{path}: not a readable GraphML contact graph ({exc})") from None
    out = nx.MultiGraph()
    for k, v in g.graph.items():
        if isinstance(v, str) and v.startswith("["):
            v = json.loads(v)
        out.graph[k] = v
    out.add_nodes_from(g.nodes(data=True))
    for u, v, key, data in g.edges(keys=True, data=True):
        d = dict(data)
        if all(k in d for k in _IMAGE_KEYS):
            d["image"] = tuple(int(d.pop(k)) for k in _IMAGE_KEYS)
        out.add_edge(u, v, key=key, **d)
    return out
