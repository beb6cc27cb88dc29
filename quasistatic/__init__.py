"""quasistatic: quasi-static analysis of granular packings (the static method).

Packing → Contacts → stiffness matrix → factorization → moduli / stability / texture.

    import quasistatic as qs
    p = qs.lattice("fcc", cells=4, diameter=1e-3, overlap=1e-4)
    st = qs.static_system(p)          # contacts, rattlers, K, reduction: built once
    qs.elastic_tensor(st)

(``stability``, ``texture`` and ``classify`` share their names with their modules, whose
import would rebind them on the package: call them from their modules,
``from quasistatic.stability import stability``.)  The verbs are loaded on first use (PEP 562
``__getattr__``), so ``import quasistatic`` and the command line's ``--help`` stay fast;
``prepare_state`` imports the MD kernels (numba).
"""

import importlib

__version__ = "0.1.0"

from .box import Box  # noqa: E402
from .contacts import Contacts, find_contacts  # noqa: E402
from .errors import (  # noqa: E402
    ConvergenceError,
    EquilibriumError,
    FileFormatError,
    IndefiniteStiffnessError,
    InputError,
    QuasistaticError,
    SingularStiffnessError,
    StiffnessError,
)
from .laws import HertzMindlin, Linear, parse_law  # noqa: E402
from .packing import ContactForces, Material, Packing  # noqa: E402

#: public name → module that defines it, imported when the name is first used
_LAZY = {
    "elastic_tensor": "elasticity", "elastic_moduli": "elasticity", "ElasticResult": "elasticity",
    "StabilityResult": "stability",
    "equilibrium_report": "equilibrium",
    "Texture": "texture",
    "static_system": "static", "StaticSystem": "static",
    "load": "io", "save": "io", "load_series": "io",
    "lattice": "lattices",
    "prepare_state": "md", "compress_isotropic": "md",
}

__all__ = [
    "__version__", "Box", "ConvergenceError", "EquilibriumError", "FileFormatError", "IndefiniteStiffnessError",
    "InputError", "QuasistaticError", "SingularStiffnessError", "StiffnessError", "HertzMindlin", "Linear",
    "parse_law", "ContactForces", "Material", "Packing", "Contacts", "find_contacts", *_LAZY,
]


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'quasistatic' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
