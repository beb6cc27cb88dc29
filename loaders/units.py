"""Unit systems of the files the loaders read: factors that convert a file's numbers to SI.

``UNIT_SYSTEMS[name].length`` is the size of the file's length unit in metres, and so on.
Names follow LAMMPS (``units si``, ``cgs``, ``micro``, ``nano``); plain formats may also
name a length unit alone (``m``, ``mm``, ``cm``, ``um``), masses and forces then stay SI.
The library itself never converts: a loader converts once and records the name in
``packing.metadata["source"]["units"]``.
"""

from __future__ import annotations

from dataclasses import dataclass

from quasistatic.errors import InputError


@dataclass(frozen=True)
class UnitSystem:
    """SI size of one file unit of each quantity (length m, mass kg, time s, force N)."""

    name: str
    length: float
    mass: float
    time: float
    force: float

    @property
    def density(self) -> float:
        """kg/m³ per file density unit."""
        return self.mass / self.length**3

    @property
    def velocity(self) -> float:
        return self.length / self.time

    @property
    def torque(self) -> float:
        """N·m per file torque unit."""
        return self.force * self.length

    @property
    def stress(self) -> float:
        """Pa per file pressure unit."""
        return self.force / self.length**2

    def to_dict(self) -> dict:
        return {"name": self.name, "length": self.length, "mass": self.mass, "time": self.time, "force": self.force}


UNIT_SYSTEMS = {
    "si": UnitSystem("si", 1.0, 1.0, 1.0, 1.0),
    # g, cm, s; dyne = 1e-5 N
    "cgs": UnitSystem("cgs", 1e-2, 1e-3, 1.0, 1e-5),
    # picogram, micrometre, microsecond; force pg·µm/µs² = 1e-9 N
    "micro": UnitSystem("micro", 1e-6, 1e-15, 1e-6, 1e-9),
    # attogram, nanometre, nanosecond; force ag·nm/ns² = 1e-12 N
    "nano": UnitSystem("nano", 1e-9, 1e-21, 1e-9, 1e-12),
    # length-only units for plain coordinate files (mass, time, force SI)
    "m": UnitSystem("m", 1.0, 1.0, 1.0, 1.0),
    "mm": UnitSystem("mm", 1e-3, 1.0, 1.0, 1.0),
    "cm": UnitSystem("cm", 1e-2, 1.0, 1.0, 1.0),
    "um": UnitSystem("um", 1e-6, 1.0, 1.0, 1.0),
}


def get_units(name: str | UnitSystem | None) -> UnitSystem:
    """The unit system called ``name`` (case-insensitive; ``None`` → SI)."""
    if isinstance(name, UnitSystem):
        return name
    key = "si" if name is None else str(name).strip().lower()
    try:
        return UNIT_SYSTEMS[key]
    except KeyError:
        raise InputError(f"units: unknown unit system {name!r}; known: {', '.join(UNIT_SYSTEMS)}") from None
