"""Moduli of an FCC lattice of glass beads against the closed form.

Run: python examples/01_lattice_moduli.py
"""

import numpy as np

from quasistatic.elasticity import elastic_tensor
from quasistatic.lattices import lattice, lattice_constant

d, h_over_d = 1e-3, 1e-4
packing = lattice("fcc", cells=4, diameter=d, overlap=h_over_d)
result = elastic_tensor(packing, prestress=False)

law = packing.material.law
h = h_over_d * d
a_contact = np.sqrt(d / 4 * h)  # contact radius √(R* h)
kn, kt = 2 * law.e_star * a_contact, 8 * law.g_star * a_contact
a = lattice_constant("fcc", d, h_over_d)
print(f"C11 = {result.voigt[0, 0] / 1e6:.6f} MPa   closed form 2(K_N + K_T)/a = {2 * (kn + kt) / a / 1e6:.6f} MPa")
print(f"C12 = {result.voigt[0, 1] / 1e6:.6f} MPa   closed form (K_N − K_T)/a  = {(kn - kt) / a / 1e6:.6f} MPa")
print(f"C44 = {result.voigt[3, 3] / 1e6:.6f} MPa   closed form (K_N + K_T)/a  = {(kn + kt) / a / 1e6:.6f} MPa")
print(result)
