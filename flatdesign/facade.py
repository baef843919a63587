"""A stage package's face: the entry points a user calls, importable from the package, loaded on first use.

Each stage package (:mod:`flatdesign.symbolic`, :mod:`flatdesign.control`,
:mod:`flatdesign.simulation`, :mod:`flatdesign.export`) declares one table
``{name: "module:attribute"}`` and hands it to :func:`lazy_names`, which returns
the package's ``__getattr__`` (PEP 562), ``__dir__`` and ``__all__``:

* ``from flatdesign.simulation import load_design, simulate`` gives the very
  objects of ``flatdesign.simulation.design`` and ``flatdesign.simulation.simulator``;
* importing the package imports none of those modules, so a heavy library
  (SymPy, CasADi, NumPy) is loaded only when a name that needs it is used, and
  ``flatdesign --help`` stays light;
* a name is resolved once, then kept in the package's namespace;
* ``dir(package)`` and ``__all__`` list the table's names; any other name is
  the usual :class:`AttributeError`, so ``from package import submodule`` still
  imports the submodule. A table name is never a submodule's name (the submodule,
  once imported, would take the name's place).

This module imports only :mod:`importlib`.

Examples
--------
>>> import flatdesign.simulation as simulation
>>> "load_design" in simulation.__all__ and "load_design" in dir(simulation)
True
>>> from flatdesign.simulation import load_design
>>> from flatdesign.simulation.design import load_design as the_same
>>> load_design is the_same
True
"""

from __future__ import annotations

import importlib
import sys

__all__ = ["lazy_names"]


def lazy_names(package: str, table: dict):
    """``(__getattr__, __dir__, __all__)`` of a package that re-exports ``table``'s names lazily.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    table : dict
        ``{name: "module:attribute"}``, each module a full dotted name.

    Returns
    -------
    tuple
        ``__getattr__(name)`` imports ``module`` and returns its ``attribute``
        (kept in the package afterwards); ``__dir__()`` lists the package's
        namespace and the table's names; ``__all__`` is the table's names in order.
    """
    targets = {}
    for name, target in table.items():
        module, sep, attribute = target.partition(":")
        if not sep or not module or not attribute:
            raise ValueError(f"{package}: {name}: expected 'module:attribute', got {target!r}")
        targets[name] = (module, attribute)

    def __getattr__(name: str):
        try:
            module, attribute = targets[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module), attribute)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__():
        return sorted(set(vars(sys.modules[package])) | set(targets))

    return __getattr__, __dir__, list(targets)
