"""The plant registry: every plant by its name, built-in or registered.

Built-in plants are looked up by name (``[plant] model = "car"`` in a design
file, ``flatdesign derive --plant car``) and imported on first use from their
module under :mod:`flatdesign.plants`, by dotted path. A plant of your own is
one file that builds a :class:`~flatdesign.symbolic.plant.PlantModel` and
passes it to :func:`register` (Python API only: a design file never imports
code).

The registry sits below every stage that needs a plant and above only the
utilities and the plant description: it never imports a plant's module by
name, so the plants stay leaves that no generic module imports.

Examples
--------
>>> get("ddwmr").name
'ddwmr'
>>> get("ddwmr_dynamc")  # doctest: +ELLIPSIS
Traceback (most recent call last):
flatdesign.errors.PlantDescriptionError: plant: expected one of ddwmr, ..., got 'ddwmr_dynamc' (did you mean 'ddwmr_dynamic'?)
"""

from __future__ import annotations

import difflib
import importlib

from flatdesign.errors import PlantDescriptionError, PlantTypeError, describe

#: Built-in plants by name, each the module (or package) ``flatdesign.plants.<name>`` holding ``MODEL``.
BUILTIN_MODULES = {"ddwmr": "flatdesign.plants.ddwmr",
                   "ddwmr_dynamic": "flatdesign.plants.ddwmr_dynamic",
                   "car": "flatdesign.plants.car"}
#: Names of the built-in plants, the default (the article's robot) first.
BUILTIN_PLANTS = tuple(BUILTIN_MODULES)
_REGISTERED: dict = {}


def names() -> tuple:
    """Names of every plant available: the built-in ones, then the registered ones.

    Returns
    -------
    tuple of str
        :data:`BUILTIN_PLANTS` first, then the names passed to :func:`register`
        in this process, in registration order.

    Examples
    --------
    >>> names()[:3]
    ('ddwmr', 'ddwmr_dynamic', 'car')
    """
    return BUILTIN_PLANTS + tuple(n for n in _REGISTERED if n not in BUILTIN_MODULES)


def get(name):
    """The :class:`~flatdesign.symbolic.plant.PlantModel` called ``name``.

    A built-in plant's module is imported on first use.

    Parameters
    ----------
    name : str or PlantModel
        A name of :func:`names`; a ``PlantModel`` is returned as it is.

    Returns
    -------
    PlantModel

    Raises
    ------
    flatdesign.errors.PlantDescriptionError
        An unknown name (the message lists the known ones and the closest match).
    flatdesign.errors.PlantTypeError
        ``name`` is neither a string nor a ``PlantModel``.

    Examples
    --------
    >>> get("ddwmr_dynamic").parameter_keys[:2]
    ('wheel_radius', 'track_width')
    """
    from flatdesign.symbolic.plant import PlantModel  # SymPy: only once a plant is asked for
    if isinstance(name, PlantModel):
        return name
    if not isinstance(name, str):
        raise PlantTypeError(f"plant: expected a plant name, got {describe(name)}")
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name in BUILTIN_MODULES:
        return importlib.import_module(BUILTIN_MODULES[name]).MODEL
    close = difflib.get_close_matches(name, names(), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise PlantDescriptionError(f"plant: expected one of {', '.join(names())}, got {name[:60]!r}{hint}")


def register(model):
    """Make ``model`` available by its name to design files, the CLI and every stage; returns it.

    The description is built and validated now (``model.plant``), not at
    first use. Registering a name again replaces the earlier model; the
    registry lasts for the process (or until :func:`unregister`).

    Parameters
    ----------
    model : PlantModel
        The plant; its ``name`` must not be a built-in plant's.

    Returns
    -------
    PlantModel
        ``model`` itself, so that a plant file can write ``MODEL = register(PlantModel(...))``.

    Raises
    ------
    flatdesign.errors.PlantTypeError
        ``model`` is not a ``PlantModel``, or its ``flat_plant()`` returns no ``FlatPlant``.
    flatdesign.errors.PlantDescriptionError
        Its name is a built-in plant's, or its description is inconsistent.

    Examples
    --------
    >>> register(get("car"))  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    flatdesign.errors.PlantDescriptionError: model.name: 'car' is a built-in plant; choose another name
    """
    from flatdesign.symbolic.plant import PlantModel
    if not isinstance(model, PlantModel):
        raise PlantTypeError(f"model: expected a PlantModel, got {describe(model)}")
    if model.name in BUILTIN_MODULES:
        raise PlantDescriptionError(f"model.name: {model.name!r} is a built-in plant; choose another name")
    _ = model.plant  # validate the description now, not at first use
    _REGISTERED[model.name] = model
    return model


def unregister(name: str):
    """Forget the plant registered as ``name``; returns its model.

    Parameters
    ----------
    name : str
        A name passed to :func:`register` in this process.

    Returns
    -------
    PlantModel
        The model that was registered under ``name``.

    Raises
    ------
    flatdesign.errors.PlantDescriptionError
        ``name`` is a built-in plant's (those cannot be removed) or was not registered.
    flatdesign.errors.PlantTypeError
        ``name`` is not a string.

    Examples
    --------
    >>> unregister("car")  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    flatdesign.errors.PlantDescriptionError: name: 'car' is a built-in plant; it cannot be unregistered
    """
    if not isinstance(name, str):
        raise PlantTypeError(f"name: expected a registered plant's name, got {describe(name)}")
    if name in BUILTIN_MODULES:
        raise PlantDescriptionError(f"name: {name!r} is a built-in plant; it cannot be unregistered")
    if name not in _REGISTERED:
        registered = ", ".join(_REGISTERED) or "none"
        raise PlantDescriptionError(f"name: expected a registered plant (registered: {registered}), got {name[:60]!r}")
    return _REGISTERED.pop(name)
