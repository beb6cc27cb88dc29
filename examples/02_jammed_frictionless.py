"""A disordered frictionless packing: relax it, compute its moduli, check against a strain probe.

Run: python examples/02_jammed_frictionless.py
"""

import numpy as np

import quasistatic as q
from quasistatic.elasticity import elastic_tensor
from quasistatic.equilibrium import contact_stress
from quasistatic.lattices import random_packing
from quasistatic.testing import relax_frictionless, strain_tensor

material = q.Material(q.HertzMindlin(70e9, 0.3, 0.0), 2500.0, "frictionless glass")
packing = relax_frictionless(random_packing(64, 0.66, rng=3, polydispersity=0.2, material=material))
result = elastic_tensor(packing)
print(result)
print(f"non-affine share of G: {1 - result.shear_modulus / result.shear_affine:.1%}")

# the same shear modulus C44 from a relaxed ±1e-7 shear of the cell
eps = 1e-7
stresses = []
for sign in (1, -1):
    e = np.zeros(6)
    e[3] = sign * eps
    strained = relax_frictionless(packing.deformed(np.eye(3) - strain_tensor(e)), minimize_first=False)
    s = contact_stress(q.find_contacts(strained), strained.box.volume)
    stresses.append(0.5 * (s[1, 2] + s[2, 1]))
c44_probe = (stresses[0] - stresses[1]) / (2 * eps)
print(f"C44 static = {result.voigt[3, 3] / 1e6:.6f} MPa, from the probe = {c44_probe / 1e6:.6f} MPa")
