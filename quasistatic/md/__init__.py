"""MD compaction: spheres in a periodic cell under stress control (docs/md.md).

Importing this package imports numba (the kernels live in ``_kernels``).

Public API: :func:`prepare_state` (recipes A–D), :func:`compress_isotropic`,
:class:`Engine` (the low-level state), :func:`random_gas`, :class:`Settings`,
:class:`Criteria`.
"""

from .engine import Check, Engine
from .protocol import Criteria, Progress, Settings, compact, compress_isotropic, equilibrate, prepare_state, random_gas

__all__ = ["Check", "Criteria", "Engine", "Progress", "Settings", "compact", "compress_isotropic", "equilibrate",
           "prepare_state", "random_gas"]
