"""Reuse along a compression path (quasistatic.pathsolve) equals the independent computation."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

import quasistatic as q
from quasistatic import linalg
from quasistatic.elasticity import elastic_tensor
from quasistatic.pathsolve import PathSolver, padded_matrix, slot_basis

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"


@pytest.fixture(scope="module")
def path_states():
    """A real compression path: the 216-grain LAMMPS state (100 kPa) compressed by the MD engine
    to 200, 400 and 800 kPa (contacts and rattlers change between states)."""
    sys.path.insert(0, str(ROOT))
    import loaders
    from quasistatic.md import compress_isotropic

    p = loaders.attach_forces(loaders.read(DATA / "hm.dump"), DATA / "hm.local")
    return [p] + compress_isotropic(p, [2e5, 4e5, 8e5], progress=False)


@pytest.fixture(scope="module")
def independent(path_states):
    return [elastic_tensor(p, method="cholmod" if linalg.cholmod_available() else "splu") for p in path_states]


def _contacts(p):
    c = q.find_contacts(p)
    return set(zip(np.minimum(c.i, c.j).tolist(), np.maximum(c.i, c.j).tolist()))


def test_the_path_changes_its_contacts(path_states):
    sets = [_contacts(p) for p in path_states]
    assert all(a != b for a, b in zip(sets, sets[1:]))


def test_padded_matrix_inverts_exactly_on_the_reduced_space(path_states):
    from quasistatic.assembly import assemble
    from quasistatic.reduction import reduce_dofs
    p = path_states[1]
    c = q.find_contacts(p)
    s = assemble(p, c)
    red = reduce_dofs(p, c, s, False)
    kr = (red.Q.T @ s.K @ red.Q).tocsr()
    ks = (0.5 * (kr + kr.T)).toarray()
    qs = slot_basis(red, p.radii)
    assert np.abs((qs.T @ qs - sp.identity(qs.shape[1])).toarray()).max() < 1e-14
    a = padded_matrix(qs, ks).toarray()
    b = np.random.default_rng(0).standard_normal((ks.shape[0], 2))
    x = qs.T @ np.linalg.solve(a, qs @ b)
    assert np.allclose(ks @ x, b, rtol=0, atol=1e-9 * np.abs(b).max())


def _run(path_states, **kw):
    solver = PathSolver(**kw)
    return solver, [elastic_tensor(p, solver=solver) for p in path_states]


def _agree(results, reference, bound):
    for r, ref in zip(results, reference):
        assert abs(r.bulk_modulus / ref.bulk_modulus - 1) < bound
        assert abs(r.shear_modulus / ref.shear_modulus - 1) < bound


@pytest.mark.skipif(not linalg.amg_available(), reason="pyamg not installed in this environment")
def test_hierarchy_reuse_equals_independent_moduli(path_states, independent):
    # CG at ITERATIVE_TOLERANCE: B and G within 1e-6 of the direct solution (its documented accuracy)
    solver, results = _run(path_states, method="cg", reuse="hierarchy")
    assert [h["kind"] for h in solver.history][0] == "fresh"
    assert "reuse" in [h["kind"] for h in solver.history]
    assert all(r.solver["method"] == "cg" for r in results)
    _agree(results, independent, 1e-6)


@pytest.mark.skipif(not linalg.cholmod_available(), reason="scikit-sparse not installed in this environment")
def test_factor_reuse_equals_independent_moduli(path_states, independent):
    solver, results = _run(path_states, method="cholmod", reuse="factor")
    kinds = [h["kind"] for h in solver.history]
    assert kinds[0] == "fresh" and len(kinds) == len(path_states)
    # fresh states are exact (rounding of the padded factorization, refinement to 1e-12 against
    # a condition of ~1e4: 1e-8 at most); reused ones (and those that gave up on the reference
    # and were factorized during the solve, whose refinement stops at the iterative tolerance)
    # are within the 1e-6 of ITERATIVE_TOLERANCE
    for h, r, ref in zip(solver.history, results, independent):
        _agree([r], [ref], 1e-8 if h["kind"] == "fresh" else 1e-6)


@pytest.mark.skipif(not linalg.cholmod_available(), reason="scikit-sparse not installed in this environment")
def test_symbolic_reuse_is_exact(path_states, independent):
    solver, results = _run(path_states, method="cholmod", reuse="symbolic")
    kinds = [h["kind"] for h in solver.history]
    assert kinds[0] == "analyzed" and "refactorized" in kinds
    # every state factorized exactly: the independent moduli to rounding (refinement stops at
    # a relative residual of 1e-12 against a matrix condition of ~1e4 here)
    _agree(results, independent, 1e-9)
    for r, ref in zip(results, independent):
        assert np.abs(r.voigt - ref.voigt).max() <= 1e-8 * np.abs(ref.voigt).max()


def test_bad_options_are_named():
    with pytest.raises(q.InputError, match="reuse"):
        PathSolver(reuse="everything")
    with pytest.raises(q.InputError, match="does not go with"):
        PathSolver(method="cg", reuse="symbolic")
    with pytest.raises(q.InputError, match="method"):
        PathSolver(method="lu")


def _howto_code() -> str:
    text = (ROOT / "docs" / "howto.md").read_text(encoding="utf-8")
    section = text.split("## Reuse a factorization along a compression path", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert blocks, "the how-to section has no python block"
    return "\n".join(blocks)


@pytest.mark.skipif(not linalg.amg_available(), reason="pyamg not installed in this environment")
def test_howto_code_runs(path_states, tmp_path, monkeypatch, capsys):
    """The code of docs/howto.md, section "Reuse a factorization along a compression path",
    run on a path file like the one its `quasistatic compress` line writes."""
    from quasistatic.io import save

    save(tmp_path / "hm_path.h5", path_states[-1], series=path_states,
         labels=[f"{x:g}" for x in (1e5, 2e5, 4e5, 8e5)])
    monkeypatch.chdir(tmp_path)
    exec(compile(_howto_code(), "docs/howto.md", "exec"), {"__name__": "__main__"})
    out = capsys.readouterr().out
    assert "same moduli: True" in out
