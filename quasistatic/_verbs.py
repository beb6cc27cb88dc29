"""Modules that share their name with their main verb (``stability``, ``texture``, ``classify``).

``import quasistatic as qs; qs.stability(p)`` must call the function, yet importing the
module ``quasistatic.stability`` binds the module to that same name on the package.  So
each such module is made callable: calling it calls its verb, and everything else
(``from quasistatic.stability import StabilityResult``, ``import quasistatic.stability as s``)
is an ordinary module.
"""

from __future__ import annotations

import sys
import types


def callable_module(name: str, verb: str) -> None:
    """Make the module ``name`` call its function ``verb`` when called (see the module docstring)."""
    module = sys.modules[name]

    class _VerbModule(types.ModuleType):
        __doc__ = module.__doc__

        def __call__(self, *args, **kwargs):
            return getattr(self, verb)(*args, **kwargs)

    _VerbModule.__name__ = _VerbModule.__qualname__ = f"{verb}_module"
    module.__class__ = _VerbModule
