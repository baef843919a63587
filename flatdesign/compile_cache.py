"""Compile C into shared libraries, cached by content hash: one trusted cache for the whole package.

Used by the C runtime of the exported controller (:mod:`flatdesign.export.c_runtime`)
and by the Monte Carlo kernel (:mod:`flatdesign.simulation.fast_kernel`). The cache key
covers the sources, the headers of the include directories, the flags and the
compiler's identity, so a stale library is never reused.

Trust model
-----------
A library in the cache is code that runs in the calling process, so the
cache only loads what the calling user alone could have written:

* **Cache directory**: ``$FLATDESIGN_CACHE_DIR`` if set (an empty value counts
  as unset), else ``~/.cache/flatdesign``, else a private fallback
  ``<tempdir>/flatdesign-<uid>``. Missing directories are created with mode
  0700. The directory (after resolving symbolic links) must be owned by the
  user and not writable by group or others, and each of its parents must be
  owned by the user or root and not writable by group or others, unless
  sticky like ``/tmp`` (the checks use ``lstat``). An unusable
  ``$FLATDESIGN_CACHE_DIR`` is an error naming it wherever a library is
  needed; where none is (a cached result, below) it is a one-line note on
  stderr, once per process, and the result is computed uncached. An unusable
  ``~/.cache/flatdesign`` silently moves on to the fallback. A
  ``$FLATDESIGN_CACHE_DIR`` you cannot write is usable read-only: trusted,
  complete entries are loaded without a write, and building a missing one is
  an error naming the directory. A pre-existing
  fallback must be a directory of the user with mode 0700; if it is not (a
  squatter), a fresh private temporary directory is used for this process,
  with a one-line note on stderr.
* **Entries**: a library is built under a temporary name, then renamed into
  place atomically, and a sidecar ``<library>.sha256`` (``sha256sum`` format)
  is then written atomically. Before every load the library and its sidecar
  must be regular files (not links) of the user, not writable by group or
  others, and the library's SHA-256 must match: anything else (a truncated or
  corrupt file, a foreign or replaced one, a corrupt sidecar) is rebuilt, with
  a one-line note on stderr; an entry without a sidecar (an older flatdesign
  built it, or a crash came between the two renames) is rebuilt quietly. A
  per-entry lock file serializes concurrent builds of one entry (pytest-xdist
  workers, cluster nodes); a verified entry is loaded without it. Something
  other than a file where the cache writes one (a directory where a source,
  a library or a lock file goes) is an error naming it, never overwritten.
* **Cached results** (:func:`cached_result`: a plant's symbolic derivation,
  seconds of SymPy per process otherwise) are pickles, which run code when
  loaded, so they are held to the same rules as libraries: a regular file of
  the user nobody else can write, in the checked directory, written
  atomically; the file carries the SHA-256 of its payload (anything else is
  recomputed) and the key covers the source of the whole flatdesign package
  and the versions of Python, SymPy, mpmath and NumPy, so a result of other code is
  never reused (a plant with classes of the user's own is not cached at all).
* **A cache shared by several users** (e.g. one directory on a cluster's
  file server) is a trust decision: every user who can write it can run code
  in every other user's sweeps. flatdesign refuses such a directory. Share a
  cache between the nodes of *one* user (same uid, the directory private to
  that user), or give each user their own; the SHA-256 sidecar detects
  damage, it is not a signature against someone who can write the directory.

Examples
--------
>>> cache_dir().is_dir()
True
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
import pickle
import platform
import re
import shutil
import stat
import subprocess
import sys
import tempfile
from functools import cache
from pathlib import Path

from flatdesign.errors import CompilerError
from flatdesign.files import file_kind

__all__ = ["CACHE_ENV", "MATCHING_CFLAGS", "cache_dir", "find_compiler", "build_shared",
           "build_shared_from_source", "verify_entry", "cached_result", "compiler_is_gcc"]

CACHE_ENV = "FLATDESIGN_CACHE_DIR"
#: Flags of every library whose arithmetic must match CasADi's virtual machine
#: (the exported controller's runtime and the Monte Carlo kernel).
#: ``-ffp-contract=off``: no fused multiply-add, so the compiled code performs
#: the same roundings as CasADi on every architecture.
MATCHING_CFLAGS = ("-std=c99", "-O2", "-fPIC", "-ffp-contract=off")

_SIDECAR = ".sha256"
#: An entry without a checksum (built by an older flatdesign, or a crash between the library's rename
#: and its checksum's): rebuilt without a note, since nothing suggests damage.
_NO_SIDECAR = "it has no checksum file"
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
_private_fallbacks: dict = {}  # uid -> per-process directory used when the fallback is squatted
_noted_unusable: set = set()  # $FLATDESIGN_CACHE_DIR values already reported as unusable for cached results


def _uid() -> int:
    return os.getuid()


def _note(text: str) -> None:
    print(f"flatdesign: note: {text}", file=sys.stderr)


def _unsafe_dir(path: Path, uid: int, private_mode: bool = False, writable: bool = True) -> str | None:
    """Why ``path`` (absolute, links resolved) cannot hold trusted code, or ``None`` (``writable``: for building too)."""
    try:
        st = os.lstat(path)
    except OSError as exc:
        return f"cannot inspect it: {exc.strerror}"
    if stat.S_ISLNK(st.st_mode):
        return "it is a symbolic link"
    if not stat.S_ISDIR(st.st_mode):
        return "it is not a directory"
    if st.st_uid != uid:
        return f"it is owned by uid {st.st_uid}, not by you (uid {uid})"
    mode = stat.S_IMODE(st.st_mode)
    if private_mode and mode & 0o077:
        return f"its mode is {mode:04o}, expected 0700"
    if mode & 0o022:
        return f"it is writable by group or others (mode {mode:04o})"
    for parent in path.parents:
        try:
            pst = os.lstat(parent)
        except OSError as exc:
            return f"cannot inspect its parent {parent}: {exc.strerror}"
        if not stat.S_ISDIR(pst.st_mode):
            return f"its parent {parent} is not a directory"
        if pst.st_uid not in (uid, 0):
            return f"its parent {parent} is owned by uid {pst.st_uid}, neither you nor root"
        if pst.st_mode & 0o022 and not pst.st_mode & stat.S_ISVTX:
            return f"its parent {parent} is writable by group or others and not sticky"
    if not os.access(path, os.R_OK | os.X_OK):
        return "it is not readable"
    if writable and not os.access(path, os.W_OK):
        return "it is not writable"
    return None


def _make_private(path: Path) -> str | None:
    """Create ``path`` and its missing parents with mode 0700; resolve links; return why it is unsafe."""
    path = Path(os.path.abspath(path))
    missing = []
    probe = path
    while not os.path.lexists(probe) and probe != probe.parent:
        missing.append(probe)
        probe = probe.parent
    for directory in reversed(missing):
        try:
            os.mkdir(directory, 0o700)
        except FileExistsError:
            pass
        except OSError as exc:
            return f"cannot create {directory}: {exc.strerror}"
    return None


def _checked(path: Path, uid: int, writable: bool = True) -> tuple:
    """``(resolved path, None)`` if ``path`` is usable, else ``(path, reason)``; creates it if missing."""
    reason = _make_private(path)
    if reason:
        return path, reason
    real = Path(os.path.realpath(path))
    return real, _unsafe_dir(real, uid, writable=writable)


def _fallback(uid: int) -> Path:
    base = Path(os.path.realpath(tempfile.gettempdir()))
    path = base / f"flatdesign-{uid}"
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    except OSError:
        pass  # reported by the check below
    reason = _unsafe_dir(path, uid, private_mode=True)
    if reason is None:
        return path
    private = _private_fallbacks.get(uid)
    if private is None or _unsafe_dir(private, uid, private_mode=True):
        # Never trust a directory we cannot verify: compile into a fresh one of our own.
        try:
            private = Path(os.path.realpath(tempfile.mkdtemp(prefix=f"flatdesign-{uid}-")))
        except OSError as exc:
            raise CompilerError(f"{CACHE_ENV}: no usable compile-cache directory (~/.cache/flatdesign and "
                                f"{path} are unusable, and a temporary one cannot be made: {exc.strerror}); "
                                f"set {CACHE_ENV} to a directory of yours") from None
        atexit.register(shutil.rmtree, private, True)
        _private_fallbacks[uid] = private
        _note(f"compile cache: not using {path} ({reason}); compiling into {private} for this run")
    return private


def cache_dir() -> Path:
    """Directory for compiled libraries: checked (see the module's trust model), created if needed.

    Returns
    -------
    pathlib.Path
        Absolute, with symbolic links resolved.

    Raises
    ------
    flatdesign.errors.CompilerError
        If ``$FLATDESIGN_CACHE_DIR`` is set but unusable (the message names it and says why).

    Examples
    --------
    >>> cache_dir().is_dir()
    True
    """
    uid = _uid()
    env = os.environ.get(CACHE_ENV, "")
    if env:
        real, reason = _checked(Path(env), uid, writable=False)  # read-only: its entries may be loaded
        if reason:
            raise CompilerError(f"{CACHE_ENV}: expected a directory of yours that nobody else can write, "
                                f"got {env} ({reason})")
        return real
    try:
        home = Path.home()
    except (RuntimeError, KeyError, OSError):
        home = None
    if home is not None and home.is_absolute():
        real, reason = _checked(home / ".cache" / "flatdesign", uid)
        if reason is None:
            return real
    return _fallback(uid)


def find_compiler(cc: str | None = None) -> str:
    """Path of the C compiler: ``cc`` argument, ``$CC`` or ``cc``."""
    name = cc or os.environ.get("CC") or "cc"
    path = shutil.which(name)
    if path is None:
        raise CompilerError(f"CC: no C compiler {name!r} found on PATH (set CC or install gcc or clang)")
    return path


def compiler_is_gcc(cc: str | None = None) -> bool:
    """Whether the C compiler (:func:`find_compiler`) is GCC, so GCC-only flags may be given to it.

    Examples
    --------
    >>> isinstance(compiler_is_gcc(), bool)
    True
    """
    identity = _compiler_identity(find_compiler(cc))
    return "Free Software Foundation" in identity and "clang" not in identity.lower()


@cache
def _compiler_identity(path: str) -> str:
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
        return path + "\n" + out.stdout
    except (OSError, subprocess.SubprocessError):
        return path


def _owned_regular(st, uid) -> str | None:
    if stat.S_ISLNK(st.st_mode):
        return "a symbolic link"
    if not stat.S_ISREG(st.st_mode):
        return "not a regular file"
    if st.st_uid != uid:
        return f"owned by uid {st.st_uid}, not by you"
    if st.st_mode & 0o022:
        return f"writable by group or others (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def _read_verified(path: Path, uid: int, limit: int | None = None):
    """``(bytes, None)`` of a regular file of ``uid`` nobody else can write, else ``(None, reason)``."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        return None, "missing"
    except OSError as exc:
        try:
            reason = _owned_regular(os.lstat(path), uid)
        except OSError:
            reason = None
        return None, reason or f"unreadable: {exc.strerror}"
    try:
        reason = _owned_regular(os.fstat(fd), uid)
        if reason:
            return None, reason
        with os.fdopen(os.dup(fd), "rb") as fh:
            return fh.read() if limit is None else fh.read(limit), None
    finally:
        os.close(fd)


def verify_entry(library) -> str | None:
    """Why the cached ``library`` must not be loaded, or ``None`` if it may.

    ``"missing"`` if there is no such file; otherwise a short reason (not a
    regular file of yours, writable by others, no checksum file, a corrupt
    one, SHA-256 mismatch).

    Examples
    --------
    >>> verify_entry(cache_dir() / "no-such-library.so")
    'missing'
    """
    library = Path(library)
    uid = _uid()
    data, reason = _read_verified(library, uid)
    if reason == "missing":
        return reason
    if reason:
        return f"the library is {reason}"
    side, reason = _read_verified(library.with_name(library.name + _SIDECAR), uid, limit=4096)
    if reason == "missing":
        return _NO_SIDECAR
    if reason:
        return f"its checksum file is {reason}"
    expected = side.split(b" ", 1)[0].strip()
    if not re.fullmatch(rb"[0-9a-f]{64}", expected):
        return "its checksum file is corrupt"
    if hashlib.sha256(data).hexdigest().encode() != expected:
        return "SHA-256 mismatch: the library is truncated or was modified"
    return None


@contextlib.contextmanager
def _entry_lock(directory: Path, entry: str):
    """Exclusive lock of one cache entry across threads and processes (``flock`` on a lock file)."""
    try:
        import fcntl  # POSIX only
    except ImportError:  # pragma: no cover - not POSIX: no cross-process lock
        yield
        return
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    lock = directory / f".{entry}.lock"
    try:
        fd = os.open(lock, flags, 0o600)
    except OSError as exc:
        raise CompilerError(f"{CACHE_ENV}: cannot build {entry} in {directory}: expected its lock file {lock} "
                            f"to be a file it can open, got {_what_is(lock, exc)}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _what_is(path: Path, exc: OSError) -> str:
    """What stopped a write to ``path``: something other than a regular file there, or the error's reason."""
    try:
        st = os.lstat(path)
    except OSError:
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode):
        return f"{file_kind(st.st_mode)} there (remove it)"
    return exc.strerror or type(exc).__name__


def _cache_write_error(path: Path, exc: OSError) -> CompilerError:
    return CompilerError(f"{CACHE_ENV}: cannot write {path} in the compile cache: {_what_is(path, exc)}")


def _write_private(path: Path, data: bytes, mode: int = 0o600) -> None:
    """Atomically replace ``path`` by a file of ``data`` with ``mode``."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            os.fchmod(fh.fileno(), mode)
        os.replace(tmp, path)
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise CompilerError(f"name: expected a library stem of letters, digits, '_', '.', '-', got {name!r}")
    return name


def build_shared(sources, include_dirs=(), cflags=MATCHING_CFLAGS, cc: str | None = None,
                 ldflags=("-lm",), name: str = "libfd") -> Path:
    """Compile ``sources`` together into a cached, verified shared library and return its path.

    A cached library is loaded only after :func:`verify_entry` accepts it;
    otherwise it is rebuilt (a one-line note on stderr says why, unless it
    was simply missing or had no checksum file yet).

    Parameters
    ----------
    sources : sequence of path-like
        C files compiled together.
    include_dirs : sequence of path-like
        ``-I`` directories; their ``*.h`` files are part of the cache key.
    cflags, ldflags : sequence of str
        Compiler and linker flags (``-shared`` is added).
    cc : str, optional
        Compiler; default :func:`find_compiler`.
    name : str
        Stem of the library file.

    Raises
    ------
    flatdesign.errors.CompilerError
        If the compiler is missing or fails (its diagnostics are in the
        message), or the cache directory is unusable.
    """
    name = _check_name(name)
    compiler = find_compiler(cc)
    sources = [Path(s).resolve() for s in sources]
    include_dirs = [Path(d).resolve() for d in include_dirs]
    digest = hashlib.sha256(_compiler_identity(compiler).encode())
    digest.update("\0".join([*cflags, *ldflags]).encode())
    headers = sorted({h for d in include_dirs for h in d.glob("*.h")})
    for path in [*sources, *headers]:
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    directory = cache_dir()
    target = directory / f"{name}-{digest.hexdigest()[:20]}.so"
    if verify_entry(target) is None:  # complete and trusted: no lock, no write (a read-only cache works)
        return target
    with _entry_lock(directory, target.name):
        reason = verify_entry(target)
        if reason is None:
            return target
        if os.path.isdir(target) and not os.path.islink(target):  # never replaced (a rename cannot)
            raise _cache_write_error(target, IsADirectoryError())
        if reason not in ("missing", _NO_SIDECAR):
            _note(f"compile cache: rebuilding {target} ({reason})")
        try:
            fd, tmp = tempfile.mkstemp(suffix=".so.tmp", prefix=f".{name}-", dir=directory)
        except OSError as exc:
            raise CompilerError(f"{CACHE_ENV}: cannot build {target.name} in {directory} "
                                f"({exc.strerror or exc})") from None
        os.close(fd)
        cmd = [compiler, *cflags, "-shared", *[f"-I{d}" for d in include_dirs],
               *map(str, sources), "-o", tmp, *ldflags]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise CompilerError(f"CC: {' '.join(cmd)} failed: {proc.stderr.strip()[:2000]}")
            os.chmod(tmp, 0o700)  # the linker may have applied a group-writable umask
            with open(tmp, "rb") as fh:
                checksum = hashlib.sha256(fh.read()).hexdigest()
            try:
                os.replace(tmp, target)  # atomic: readers see either no file or a complete one
            except OSError as exc:
                raise _cache_write_error(target, exc) from None
        finally:
            if os.path.lexists(tmp):
                os.unlink(tmp)
        # Written after the library: a crash in between leaves an entry that is rebuilt, never trusted.
        sidecar = target.with_name(target.name + _SIDECAR)
        try:
            _write_private(sidecar, f"{checksum}  {target.name}\n".encode())
        except OSError as exc:
            raise _cache_write_error(sidecar, exc) from None
    return target


def build_shared_from_source(source: str, name: str, cflags=MATCHING_CFLAGS,
                             cc: str | None = None, libraries=()) -> Path:
    """:func:`build_shared` of one C translation unit given as text.

    The source is kept in the cache directory (content-addressed); an existing
    copy is used only if it is a file of the user with exactly this content.
    ``libraries`` are static archives (``.a``) linked in after it; their
    content is part of the cache key, like a source's.

    Examples
    --------
    >>> import ctypes
    >>> lib = ctypes.CDLL(str(build_shared_from_source("int fd_answer(void) { return 42; }", "answer")))
    >>> lib.fd_answer()
    42
    """
    name = _check_name(name)
    data = source.encode()
    digest = hashlib.sha256(data).hexdigest()[:20]
    directory = cache_dir()
    path = directory / f"{name}-{digest}.c"
    existing, _ = _read_verified(path, _uid(), limit=len(data) + 1)
    if existing != data:
        try:
            _write_private(path, data)
        except OSError as exc:
            raise _cache_write_error(path, exc) from None
    return build_shared([path, *libraries], cflags=cflags, cc=cc, name=name)


#: Largest cached result read back (a derivation is a few kB).
MAX_RESULT_BYTES = 16 * 2**20


@cache
def _code_identity() -> bytes:
    """SHA-256 of the flatdesign package's Python source and the versions it runs on."""

    import mpmath  # a utility stays light: their versions only for a cache key
    import numpy
    import sympy
    root = Path(__file__).resolve().parent
    versions = [platform.python_version(), sympy.__version__, mpmath.__version__, numpy.__version__]
    digest = hashlib.sha256("\0".join(versions).encode())
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.digest()


def cached_result(name: str, key: bytes, compute, expected_type):
    """``compute()``, computed once per ``key`` for every process: its pickle kept in the cache directory.

    The entry is ``<name>-<hash>.pickle`` under :func:`cache_dir` (see the
    trust model: it is loaded only if it is a regular file of the user that
    nobody else can write and its payload matches the SHA-256 it carries),
    keyed by ``key`` and the package's code (:func:`_code_identity`). A
    result that cannot be pickled, or a cache that cannot be written, is
    simply not kept; an unusable cache directory (:func:`cache_dir` refuses
    it) is not used either, with a one-line note on stderr once per process.

    Examples
    --------
    >>> cached_result("answer", b"6*7", lambda: 42, int)
    42
    """
    name = _check_name(name)
    digest = hashlib.sha256(_code_identity() + b"\0" + key).hexdigest()[:24]
    try:
        path = cache_dir() / f"{name}-{digest}.pickle"
    except CompilerError as exc:  # no usable cache directory: a result needs none (code does: an error there)
        env = os.environ.get(CACHE_ENV, "")
        if env not in _noted_unusable:
            _noted_unusable.add(env)
            _note(f"{exc}; cached results are computed without it")
        return compute()
    data, _ = _read_verified(path, _uid(), limit=MAX_RESULT_BYTES + 33)
    if data is not None and 32 < len(data) <= MAX_RESULT_BYTES + 32 and hashlib.sha256(data[32:]).digest() == data[:32]:
        try:  # the user's own private, checksummed entry (trust model)
            value = pickle.loads(data[32:])  # noqa: S301
        except Exception:  # noqa: BLE001 - e.g. a class renamed since: computed again, never an error
            value = None
        if isinstance(value, expected_type):
            return value
    value = compute()
    try:
        payload = pickle.dumps(value, protocol=4)
    except (pickle.PicklingError, TypeError, AttributeError):
        return value
    if len(payload) <= MAX_RESULT_BYTES:
        with contextlib.suppress(OSError):
            _write_private(path, hashlib.sha256(payload).digest() + payload)
    return value
