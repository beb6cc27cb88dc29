"""Independent check of the non-affine part: C from K against relaxed stress–strain probes.

A disordered frictionless Hertz packing is brought to force balance (L-BFGS then Newton on
directly computed forces, residual ≤ 1e-12 ⟨F_N⟩), strained by ±1e-7 in each of the six
directions and relaxed again; the Cauchy stress change gives C column by column.
Error budget: central differences O((ε l / h_min)²) ≈ (1e-7 / 1.5e-4)² ≈ 5e-7; relaxation
residual 1e-12 ⟨F_N⟩ against stress changes of order C ε ≈ 1e-7 P/ (h/d) gives ~1e-8.
We require 1e-5 of max |C|.  No contact opens or closes: ε l ≪ h_min, checked.
"""

import numpy as np
import pytest

import quasistatic as q
from quasistatic.elasticity import elastic_tensor
from quasistatic.equilibrium import contact_stress
from quasistatic.lattices import random_packing
from quasistatic.packing import Material
from quasistatic.testing import relax_frictionless, strain_tensor

PAIRS = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


@pytest.fixture(scope="module")
def jammed():
    mat = Material(q.HertzMindlin(70e9, 0.3, 0.0), 2500.0, "frictionless glass")
    return relax_frictionless(random_packing(64, 0.66, 1, polydispersity=0.2, material=mat))


def test_static_tensor_matches_relaxed_probes(jammed):
    p = jammed
    c0 = q.find_contacts(p)
    eps = 1e-7
    assert eps * c0.length.max() < 1e-2 * c0.overlap.min()
    r = elastic_tensor(p)
    probe = np.zeros((6, 6))
    for k in range(6):
        s = []
        for sign in (1, -1):
            e = np.zeros(6)
            e[k] = sign * eps
            pk = relax_frictionless(p.deformed(np.eye(3) - strain_tensor(e)), minimize_first=False)
            ck = q.find_contacts(pk)
            assert len(ck) == len(c0)
            sig = contact_stress(ck, pk.box.volume)
            s.append([0.5 * (sig[a, b] + sig[b, a]) for a, b in PAIRS])
        probe[:, k] = (np.array(s[0]) - np.array(s[1])) / (2 * eps)
    scale = np.abs(r.voigt).max()
    assert np.abs(probe - r.voigt).max() <= 1e-5 * scale
    # the check has teeth: the affine tensor and the tensor without prestress both differ by far more
    assert np.abs(probe - r.affine).max() > 1e-2 * scale
    assert np.abs(probe - elastic_tensor(p, prestress=False).voigt).max() > 1e-3 * scale
