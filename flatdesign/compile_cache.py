"""Compile C into shared libraries, cached by content hash: one cache for the whole package.

Used by the C runtime of the exported controller (:mod:`flatdesign.export.c_runtime`)
and by the Monte Carlo kernel (:mod:`flatdesign.simulation.fast_kernel`). The cache key
covers the sources, the headers of the include directories, the flags and the
compiler's identity, so a stale library is never reused. A library is written
under a temporary name and renamed atomically, so concurrent builds (pytest-xdist
workers, cluster nodes sharing the cache) are safe.

Cache directory: ``$FLATDESIGN_CACHE_DIR``, else ``~/.cache/flatdesign``, else
a per-user temporary directory.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

from flatdesign.errors import CompilerError

CACHE_ENV = "FLATDESIGN_CACHE_DIR"
#: Flags of every library whose arithmetic must match CasADi's virtual machine
#: (the exported controller's runtime and the Monte Carlo kernel).
#: ``-ffp-contract=off``: no fused multiply-add, so the compiled code performs
#: the same roundings as CasADi on every architecture.
MATCHING_CFLAGS = ("-std=c99", "-O2", "-fPIC", "-ffp-contract=off")


def cache_dir() -> Path:
    """Directory for compiled libraries (created if needed).

    Examples
    --------
    >>> cache_dir().is_dir()
    True
    """
    candidates = []
    if os.environ.get(CACHE_ENV):
        candidates.append(Path(os.environ[CACHE_ENV]))
    candidates.append(Path.home() / ".cache" / "flatdesign")
    candidates.append(Path(tempfile.gettempdir()) / f"flatdesign-{os.getuid() if hasattr(os, 'getuid') else 0}")
    for path in candidates:
        try:
            path.mkdir(parents=True, exist_ok=True)
            if os.access(path, os.W_OK):
                return path
        except OSError:
            continue
    raise CompilerError(f"{CACHE_ENV}: no writable cache directory among {[str(p) for p in candidates]}")


def find_compiler(cc: str | None = None) -> str:
    """Path of the C compiler: ``cc`` argument, ``$CC`` or ``cc``."""
    name = cc or os.environ.get("CC") or "cc"
    path = shutil.which(name)
    if path is None:
        raise CompilerError(f"CC: no C compiler {name!r} found on PATH (set CC or install gcc or clang)")
    return path


@lru_cache(maxsize=None)
def _compiler_identity(path: str) -> str:
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
        return path + "\n" + out.stdout
    except (OSError, subprocess.SubprocessError):
        return path


def build_shared(sources, include_dirs=(), cflags=MATCHING_CFLAGS, cc: str | None = None,
                 ldflags=("-lm",), name: str = "libfd") -> Path:
    """Compile ``sources`` together into a cached shared library and return its path.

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
        If the compiler is missing or fails (its diagnostics are in the message).
    """
    compiler = find_compiler(cc)
    sources = [Path(s).resolve() for s in sources]
    include_dirs = [Path(d).resolve() for d in include_dirs]
    digest = hashlib.sha256(_compiler_identity(compiler).encode())
    digest.update("\0".join([*cflags, *ldflags]).encode())
    headers = sorted({h for d in include_dirs for h in d.glob("*.h")})
    for path in [*sources, *headers]:
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    target = cache_dir() / f"{name}-{digest.hexdigest()[:20]}.so"
    if target.exists():
        return target
    fd, tmp = tempfile.mkstemp(suffix=".so.tmp", prefix=f".{name}-", dir=target.parent)
    os.close(fd)
    cmd = [compiler, *cflags, "-shared", *[f"-I{d}" for d in include_dirs],
           *map(str, sources), "-o", tmp, *ldflags]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise CompilerError(f"CC: {' '.join(cmd)} failed: {proc.stderr.strip()[:2000]}")
        os.replace(tmp, target)  # atomic: readers see either no file or a complete one
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def build_shared_from_source(source: str, name: str, cflags=MATCHING_CFLAGS,
                             cc: str | None = None) -> Path:
    """:func:`build_shared` of one C translation unit given as text.

    Examples
    --------
    >>> import ctypes
    >>> lib = ctypes.CDLL(str(build_shared_from_source("int fd_answer(void) { return 42; }", "answer")))
    >>> lib.fd_answer()
    42
    """
    digest = hashlib.sha256(source.encode()).hexdigest()[:20]
    directory = cache_dir()
    path = directory / f"{name}-{digest}.c"
    if not path.exists():
        fd, tmp = tempfile.mkstemp(suffix=".c.tmp", prefix=f".{name}-", dir=directory)
        with os.fdopen(fd, "w") as fh:
            fh.write(source)
        os.replace(tmp, path)
    return build_shared([path], cflags=cflags, cc=cc, name=name)
