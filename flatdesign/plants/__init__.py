"""The plants: each one file holding a :class:`~flatdesign.symbolic.plant.PlantModel` named ``MODEL``.

Built-in plants are looked up by name (``[plant] model = "car"`` in a design
file, ``flatdesign derive --plant car``); a plant of your own is one file that
builds a ``PlantModel`` and passes it to :func:`register` (Python API only: a
design file never imports code).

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

#: Built-in plants, each in ``flatdesign/plants/<name>.py``.
BUILTIN_PLANTS = ("ddwmr", "ddwmr_dynamic", "car")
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
    return BUILTIN_PLANTS + tuple(n for n in _REGISTERED if n not in BUILTIN_PLANTS)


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
    """Make ``model`` available by its name to design files, the CLI and every stage; returns it.

    The description is built and validated now (``model.plant``), not at
    first use. Registering a name again replaces the earlier model; the
    registry lasts for the process.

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
    if model.name in BUILTIN_PLANTS:
        raise PlantDescriptionError(f"model.name: {model.name!r} is a built-in plant; choose another name")
    _ = model.plant  # validate the description now, not at first use
    _REGISTERED[model.name] = model
    return model
