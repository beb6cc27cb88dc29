"""Elastic tensor of a frictionless Hertz packing against two independent codes.

JAX MD (``jax_md.elasticity.athermal_moduli``, energy-derivative moduli, converted with the
stress) and matscipy (``PairPotential.get_elastic_constants``, stress–strain moduli), set up
by benchmarks/peer_moduli.py.  Slow; skipped when a peer is not installed (they are
benchmark-only: ``.venv/bin/pip install -r benchmarks/requirements-peers.txt``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from quasistatic.elasticity import isotropic_projection

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
EPS = np.finfo(float).eps
PEER_TOL = 1e-12  # CG tolerance given to both peers


def _bench():
    spec = importlib.util.spec_from_file_location("peer_moduli", ROOT / "benchmarks" / "peer_moduli.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def case():
    from quasistatic.assembly import assemble
    from quasistatic.backbone import rattlers
    from quasistatic.contacts import find_contacts
    from quasistatic.md import prepare_state

    pm = _bench()
    raw = prepare_state("A", n=128, mu=0.0, pressure=1e6, seed=3, progress=False)
    pack, _ = pm.polish(raw)
    qs = pm.run_quasistatic(pack, repeats=1)
    # condition number of the stiffness matrix on the backbone (the 3 translations dropped)
    c = find_contacts(pack)
    keep = np.repeat(~rattlers(c, pack.n, True), 3)
    k = assemble(pack, c, rotations=False).K.toarray()[np.ix_(keep, keep)]
    ev = np.linalg.eigvalsh(0.5 * (k + k.T))
    assert ev[3] > 1e-6 * ev[-1], "the test packing must be stable beyond the translations"
    kappa = ev[-1] / ev[3]
    scale = np.abs(qs["voigt"]).max()
    affine_ratio = np.abs(qs["affine"]).max() / scale
    # Error analysis (relative to max |C|).  C = C_aff + C_na; the non-affine part, of size at
    # most (1 + max|C_aff|/max|C|), comes from a solve with the stiffness matrix: a backward
    # stable direct solve loses κ ε (quasistatic; 100 ε for the sums over contacts), a CG
    # stopped at relative residual t leaves |x*ᵀ r| / (bᵀ x*) ≤ κ t in the quadratic form.
    bound = (1.0 + affine_ratio) * kappa * (100.0 * EPS + PEER_TOL)
    return pm, pack, qs, bound


def test_matscipy_agrees(case):
    pytest.importorskip("matscipy", reason="matscipy not installed (benchmarks/requirements-peers.txt)")
    pm, pack, qs, bound = case
    ms = pm.run_matscipy(pack, rtol=PEER_TOL)
    a = pm.agreement(qs["voigt"], ms["voigt"])
    assert a["max_abs_dC_over_max_abs_C"] <= bound, (a, bound)
    # |ΔB|, |ΔG| ≤ max |ΔC| (their Voigt weights sum to 1 in absolute value)
    b, g = isotropic_projection(qs["voigt"])
    scale = np.abs(qs["voigt"]).max()
    assert abs(a["dB_over_B"]) <= bound * scale / b and abs(a["dG_over_G"]) <= bound * scale / g, a


def test_jax_md_agrees_after_the_stress_conversion(case):
    pytest.importorskip("jax_md", reason="JAX MD not installed (benchmarks/requirements-peers.txt)")
    pm, pack, qs, bound = case
    jx = pm.run_jax(pack, cg_tol=PEER_TOL)
    assert jx["converged"]
    a = pm.agreement(qs["voigt"], jx["voigt"])
    assert a["max_abs_dC_over_max_abs_C"] <= bound, (a, bound)
    # without the conversion the two differ by the stress terms: +P on C12-type entries,
    # −P/2 on C44-type ones, so by max |ΔC| = P up to the deviatoric stress of the packing
    raw = pm.agreement(qs["voigt"], jx["voigt_energy"])["max_abs_dC_over_max_abs_C"]
    scale = np.abs(qs["voigt"]).max()
    assert 0.5 * qs["pressure"] / scale <= raw <= 1.5 * qs["pressure"] / scale
    assert raw > 100 * bound
