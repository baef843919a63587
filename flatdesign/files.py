"""Reading user-supplied files and writing output files: the one home for both.

Reading (:func:`read_text`) accepts regular files only: a FIFO, a device, a
directory or a socket is reported as what it is, without being opened for
reading (a FIFO is never waited on, ``/dev/zero`` never read). The size is
capped, and the cap holds even if the file grows while it is read. The text
is UTF-8, with an optional byte-order mark (some Windows editors write one).

Caps, each documented where a command reads such a file:

* :data:`DESIGN_FILE_MAX_BYTES` (1 MiB) for TOML design files: the built-in
  designs are about 2 kB;
* :data:`PLANT_FILE_MAX_BYTES` (1 MiB) for plant files (Python source);
* :data:`PART_FILE_MAX_BYTES` (256 MiB) for the JSON part files of
  ``sweep --chunk``: about 380 000 runs of about 700 bytes each (parsed, about
  1 kB of memory each);
* :data:`MAX_NESTING` (32) levels of tables, arrays or objects in TOML
  (:func:`parse_toml`; the document's root table counts as one) and JSON
  (:func:`flatdesign.jsonio.loads`); the designs and part files use at most 3.

Writing (:func:`write_bytes_atomic`, :func:`write_text_atomic`) goes to a temporary file in the target's
directory, then :func:`os.replace` puts it in place: a reader sees the old
file or the new one, never half of one. The target must be a regular file or
not exist yet; a symbolic link is refused rather than written through, so a
write never leaves the directory it names. :func:`check_writable` lets a
command fail before a long computation, not after it; :func:`prepare_directory`
does the same for an output directory (created with its parents).

Every failure raises the error class the caller passes (a
:class:`~flatdesign.errors.FlatdesignError`), with a message that names the
argument (``what``), the path, what was expected and what was found.

Examples
--------
>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> write_text_atomic(d / "a.toml", "x = 1\\n").name
'a.toml'
>>> read_text(d / "a.toml", "design", DESIGN_FILE_MAX_BYTES)
'x = 1\\n'
>>> parse_toml("x = 1", "design")
{'x': 1}
>>> read_text(d, "design", DESIGN_FILE_MAX_BYTES)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
flatdesign.errors.ParameterError: design: ...: expected a regular file, got a directory
"""

from __future__ import annotations

import os
import re
import stat
import tempfile
import tomllib
from pathlib import Path

from flatdesign.errors import OutputPathError, ParameterError

__all__ = ["DESIGN_FILE_MAX_BYTES", "PLANT_FILE_MAX_BYTES", "PART_FILE_MAX_BYTES", "MAX_NESTING", "file_kind", "check_path",
           "check_not_an_input", "same_file",
           "read_text", "parse_toml", "nesting_depth", "check_writable", "write_bytes_atomic",
           "write_text_atomic", "prepare_directory"]

DESIGN_FILE_MAX_BYTES = 1 << 20
#: Largest plant file (Python source) read: the built-in plants are 5 to 15 kB.
PLANT_FILE_MAX_BYTES = 1 << 20
PART_FILE_MAX_BYTES = 256 << 20
MAX_NESTING = 32

_READ_BLOCK = 1 << 20
_BOM = b"\xef\xbb\xbf"


def _size_text(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 and n % (1 << 20) == 0 else f"{n} bytes"


def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, as a message reads it.

    Examples
    --------
    >>> import os
    >>> file_kind(os.stat("/").st_mode)
    'a directory'
    """
    for test, text in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a directory"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return text
    return "a special file"


def check_path(what: str, path, error=ParameterError, noun: str = "file path") -> Path:
    """``path`` as a :class:`~pathlib.Path` if it is a non-empty path without NUL characters.

    ``noun`` names what is expected in the message (``"file path"``, ``"directory path"``).

    Examples
    --------
    >>> check_path("output", "")
    Traceback (most recent call last):
    ...
    flatdesign.errors.ParameterError: output: expected a file path, got an empty string
    """
    if isinstance(path, bytes) or not isinstance(path, (str, os.PathLike)):
        raise error(f"{what}: expected a {noun}, got {type(path).__name__}")
    text = os.fspath(path)
    if not isinstance(text, str):
        raise error(f"{what}: expected a {noun}, got {type(text).__name__}")
    if text == "":
        raise error(f"{what}: expected a {noun}, got an empty string")
    if "\0" in text:
        raise error(f"{what}: expected a {noun}, got one with a NUL character")
    if noun == "file path" and text.endswith(("/", os.sep)):  # Path() would drop the slash: "out/" is "out"
        raise error(f"{what}: expected a {noun}, got {text[-60:]!r}, which ends in '/' (a directory)")
    return Path(text)


def _os_reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def read_text(path, what: str, max_bytes: int, error=ParameterError) -> str:
    """Text of the regular file ``path``: at most ``max_bytes`` bytes of UTF-8 (optional BOM dropped).

    The bytes are read by :func:`read_bytes` and decoded by :func:`decode_text`.

    Parameters
    ----------
    path : str or path-like
    what : str
        Argument name used in messages (e.g. ``"design"``).
    max_bytes : int
        Size cap; a larger file (or one that grows past it) is an error.
    error : type
        Exception class raised on failure.

    Raises
    ------
    error
        No such file, not a regular file (FIFO, device, directory, socket),
        larger than ``max_bytes``, not UTF-8, or unreadable.
    """
    p = check_path(what, path, error)
    return decode_text(read_bytes(p, what, max_bytes, error), f"{what}: {p}", error)


def untrusted_reason(st, uid: int | None = None) -> str | None:
    """Why a file or directory of status ``st`` is not safe to run code from, or None.

    Safe: owned by the user (or root) and writable by nobody else; a directory
    writable by others only with the sticky bit (``/tmp``: no one can replace
    another's file there).
    """
    uid = os.getuid() if uid is None else uid
    if st.st_uid not in (uid, 0):
        return f"owned by another user (uid {st.st_uid})"
    if stat.S_ISDIR(st.st_mode) and st.st_mode & stat.S_ISVTX:
        return None
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"writable by others (mode {stat.S_IMODE(st.st_mode):04o}; chmod go-w)"
    return None


def read_bytes(path, what: str, max_bytes: int, error=ParameterError, trusted: bool = False) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` (read once, as :func:`read_text` reads them).

    ``trusted=True`` is for files whose content runs as code: the file (checked on the
    descriptor it is read from) and its directory must pass :func:`untrusted_reason`.

    Raises
    ------
    error
        No such file, not a regular file (FIFO, device, directory, socket),
        larger than ``max_bytes``, unreadable, or (``trusted``) open to others.
    """
    p = check_path(what, path, error)
    try:
        st = os.stat(p)  # before opening: a FIFO is never opened, a device never read
    except FileNotFoundError:
        raise error(f"{what}: {p}: no such file") from None
    except OSError as exc:
        raise error(f"{what}: {p}: cannot read it ({_os_reason(exc)})") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{what}: {p}: expected a regular file, got {file_kind(st.st_mode)}")
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(p, flags)  # O_NONBLOCK: should the path become a FIFO meanwhile, never block
    except OSError as exc:
        raise error(f"{what}: {p}: cannot read it ({_os_reason(exc)})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{what}: {p}: expected a regular file, got {file_kind(st.st_mode)}")
        if trusted:
            parent = p.resolve().parent
            for where, status in ((p, st), (parent, os.stat(parent))):
                reason = untrusted_reason(status)
                if reason:
                    raise error(f"{what}: {where}: refused: its code would run as you, and it is {reason}")
        too_big = error(f"{what}: {p}: expected a file of at most {_size_text(max_bytes)}, got a larger one")
        if st.st_size > max_bytes:
            raise too_big
        blocks, left = [], max_bytes + 1  # one byte more than allowed tells a file that grew
        while left > 0:
            block = os.read(fd, min(left, _READ_BLOCK))
            if not block:
                break
            blocks.append(block)
            left -= len(block)
        if left <= 0:
            raise too_big
    except OSError as exc:
        raise error(f"{what}: {p}: cannot read it ({_os_reason(exc)})") from None
    finally:
        os.close(fd)
    return b"".join(blocks)


def decode_text(data: bytes, where: str, error=ParameterError) -> str:
    """``data`` as UTF-8 text, an optional byte-order mark dropped; ``where`` prefixes the error.

    Examples
    --------
    >>> decode_text(b"\\xef\\xbb\\xbfa = 1", "design")
    'a = 1'
    """
    if data.startswith(_BOM):
        data = data[len(_BOM):]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{where}: expected UTF-8 text, got the byte 0x{data[exc.start]:02x} "
                    f"at offset {exc.start}") from None


# A dotted key of more than MAX_NESTING parts (bare or quoted). tomllib's cost is quadratic in
# the number of parts (100 000 parts need > 4 GB), so such keys are refused before parsing.
# The pattern ignores TOML's lexical context: a string or comment holding 33 dot-separated
# words is refused too, which a design file never needs.
_KEY_PART = r"""(?:[A-Za-z0-9_-]+|"(?:[^"\\\n]|\\.)*"|'[^'\n]*')"""


def _dotted_chain(parts: int):
    # The look-behind starts a match only where a key can start: linear time, not quadratic.
    return re.compile(r"""(?<![A-Za-z0-9_.'"-])""" + _KEY_PART
                      + r"(?:[ \t]*\.[ \t]*" + _KEY_PART + r"){" + str(parts - 1) + ",}")


_LONG_KEY = _dotted_chain(MAX_NESTING + 1)


def nesting_depth(value) -> int:
    """Levels of dicts and lists in ``value`` (a scalar is 0), computed without recursion.

    Examples
    --------
    >>> nesting_depth({"a": [1, {"b": 2}]}), nesting_depth(3)
    (3, 0)
    """
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, level = stack.pop()
        if isinstance(item, dict):
            children = item.values()
        elif isinstance(item, list):
            children = item
        else:
            continue
        deepest = max(deepest, level)
        stack.extend((child, level + 1) for child in children if isinstance(child, (dict, list)))
    return deepest


def parse_toml(text: str, what: str, error=ParameterError, max_depth: int = MAX_NESTING) -> dict:
    """``tomllib.loads(text)`` with nesting capped at ``max_depth``; every failure is one ``error``.

    The structure is checked before parsing (no dotted key of more than
    ``max_depth`` parts) and after it (no more than ``max_depth`` levels of
    tables and arrays); a nesting that exhausts the parser's recursion is
    refused too. Integers beyond Python's 4300-digit conversion limit are
    refused with the parser's reason.

    Examples
    --------
    >>> parse_toml("a.b.c = 1", "design")
    {'a': {'b': {'c': 1}}}
    >>> parse_toml("x = " + "[" * 40 + "]" * 40, "design")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    flatdesign.errors.ParameterError: design: expected tables and arrays nested at most 32 deep, got ...
    """
    if not isinstance(text, str):
        raise error(f"{what}: expected TOML text, got {type(text).__name__}")
    pattern = _LONG_KEY if max_depth == MAX_NESTING else _dotted_chain(max_depth + 1)
    match = pattern.search(text)
    if match:
        line = text.count("\n", 0, match.start()) + 1
        raise error(f"{what}: expected dotted keys of at most {max_depth} parts, got a longer one "
                    f"at line {line}")
    deeper = error(f"{what}: expected tables and arrays nested at most {max_depth} deep, got deeper nesting")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what}: invalid TOML: {exc}") from None
    except RecursionError:
        raise deeper from None
    except ValueError as exc:  # e.g. an integer beyond the int max str digits limit
        raise error(f"{what}: invalid TOML value: {str(exc).split(';')[0]}") from None
    if nesting_depth(data) > max_depth:
        raise deeper
    return data


def _umask() -> int:
    try:  # Linux: read it without changing it (os.umask would race with other threads)
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _check_target(p: Path, what: str, error):
    """The target must not exist, or be a regular file (never a link, a directory or a device)."""
    try:
        st = os.lstat(p)
    except (FileNotFoundError, NotADirectoryError):  # the parent check says which
        return
    except OSError as exc:
        raise error(f"{what}: {p}: cannot write it ({_os_reason(exc)})") from None
    if stat.S_ISLNK(st.st_mode):
        raise error(f"{what}: {p}: expected a regular file, got a symbolic link (not written through; "
                    "give the link's target instead)")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{what}: {p}: expected a regular file path, got {file_kind(st.st_mode)}")


def _parent(p: Path, what: str, error) -> Path:
    parent = p.parent
    try:
        st = os.stat(parent)
    except FileNotFoundError:
        raise error(f"{what}: {p}: no such directory {str(parent)!r}") from None
    except OSError as exc:
        raise error(f"{what}: {p}: cannot write it ({_os_reason(exc)})") from None
    if not stat.S_ISDIR(st.st_mode):
        raise error(f"{what}: {p}: expected a directory for {str(parent)!r}, got {file_kind(st.st_mode)}")
    return parent


def _probe_write(directory: Path, message: str, error) -> None:
    """Create and remove a temporary file in ``directory``: fail with ``message (reason)`` if it cannot be."""
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=".flatdesign-probe-", suffix=".tmp")
    except OSError as exc:
        raise error(f"{message} ({_os_reason(exc)})") from None
    os.close(fd)
    os.unlink(tmp)


def check_writable(path, what: str = "output", error=OutputPathError) -> Path:
    """Fail now if :func:`write_bytes_atomic` could not write ``path`` (probed with a temporary file).

    Examples
    --------
    >>> check_writable("/no/such/dir/out.json")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    flatdesign.errors.OutputPathError: output: /no/such/dir/out.json: no such directory '/no/such/dir'
    """
    p = check_path(what, path, error)
    _check_target(p, what, error)
    _probe_write(_parent(p, what, error), f"{what}: {p}: cannot write it", error)
    return p


def same_file(a, b) -> bool:
    """True when the paths ``a`` and ``b`` name one file: the same path, or a hard or symbolic link to it."""
    a, b = os.fspath(a), os.fspath(b)
    if os.path.abspath(a) == os.path.abspath(b):
        return True
    try:
        return os.path.samefile(a, b)  # another name of one file (a hard or symbolic link)
    except OSError:  # one of them does not exist (yet)
        return False


def check_not_an_input(flag: str, path, inputs, error=ParameterError) -> None:
    """Refuse an output ``path`` that names one of the command's input files: writing it would destroy it.

    ``inputs`` holds ``(flag, path)`` pairs; a path that is no existing file (a built-in design's
    name, say) is no input to protect. ``flag`` names the output's option in the message.

    Parameters
    ----------
    flag : str
        The output's option, e.g. ``"--output"``.
    path : str or os.PathLike
        The output file.
    inputs : iterable of (str, str or os.PathLike or None)
        The input options and their paths (None: not given).
    error : type
        The exception raised.

    Examples
    --------
    >>> check_not_an_input("--output", os.__file__, [("--design", os.__file__)])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    flatdesign.errors.ParameterError: output: expected a file other than the --design file, got --output ...
    >>> check_not_an_input("--output", "result.json", [("--design", "default")])  # a built-in name: no file
    """
    out = os.fspath(path)
    for in_flag, in_path in inputs:
        if in_path is None or not os.path.isfile(in_path):
            continue
        if same_file(out, in_path):
            raise error(f"{flag.lstrip('-')}: expected a file other than the {in_flag} file, got {flag} {out} and "
                        f"{in_flag} {os.fspath(in_path)} (writing it would replace it)")


def write_bytes_atomic(path, data: bytes, what: str = "output", error=OutputPathError) -> Path:
    """Write ``data`` to ``path`` atomically: temporary file in the same directory, then rename.

    The target must be a regular file or not exist yet, checked before the
    write and again just before the rename (a symbolic link or directory
    created meanwhile is not replaced). The new file gets the usual
    permissions (``0o666`` less the umask). The temporary file is removed if
    anything fails (a full disk, for example).

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.
    data : bytes
        Its new content.
    what : str
        The argument named in error messages.
    error : type
        The exception raised.

    Returns
    -------
    pathlib.Path
        ``path``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.bin"
    >>> write_bytes_atomic(p, b"\\x00\\x01").read_bytes()
    b'\\x00\\x01'
    """
    p = check_path(what, path, error)
    _check_target(p, what, error)
    parent = _parent(p, what, error)
    try:
        fd, tmp = tempfile.mkstemp(dir=parent, prefix="." + p.name[:40] + ".", suffix=".tmp")
    except OSError as exc:
        raise error(f"{what}: {p}: cannot write it ({_os_reason(exc)})") from None
    try:
        try:
            os.fchmod(fd, 0o666 & ~_umask())
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        _check_target(p, what, error)  # a link or directory created meanwhile is not replaced
        os.replace(tmp, p)
    except OSError as exc:
        raise error(f"{what}: {p}: cannot write it ({_os_reason(exc)})") from None
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)
    return p


def write_text_atomic(path, text: str, what: str = "output", error=OutputPathError) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically, as :func:`write_bytes_atomic` does.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return write_bytes_atomic(path, text.encode("utf-8"), what, error)


def prepare_directory(path, what: str = "out", error=OutputPathError) -> Path:
    """Create the directory ``path`` (and its parents) if needed, and check that files can be created in it.

    An empty path (which would mean the current directory), an existing
    file that is not a directory, or a directory that cannot be created or
    written is one ``error`` naming ``what`` and the path.

    Examples
    --------
    >>> prepare_directory("/etc/passwd")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    flatdesign.errors.OutputPathError: out: /etc/passwd: expected a directory, got a regular file
    """
    p = check_path(what, path, error, "directory path")
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:  # e.g. a parent that is a file (ENOTDIR), a name too long
        raise error(f"{what}: {p}: cannot create it ({_os_reason(exc)})") from None
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise error(f"{what}: {p}: expected a directory, got {file_kind(st.st_mode)}")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # a parent (or the path, meanwhile) is not a directory
        raise error(f"{what}: {p}: cannot create it (a part of the path is a file, not a directory)") from None
    except OSError as exc:
        raise error(f"{what}: {p}: cannot create it ({_os_reason(exc)})") from None
    _probe_write(p, f"{what}: {p}: cannot write in it", error)
    return p
