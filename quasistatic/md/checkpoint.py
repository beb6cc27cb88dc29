"""Checkpoints of MD runs: one pickle file, written atomically (io.atomic_path).

A checkpoint holds the complete engine state (positions, velocities, cell, neighbour list,
tangential springs, controller and FIRE variables), the protocol phase and the log, so a
resumed run continues bit for bit.  It is a restart file of this library version, not a
data format: results are stored with quasistatic.io.save.
"""

from __future__ import annotations

import pickle
from pathlib import Path

from ..errors import FileFormatError
from ..io import atomic_path

_MAGIC = "quasistatic-md-checkpoint-1"


def save_checkpoint(path, state: dict) -> None:
    """Write ``state`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            pickle.dump({"magic": _MAGIC, "state": state}, f, protocol=pickle.HIGHEST_PROTOCOL)


def load_checkpoint(path) -> dict:
    """The state saved by :func:`save_checkpoint`; FileFormatError if ``path`` is not one."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            d = pickle.load(f)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ValueError) as exc:
        raise FileFormatError(f"{path}: not a readable md checkpoint ({exc})") from None
    if not isinstance(d, dict) or d.get("magic") != _MAGIC:
        raise FileFormatError(f"{path}: not an md checkpoint of this library version")
    return d["state"]
