"""HOOMD-blue GSD files → :class:`quasistatic.Packing`, through the ``gsd`` package.

One frame (``frame``, default the last, negative from the end) of a ``gsd.hoomd``
trajectory: ``particles/position`` (N, 3), ``particles/diameter`` (N,) (radius = diameter / 2)
and ``configuration/box`` = [Lx, Ly, Lz, xy, xz, yz].  HOOMD's tilt factors are
dimensionless and its box is centred on the origin: the cell vectors are
a1 = (Lx, 0, 0), a2 = (xy Ly, Ly, 0), a3 = (xz Lz, yz Lz, Lz), so the cell matrix is
H = [[Lx, xy Ly, xz Lz], [0, Ly, yz Lz], [0, 0, Lz]] (columns a1, a2, a3), and positions are
shifted by (a1 + a2 + a3) / 2 to the package's cell [0, 1)³.  HOOMD is unitless: ``units``
names the length unit of the file (default m).  Every HOOMD box is periodic; a 2D frame
(``configuration/dimensions`` = 2) is refused.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quasistatic.errors import FileFormatError, InputError
from quasistatic.optional import require
from quasistatic.packing import Packing

from ._common import build_packing, make_material, source_metadata, warn_coarse_positions
from .units import get_units

#: First bytes of every GSD file: the uint64 0x65DF65DF65DF65DF, little-endian.
MAGIC = bytes.fromhex("df65df65df65df65")


class GSDFile:
    """A GSD file for the shared readers' error messages: ``error(k, message)`` names the
    particle at 1-based row ``k`` of frame ``frame`` (None: the whole frame)."""

    def __init__(self, path, frame: int):
        self.path = Path(path)
        self.frame = frame

    def error(self, line: int | None, message: str) -> FileFormatError:
        where = f"{self.path}, frame {self.frame}" + ("" if line is None else f", particle {line - 1}")
        return FileFormatError(f"{where}: {message}")


def cell_matrix(box) -> np.ndarray:
    """(3, 3) cell matrix (columns a1, a2, a3) of a HOOMD box [Lx, Ly, Lz, xy, xz, yz]."""
    lx, ly, lz, xy, xz, yz = (float(v) for v in box)
    return np.array([[lx, xy * ly, xz * lz], [0.0, ly, yz * lz], [0.0, 0.0, lz]])


def read(path, *, frame=None, units=None, law=None, density=None) -> Packing:
    """Packing from frame ``frame`` (default last) of a HOOMD-blue GSD file."""
    gsd_hoomd = require("gsd.hoomd")
    path = Path(path)
    u = get_units(units)
    try:
        traj = gsd_hoomd.open(str(path), mode="r")
    except FileNotFoundError:
        raise FileFormatError(f"{path}: no such file") from None
    except (OSError, RuntimeError, ValueError, KeyError) as exc:
        raise FileFormatError(f"{path}: not a readable HOOMD GSD file ({exc})") from None
    with traj:
        n_frames = len(traj)
        k = -1 if frame is None else int(frame)
        if not -n_frames <= k < n_frames:
            raise InputError(f"{path}: frame {frame} out of range: the file has {n_frames} frame(s)")
        k %= n_frames
        gf = GSDFile(path, k)
        # gsd fills a chunk missing from a frame from frame 0, else with HOOMD's default
        # (diameter 1): a default is no grain size, so one of them must hold the diameters
        if not any(traj.file.chunk_exists(frame=f, name="particles/diameter") for f in {0, k}):
            raise gf.error(None, "no particles/diameter: the grain sizes are needed")
        try:
            snap = traj[k]
        except (OSError, RuntimeError, ValueError, KeyError) as exc:
            raise gf.error(None, f"unreadable frame ({exc})") from None
    if snap.configuration.dimensions != 3:
        raise gf.error(None, f"a {snap.configuration.dimensions}D frame: the static analysis needs 3D grains")
    box = np.asarray(snap.configuration.box, dtype=float)
    pos = np.asarray(snap.particles.position, dtype=float).reshape(-1, 3)
    diam = np.asarray(snap.particles.diameter, dtype=float).reshape(-1)
    for name, arr in (("configuration/box", box), ("particles/position", pos), ("particles/diameter", diam)):
        bad = ~np.isfinite(arr)
        if bad.any():
            where = None if arr is box else int(np.argmax(bad.reshape(len(arr), -1).any(axis=1))) + 1
            raise gf.error(where, f"{name}: not finite")
    h = cell_matrix(box)
    pos = pos + h.sum(axis=1) / 2  # HOOMD's box is centred on the origin
    meta = {"source": source_metadata(gf, "gsd", u, frame=k, timestep=int(snap.configuration.step))}
    try:
        material = make_material(law, density)
    except InputError as exc:
        raise gf.error(None, str(exc)) from None
    packing = build_packing(gf, pos * u.length, diam / 2 * u.length, h * u.length, rows=np.arange(1, len(pos) + 1),
                            box_line=None, box_from="of configuration/box", material=material, metadata=meta)
    # GSD stores single precision: the resolution is the float spacing at the coordinates
    raw = np.abs(np.asarray(snap.particles.position).reshape(-1))
    warn_coarse_positions(gf, packing, float(np.median(np.spacing(raw))) * u.length if raw.size else 0.0)
    return packing


def sniff_bytes(head: bytes) -> bool:
    return head.startswith(MAGIC)
