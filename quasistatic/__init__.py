"""quasistatic: quasi-static analysis of granular packings (the static method).

Packing → Contacts → stiffness matrix → factorization → moduli / stability / texture.

    import quasistatic as qs
    p = qs.lattice("fcc", cells=4, diameter=1e-3, overlap=1e-4)
    st = qs.static_system(p)          # contacts, rattlers, K, reduction: built once
    qs.elastic_tensor(st), qs.stability(st), qs.texture(st)

``qs.stability``, ``qs.texture`` and ``qs.classify`` are the modules of those names, made
callable: ``qs.stability(p)`` calls the verb (quasistatic._verbs).  The verbs are loaded on first use (PEP 562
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
    "Classification": "classify",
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


#: verbs whose module has their name: the package attribute is the (callable) module itself
_VERB_MODULES = ("stability", "texture", "classify")

__all__ += list(_VERB_MODULES)


def __getattr__(name):
    if name in _VERB_MODULES:
        return importlib.import_module(f".{name}", __name__)  # also binds it on the package
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'quasistatic' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
