"""Contact laws: forces and tangent stiffnesses (docs/science.md §1).

A law maps the overlap ``h`` (m, ≥ 0) of two spheres and their reduced radius
``R* = R1 R2 / (R1 + R2)`` (m) to the normal force ``F_N`` (N, repulsive positive) and the
tangent stiffnesses ``K_N = dF_N/dh`` and ``K_T = dF_T/dδ_T`` (N/m).  All functions take
arrays (broadcast) or scalars.  The tangential force itself is incremental (history
dependent) and lives with the contacts, not here; the law gives only its stiffness and the
Coulomb coefficient ``mu``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .validation import positive


@dataclass(frozen=True)
class HertzMindlin:
    """Hertz normal force with Mindlin's (simplified) tangential stiffness, one material.

    F_N = (4/3) E* √R* h^{3/2},  E* = E / (2(1−ν²));   K_N = 2 E* a,  a = √(R* h);
    K_T = 8 G* a,  G* = E / (4 (2−ν)(1+ν)).

    Parameters: Young modulus ``E`` (Pa), Poisson ratio ``nu``, friction coefficient ``mu``.
    """

    E: float = 70e9
    nu: float = 0.3
    mu: float = 0.3
    name: str = field(default="hertz-mindlin", init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "E", positive("HertzMindlin.E", self.E))
        nu = float(self.nu)
        if not (-1.0 < nu < 0.5):
            raise InputError(f"HertzMindlin.nu must lie in (-1, 0.5), got {nu!r}")
        object.__setattr__(self, "nu", nu)
        object.__setattr__(self, "mu", positive("HertzMindlin.mu", self.mu, allow_zero=True))

    @property
    def e_star(self) -> float:
        """Contact modulus E* = E / (2 (1 − ν²)), Pa."""
        return self.E / (2.0 * (1.0 - self.nu**2))

    @property
    def g_star(self) -> float:
        """Tangential contact modulus G* = E / (4 (2 − ν)(1 + ν)), Pa."""
        return self.E / (4.0 * (2.0 - self.nu) * (1.0 + self.nu))

    def normal_force(self, h, rstar):
        h = np.maximum(h, 0.0)
        return (4.0 / 3.0) * self.e_star * np.sqrt(rstar) * h**1.5

    def normal_stiffness(self, h, rstar):
        return 2.0 * self.e_star * np.sqrt(rstar * np.maximum(h, 0.0))

    def tangential_stiffness(self, h, rstar):
        return 8.0 * self.g_star * np.sqrt(rstar * np.maximum(h, 0.0))

    def normal_energy(self, h, rstar):
        """Elastic energy stored in the normal direction, (2/5) F_N h (J)."""
        h = np.maximum(h, 0.0)
        return 0.4 * self.normal_force(h, rstar) * h

    def overlap_for_force(self, force, rstar):
        """Inverse of :meth:`normal_force`: overlap h (m) carrying ``force`` (N)."""
        return (np.asarray(force) / ((4.0 / 3.0) * self.e_star * np.sqrt(rstar))) ** (2.0 / 3.0)

    def to_dict(self) -> dict:
        return {"name": self.name, "E": self.E, "nu": self.nu, "mu": self.mu}

    def with_friction(self, mu: float) -> HertzMindlin:
        return HertzMindlin(self.E, self.nu, mu)


@dataclass(frozen=True)
class Linear:
    """Linear springs: F_N = kn h, tangential stiffness kt (default kn/2), friction ``mu``.

    ``kn``, ``kt`` in N/m.  ``kt = 0`` or ``mu = 0`` gives a frictionless (central) law.
    """

    kn: float = 1.0
    kt: float | None = None
    mu: float = 0.3
    name: str = field(default="linear", init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "kn", positive("Linear.kn", self.kn))
        kt = self.kn / 2.0 if self.kt is None else self.kt
        object.__setattr__(self, "kt", positive("Linear.kt", kt, allow_zero=True))
        object.__setattr__(self, "mu", positive("Linear.mu", self.mu, allow_zero=True))

    def normal_force(self, h, rstar):
        return self.kn * np.maximum(h, 0.0) * np.ones_like(np.asarray(rstar, dtype=float))

    def normal_stiffness(self, h, rstar):
        return np.where(np.asarray(h) >= 0.0, self.kn, 0.0) * np.ones_like(np.asarray(rstar, dtype=float))

    def tangential_stiffness(self, h, rstar):
        return np.where(np.asarray(h) >= 0.0, self.kt, 0.0) * np.ones_like(np.asarray(rstar, dtype=float))

    def normal_energy(self, h, rstar):
        return 0.5 * self.kn * np.maximum(h, 0.0) ** 2 * np.ones_like(np.asarray(rstar, dtype=float))

    def overlap_for_force(self, force, rstar):
        return np.asarray(force) / self.kn * np.ones_like(np.asarray(rstar, dtype=float))

    def to_dict(self) -> dict:
        return {"name": self.name, "kn": self.kn, "kt": self.kt, "mu": self.mu}

    def with_friction(self, mu: float) -> Linear:
        return Linear(self.kn, self.kt, mu)


Law = HertzMindlin | Linear

_LAWS = {"hertz-mindlin": HertzMindlin, "hertz": HertzMindlin, "linear": Linear}


def is_frictionless(law: Law) -> bool:
    """True when the law can carry no tangential force (mu = 0 or zero tangential stiffness)."""
    return law.mu == 0.0 or (isinstance(law, Linear) and law.kt == 0.0)


def law_from_dict(d: dict) -> Law:
    """Inverse of ``law.to_dict()``."""
    d = dict(d)
    name = d.pop("name", None)
    if name not in _LAWS:
        raise InputError(f"law: unknown name {name!r}; known: {', '.join(sorted(_LAWS))}")
    try:
        return _LAWS[name](**d)
    except TypeError as exc:
        raise InputError(f"law {name}: {exc}") from None


def parse_law(text: str) -> Law:
    """Parse ``"hertz-mindlin:E=70e9,nu=0.3,mu=0.3"`` or ``"linear:kn=1e3,kt=0,mu=0"``."""
    return parse_law_given(text)[0]


def parse_law_given(text: str) -> tuple[Law, tuple[str, ...]]:
    """:func:`parse_law`, and the names of the parameters ``text`` gives (the others take
    the law's defaults: glass for hertz-mindlin)."""
    name, _, params = text.strip().partition(":")
    name = name.strip().lower()
    if name not in _LAWS:
        raise InputError(f"--law {text!r}: unknown law {name!r}; known: hertz-mindlin, linear")
    kwargs = {}
    for item in filter(None, (p.strip() for p in params.split(","))):
        key, eq, value = item.partition("=")
        if not eq:
            raise InputError(f"--law {text!r}: expected KEY=VALUE, got {item!r}")
        key = key.strip()
        if key in kwargs:  # "E=70e9,E=1e9": refused, not the last one silently kept
            raise InputError(f"--law {text!r}: parameter {key} given twice")
        try:
            kwargs[key] = float(value)
        except ValueError:
            raise InputError(f"--law {text!r}: {key} = {value!r} is not a number") from None
    try:
        return _LAWS[name](**kwargs), tuple(kwargs)
    except TypeError:
        allowed = "E, nu, mu" if _LAWS[name] is HertzMindlin else "kn, kt, mu"
        raise InputError(f"--law {text!r}: unknown parameter; {name} takes {allowed}") from None


def law_record(law: Law, given=(), others: str | None = None) -> dict:
    """The law used, for a result: ``{"name", "parameters": {key: {"value", "source"}}}``.

    ``given``: the parameters given (source "given"); the others have the source ``others``
    (default: "default of glass" for hertz-mindlin, whose defaults are glass, else "default";
    "file" for a law stored in the file read)."""
    if others is None:
        others = "default of glass" if isinstance(law, HertzMindlin) else "default"
    d = law.to_dict()
    name = d.pop("name")
    return {"name": name, "parameters": {k: {"value": v, "source": "given" if k in given else others}
                                         for k, v in d.items()}}


def describe_law(record: dict) -> str:
    """One line for :func:`law_record`: ``hertz-mindlin E=1e+09 (given), nu=0.3, mu=0.3 (defaults of glass)``."""
    groups: dict[str, list[str]] = {}
    for k, p in record["parameters"].items():
        groups.setdefault(p["source"], []).append(f"{k}={p['value']:g}")
    parts = []
    for source, items in groups.items():
        if len(items) > 1 and source.startswith("default"):
            source = "defaults" + source[len("default"):]
        parts.append(f"{', '.join(items)} ({source})")
    return f"{record['name']} {', '.join(parts)}"


def reduced_radius(r1, r2):
    """R* = R1 R2 / (R1 + R2)."""
    return r1 * r2 / (r1 + r2)
