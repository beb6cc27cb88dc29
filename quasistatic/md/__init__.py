"""MD compaction: spheres in a periodic cell under stress control (docs/md.md).

Importing this package imports numba (the kernels: ``neighbours``, ``forces``, ``integrate``,
``random_fill``, over the arrays of ``layout``).

Public API: :func:`prepare_state` (recipes A–D), :func:`compress_isotropic`,
:class:`Engine` (the low-level state), :func:`random_gas`, :class:`Settings`,
:class:`Criteria`; the triaxial test (docs/triaxial.md): :func:`triaxial_compression`,
:func:`path_moduli`, :func:`tangent_check`, :func:`triaxial_summary`; stress–dilatancy of
triaxial curves: :func:`fit_stress_dilatancy`, :func:`window_prediction`; several recorded
tests side by side: :func:`compare_triaxial`.
"""

from ..optional import require

require("numba")  # the kernels are compiled by numba: a clear error when it is missing

from .comparison import compare_triaxial  # noqa: E402
from .dilatancy import StressDilatancy, dilatancy_curve, fit_stress_dilatancy, window_prediction  # noqa: E402
from .engine import Check, Engine  # noqa: E402
from .protocol import Criteria, Progress, Settings, compact, compress_isotropic, equilibrate, prepare_state, random_gas  # noqa: E402
from .statistics import triaxial_summary  # noqa: E402
from .tangent import TangentCheck, path_moduli, tangent_check  # noqa: E402
from .triaxial import TriaxialResult, triaxial_compression  # noqa: E402

__all__ = ["Check", "Criteria", "Engine", "Progress", "Settings", "StressDilatancy", "TangentCheck",
           "TriaxialResult", "compact", "compare_triaxial", "compress_isotropic", "dilatancy_curve", "equilibrate",
           "fit_stress_dilatancy", "path_moduli", "prepare_state", "random_gas", "tangent_check",
           "triaxial_compression", "triaxial_summary", "window_prediction"]
