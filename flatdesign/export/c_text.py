"""Text that reaches generated C: comments, identifiers, string literals and numbers.

Every string the export writes into C goes through one of these functions, so
no design name, description, plant or parameter name can change what the C
compiler sees outside a comment:

* :func:`comment` makes any text safe inside a ``/* ... */`` comment: no
  ``*/`` (which would end it), no ``/*`` (``-Wcomment``), no backslash (a
  backslash-newline splices lines), no ``??`` (trigraphs: ``??/`` is a
  backslash under ``-std=c99``), no line break and only printable ASCII; any
  other character is written as ``<U+XXXX>``. The result is checked again
  before it is returned.
* :func:`identifier` accepts a C identifier only (ASCII letters, digits and
  ``_``, not a C keyword, not reserved), else raises :class:`ExportError`.
* :func:`string_literal` writes a string literal from a restricted alphabet
  (letters, digits and ``_ . - + / ^ * =`` and space), refusing anything else.
* :func:`real_literal` writes a number as a C floating literal that reads
  back to the same double (``repr`` is the shortest round trip), with the
  ``f`` suffix in single precision.

Examples
--------
>>> comment("evil */ int x; /* ??/")
'evil * / int x; / * ?<U+003F>/'
>>> identifier("gain_max", "parameter")
'gain_max'
>>> real_literal(0.033, use_float=True)
'0.033f'
"""

from __future__ import annotations

import math
import re

from flatdesign.errors import ExportError, describe

__all__ = ["comment", "identifier", "string_literal", "real_literal", "C_KEYWORDS"]

#: C99 keywords (and the C11 ones a C99 compiler may still reserve).
C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern float for goto
if inline int long register restrict return short signed sizeof static struct switch typedef union unsigned
void volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic _Generic _Noreturn _Static_assert
_Thread_local""".split())
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,62}")
_SAFE_COMMENT_CHARS = frozenset(chr(c) for c in range(0x20, 0x7F)) - {"\\"}
_STRING_CHARS = re.compile(r"[A-Za-z0-9_.\-+/^*= ]*")
#: A comment longer than this is cut (with a marker): headers stay readable.
MAX_COMMENT = 2000


def comment(text, max_length: int = MAX_COMMENT) -> str:
    """``text`` made safe for the inside of a C block comment (see the module docstring).

    Examples
    --------
    >>> comment("a\\\\\\nb")
    'a<U+005C><U+000A>b'
    """
    text = str(text)
    cut = len(text) > max_length
    text = text[:max_length]
    out = []
    for ch in text:
        out.append(ch if ch in _SAFE_COMMENT_CHARS else f"<U+{ord(ch):04X}>")
    safe = "".join(out)
    # Pairs that mean something to the preprocessor inside a comment; replacing
    # until none is left also catches overlaps such as "*/*/" or "???".
    while True:
        fixed = safe.replace("*/", "* /").replace("/*", "/ *").replace("??", "?<U+003F>")
        if fixed == safe:
            break
        safe = fixed
    if cut:
        safe += " [...]"
    if "*/" in safe or "/*" in safe or "??" in safe or "\\" in safe or any(c not in _SAFE_COMMENT_CHARS for c in safe):
        raise ExportError(f"comment: could not make {describe(text)} safe for C")  # unreachable by construction
    return safe


def identifier(name, what: str) -> str:
    """``name`` if it is a usable C identifier, else :class:`ExportError` naming ``what``.

    Reserved: C keywords, names starting with ``_`` and a capital or two
    underscores (the implementation's), and the ``fd``/``FD`` namespaces of the
    export itself are the caller's business.
    """
    if not isinstance(name, str) or not _IDENTIFIER.fullmatch(name):
        raise ExportError(f"{what}: expected a C identifier (ASCII letters, digits and '_', at most 63, not "
                          f"starting with a digit), got {describe(name)}")
    if name in C_KEYWORDS or name.startswith("__") or re.match(r"_[A-Z]", name):
        raise ExportError(f"{what}: {name!r} is a C keyword or a name reserved by the C standard")
    return name


def string_literal(text, what: str) -> str:
    """``"text"`` for a C string literal, from a restricted alphabet (no quotes, backslashes, ``%`` or ``??``)."""
    if not isinstance(text, str) or not _STRING_CHARS.fullmatch(text) or len(text) > 200:
        raise ExportError(f"{what}: expected at most 200 of letters, digits, space and _ . - + / ^ * =, "
                          f"got {describe(text)}")
    return f'"{text}"'


def real_literal(value, use_float: bool = False) -> str:
    """A C literal of ``value`` that round-trips (``repr`` is the shortest exact decimal)."""
    value = float(value)
    if not math.isfinite(value):
        raise ExportError(f"value: expected a finite number for a C literal, got {value!r}")
    text = repr(value)
    if "." not in text and "e" not in text:
        text += ".0"
    return text + ("f" if use_float else "")
