"""Checks of input values shared by the library: positive scalars and validated arrays.

Each check returns the value in its checked form or raises
:class:`~quasistatic.errors.InputError` with a message that names the value and says what
was expected, so that every module refuses bad input in the same words.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError


def positive(name: str, value, *, allow_zero: bool = False, allow_none: bool = False) -> float | None:
    """``value`` as a float, checked finite and > 0 (≥ 0 with ``allow_zero``).

    ``None`` is returned as is with ``allow_none``.  InputError "``name`` must be a number"
    when ``value`` is not one, "``name`` must be finite and positive" (or "non-negative")
    otherwise; ``name`` says where the value comes from (e.g. "HertzMindlin.E").
    """
    if value is None and allow_none:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)):
        raise InputError(f"{name} must be finite and {'non-negative' if allow_zero else 'positive'}, got {value!r}")
    return v


def frozen_array(value, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
    """Validated, C-contiguous, read-only copy of ``value`` of ``shape`` (``None`` in shape:
    any size) and ``dtype``, finite if floating; InputError naming ``name`` otherwise."""
    try:
        arr = np.array(value, dtype=dtype, order="C", copy=True)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: cannot be read as an array of {np.dtype(dtype).name}: {exc}") from None
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{name}: expected shape {want}, got {arr.shape}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(f"{name}: non-finite value at index {tuple(int(b) for b in bad)}")
    arr.setflags(write=False)
    return arr
