"""The plants, one module (or package) each, holding a :class:`~flatdesign.symbolic.plant.PlantModel` named ``MODEL``.

Nothing in the package imports a plant by name: every stage asks
:mod:`flatdesign.registry` for one. The names below are the registry's, so
that ``flatdesign.plants.get("car")`` keeps working.

Examples
--------
>>> get("car") is __import__("flatdesign.registry").registry.get("car")
True
"""

from flatdesign.registry import BUILTIN_PLANTS, get, names, register, unregister

__all__ = ["BUILTIN_PLANTS", "get", "names", "register", "unregister"]
