"""Rattlers are free: their contacts carry no stiffness (quasistatic.static).

Exact checks: adding rattlers (one-contact grains and two-grain chains, found by the
iterative rule) to a packing leaves the stiffness system of its backbone unchanged, so C,
the stability verdict and margin are unchanged up to rounding (1e-12 of max |C|: the same
sums over the same backbone contacts, only the contact list around them differs).

Independent check: the relaxed strain probe (every grain free, rattlers included; forces
computed directly from the incremental contact law, quasistatic.testing) against C from K,
on a D-state packing with rattler contacts.  Error budget (1e-6 of max |C|): central
differences O((ε l / h_min)²) with ε = 1e-7, l / h ≈ 2e3 at κ ≈ 1700 and h_min ≈ 0.1 ⟨h⟩:
~4e-6 of the smallest contact's share, ≲ 1e-7 of C; the balance tolerance 1e-12 ⟨F_N⟩
against stress changes C ε ≈ 1e-4 P: 1e-8.  The reference state must be balanced: the
MD state (residual ~1e-6 ⟨F_N⟩) is balanced first (quasistatic.testing.balanced), because a
residual that soft modes amplify shifts C by up to 3e-5 on this packing (measured); the
added rattlers' own forces (overlap 1e-6 ⟨h⟩: F ≈ 1e-9 ⟨F_N⟩) are released in the probe.
Measured: 3.7e-7 on this packing (seed 3).  On seed 5 the balanced probe and C differ by
8e-7 to 1.2e-6 whatever ε (1e-8 to 1e-7) and with or without rattlers: a floor of that
packing unrelated to rattlers, left for a separate study.
Holding the rattlers fixed with their springs (K_N ≈ 1e-3 ⟨K_N⟩ each, on ≥ 1 % of the
contacts) shifts C by > 1e-5: checked below, so the probe has teeth.
"""

import numpy as np
import pytest
from builders import add_rattlers

import quasistatic as q
from quasistatic.assembly import assemble
from quasistatic.backbone import rattlers
from quasistatic.elasticity import elastic_tensor
from quasistatic.lattices import random_packing
from quasistatic.md import prepare_state
from quasistatic.packing import Material
from quasistatic.pathsolve import PathSolver
from quasistatic.reduction import reduce_dofs, reduced_solver
from quasistatic.stability import stability
from quasistatic.static import StaticSystem, static_system
from quasistatic.testing import balanced, relax_frictionless, relaxed_strain_probe


@pytest.fixture(scope="module")
def state_d():
    """A D-state packing by the toolkit's MD (60 grains, 1 MPa: κ ≈ 1700, fast)."""
    return prepare_state("D", n=60, pressure=1e6, seed=3, progress=False)


@pytest.fixture(scope="module")
def jammed_frictionless():
    mat = Material(q.HertzMindlin(70e9, 0.3, 0.0), 2500.0, "frictionless glass")
    return relax_frictionless(random_packing(64, 0.66, 1, polydispersity=0.2, material=mat))


def _fixed_rattler_tensor(packing):
    """C as it was computed before rattler contacts were left out: every contact assembled,
    the rattlers' DOFs removed (held fixed).  The wrong answer the tests tell apart."""
    c = q.find_contacts(packing)
    fr = q.laws.is_frictionless(packing.material.law)
    ratt = rattlers(c, packing.n, fr)
    system = assemble(packing, c, rattlers=np.zeros(packing.n, bool))
    red = reduce_dofs(packing, c, system, fr, rattlers=ratt)
    x = reduced_solver(system, red, packing=packing).solve(system.xi, system.xi_scale)
    return system.affine + system.stress_coupling @ x / system.volume


@pytest.mark.parametrize("which", ["state_d", "jammed_frictionless"])
def test_added_rattlers_leave_moduli_and_stability_unchanged(which, request):
    base = request.getfixturevalue(which)
    h = float(q.find_contacts(base).overlap.mean())  # as stiff as a typical contact
    more, added = add_rattlers(base, singles=3, chains=2, overlap=h, rng=3)
    st0, st1 = static_system(base), static_system(more)
    # the construction: the new grains are rattlers, each with the contacts intended
    assert st1.rattlers[base.n:].all() and np.array_equal(st1.rattlers[: base.n], st0.rattlers)
    assert len(st1.contacts) == len(st0.contacts) + added == len(st0.contacts) + 7
    assert int(st1.backbone.sum()) == int(st0.backbone.sum())
    r0, r1 = elastic_tensor(st0), elastic_tensor(st1)
    scale = np.abs(r0.voigt).max()
    assert np.abs(r1.voigt - r0.voigt).max() <= 1e-12 * scale
    assert r1.coordination_backbone == r0.coordination_backbone
    assert r1.n_backbone_contacts == r0.n_backbone_contacts == int(st0.backbone.sum())
    s0, s1 = stability(st0), stability(st1)
    assert s1.verdict == s0.verdict == "stable"
    assert s1.margin == pytest.approx(s0.margin, rel=1e-10, abs=1e-14)
    # path solves see the same backbone (a fresh CHOLMOD state is exact)
    path = PathSolver(method="cholmod", reuse="factor")
    assert np.abs(elastic_tensor(more, solver=path).voigt - r0.voigt).max() <= 1e-10 * scale
    # teeth: holding the rattlers fixed with their contacts kept changes C by far more
    assert np.abs(_fixed_rattler_tensor(more) - r0.voigt).max() > 1e-3 * scale


def test_relaxed_probe_with_free_rattlers_matches_static_tensor(state_d):
    base = balanced(state_d)  # every grain balanced to 1e-12 <F_N>: the probe's reference state
    h = float(q.find_contacts(base).overlap.mean())
    packing, added = add_rattlers(base, singles=3, chains=1, overlap=1e-6 * h, rng=7)
    st = static_system(packing)
    touching = int((~st.backbone).sum())
    assert touching >= 0.01 * len(st.contacts) and touching >= added
    c_static = elastic_tensor(st).voigt
    probe = relaxed_strain_probe(packing, 1e-7)
    scale = np.abs(c_static).max()
    assert np.abs(probe - c_static).max() <= 1e-6 * scale
    # teeth: rattlers held fixed with their contacts (the former treatment) miss by > 1e-5
    assert np.abs(probe - _fixed_rattler_tensor(packing)).max() > 1e-5 * scale


def test_no_path_assembles_a_rattler_contact(state_d):
    """assemble() given every contact leaves out those touching a rattler, unless told otherwise."""
    h = float(q.find_contacts(state_d).overlap.mean())
    packing, _ = add_rattlers(state_d, singles=2, overlap=h, rng=1)
    c = q.find_contacts(packing)
    back = StaticSystem(packing).backbone_contacts
    k_all = assemble(packing, c).K
    k_back = assemble(packing, back).K
    assert (k_all != k_back).nnz == 0
    assert (assemble(packing, c, rattlers=np.zeros(packing.n, bool)).K != k_back).nnz > 0
