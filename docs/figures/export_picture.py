"""Draw docs/figures/export_force_chains.png: the force-chain picture of the .vtu export.

ParaView is not needed: the picture is drawn with matplotlib from what the exported file
holds, read back with meshio (points, radius, rattler flag, contact lines, normal_force),
a projection on the x–z plane of the LAMMPS Hertz–Mindlin packing of tests/data (216 grains,
its forces from hm.local).  Run from the repository root:

    python docs/figures/export_picture.py [OUT.png]
"""

from __future__ import annotations

import io
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def draw(vtu, out, *, dpi: int = 100):
    """Draw the grains (circles, rattlers hollow) and the contact lines (colour and width
    by normal force) of the .vtu ``vtu`` in projection on x–z; save the PNG ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import meshio
    import numpy as np
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.patches import Circle
    from PIL import Image

    mesh = meshio.read(vtu)
    pts = mesh.points * 1e3  # mm
    lines = mesh.cells_dict["line"]
    k_line = next(k for k, c in enumerate(mesh.cells) if c.type == "line")
    fn = mesh.cell_data["normal_force"][k_line]
    grain = mesh.point_data["image"] == 0
    radius = mesh.point_data["radius"] * 1e3
    rattler = mesh.point_data["rattler"].astype(bool)
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    circles = [Circle((x, z), r) for (x, _, z), r, g in zip(pts, radius, grain) if g]
    face = ["none" if rat else "0.85" for rat, g in zip(rattler, grain) if g]
    ax.add_collection(PatchCollection(circles, facecolors=face, edgecolors="0.55", linewidths=0.4))
    order = np.argsort(fn)  # the strong chains on top
    seg = pts[lines[order]][:, :, [0, 2]]
    lc = LineCollection(seg, array=fn[order], cmap="inferno_r", linewidths=0.4 + 3.0 * fn[order] / fn.max())
    ax.add_collection(lc)
    fig.colorbar(lc, ax=ax, label="normal force F_N (N)", shrink=0.85)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_title("force chains from the .vtu export (drawn from the file)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    # a 128-colour palette: the same picture in a third of the bytes
    Image.open(buf).convert("RGB").quantize(128).save(out, optimize=True)
    return Path(out)


def main(argv=None) -> int:
    import tempfile

    import loaders
    from loaders import export

    out = Path((argv or sys.argv[1:] or [ROOT / "docs" / "figures" / "export_force_chains.png"])[0])
    data = ROOT / "tests" / "data"
    packing = loaders.read(data / "hm.dump", forces=data / "hm.local")
    with tempfile.TemporaryDirectory() as tmp:
        vtu = Path(tmp) / "hm.vtu"
        export.write(vtu, packing)
        draw(vtu, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
