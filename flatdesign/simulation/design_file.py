"""The design file as text: where its bytes come from, and the one TOML writer of design tables.

Reading: :func:`read_design_source` finds a design file by path or built-in
name (:data:`BUILTIN_DESIGNS`) and reads it once, keeping the bytes it read
(:class:`DesignSource`), so whoever records the file (the C export's SHA-256)
records exactly what was parsed. :func:`flatdesign.simulation.design.design_from_dict`
turns the parsed tables into a :class:`~flatdesign.simulation.design.Design`
(:func:`flatdesign.simulation.design.read_design` does both).

Writing: :func:`toml_value` writes one value (every string escaped as a TOML
basic string, so no text can end it early or add a key), :func:`dump_table`
one table and :func:`dump_design` a whole design, whose text loads back to an
equal design (``load(dump(d)) == d``). It is the only writer of design-file
text: ``flatdesign plan`` prints its ``[reference]`` table through
:func:`dump_table`, and the export's canonical identity is :func:`dump_design`.

Examples
--------
>>> print(dump_table("reference", {"type": 'a "quoted"\\nname', "radius": 1.5}), end="")
[reference]
type = "a \\"quoted\\"\\nname"
radius = 1.5
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
import stat
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from flatdesign import files, registry
from flatdesign.errors import DesignFileError, ParameterError, describe
from flatdesign.simulation.controller_types import LOOP_TYPES
from flatdesign.simulation.references import REFERENCE_TYPES, Composite

__all__ = ["BUILTIN_DESIGNS", "DesignSource", "read_design_source", "builtin_design_text", "toml_string",
           "toml_value", "dump_table", "design_tables", "dump_design"]


def _builtin_designs() -> tuple:
    """Names of ``flatdesign/designs/*.toml``: the article's two first, then the others by name."""
    names = sorted(p.name[:-5] for p in resources.files("flatdesign").joinpath("designs").iterdir()
                   if p.name.endswith(".toml"))
    first = [n for n in ("default", "paper") if n in names]
    return tuple(first + [n for n in names if n not in first])


#: Built-in designs: every ``flatdesign/designs/<name>.toml`` shipped with the package.
BUILTIN_DESIGNS = _builtin_designs()
#: Flat arrays longer than this are written a few numbers a line.
_NUMBERS_PER_LINE = 6
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


# --------------------------------------------------------------------------- reading

@dataclass(frozen=True)
class DesignSource:
    """One design file as read: its bytes, its text and what to call it.

    Attributes
    ----------
    data : bytes
        The bytes read (for a file: exactly as on disk, a byte-order mark included).
    text : str
        ``data`` decoded (UTF-8, the byte-order mark dropped): what is parsed.
    source : str
        The label of messages and the default name: the path, or ``NAME.toml``.
    path : str or None
        The file's path; ``None`` for a built-in design.
    """

    data: bytes
    text: str
    source: str
    path: str | None = None

    @property
    def described_as(self) -> str:
        """What ``data`` is, for a record: ``"design file PATH"`` or ``"built-in design file ..."``."""
        if self.path is None:
            return f"built-in design file flatdesign/designs/{self.source}"
        return f"design file {self.path}"


def builtin_design_text(name: str) -> str:
    """TOML text of the built-in design ``name``."""
    return resources.files("flatdesign").joinpath("designs", f"{name}.toml").read_text(encoding="utf-8")


def read_design_source(name_or_path) -> DesignSource:
    """Read a design file, by path or built-in name, once; a file of a built-in's name takes precedence.

    A file is read by :func:`flatdesign.files.read_bytes`: a regular file of
    at most :data:`flatdesign.files.DESIGN_FILE_MAX_BYTES` (1 MiB) of UTF-8,
    optionally with a byte-order mark; a FIFO, a device or a directory is
    refused as what it is.

    Raises
    ------
    flatdesign.errors.DesignFileError
        No such file or name (with the closest built-in name), or a file that
        is not a regular UTF-8 file within the size limit.

    Examples
    --------
    >>> src = read_design_source("default")
    >>> src.source, src.path, src.data == src.text.encode()
    ('default.toml', None, True)
    """
    if not isinstance(name_or_path, (str, Path)):
        raise DesignFileError(f"design: expected a file path or a built-in name, got {describe(name_or_path)}")
    name = str(name_or_path)
    if name == "":
        raise DesignFileError(f"design: expected a TOML file path or one of {BUILTIN_DESIGNS}, got an empty string")
    if name in BUILTIN_DESIGNS and not _is_regular_file(name):
        text = builtin_design_text(name)
        return DesignSource(text.encode("utf-8"), text, f"{name}.toml")
    if _missing(name):
        close = difflib.get_close_matches(name, BUILTIN_DESIGNS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise DesignFileError(f"design: expected a TOML file path or one of {BUILTIN_DESIGNS}, "
                              f"got {name!r} (no such file){hint}")
    path = files.check_path("design", name, DesignFileError)
    data = files.read_bytes(path, "design", files.DESIGN_FILE_MAX_BYTES, DesignFileError)
    return DesignSource(data, files.decode_text(data, f"design: {path}", DesignFileError), name, name)


def _is_regular_file(path: str) -> bool:
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except (OSError, ValueError):
        return False


def _missing(path: str) -> bool:
    """True if nothing exists at ``path`` (other failures, e.g. a name too long, are read_bytes's to report)."""
    try:
        os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return True
    except (OSError, ValueError):
        return False
    return False


# --------------------------------------------------------------------------- writing

_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def toml_string(text: str, where: str = "value") -> str:
    """``text`` as a TOML basic string: quote, backslash and every control character escaped.

    Examples
    --------
    >>> print(toml_string('say "hi"\\\\ \\x00 é'))
    "say \\"hi\\"\\\\ \\u0000 é"
    """
    out = ['"']
    for ch in text:
        code = ord(ch)
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04X}")
        elif 0xD800 <= code <= 0xDFFF:
            raise ParameterError(f"{where}: expected text of Unicode scalar values, got the lone surrogate "
                                 f"U+{code:04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else toml_string(key, "key")


def toml_value(value, where: str = "value") -> str:
    """One value as TOML on one line: a bool, an integer, a float (``repr``, exact), a string, an array or a table.

    Examples
    --------
    >>> toml_value([1, 2.5, "a"]), toml_value({"type": "line", "length": 1.0})
    ('[1, 2.5, "a"]', '{type = "line", length = 1.0}')
    """
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f"{where}: expected a finite number, got {value!r}")
        return repr(value)
    if isinstance(value, str):
        return toml_string(value, where)
    if isinstance(value, (tuple, list, np.ndarray)):
        return "[" + ", ".join(toml_value(v, f"{where}[{i}]") for i, v in enumerate(value)) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key(k)} = {toml_value(v, f'{where}.{k}')}" for k, v in value.items()) + "}"
    raise ParameterError(f"{where}: cannot be written as TOML, got {describe(value)}")


def _lines(key: str, value, where: str) -> list:
    """``key = value``; an array of arrays or tables one element a line, a long flat array a few numbers a line."""
    if isinstance(value, (tuple, list, np.ndarray)) and len(value):
        items = [toml_value(v, f"{where}[{i}]") for i, v in enumerate(value)]
        if isinstance(value[0], (tuple, list, np.ndarray, dict)):
            return [f"{_key(key)} = ["] + [f"    {item}," for item in items] + ["]"]
        if len(items) > _NUMBERS_PER_LINE:
            return [f"{_key(key)} = ["] + ["    " + ", ".join(items[i:i + _NUMBERS_PER_LINE]) + ","
                                           for i in range(0, len(items), _NUMBERS_PER_LINE)] + ["]"]
    return [f"{_key(key)} = {toml_value(value, where)}"]


def dump_table(name: str, table: dict) -> str:
    """The table ``[name]`` as TOML text (``name=""``: top-level keys, no header); ``None`` values left out.

    Parameters
    ----------
    name : str
        The table's name (e.g. ``"reference"``).
    table : dict
        Key -> value (bool, number, string, array, or dict for an inline table).

    Returns
    -------
    str
        The text, ending in a newline.
    """
    lines = [f"[{_key(name)}]"] if name else []
    for key, value in table.items():
        if value is not None:
            lines += _lines(key, value, f"{name}.{key}" if name else key)
    return "\n".join(lines) + "\n"


def _reference_table(ref) -> dict:
    kind = next((k for k, cls in REFERENCE_TYPES.items() if type(ref) is cls), None)
    if kind is None:
        raise ParameterError(f"reference: a {type(ref).__name__} has no design-file form "
                             f"(types: {', '.join(REFERENCE_TYPES)})")
    table = {"type": kind}
    for f in dataclasses.fields(ref):
        if f.init and not f.name.startswith("_"):
            table[f.name] = getattr(ref, f.name)
    if isinstance(ref, Composite):  # the class keeps its segments as tuples; the file has tables
        table["segments"] = [{"type": "line", "length": s[1]} if s[0] == "line" else
                             {"type": "arc", "radius": s[1], "angle": s[2]} for s in ref.segments]
    return table


def _controller_table(spec) -> dict:
    required, optional = LOOP_TYPES[spec.type].table_keys()
    table = {"type": spec.type, **{k: getattr(spec, k) for k in required + optional}}
    for key in ("sample_time", "discretization", "guard_floor", "direction", "max_measurement_jump", "speed_bound",
                "integral_limit"):
        table[key] = getattr(spec, key)
    return table


_DISTURBANCE_KEYS = {"none": (), "constant": ("value",), "step": ("value", "time"),
                     "gaussian": ("std", "seed", "bandwidth_hz")}


def design_tables(design) -> dict:
    """The tables of ``design`` as a design file writes them (table name -> key -> value; ``""``: top level).

    Every value the design holds is written, so the tables load back to an
    equal design (a plant loaded from a plant file as ``file``, its absolute
    path); keys the loader derives (the loop's order, the channel and
    state counts) are not.
    """
    dist = design.disturbance
    source = registry.source_of(design.model)  # a plant file's model is written as its file: any process loads it
    plant = {"file": source.path} if source is not None else {"model": design.model.name}
    return {
        "": {"name": design.name, "description": design.description, "duration": design.duration},
        "plant": {**plant, **design.plant.values},
        "reference": _reference_table(design.reference),
        "controller": _controller_table(design.controller),
        "initial": dict(design.initial.values),
        "disturbance": {"type": dist.type, **{k: getattr(dist, k) for k in _DISTURBANCE_KEYS[dist.type]}},
        "measurement_noise": {"std": design.noise.std, "seed": design.noise.seed},
        "sweep": design.sweep.given(),
    }


def dump_design(design) -> str:
    """``design`` as the text of a design file, in a fixed layout: it loads back to an equal design.

    Two designs give the same text exactly when they are equal (floats are
    written with ``repr``, which round-trips), so the text also identifies a
    design built in Python (the C export hashes it).

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
        Any valid design (built-in, loaded or built in Python).

    Returns
    -------
    str
        TOML text: the top-level keys, then ``[plant]``, ``[reference]``,
        ``[controller]``, ``[initial]``, ``[disturbance]``,
        ``[measurement_noise]`` and, if it sets any spread, ``[sweep]``.

    Raises
    ------
    flatdesign.errors.ParameterError
        A reference type without a design-file form (e.g. a ``FunctionReference``).

    Examples
    --------
    >>> from flatdesign.simulation.design import design_from_dict, load_design
    >>> import tomllib
    >>> d = load_design("default")
    >>> design_from_dict(tomllib.loads(dump_design(d))) == d
    True
    """
    return "\n".join(dump_table(name, table) for name, table in design_tables(design).items() if table or not name)
