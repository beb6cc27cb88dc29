"""quasistatic: quasi-static analysis of granular packings (the static method).

Packing → Contacts → stiffness matrix → factorization → moduli / stability / texture.
"""

__version__ = "0.1.0"

from .box import Box  # noqa: E402
from .errors import (  # noqa: E402
    ConvergenceError, EquilibriumError, FileFormatError, IndefiniteStiffnessError, InputError,
    QuasistaticError, SingularStiffnessError, StiffnessError,
)
from .laws import HertzMindlin, Linear, parse_law  # noqa: E402
from .packing import ContactForces, Material, Packing  # noqa: E402
from .contacts import Contacts, find_contacts  # noqa: E402
