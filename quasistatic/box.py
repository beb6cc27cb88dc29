"""Periodic simulation cell.

A :class:`Box` holds the cell matrix ``H`` (3, 3) whose *columns* are the cell vectors
(m).  A point with fractional coordinates ``s`` (3,) sits at ``r = H @ s``; periodic images
are ``r + H @ k`` for integer ``k``.  Any non-singular ``H`` is allowed (sheared cells).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .validation import frozen_array


@dataclass(frozen=True, eq=False)
class Box:
    """Periodic cell.

    Parameters
    ----------
    matrix : (3, 3) array, m
        Cell vectors as columns.  Must have a positive determinant.
    """

    matrix: np.ndarray

    def __post_init__(self):
        h = frozen_array(self.matrix, "box.matrix", (3, 3))
        scale = float(np.max(np.abs(h)))
        # determinant of the normalised matrix: no overflow for extreme lengths
        det = float(np.linalg.det(h / scale)) if scale > 0 else 0.0
        if not det > 1e-12:
            raise InputError(
                f"box.matrix: cell vectors (columns) must be right-handed and non-degenerate "
                f"(det(H)/max|H|^3 = {det:.3g})"
            )
        object.__setattr__(self, "matrix", h)

    # constructors -------------------------------------------------------------------
    @classmethod
    def cubic(cls, length: float) -> Box:
        """Cubic cell of side ``length`` (m)."""
        return cls(np.eye(3) * float(length))

    @classmethod
    def orthorhombic(cls, lx: float, ly: float, lz: float) -> Box:
        """Rectangular cell with sides ``lx, ly, lz`` (m)."""
        return cls(np.diag([float(lx), float(ly), float(lz)]))

    # derived quantities ---------------------------------------------------------------
    @property
    def volume(self) -> float:
        """Cell volume (m³)."""
        return float(np.linalg.det(self.matrix))

    @property
    def inverse(self) -> np.ndarray:
        """H⁻¹ (3, 3), maps Cartesian to fractional coordinates."""
        return np.linalg.inv(self.matrix)

    @property
    def lengths(self) -> np.ndarray:
        """Lengths of the three cell vectors (3,), m."""
        return np.linalg.norm(self.matrix, axis=0)

    @property
    def widths(self) -> np.ndarray:
        """Perpendicular distances between opposite faces (3,), m."""
        return 1.0 / np.linalg.norm(self.inverse, axis=1)

    @property
    def is_orthorhombic(self) -> bool:
        h = self.matrix
        return bool(np.all(np.abs(h - np.diag(np.diag(h))) <= 1e-14 * np.max(np.abs(h))))

    def fractional(self, positions: np.ndarray) -> np.ndarray:
        """Fractional coordinates (n, 3) of Cartesian ``positions`` (n, 3)."""
        return np.asarray(positions) @ self.inverse.T

    def cartesian(self, fractional: np.ndarray) -> np.ndarray:
        """Cartesian coordinates (n, 3) of ``fractional`` (n, 3)."""
        return np.asarray(fractional) @ self.matrix.T

    def wrap(self, positions: np.ndarray) -> np.ndarray:
        """Positions (n, 3) mapped into the primary cell, fractional coordinates in [0, 1)."""
        s = self.fractional(positions)
        s = s - np.floor(s)
        s[s >= 1.0] = 0.0  # floor of values within an ulp of 1
        return self.cartesian(s)

    def minimum_image(self, vectors: np.ndarray) -> np.ndarray:
        """Shortest periodic equivalents of separation ``vectors`` (n, 3).

        Exact for orthorhombic cells; for sheared cells exact while |v| < min(widths)/2.
        """
        s = self.fractional(vectors)
        return self.cartesian(s - np.round(s))

    # transformations ------------------------------------------------------------------
    def deformed(self, gradient: np.ndarray) -> Box:
        """Cell mapped by the deformation gradient ``gradient`` (3, 3): H' = F H."""
        return Box(np.asarray(gradient, dtype=float) @ self.matrix)

    def scaled(self, factor: float) -> Box:
        """Cell scaled homothetically by ``factor``."""
        return Box(self.matrix * float(factor))

    def __repr__(self) -> str:
        if self.is_orthorhombic:
            lx, ly, lz = np.diag(self.matrix)
            return f"Box.orthorhombic({lx:.6g}, {ly:.6g}, {lz:.6g})"
        return f"Box(matrix={self.matrix.tolist()!r})"

    def __eq__(self, other) -> bool:
        return isinstance(other, Box) and np.array_equal(self.matrix, other.matrix)

    def __hash__(self):
        return hash(self.matrix.tobytes())
