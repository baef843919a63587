"""The plants: each one file holding a :class:`~flatdesign.symbolic.plant.PlantModel` named ``MODEL``.

Built-in plants are looked up by name (``[plant] model = "car"`` in a design
file, ``flatdesign derive --plant car``); a plant of your own is one file that
builds a ``PlantModel`` and passes it to :func:`register` (Python API only: a
design file never imports code).

Examples
--------
>>> get("ddwmr").name
'ddwmr'
>>> get("ddwmr_dynamc")  # doctest: +IGNORE_EXCEPTION_DETAIL
Traceback (most recent call last):
flatdesign.errors.PlantDescriptionError: plant: expected one of ddwmr, ddwmr_dynamic, car, got 'ddwmr_dynamc' (did you mean 'ddwmr_dynamic'?)
"""

from __future__ import annotations

import difflib
import importlib

from flatdesign.errors import PlantDescriptionError, PlantTypeError, describe

#: Built-in plants, each in ``flatdesign/plants/<name>.py``.
BUILTIN_PLANTS = ("ddwmr", "ddwmr_dynamic", "car")
_REGISTERED: dict = {}


def names() -> tuple:
    """Names of every plant available: the built-in ones, then the registered ones."""
    return BUILTIN_PLANTS + tuple(n for n in _REGISTERED if n not in BUILTIN_PLANTS)


def get(name):
    """The :class:`~flatdesign.symbolic.plant.PlantModel` called ``name``."""
    from flatdesign.symbolic.plant import PlantModel
    if isinstance(name, PlantModel):
        return name
    if not isinstance(name, str):
        raise PlantTypeError(f"plant: expected a plant name, got {describe(name)}")
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name in BUILTIN_PLANTS:
        return importlib.import_module(f"{__name__}.{name}").MODEL
    close = difflib.get_close_matches(name, names(), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise PlantDescriptionError(f"plant: expected one of {', '.join(names())}, got {name[:60]!r}{hint}")


def register(model):
    """Make ``model`` (a :class:`~flatdesign.symbolic.plant.PlantModel`) available by its name; returns it."""
    from flatdesign.symbolic.plant import PlantModel
    if not isinstance(model, PlantModel):
        raise PlantTypeError(f"model: expected a PlantModel, got {describe(model)}")
    if model.name in BUILTIN_PLANTS:
        raise PlantDescriptionError(f"model.name: {model.name!r} is a built-in plant; choose another name")
    model.plant  # validate the description now, not at first use
    _REGISTERED[model.name] = model
    return model
