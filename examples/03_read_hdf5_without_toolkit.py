"""Read a quasistatic HDF5 file with h5py alone (schema: docs/hdf5.md).

Run: python examples/03_read_hdf5_without_toolkit.py
"""

import json
import tempfile
from pathlib import Path

import h5py
import numpy as np

from quasistatic.io import save
from quasistatic.lattices import lattice

path = Path(tempfile.mkdtemp()) / "fcc.h5"
save(path, lattice("fcc", cells=3))

with h5py.File(path, "r") as f:
    assert f.attrs["format"] == "quasistatic"
    print("schema version", f.attrs["schema_version"])
    positions = f["packing/positions"][()]
    radii = f["packing/radii"][()]
    cell = f["packing/box"][()]  # columns are the cell vectors
    material = json.loads(f["packing"].attrs["material"])
phi = 4 / 3 * np.pi * np.sum(radii**3) / np.linalg.det(cell)
print(f"{len(radii)} grains, packing fraction {phi:.4f}, law {material['law']}")
