"""Stability: verdicts on constructed cases with known answers, checked against dense eigenvalues.

Every case is small enough for numpy's dense eigensolvers, used here as the independent
reference: (1) eigvalsh of the dense reduced symmetric matrix (same inertia as the library's
verdict by Sylvester's law), and (2) eigenvalues of the full scaled symmetric K compressed to
the complement of explicitly built trivial modes (no use of quasistatic.reduction), which
must equal the library's eigenvalues.
"""

import json
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg as sla
from builders import disordered_fcc

import quasistatic as q
from quasistatic.assembly import assemble
from quasistatic.cli import main
from quasistatic.lattices import lattice
from quasistatic.stability import reduced_symmetric_matrix, save_modes, stability

D = 1e-3
FRICTIONLESS = q.HertzMindlin(70e9, 0.3, 0.0)


# -- independent references ------------------------------------------------------------------------
def dense_reduced_check(packing, result, law=None, prestress=True):
    """Inertia of the dense reduced symmetric matrix (numpy) against the result's counts and verdict."""
    ks, _ = reduced_symmetric_matrix(packing, law=law, prestress=prestress)
    w = np.linalg.eigvalsh(ks.toarray())
    tau = result.zero_threshold
    # the library's τ is relative to λ_max of the same matrix: check it is
    assert tau == pytest.approx(1e-10 * w[-1], rel=1e-4)
    n_neg = int(np.sum(w < -tau))
    n_zero = int(np.sum(np.abs(w) <= tau))
    # no eigenvalue within a factor 10 of the threshold: the counts are not a matter of rounding
    assert not np.any((np.abs(w) > 0.1 * tau) & (np.abs(w) < 10 * tau))
    assert result.inertia == (n_neg, n_zero, w.size - n_neg - n_zero)
    z = result.zero_modes
    assert n_zero == z["rolling"] + z["floppy"]
    expected = "unstable" if n_neg else ("marginal" if z["floppy"] else "stable")
    assert result.verdict == expected
    assert "agree" in result.decided_by and "DISAGREE" not in result.decided_by
    return w


def complement_eigenvalues(packing, law=None, prestress=True, rattlers=()):
    """Eigenvalues (ascending) of the full symmetric K in (u, Rθ) coordinates compressed to the
    orthogonal complement of the global translations of the non-rattlers and the rattlers' DOFs
    (cases without two-contact grains)."""
    law = packing.material.law if law is None else law
    s = assemble(packing, law=law, prestress=prestress)
    p, n = s.dofs_per_particle, packing.n
    scale = np.ones((n, p))
    if p == 6:
        scale[:, 3:] = 1.0 / packing.radii[:, None]
    dmat = np.diag(scale.ravel())
    k = dmat @ s.K.toarray() @ dmat
    k = 0.5 * (k + k.T)
    trivial = []
    active = np.ones(n, bool)
    active[list(rattlers)] = False
    for a in range(3):
        t = np.zeros((n, p))
        t[active, a] = 1.0
        trivial.append(t.ravel())
    for g in rattlers:
        for c in range(p):
            e = np.zeros(n * p)
            e[g * p + c] = 1.0
            trivial.append(e)
    basis = sla.null_space(np.array(trivial))
    return np.linalg.eigvalsh(basis.T @ k @ basis)


def assert_eigenvalues_match(result, reference):
    """The reported non-trivial eigenvalues are the lowest of the reference (rolling modes aside).

    Tolerance 1e-8 λ_max: eigsh is run to tol 1e-12, dense eigensolvers are backward stable
    (error ~ n ε λ_max ≈ 1e-13 λ_max for n ≤ 700).
    """
    top = reference[-1]
    ref = reference[np.abs(reference) > 1e-10 * top] if result.zero_modes["rolling"] else reference
    got = np.sort(result.eigenvalues)
    nonfloppy = np.array([k != "floppy" for k in result.mode_kinds])
    ref_nonzero = ref[np.abs(ref) > 1e-10 * top]
    got_nonzero = got[nonfloppy[np.argsort(result.eigenvalues)]]
    assert got_nonzero.size > 0
    assert np.abs(got_nonzero - ref_nonzero[: got_nonzero.size]).max() <= 1e-8 * top


# -- constructed packings --------------------------------------------------------------------------
def shrunk(packing, grain, radius):
    rad = packing.radii.copy()
    rad[grain] = radius
    return replace(packing, radii=rad, metadata={})


def chains(nx, force, *, h=1e-3, h_lateral=1e-4, law=None):
    """nx × 2 × 2 grains of diameter D on a tetragonal grid: chains along x (spacing
    l = D(1 − h)) touching the neighbouring chains lightly (spacing l' = D(1 − h_lateral)).
    The x contacts carry the normal force ``force`` (N), the lateral ones the law's force.
    """
    law = law or q.Linear(kn=1e4, kt=100.0, mu=0.5)
    lx, ly = D * (1 - h), D * (1 - h_lateral)
    grid = np.stack(np.meshgrid(np.arange(nx), np.arange(2), np.arange(2), indexing="ij"), -1).reshape(-1, 3)
    pos = (grid + 0.25) * np.array([lx, ly, ly])
    box = q.Box.orthorhombic(nx * lx, 2 * ly, 2 * ly)
    p = q.Packing(pos, np.full(len(pos), D / 2), box, q.Material(law, 2500.0, "test"))
    c = q.find_contacts(p)
    fn = np.where(np.abs(c.normal[:, 0]) > 0.5, force, c.normal_force)
    return p.with_forces(q.ContactForces(c.i, c.j, c.image, fn, np.zeros((len(c), 3)))), lx, ly, law


def critical_chain_force(nx, lx, ly, kt):
    """F_c = K_T l ρ / (ρ + cos²(π/N)), ρ = (l'/l)² (docs/stability.md §4)."""
    rho = (ly / lx) ** 2
    return kt * lx * rho / (rho + np.cos(np.pi / nx) ** 2)


# -- a stable lattice ------------------------------------------------------------------------------
@pytest.mark.parametrize("prestress", [False, True])
def test_fcc_is_stable(prestress):
    p = lattice("fcc", 2, D, 1e-4)
    r = stability(p, prestress=prestress)
    assert r.verdict == "stable" and r.reliable
    assert r.n_rattlers == 0 and r.zero_modes == {
        "global_translations": 3, "rattler_dofs": 0, "free_rotations": 0, "two_contact_spins": 0,
        "rolling": 0, "floppy": 0}
    w = dense_reduced_check(p, r, prestress=prestress)
    assert w[0] > 1e-3 * w[-1]  # well inside the stable region
    assert_eigenvalues_match(r, complement_eigenvalues(p, prestress=prestress))
    assert r.margin > 0 and np.isfinite(r.condition)
    # hyperstaticity h = 3 N_c − 6 N + 3 for a rigid frictional packing (z = 12: N_c = 6 N)
    assert r.hyperstaticity == 3 * r.n_contacts - 6 * p.n + 3
    json.dumps(r.to_dict())
    assert "stable" in repr(r)


# -- a rattler -------------------------------------------------------------------------------------
def test_shrunk_grain_is_a_rattler_and_the_lattice_stays_stable():
    p = shrunk(lattice("fcc", 2, D, 1e-4), 5, 0.45 * D)
    r = stability(p)
    assert r.n_rattlers == 1 and r.zero_modes["rattler_dofs"] == 6
    assert r.verdict == "stable"
    dense_reduced_check(p, r)
    assert_eigenvalues_match(r, complement_eigenvalues(p, rattlers=[5]))
    # no reported mode moves the rattler
    assert np.abs(r.modes[:, 5, :]).max() == 0.0


# -- frictionless packings with floppy modes -------------------------------------------------------
def line_translations(n_cells):
    """Rigid translations of the lines of a simple-cubic lattice along their own axis (N·3, k)."""
    p = lattice("sc", n_cells, D, 1e-4)
    idx = np.rint(p.positions / (p.box.lengths / n_cells)).astype(int) % n_cells
    vecs = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for a in range(n_cells):
            for b in range(n_cells):
                on = (idx[:, others[0]] == a) & (idx[:, others[1]] == b)
                v = np.zeros((p.n, 3))
                v[on, axis] = 1.0
                vecs.append(v.ravel())
    return p, np.array(vecs).T


def test_simple_cubic_frictionless_floppy_lines():
    """Without friction, the lines of SC slide along themselves at no cost: 3n² − 3 floppy modes
    spanning exactly the line translations (less the global ones); every grain takes part."""
    n = 3
    p, lines = line_translations(n)
    r = stability(p, law=FRICTIONLESS, prestress=False)
    assert r.verdict == "marginal"
    assert r.zero_modes["floppy"] == 3 * n * n - 3 and r.zero_modes["free_rotations"] == 3 * p.n
    dense_reduced_check(p, r, law=FRICTIONLESS, prestress=False)
    floppy = np.array([k == "floppy" for k in r.mode_kinds])
    modes = r.modes[floppy][:, :, :3].reshape(floppy.sum(), -1).T
    # the floppy subspace ⊂ span(line translations): residual of the projection at rounding
    basis, _ = np.linalg.qr(lines)
    resid = modes - basis @ (basis.T @ modes)
    assert np.abs(resid).max() <= 1e-8 * np.abs(modes).max()
    assert np.linalg.matrix_rank(modes, tol=1e-8) == 3 * n * n - 3
    assert set(r.floppy_grains) == set(range(p.n))
    # isostaticity counting: z* = 6, N_c − (3N' − 3) = 3, h = 3 + floppy (one self-stress per line)
    assert r.isostaticity["coordination_backbone_minus_6"] == pytest.approx(0.0, abs=1e-12)
    assert r.isostaticity["contact_excess"] == 3
    assert r.hyperstaticity == 3 + r.zero_modes["floppy"] == 3 * n * n


def test_simple_cubic_frictionless_unstable_with_prestress():
    """With the geometric term the line translations cost −(F_N/l)·(Laplacian of the grid of
    lines): for 3×3 lines per direction, eigenvalues −6F/l and −3F/l, four of each per direction."""
    p = lattice("sc", 3, D, 1e-4)
    r = stability(p, law=FRICTIONLESS, prestress=True)
    assert r.verdict == "unstable" and r.reliable
    dense_reduced_check(p, r, law=FRICTIONLESS)
    c = q.find_contacts(p, FRICTIONLESS)
    f_over_l = float(np.mean(c.normal_force / c.length))
    neg = np.sort(r.eigenvalues[np.array([k == "unstable" for k in r.mode_kinds])])
    expected = np.repeat([-6.0, -3.0], 12) * f_over_l
    assert neg.size == 24
    # the geometric eigenvalues are ~1e-4 λ_max; both routes resolve them to ~1e-12 λ_max
    assert np.abs(neg - expected).max() <= 1e-6 * f_over_l
    assert_eigenvalues_match(r, complement_eigenvalues(p, law=FRICTIONLESS))


def coplanar_grain_packing():
    """FCC (3 cells) in which grain 0 keeps only its 4 neighbours of the plane z = 0."""
    p = lattice("fcc", 3, D, 1e-4)
    c = q.find_contacts(p)
    at0 = (c.i == 0) | (c.j == 0)
    other = np.where(c.i[at0] == 0, c.j[at0], c.i[at0])
    off_plane = np.abs(c.normal[at0, 2]) > 1e-9
    keep = np.ones(p.n, bool)
    keep[np.unique(other[off_plane])] = False
    return replace(p, positions=p.positions[keep], radii=p.radii[keep], metadata={})


def test_localized_floppy_mode_names_its_grain():
    """A frictionless grain held by four coplanar contacts can leave the plane: one floppy mode,
    carried by that grain alone, along z; with prestress it becomes the one unstable direction."""
    p = coplanar_grain_packing()
    r = stability(p, law=FRICTIONLESS, prestress=False)
    assert r.verdict == "marginal" and r.zero_modes["floppy"] == 1
    assert r.floppy_grains == (0,) and r.mode_grains[0] == (0,)
    mode = r.modes[0]
    assert abs(mode[0, 2]) > 0.99 and np.abs(mode[0, :2]).max() < 1e-8
    dense_reduced_check(p, r, law=FRICTIONLESS, prestress=False)
    r1 = stability(p, law=FRICTIONLESS, prestress=True)
    assert r1.verdict == "unstable" and r1.unstable_grains == (0,) and r1.inertia[0] == 1
    dense_reduced_check(p, r1, law=FRICTIONLESS)
    ref = complement_eigenvalues(p, law=FRICTIONLESS)
    assert r1.lowest_eigenvalue == pytest.approx(ref[0], rel=1e-8)
    # grain 0 alone, as a motion with zero mean translation (norm² 1 − 1/N'), has the Rayleigh
    # quotient −4 (F_N/l) N'/(N' − 1) from its four transverse contacts; the coupling to its stiff
    # neighbours lowers it by O((F_N/l)²/K_N) ~ 1e-4 relative
    c = q.find_contacts(p, FRICTIONLESS)
    f_over_l = float(np.mean((c.normal_force / c.length)[(c.i == 0) | (c.j == 0)]))
    rayleigh = -4.0 * f_over_l * p.n / (p.n - 1)
    assert r1.lowest_eigenvalue <= rayleigh
    assert r1.lowest_eigenvalue == pytest.approx(rayleigh, rel=1e-3)


def test_eigenvalues_do_not_depend_on_the_pinned_grain():
    p = coplanar_grain_packing()
    perm = np.random.default_rng(3).permutation(p.n)
    pp = replace(p, positions=p.positions[perm], radii=p.radii[perm])
    a = stability(p, law=FRICTIONLESS, n_modes=4)
    b = stability(pp, law=FRICTIONLESS, n_modes=4)
    assert np.abs(a.eigenvalues - b.eigenvalues).max() <= 1e-8 * a.largest_eigenvalue
    assert b.unstable_grains == (int(np.argsort(perm)[0]),)


# -- a chain under compression along its line ------------------------------------------------------
@pytest.mark.parametrize("nx", [2, 3, 4])
@pytest.mark.parametrize("ratio", [0.99, 1.01])
def test_compressed_chains_buckle_above_the_derived_force(nx, ratio):
    """Stable without the prestress term at any force; with it, stable below F_c, unstable above."""
    lx, ly = D * (1 - 1e-3), D * (1 - 1e-4)
    fc = critical_chain_force(nx, lx, ly, 100.0)
    p, lx2, ly2, law = chains(nx, ratio * fc)
    assert (lx2, ly2) == (lx, ly)
    r0 = stability(p, prestress=False)
    assert r0.verdict == "stable"
    dense_reduced_check(p, r0, prestress=False)
    r = stability(p, prestress=True)
    assert r.verdict == ("stable" if ratio < 1 else "unstable")
    dense_reduced_check(p, r)
    assert_eigenvalues_match(r, complement_eigenvalues(p))
    assert r.force_residual < 1e-12  # the chains are in equilibrium by symmetry


def test_two_plane_chain_mode_has_the_derived_eigenvalue():
    """N = 2: the two planes x = const slide against each other; rotations cannot help (they
    cancel at the two contacts of a pair), so λ = 4 (K_T − F_N/l) exactly, and it is the lowest."""
    kt = 100.0
    for ratio in (0.5, 0.99, 1.01):
        p, lx, _, law = chains(2, ratio * kt * D * (1 - 1e-3))
        r = stability(p)
        lam = 4.0 * (kt - ratio * kt)
        assert r.lowest_eigenvalue == pytest.approx(lam, abs=1e-9 * r.largest_eigenvalue)
        assert set(r.mode_grains[0]) == set(range(p.n))
        mode = r.modes[0][:, :3]
        assert np.abs(mode[:, [0]]).max() < 1e-8  # transverse
        plane = np.rint(p.positions[:, 0] / lx - 0.25).astype(int)
        ty = mode[:, 1] if np.abs(mode[:, 1]).max() > np.abs(mode[:, 2]).max() else mode[:, 2]
        assert np.allclose(ty, np.where(plane == 0, 1, -1) * ty[0], atol=1e-8)


# -- duplicate and nearly touching grains ----------------------------------------------------------
def test_duplicate_grains_are_refused():
    p = lattice("fcc", 2, D, 1e-4)
    pos = p.positions.copy()
    pos[7] = pos[3]
    with pytest.raises(q.InputError, match="duplicate grains 3 and 7"):
        stability(replace(p, positions=pos))


@pytest.mark.parametrize("law", [None, q.Linear(1e4, 5e3, 0.3)])
def test_nearly_touching_grain(law):
    """Grain 5 resized to overlap its 12 neighbours by 1e-12 D (zero-force contacts, kept:
    stable) or to miss them by 1e-12 D (no contact: a rattler, 12 nearly touching pairs)."""
    p = lattice("fcc", 2, D, 1e-4)
    length = D * (1 - 1e-4)
    touching = shrunk(p, 5, length - D / 2 + 1e-12 * D)
    r = stability(touching, law=law)
    assert r.zero_force_contacts == 12 and r.near_contacts == 0 and r.n_rattlers == 0
    assert r.verdict == "stable"
    assert any("almost no force" in n for n in r.notes)
    dense_reduced_check(touching, r, law=law)
    apart = shrunk(p, 5, length - D / 2 - 1e-12 * D)
    r = stability(apart, law=law)
    assert r.near_contacts == 12 and r.zero_force_contacts == 0 and r.n_rattlers == 1
    assert r.verdict == "stable"
    dense_reduced_check(apart, r, law=law)


# -- friction specifics ----------------------------------------------------------------------------
def test_bcc_rolling_mechanisms_are_counted_not_judged():
    """Frictional BCC: the two simple-cubic sublattices counter-rotate without deforming any
    contact (3 rolling mechanisms); they move no centre, so the lattice is stable."""
    p = lattice("bcc", 2, D, 1e-4)
    r = stability(p)
    assert r.zero_modes["rolling"] == 3 and r.zero_modes["floppy"] == 0
    assert r.verdict == "stable"
    dense_reduced_check(p, r)
    assert r.hyperstaticity == 3 * r.n_contacts - 6 * p.n + 3 + 3


def test_non_symmetric_stiffness_judged_by_its_symmetric_part():
    p = disordered_fcc(seed=2)
    r = stability(p)
    assert r.asymmetry > 1e-6
    assert any("Hill" in n for n in r.notes)
    dense_reduced_check(p, r)


def test_two_contact_spins_are_trivial():
    p = lattice("fcc", 2, D, 1e-4)
    c = q.find_contacts(p)
    at0 = (c.i == 0) | (c.j == 0)
    other = np.where(c.i[at0] == 0, c.j[at0], c.i[at0])
    keep = np.ones(p.n, bool)
    keep[np.unique(other)[2:]] = False
    p2 = replace(p, positions=p.positions[keep], radii=p.radii[keep], metadata={})
    r = stability(p2)
    assert r.zero_modes["two_contact_spins"] >= 1
    dense_reduced_check(p2, r)


def test_bad_arguments():
    p = lattice("fcc", 2, D, 1e-4)
    with pytest.raises(q.InputError, match="method"):
        stability(p, method="magic")
    with pytest.raises(q.InputError, match="n_modes"):
        stability(p, n_modes=-1)


# -- saving modes and the command ------------------------------------------------------------------
def test_save_modes_round_trip(tmp_path):
    p = coplanar_grain_packing()
    r = stability(p, law=FRICTIONLESS, n_modes=2)
    out = tmp_path / "modes.npz"
    save_modes(r, p, out)
    with np.load(out) as f:
        assert f["displacements"].shape == (r.eigenvalues.size, p.n, 3)
        assert np.array_equal(f["eigenvalues"], r.eigenvalues)
        assert list(f["kinds"]) == list(r.mode_kinds)
        assert str(f["verdict"]) == "unstable"
    assert [x.name for x in tmp_path.iterdir()] == ["modes.npz"]  # nothing half-written left over
    with pytest.raises(q.InputError, match="npz"):
        save_modes(r, p, tmp_path / "modes.h5")


def test_cli_table_json_and_modes(tmp_path, capsys):
    f = tmp_path / "sc.h5"
    assert main(["lattice", "sc", "--cells", "3", "-o", str(f)]) == 0
    capsys.readouterr()
    assert main(["stability", str(f), "--law", "linear:kn=1e4,kt=0,mu=0", "--no-prestress"]) == 0
    out = capsys.readouterr().out
    assert "MARGINAL" in out and "floppy mechanisms" in out and "24" in out
    npz = tmp_path / "m.npz"
    assert main(["stability", str(f), "--json", "--modes", "2", "--save-modes", str(npz)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["verdict"] == "stable" and len(d["eigenvalues"]) == 2 and d["modes_file"] == str(npz)
    assert npz.exists()
    assert main(["stability", str(f), "--save-modes", str(tmp_path / "m.txt")]) == 2
    assert "npz" in capsys.readouterr().err
    assert main(["stability", str(tmp_path / "missing.h5")]) == 2


def test_routes_alone_give_the_same_verdict():
    """The eigenvalue route with a Cholesky certificate, and the inertia route alone, agree."""
    p = coplanar_grain_packing()
    both = stability(p, law=FRICTIONLESS)
    by_eig = stability(p, law=FRICTIONLESS, method="eigsh")
    by_inertia = stability(p, law=FRICTIONLESS, method="inertia", n_modes=0)
    assert both.verdict == by_eig.verdict == by_inertia.verdict == "unstable"
    assert "Cholesky certificate" in by_eig.decided_by and by_eig.inertia is None
    assert by_inertia.inertia == both.inertia and by_inertia.eigenvalues.size == 0
    assert by_eig.lowest_eigenvalue == pytest.approx(both.lowest_eigenvalue, rel=1e-9)


def test_no_contacts_and_strict_json():
    p = lattice("sc", 2, D, 1e-4)
    apart = replace(p, radii=np.full(p.n, 0.45 * D))
    with pytest.raises(q.InputError, match="no contacts"):
        stability(apart)
    r = stability(p, law=FRICTIONLESS, prestress=False)  # marginal: condition is infinite
    assert r.condition == float("inf")
    d = r.to_dict()
    assert d["condition"] is None
    json.dumps(d, allow_nan=False)
