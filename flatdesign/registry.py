"""The plant registry: every plant by its name, built-in or registered.

Built-in plants are looked up by name (``[plant] model = "car"`` in a design
file, ``flatdesign derive --plant car``) and imported on first use from their
module under :mod:`flatdesign.plants`, by dotted path. A plant of your own is
one file that builds a :class:`~flatdesign.symbolic.plant.PlantModel` and
passes it to :func:`register` (Python API only: a design file never imports
code).

A plant file is a Python file that defines ``MODEL`` (a ``PlantModel``);
it is named explicitly, never found implicitly: ``[plant] file = "trailer.py"``
in a design file (relative to the design file), ``--plant-file PATH`` on the
command line, or :func:`load_file`. Loading it runs its code as you, as
``pytest`` runs a ``conftest.py``: the file and its directory must be yours
(or root's) and writable by nobody else. Its bytes are kept
(:func:`source_of`): they are part of a sweep's fingerprint and travel with
its tasks to Dask workers. An installed package offers plants through the
entry-point group ``flatdesign.plants`` (``name = "module"`` or
``"module:MODEL"``), imported only when that name is asked for.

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
import hashlib
import importlib
import sys
import threading
import types
from dataclasses import dataclass

from flatdesign.errors import PlantDescriptionError, PlantFileError, PlantTypeError, describe

#: Built-in plants by name, each the module (or package) ``flatdesign.plants.<name>`` holding ``MODEL``.
BUILTIN_MODULES = {"ddwmr": "flatdesign.plants.ddwmr",
                   "ddwmr_dynamic": "flatdesign.plants.ddwmr_dynamic",
                   "car": "flatdesign.plants.car",
                   "car_trailer": "flatdesign.plants.car_trailer",
                   "planar_vtol": "flatdesign.plants.planar_vtol"}
#: Names of the built-in plants, the default (the article's robot) first.
BUILTIN_PLANTS = tuple(BUILTIN_MODULES)
#: Entry-point group under which installed packages offer plants.
ENTRY_POINT_GROUP = "flatdesign.plants"
#: How to name a plant of your own, for the messages that refuse an unknown one.
PLANT_FILE_HINT = 'your own plant: [plant] file = "my_plant.py" or --plant-file my_plant.py (a file defining MODEL)'
_REGISTERED: dict = {}
_SOURCES: dict = {}  # plant name -> PlantSource of the file it was loaded from
_LOADED: dict = {}  # SHA-256 of a plant file's bytes -> its MODEL: a file's code runs once per process
_LOCK = threading.RLock()


@dataclass(frozen=True)
class PlantSource:
    """The plant file a model was loaded from: ``path`` (as given, resolved), ``data`` (its bytes), ``sha256``."""

    path: str
    data: bytes
    sha256: str


def names(installed: bool = True) -> tuple:
    """Names of every plant available: the built-in ones, the registered ones, then the installed ones.

    Parameters
    ----------
    installed : bool
        Include the plants of installed packages (entry-point group
        :data:`ENTRY_POINT_GROUP`). The design loader leaves them out where it
        asks every plant about a table: that would import every such package.

    Returns
    -------
    tuple of str
        :data:`BUILTIN_PLANTS` first, then the names passed to :func:`register`
        (or loaded from a plant file) in this process, in registration order,
        then the installed ones.

    Examples
    --------
    >>> names()[:3]
    ('ddwmr', 'ddwmr_dynamic', 'car')
    """
    extra = tuple(n for n in _REGISTERED if n not in BUILTIN_MODULES)
    if not installed:
        return BUILTIN_PLANTS + extra
    return BUILTIN_PLANTS + extra + tuple(n for n in _entry_points() if n not in BUILTIN_MODULES and n not in extra)


def _entry_points() -> dict:
    """The installed packages' plants: ``{name: entry point}`` of group :data:`ENTRY_POINT_GROUP`."""
    from importlib.metadata import entry_points  # scans the installed distributions: only when asked
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def _from_entry_point(name, ep):
    from flatdesign.symbolic.plant import PlantModel  # SymPy: the registry stays light for --help
    try:
        target = ep.load()
    except Exception as exc:  # noqa: BLE001 - the installed package's code: its failure, named in one line
        raise PlantFileError(f"plant {name!r}: entry point {ep.value!r} of group {ENTRY_POINT_GROUP} raised "
                             f"{type(exc).__name__}: {exc}") from None
    model = getattr(target, "MODEL", target)
    if not isinstance(model, PlantModel):
        raise PlantFileError(f"plant {name!r}: entry point {ep.value!r}: expected a PlantModel or a module "
                             f"defining MODEL, got {describe(model)}")
    if model.name != name:
        raise PlantFileError(f"plant {name!r}: entry point {ep.value!r}: expected a model named {name!r}, "
                             f"got {model.name!r}")
    with _LOCK:
        _REGISTERED.setdefault(name, model)
        return _REGISTERED[name]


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
    installed = _entry_points()
    if name in installed:
        return _from_entry_point(name, installed[name])
    known = names()
    close = difflib.get_close_matches(name, known, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else f"; {PLANT_FILE_HINT}"
    raise PlantDescriptionError(f"plant: expected one of {', '.join(known)}, got {name[:60]!r}{hint}")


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
    from flatdesign.symbolic.plant import PlantModel  # SymPy: the registry stays light for --help
    if not isinstance(model, PlantModel):
        raise PlantTypeError(f"model: expected a PlantModel, got {describe(model)}")
    if model.name in BUILTIN_MODULES:
        raise PlantDescriptionError(f"model.name: {model.name!r} is a built-in plant; choose another name")
    _ = model.plant  # validate the description now, not at first use
    with _LOCK:
        _REGISTERED[model.name] = model
        _SOURCES.pop(model.name, None)
    return model


def load_file(path, what: str = "plant file"):
    """The ``MODEL`` of the plant file ``path``, registered under its name; its code runs once per process.

    Parameters
    ----------
    path : str or path-like
        A Python file defining ``MODEL = PlantModel(...)``; at most
        :data:`flatdesign.files.PLANT_FILE_MAX_BYTES`. It and its directory
        must be yours (or root's) and writable by nobody else: its code runs as you.
    what : str
        The argument named in messages (``--plant-file``, ``plant.file``).

    Returns
    -------
    PlantModel
        The file's model, also available by its name (:func:`get`) and with its
        bytes (:func:`source_of`).

    Raises
    ------
    flatdesign.errors.PlantFileError
        No such file, not a regular file, too large, open to others, not UTF-8,
        raising while it loads (the message shows its exception and line), no
        ``MODEL``, a ``MODEL`` that is not a ``PlantModel``, a built-in plant's
        name, or a name another plant file already took.
    """
    from flatdesign import files  # the registry stays light for --help (tempfile, tomllib)
    p = files.check_path(what, path, PlantFileError)
    data = files.read_bytes(p, what, files.PLANT_FILE_MAX_BYTES, PlantFileError, trusted=True)
    return load_source(data, str(p.resolve()), what)


def load_source(data: bytes, path: str, what: str = "plant file"):
    """:func:`load_file` of bytes already read (a plant file sent to a sweep's worker); ``path`` labels it."""
    from flatdesign import files  # the registry stays light for --help (tempfile, tomllib)
    from flatdesign.symbolic.plant import PlantModel  # SymPy: the registry stays light for --help
    if not isinstance(data, bytes):
        raise PlantTypeError(f"{what}: expected the bytes of a plant file, got {describe(data)}")
    digest = hashlib.sha256(data).hexdigest()
    with _LOCK:
        model = _LOADED.get(digest)
        if model is None:
            text = files.decode_text(data, f"{what}: {path}", PlantFileError)
            model = _run_plant_file(text, path, digest, what)
            if not isinstance(model, PlantModel):
                raise PlantFileError(f"{what}: {path}: expected MODEL to be a PlantModel, got {describe(model)}")
            if model.name in BUILTIN_MODULES:
                raise PlantFileError(f"{what}: {path}: MODEL.name {model.name!r} is a built-in plant's; "
                                     f"choose another name")
            _ = model.plant  # its description checked now, in the file's terms
            _LOADED[digest] = model
        known = _SOURCES.get(model.name)
        if known is not None and known.sha256 != digest:
            raise PlantFileError(f"{what}: {path}: plant {model.name!r} is already loaded from another file "
                                 f"({known.path}); give one file per plant name")
        _REGISTERED[model.name] = model
        _SOURCES[model.name] = PlantSource(path, data, digest)
    return model


def _run_plant_file(text: str, path: str, digest: str, what: str):
    """Execute a plant file's text as a module of its own; its ``MODEL``."""
    module = types.ModuleType(f"_flatdesign_plant_file_{digest[:16]}")
    module.__file__ = path
    # registered while it runs and after: dataclasses and pickling look a class's module up by name
    sys.modules[module.__name__] = module
    try:
        code = compile(text, path, "exec", dont_inherit=True)
        exec(code, module.__dict__)  # noqa: S102 - the user's own, trusted plant file (module docstring)
    except BaseException as exc:
        del sys.modules[module.__name__]
        if isinstance(exc, KeyboardInterrupt):
            raise
        line = _line_of(exc, path)
        raise PlantFileError(f"{what}: {path}{line}: raised {type(exc).__name__}: {exc}") from None
    if "MODEL" not in module.__dict__:
        del sys.modules[module.__name__]
        raise PlantFileError(f"{what}: {path}: expected a file that defines MODEL = PlantModel(...), got none")
    return module.MODEL


def _line_of(exc: BaseException, path: str) -> str:
    """``", line N"`` of the deepest frame of ``exc`` in the plant file (or of its syntax error)."""
    if isinstance(exc, SyntaxError) and exc.lineno:
        return f", line {exc.lineno}"
    line, tb = None, exc.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code.co_filename == path:
            line = tb.tb_lineno
        tb = tb.tb_next
    return f", line {line}" if line else ""


def source_of(model) -> PlantSource | None:
    """The :class:`PlantSource` of a model loaded from a plant file (None for any other plant)."""
    with _LOCK:
        src = _SOURCES.get(getattr(model, "name", None))
        return src if src is not None and _LOADED.get(src.sha256) is model else None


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
    with _LOCK:
        if name not in _REGISTERED:
            registered = ", ".join(_REGISTERED) or "none"
            raise PlantDescriptionError(f"name: expected a registered plant (registered: {registered}), "
                                        f"got {name[:60]!r}")
        _SOURCES.pop(name, None)
        return _REGISTERED.pop(name)
