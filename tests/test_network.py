"""Contact network: graph, rattlers, backbone, counts, components, forces, GraphML, CLI."""

from __future__ import annotations

import json

import networkx as nx
import numpy as np
import pytest
from builders import relaxed_packing  # noqa: E402

from quasistatic import Box, ContactForces, InputError, Linear, Material, Packing, find_contacts
from quasistatic.backbone import backbone_contacts, rattlers
from quasistatic.cli import main
from quasistatic.io import save
from quasistatic.network import (
    backbone_graph,
    components,
    contact_graph,
    graph_rattlers,
    network_summary,
    read_graphml,
    write_graphml,
)

D = 1e-3  # grain diameter, m


# ----------------------------------------------------------------------------- packings
def fcc(m: int = 2, a: float = 1.0e-3, squeeze: float = 1e-3, law=None) -> Packing:
    """FCC crystal, m³ cubic cells of side a (4 grains each), diameter (a/√2)(1 + squeeze):
    every grain overlaps its 12 nearest neighbours by squeeze·a/√2, and no others (the next
    shell is at a > diameter)."""
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    cells = np.array([[x, y, z] for x in range(m) for y in range(m) for z in range(m)])
    pos = ((cells[:, None, :] + base[None]).reshape(-1, 3) + 0.25) * a
    d = a / np.sqrt(2.0) * (1.0 + squeeze)
    return Packing(pos, np.full(len(pos), d / 2), Box.cubic(m * a), Material(law or Linear(1e5, mu=0.3)))


def random_packing(n: int, phi: float, seed: int, eps: float = 0.03, law=None) -> Packing:
    """Random sequential addition of n grains of diameter D in a cube at solid fraction phi,
    accepting a trial centre if it is farther than D(1 − eps) from every grain: mostly
    separate grains, with a few overlapping pairs (contacts), chains and small clusters."""
    rng = np.random.default_rng(seed)
    length = (n * np.pi * D**3 / 6 / phi) ** (1 / 3)
    pos = np.zeros((0, 3))
    while len(pos) < n:
        p = rng.uniform(0, length, 3)
        if len(pos):
            v = pos - p
            v -= length * np.round(v / length)
            if np.min(np.sum(v * v, axis=1)) < (D * (1 - eps)) ** 2:
                continue
        pos = np.vstack([pos, p])
    return Packing(pos, np.full(n, D / 2), Box.cubic(length), Material(law or Linear(1e4, mu=0.3)))


def ring_with_tail(n_ring: int = 8, n_tail: int = 3, law=None) -> Packing:
    """A ring of n_ring grains (each touching its two neighbours) with a straight tail of
    n_tail grains sticking out radially from ring grain 0, in a large cell.  With friction
    only the tail's end has < 2 contacts; removing it exposes the next one, and so on."""
    dd = D * (1 - 1e-3)  # centre distance of touching neighbours
    rc = dd / (2 * np.sin(np.pi / n_ring))
    ang = 2 * np.pi * np.arange(n_ring) / n_ring
    ring = np.column_stack([rc * np.cos(ang), rc * np.sin(ang), np.zeros(n_ring)])
    tail = np.column_stack([rc + dd * np.arange(1, n_tail + 1), np.zeros(n_tail), np.zeros(n_tail)])
    length = 2 * (rc + dd * (n_tail + 2))
    pos = np.vstack([ring, tail]) + length / 2
    return Packing(pos, np.full(len(pos), D / 2), Box.cubic(length), Material(law or Linear(1e4, mu=0.3)))


def brute_force_contacts(packing: Packing) -> list:
    """All (i, j, image) with |r_j + H k − r_i| < R_i + R_j, i ≤ j, k over the 27 nearest
    images (enough while the cell is wider than a diameter): O(27 N²), no tree, no wrapping."""
    h = packing.box.matrix
    pos, rad = packing.positions, packing.radii
    images = np.array([[a, b, c] for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)])
    shifts = images @ h.T  # (27, 3)
    found = []
    for i in range(packing.n):
        j = np.arange(i, packing.n)
        dist = np.linalg.norm(pos[j][None, :, :] + shifts[:, None, :] - pos[i], axis=2)  # (27, n − i)
        for k, jj in zip(*np.nonzero(dist < rad[i] + rad[j][None, :])):
            img = tuple(int(v) for v in images[k])
            if j[jj] == i and img <= (0, 0, 0):  # a grain and its own image: count (i, i, k) once
                continue
            found.append((i, int(j[jj]), img))
    return found


def brute_force_rattlers(edges: list, n: int, need: int) -> set:
    """Rattlers by the naive fixed point: remove one deficient grain at a time, recount."""
    alive = set(range(n))
    while True:
        deg = {k: 0 for k in alive}
        for i, j, _ in edges:
            if i in alive and j in alive:
                deg[i] += 1
                deg[j] += 1
        bad = [k for k in sorted(alive) if deg[k] < need]
        if not bad:
            return set(range(n)) - alive
        alive.remove(bad[-1])  # a different order than the library's rounds


# ----------------------------------------------------------------------------- graph
@pytest.mark.parametrize("m", [1, 2])
def test_fcc_graph_counts(m):
    p = fcc(m)
    g = contact_graph(p)
    assert g.number_of_nodes() == 4 * m**3
    assert g.number_of_edges() == 6 * 4 * m**3  # 12 per grain, each shared by two
    assert all(d == 12 for _, d in g.degree())
    if m == 1:  # 4 grains: each pair touches through 4 different images -> parallel edges
        assert nx.Graph(g).number_of_edges() == 6
        assert {len(g[0][1])} == {4}
    s = network_summary(p, graph=g)
    assert (s.coordination, s.coordination_backbone, s.rattler_fraction, s.n_rattlers) == (12.0, 12.0, 0.0, 0)
    assert s.n_components == 1 and s.components[0].wrapping_dimension == 3
    assert s.count_histogram_all[12] == p.n and s.count_histogram_all.sum() == p.n
    # equal forces up to rounding are all weak
    assert s.strong_fraction == 0.0 and s.coordination_weak == 12.0
    assert s.max_force_ratio == pytest.approx(1.0, abs=1e-9)


def test_graph_attributes_match_contacts():
    """Carried forces (normal and tangential, some at the Coulomb limit) reach the edges."""
    p = random_packing(60, 0.3, seed=3)
    c0 = find_contacts(p)
    rng = np.random.default_rng(0)
    t = rng.normal(size=(len(c0), 3))
    t -= np.sum(t * c0.normal, axis=1)[:, None] * c0.normal
    t *= (0.3 * 2 * c0.normal_force * rng.choice([0.5, 1.0], len(c0)) / np.linalg.norm(t, axis=1))[:, None]
    p = p.with_forces(ContactForces(c0.i, c0.j, c0.image, 2 * c0.normal_force, t))
    c = find_contacts(p)
    assert 0 < c.sliding.sum() < len(c)
    g = contact_graph(p, c)
    ratt = rattlers(c, p.n, frictionless=False)
    assert [g.nodes[k]["rattler"] for k in range(p.n)] == ratt.tolist()
    for row in range(len(c)):
        e = g.edges[int(c.i[row]), int(c.j[row]), row]
        assert e["source"] == c.i[row] and e["image"] == tuple(c.image[row])
        assert e["normal_force"] == c.normal_force[row]
        assert e["tangential_force"] == np.linalg.norm(c.tangential_force[row])
        assert e["sliding"] == c.sliding[row] and e["overlap"] == c.overlap[row]
    assert np.allclose([d for _, _, d in g.edges(data="tangential_force")], np.linalg.norm(t, axis=1)[
        [list(zip(c0.i, c0.j, map(tuple, c0.image))).index(k) for k in zip(c.i, c.j, map(tuple, c.image))]],
        rtol=1e-12)
    assert g.graph["min_contacts"] == 2 and g.graph["frictionless"] is False


@pytest.mark.parametrize("case", [(0, 0.25), (1, 0.25), (2, 0.35), (3, 0.35), (4, None), (5, None)])
def test_counts_agree_with_brute_force(case):
    seed, phi = case
    p = random_packing(70, phi, seed=seed) if phi else relaxed_packing(60, 0.58, seed=seed, steps=300)
    brute = brute_force_contacts(p)
    c = find_contacts(p)
    assert sorted(zip(c.i.tolist(), c.j.tolist(), map(tuple, c.image.tolist()))) == sorted(brute)
    per_grain = np.zeros(p.n, int)
    for i, j, _ in brute:
        per_grain[i] += 1
        per_grain[j] += 1
    s = network_summary(p)
    assert s.n_contacts == len(brute) and s.coordination == pytest.approx(2 * len(brute) / p.n, rel=1e-15)
    assert s.count_histogram_all.tolist() == np.bincount(per_grain).tolist()
    for need, fr in ((2, False), (4, True)):
        ratt = brute_force_rattlers(brute, p.n, need)
        s = network_summary(p, frictionless=fr)
        assert s.n_rattlers == len(ratt) and s.rattler_fraction == len(ratt) / p.n
        live = [(i, j) for i, j, _ in brute if i not in ratt and j not in ratt]
        zstar = 2 * len(live) / (p.n - len(ratt)) if len(ratt) < p.n else 0.0
        assert s.coordination_backbone == pytest.approx(zstar, rel=1e-15)
        assert s.n_backbone_contacts == len(live)
        bb_counts = np.zeros(p.n, int)
        for i, j in live:
            bb_counts[i] += 1
            bb_counts[j] += 1
        active = [k for k in range(p.n) if k not in ratt]
        hist = np.bincount(bb_counts[active], minlength=len(s.count_values)) if active else np.zeros(len(s.count_values))
        assert s.count_histogram_backbone.tolist() == hist.tolist()
        if s.n_backbone_contacts:
            assert s.coordination_strong + s.coordination_weak == pytest.approx(s.coordination_backbone, rel=1e-12)


# ----------------------------------------------------------------------------- rattlers
def test_rattler_removal_is_iterative():
    p = ring_with_tail(8, 3)
    c = find_contacts(p)
    counts = c.counts(p.n)
    assert counts.tolist() == [3] + [2] * 7 + [2, 2, 1]  # before removal only the tip is deficient
    ratt = rattlers(c, p.n, frictionless=False)
    assert np.nonzero(ratt)[0].tolist() == [8, 9, 10]  # the whole tail, one after another
    s = network_summary(p)
    assert (s.n_rattlers, s.n_backbone_grains, s.coordination_backbone) == (3, 8, 2.0)
    assert s.n_components == 1 and s.components[0].size == 8 and s.components[0].wrapping_dimension == 0
    # without friction (4 contacts needed) everything goes: no backbone, no force statistics
    s0 = network_summary(p, frictionless=True)
    assert (s0.n_rattlers, s0.rattler_fraction, s0.coordination_backbone, s0.n_components) == (p.n, 1.0, 0.0, 0)
    assert s0.mean_normal_force is None and s0.force_density is None and s0.count_histogram_backbone.sum() == 0
    assert dict((r[0], r[1]) for r in s0.rows())["<F_N>"] == "—"
    with pytest.raises(InputError, match="graph"):
        network_summary(p, frictionless=True, graph=contact_graph(p, frictionless=False))


@pytest.mark.parametrize("seed", range(6))
def test_rattlers_graph_based_cross_check(seed):
    if seed < 3:
        p = random_packing(80, 0.33, seed=10 + seed, eps=0.045)
    else:  # denser, with a backbone
        p = relaxed_packing(120, (0.55, 0.58, 0.60)[seed - 3], seed=seed)
    c = find_contacts(p)
    g = contact_graph(p, c)
    for need, fr in ((2, False), (4, True)):
        lib = set(np.nonzero(rattlers(c, p.n, fr))[0].tolist())
        assert graph_rattlers(g, need) == lib
        assert brute_force_rattlers(list(zip(c.i, c.j, c.image)), p.n, need) == lib
        simple = nx.Graph(g)
        if simple.number_of_edges() == g.number_of_edges():  # no parallel edges: k-core applies
            assert set(g) - set(nx.k_core(simple, need)) == lib


def test_rattler_rule_needs_several_rounds_on_disordered_packings():
    """On a loose disordered packing the fixed point removes more grains than one pass of the
    count rule, with and without friction, and the result matches the graph-based removal."""
    for need, fr, phi, seed in ((2, False, 0.50, 2), (4, True, 0.60, 0)):
        p = relaxed_packing(150, phi, seed=seed)
        c = find_contacts(p)
        counts = c.counts(p.n)
        ratt = rattlers(c, p.n, fr)
        assert ratt.sum() < p.n / 4
        one_pass = counts < need
        assert np.all(ratt[one_pass]) and ratt.sum() > one_pass.sum()
        assert set(np.nonzero(ratt)[0].tolist()) == graph_rattlers(contact_graph(p, c, frictionless=fr), need)


def test_rattlers_idempotent_and_order_independent():
    p = relaxed_packing(150, 0.55, seed=21)
    c = find_contacts(p)
    ratt = rattlers(c, p.n, False)
    assert 0 < ratt.sum() < p.n / 2
    # idempotent: the rule applied to the backbone finds the same rattlers and no new ones
    again = rattlers(c.subset(backbone_contacts(c, ratt)), p.n, False)
    assert np.array_equal(again, ratt)
    # order independent: relabel the grains
    perm = np.random.default_rng(5).permutation(p.n)
    q = Packing(p.positions[perm], p.radii[perm], p.box, p.material)
    ratt_q = rattlers(find_contacts(q), q.n, False)
    assert np.array_equal(ratt_q, ratt[perm])
    assert network_summary(q).coordination_backbone == network_summary(p).coordination_backbone


# ----------------------------------------------------------------------------- components
def test_components_of_separate_clusters():
    """Two rings far apart: two finite components; a row of touching grains around a
    periodic cell wraps once."""
    a = ring_with_tail(6, 0)
    pos = np.vstack([a.positions, a.positions + [0, 0, a.box.lengths[0] / 4]])
    p = Packing(pos, np.full(len(pos), D / 2), a.box, a.material)
    s = network_summary(p)
    assert s.component_sizes == (6, 6) and [c.wrapping_dimension for c in s.components] == [0, 0]
    # a periodic row: 5 grains along x in a cell of length 5 d (1 − 1e-3)
    dd = D * (1 - 1e-3)
    row = np.column_stack([dd * (np.arange(5) + 0.5), np.full(5, 2 * D), np.full(5, 2 * D)])
    p = Packing(row, np.full(5, D / 2), Box.orthorhombic(5 * dd, 4 * D, 4 * D), a.material)
    (comp,) = components(backbone_graph(contact_graph(p)))
    assert comp.size == 5 and comp.n_contacts == 5 and comp.wrapping_dimension == 1
    assert comp.wrapping_vectors in (((1, 0, 0),), ((-1, 0, 0),))
    assert network_summary(p).n_boundary_contacts == 1


# ----------------------------------------------------------------------------- forces
def test_force_distribution_normalised_and_strong_network():
    p = relaxed_packing(150, 0.60, seed=7)
    c = find_contacts(p)
    s = network_summary(p, c, force_bins=12)
    bb = c.normal_force[backbone_contacts(c, rattlers(c, p.n, False))]
    assert s.n_backbone_contacts == bb.size > 200
    assert s.mean_normal_force == pytest.approx(bb.mean(), rel=1e-14)
    assert np.sum(s.force_density * np.diff(s.force_bin_edges)) == pytest.approx(1.0, rel=1e-12)
    assert s.force_bin_edges[-1] == pytest.approx(bb.max() / bb.mean(), rel=1e-14)
    strong = bb > bb.mean()
    assert s.strong_fraction == strong.mean()
    assert s.strong_force_share == pytest.approx(bb[strong].sum() / bb.sum(), rel=1e-12)
    assert 0 < s.strong_fraction < 1 and s.strong_force_share > s.strong_fraction  # strong carry more
    with pytest.raises(InputError, match="force_bins"):
        network_summary(p, c, force_bins=0)


# ----------------------------------------------------------------------------- export, errors
def test_graphml_round_trip(tmp_path):
    p = fcc(1)  # parallel edges and non-zero images
    g = contact_graph(p)
    out = tmp_path / "sub" / "g.graphml"
    write_graphml(g, out)
    assert not list(out.parent.glob("*.tmp"))
    h = read_graphml(out)
    assert isinstance(h, nx.MultiGraph)
    assert sorted(h.nodes) == sorted(g.nodes) and h.number_of_edges() == g.number_of_edges()
    for k in g.nodes:
        assert h.nodes[k] == g.nodes[k]
    for u, v, key, data in g.edges(keys=True, data=True):
        assert h.edges[u, v, key] == data
    assert np.allclose(h.graph["box"], g.graph["box"], rtol=0, atol=0)
    assert graph_rattlers(h, h.graph["min_contacts"]) == set()
    bad = tmp_path / "bad.graphml"
    bad.write_text("not xml")
    with pytest.raises(Exception, match="GraphML"):
        read_graphml(bad)


def test_empty_contact_set_is_an_error():
    p = random_packing(10, 0.05, seed=0, eps=0.0)
    assert len(find_contacts(p)) == 0
    with pytest.raises(InputError, match="no contacts"):
        network_summary(p)
    s = network_summary(ring_with_tail(8, 3))
    assert "NetworkSummary(" in repr(s) and "z*=2.0000" in repr(s)
    json.dumps(s.to_dict())
    with pytest.raises(AttributeError):
        s.coordination = 0.0
    with pytest.raises(ValueError):
        s.count_histogram_all[0] = 1


def test_cli_network(tmp_path, capsys):
    f = tmp_path / "p.h5"
    save(f, relaxed_packing(80, 0.6, seed=4, steps=300))
    graph = tmp_path / "g.graphml"
    assert main(["network", str(f), "--json", "--graphml", str(graph)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["n_particles"] == 80 and d["n_contacts"] == read_graphml(graph).number_of_edges()
    png, sl = tmp_path / "f.png", tmp_path / "s.png"
    assert main(["network", str(f), "--plot", str(png), "--slice", str(sl), "--slice-axis", "2"]) == 0
    out = capsys.readouterr().out
    assert "z*" in out and f"{d['coordination_backbone']:.4f}" in out
    assert png.stat().st_size > 1000 and sl.stat().st_size > 1000
    assert main(["network", str(f), "--json", "--law", "linear:kn=1e4,kt=0,mu=0"]) == 0
    d0 = json.loads(capsys.readouterr().out)
    assert d0["frictionless"] is True and d0["min_contacts"] == 4 and d0["n_rattlers"] >= d["n_rattlers"]
    assert main(["network", str(tmp_path / "missing.h5")]) == 2
    assert "no such file" in capsys.readouterr().err
    save(f, random_packing(10, 0.05, seed=0, eps=0.0))
    assert main(["network", str(f)]) == 2
    assert "no contacts" in capsys.readouterr().err
