"""Write an export into its directory without ever destroying work.

:func:`write_export` is the only code that writes into ``--out``. Its rules:

* **Everything is checked before anything is written.** A refused export
  leaves the directory exactly as it was (new or existing).
* **Edited files stop the export.** The manifest (``flatdesign_export.json``)
  holds the SHA-256 of every file the export wrote. A target file whose
  content is neither what a previous export wrote nor what this one is about
  to write has been edited: the export stops with :class:`ExportError`
  naming it, unless ``force`` (``--force``) is given. (Manifests written
  before they held hashes list the files only; such a file counts as edited
  when it was modified after the manifest.) A file a previous
  export never wrote is never overwritten, ``force`` or not; files that are
  not targets (the user's own sources, build products such as ``*.o``) are
  never touched at all.
* **No symbolic link is followed** inside the directory: a target, or a
  folder on the way to it, that is a symbolic link is refused, and every
  file is opened relative to its folder's descriptor with ``O_NOFOLLOW``, so
  a link swapped in after the checks is not followed either.
* **Atomic files, manifest last.** Each file is written to a temporary file
  in its folder and renamed into place. Before the first file, a journal
  (``.flatdesign_export.pending.json``) records the hashes about to be
  written; the manifest is written after the last file and the journal then
  removed. An export interrupted half-way therefore leaves files whose hashes
  the journal holds: the next export recognizes them as its own, and a
  reader (:class:`~flatdesign.export.c_runtime.CController`) sees the journal
  and knows the directory is incomplete.
* **One export at a time.** The directory itself is locked (``flock``) for
  the whole export; a second, concurrent one stops at once with a message
  saying so.
* Files a previous export wrote that this one no longer writes are removed
  if they are unchanged (and left alone if edited).

Examples
--------
>>> import tempfile, pathlib
>>> out = pathlib.Path(tempfile.mkdtemp()) / "ctrl"
>>> paths = write_export(out, {"a.c": b"int a;\\n"}, lambda files: "{}\\n")
>>> sorted(p.name for p in out.iterdir())
['a.c', 'flatdesign_export.json']
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
import secrets
import stat
from collections.abc import Callable
from pathlib import Path, PurePosixPath

from flatdesign.errors import ExportError, describe
from flatdesign.files import file_kind

__all__ = ["MANIFEST", "JOURNAL", "OUT", "write_export", "read_manifest", "sha256", "is_incomplete"]

MANIFEST = "flatdesign_export.json"
JOURNAL = ".flatdesign_export.pending.json"
OUT = "out_dir (--out)"
#: Largest manifest or journal read back (the real ones are a few kB).
_MAX_MANIFEST_BYTES = 1 << 20
_DIR_FLAGS = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_NOFOLLOW", 0)
# O_NONBLOCK: a FIFO (or a device) put where a file is expected is opened without blocking, then refused.
_READ_FLAGS = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
_WRITE_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)


def sha256(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def _check_rel(rel: str) -> tuple:
    parts = PurePosixPath(rel).parts
    if not parts or PurePosixPath(rel).is_absolute() or any(p in ("", ".", "..") for p in parts):
        raise ExportError(f"export file name: expected a relative path inside the export, got {describe(rel)}")
    return parts


def _read_json(dir_fd: int, name: str):
    """Parsed JSON of ``name`` in ``dir_fd`` (no link followed), None if absent; ``ValueError`` if unusable."""
    try:
        fd = os.open(name, _READ_FLAGS, dir_fd=dir_fd)
    except FileNotFoundError:
        return None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ValueError(f"{name} is a symbolic link") from None
        raise ValueError(f"cannot read {name}: {_reason(exc)}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):  # checked before fdopen, which refuses a directory with its own error
        os.close(fd)
        raise ValueError(f"{name} is {file_kind(mode)}, not a regular file")
    with os.fdopen(fd, "rb") as fh:
        data = fh.read(_MAX_MANIFEST_BYTES + 1)
    if len(data) > _MAX_MANIFEST_BYTES:
        raise ValueError(f"{name} is larger than {_MAX_MANIFEST_BYTES} bytes")
    try:
        return json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"{name} is not valid JSON ({exc})") from None


def _hashes(document, name: str) -> dict:
    """``{relative path: sha256 or None}`` of a manifest or journal (None: written without a hash)."""
    if not isinstance(document, dict) or document.get("generator") != "flatdesign":
        raise ValueError(f"{name} was not written by flatdesign")
    files = document.get("files")
    if isinstance(files, list):  # manifests before hashes: the files, without their content
        if not all(isinstance(f, str) for f in files):
            raise ValueError(f"{name} has a malformed file list")
        return dict.fromkeys(files)
    if not isinstance(files, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in files.items()):
        raise ValueError(f"{name} has a malformed file table")
    return dict(files)


def read_manifest(out_dir) -> dict | None:
    """The manifest of the export in ``out_dir`` (a dict), or None when there is none or it is unusable."""
    try:
        fd = os.open(str(out_dir), _DIR_FLAGS)
    except OSError:
        return None
    try:
        document = _read_json(fd, MANIFEST)
        _hashes(document, MANIFEST)
        return document
    except ValueError:
        return None
    finally:
        os.close(fd)


def is_incomplete(out_dir) -> bool:
    """True when an export into ``out_dir`` was interrupted (its journal is still there) or has no manifest."""
    path = Path(out_dir)
    return (path / JOURNAL).exists() or read_manifest(path) is None


class _Folder:
    """Descriptors of the folders of the export, opened one level at a time without following links."""

    def __init__(self, root_fd: int, out_dir: Path):
        self.fds = {(): root_fd}
        self.out_dir = out_dir

    def path(self, parts) -> Path:
        return self.out_dir.joinpath(*parts)

    def kind(self, parts) -> str:
        """``"missing"``, ``"dir"``, ``"file"``, ``"link"`` or ``"other"`` for ``parts`` (never followed)."""
        parent = self.fds.get(tuple(parts[:-1]))
        if parent is None:
            return "missing"
        try:
            st = os.stat(parts[-1], dir_fd=parent, follow_symlinks=False)
        except FileNotFoundError:
            return "missing"
        except OSError as exc:
            raise ExportError(f"{OUT}: cannot read {self.path(parts)}: {_reason(exc)}") from exc
        if stat.S_ISLNK(st.st_mode):
            return "link"
        if stat.S_ISDIR(st.st_mode):
            return "dir"
        return "file" if stat.S_ISREG(st.st_mode) else "other"

    def open_dir(self, parts, create: bool) -> int | None:
        parts = tuple(parts)
        if parts in self.fds:
            return self.fds[parts]
        parent = self.open_dir(parts[:-1], create)
        if parent is None:
            return None
        if create and self.kind(parts) == "missing":
            os.mkdir(parts[-1], 0o777, dir_fd=parent)
        try:
            fd = os.open(parts[-1], _DIR_FLAGS, dir_fd=parent)
        except FileNotFoundError:
            if create:
                raise
            return None
        self.fds[parts] = fd
        return fd

    def read(self, parts) -> bytes:
        fd = os.open(parts[-1], _READ_FLAGS, dir_fd=self.fds[tuple(parts[:-1])])
        with os.fdopen(fd, "rb") as fh:
            return fh.read()

    def write(self, parts, data: bytes) -> None:
        """Atomic write: a temporary file in the same folder, then a rename onto ``parts[-1]``."""
        folder = self.open_dir(parts[:-1], create=True)
        tmp = f".{parts[-1]}.{os.getpid()}.{secrets.token_hex(4)}.fdtmp"
        fd = os.open(tmp, _WRITE_FLAGS, 0o666, dir_fd=folder)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, parts[-1], src_dir_fd=folder, dst_dir_fd=folder)
        except BaseException:
            try:
                os.unlink(tmp, dir_fd=folder)
            except OSError:
                pass
            raise

    def newer_than(self, parts, other) -> bool:
        """True if ``parts`` was modified after ``other`` (both files of the tree)."""
        mtime = [os.stat(p[-1], dir_fd=self.fds[tuple(p[:-1])], follow_symlinks=False).st_mtime_ns
                 for p in (parts, other)]
        return mtime[0] > mtime[1]

    def remove(self, parts) -> None:
        os.unlink(parts[-1], dir_fd=self.fds[tuple(parts[:-1])])

    def close(self) -> None:
        for key, fd in self.fds.items():
            if key:
                os.close(fd)
        self.fds = {}


def _has_files(root_fd: int) -> bool:
    """True if the tree under ``root_fd`` holds anything but empty folders (links are not followed)."""
    stack = [os.dup(root_fd)]
    try:
        while stack:
            fd = stack.pop()
            try:
                with os.scandir(fd) as entries:
                    for entry in entries:
                        if entry.is_dir(follow_symlinks=False):
                            stack.append(os.open(entry.name, _DIR_FLAGS, dir_fd=fd))
                        else:
                            return True
            finally:
                os.close(fd)
        return False
    finally:
        for fd in stack:
            os.close(fd)


def _open_out_dir(out_dir: Path) -> int:
    try:
        st = os.stat(out_dir)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise ExportError(f"{OUT}: cannot use {out_dir}: {_reason(exc)}") from exc
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise ExportError(f"{OUT}: {out_dir} exists and is not a directory")
    try:
        if st is None:
            os.makedirs(out_dir)
        return os.open(out_dir, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError as exc:
        raise ExportError(f"{OUT}: cannot create {out_dir}: {_reason(exc)}") from exc


def _lock(fd: int, out_dir: Path) -> None:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise ExportError(f"{OUT}: another export into {out_dir} is running (the directory is locked); "
                          "wait for it to finish") from None
    except OSError as exc:
        raise ExportError(f"{OUT}: cannot lock {out_dir}: {_reason(exc)}") from exc


def _previous(root_fd: int, out_dir: Path) -> tuple[dict, dict | None]:
    """``(accepted hashes per file, files of the previous manifest or None)`` of ``out_dir``.

    A file's accepted hashes are those the manifest and an interrupted
    export's journal record for it (``None``: an old manifest without hashes).
    """
    accepted: dict = {}
    previous = None
    for name in (MANIFEST, JOURNAL):
        try:
            document = _read_json(root_fd, name)
            files = None if document is None else _hashes(document, name)
        except ValueError as exc:
            raise ExportError(f"{OUT}: {out_dir / name}: {exc}; refusing to write into {out_dir} "
                              "(choose another directory, or remove it if it is not yours)") from None
        if files is None:
            continue
        if name == MANIFEST:
            previous = files
        for rel, digest in files.items():
            accepted.setdefault(rel, set()).add(digest)
        if name == JOURNAL:  # what the interrupted export accepted in its turn
            earlier = document.get("previous", {})
            if isinstance(earlier, dict):
                for rel, digests in earlier.items():
                    if isinstance(rel, str) and isinstance(digests, list):
                        accepted.setdefault(rel, set()).update(d for d in digests if isinstance(d, str))
    return accepted, previous


def _plan(tree: _Folder, out_dir: Path, targets: dict, hashes: dict, force: bool) -> tuple[list, list, dict]:
    """The checks of :func:`write_export`: ``(files to write, unchanged stale files to remove, accepted hashes)``."""
    root_fd = tree.fds[()]
    accepted, previous = _previous(root_fd, out_dir)
    if previous is None and not accepted and _has_files(root_fd):
        raise ExportError(f"{OUT}: {out_dir} is not empty and is not a previous flatdesign export; "
                          "refusing to overwrite it (choose an empty or new directory)")
    writes = []
    for parts, data in targets.items():
        rel = "/".join(parts)
        for depth in range(1, len(parts)):
            folder = parts[:depth]
            kind = tree.kind(folder)
            if kind == "link":
                raise ExportError(f"{OUT}: {tree.path(folder)} is a symbolic link; refusing to follow it "
                                  f"out of {out_dir} (remove it or choose another directory)")
            if kind not in ("dir", "missing"):
                raise ExportError(f"{OUT}: {tree.path(folder)} exists and is not a directory; remove it "
                                  "or choose another directory")
            if kind == "missing":
                break
            tree.open_dir(folder, create=False)
        kind = tree.kind(parts)
        if kind == "missing":
            writes.append((parts, data))
            continue
        if kind == "link":
            raise ExportError(f"{OUT}: {tree.path(parts)} is a symbolic link; refusing to write through it "
                              "(remove it or choose another directory)")
        if kind != "file":
            raise ExportError(f"{OUT}: {tree.path(parts)} exists and is not a regular file; remove it "
                              "or choose another directory")
        digest = sha256(tree.read(parts))
        if digest == hashes[rel]:
            continue  # already what this export writes: left as it is (and its timestamp too)
        if rel not in accepted:
            raise ExportError(f"{OUT}: {tree.path(parts)} was not written by a previous export; refusing "
                              "to overwrite it (move it away or choose another directory)")
        if digest not in accepted[rel] and not force:
            if None in accepted[rel] and not tree.newer_than(parts, (MANIFEST,)):
                writes.append((parts, data))  # an old manifest without hashes, and not touched since it
                continue
            what = ("was edited since the previous export (it differs from what flatdesign wrote)"
                    if None not in accepted[rel] else
                    "was changed after the previous export's manifest (which recorded no hashes)")
            raise ExportError(f"{OUT}: {tree.path(parts)} {what}; keep your changes elsewhere, or pass "
                              "--force (force=True) to overwrite it")
        writes.append((parts, data))
    stale = []
    for rel, digests in accepted.items():
        if rel in hashes:
            continue
        parts = _check_rel(rel)
        if all(tree.kind(parts[:d]) == "dir" and tree.open_dir(parts[:d], False) is not None
               for d in range(1, len(parts))) and tree.kind(parts) == "file" \
                and sha256(tree.read(parts)) in digests:
            stale.append(parts)

    return writes, stale, accepted


def write_export(out_dir, contents: dict, manifest: Callable[[dict], str], force: bool = False) -> list:
    """Write ``contents`` (relative path -> bytes) and then the manifest into ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        The export directory; created (with its parents) if missing.
    contents : dict of str -> bytes
        Files to write, relative POSIX paths (``"example/main.c"``).
    manifest : callable
        ``files -> text``: the manifest's text from ``{relative path: sha256}``.
    force : bool
        Overwrite files a previous export wrote even if they were edited since.

    Returns
    -------
    list of Path
        Every file of the export (written or already identical), manifest last.

    Raises
    ------
    ExportError
        One line naming ``--out`` and the path: not a directory, not a previous
        export, an edited or foreign file, a symbolic link, locked by another
        export, or a write that failed. Nothing is written unless every check passes.
    """
    if not isinstance(force, bool):
        raise ExportError(f"force: expected True or False, got {describe(force)}")
    if isinstance(out_dir, str) and not out_dir.strip():
        raise ExportError(f"{OUT}: expected a directory path, got {out_dir!r}")
    if not isinstance(out_dir, (str, os.PathLike)):
        raise ExportError(f"{OUT}: expected a directory path, got {describe(out_dir)}")
    out_dir = Path(out_dir)
    targets = {}
    for rel, data in contents.items():
        if rel in (MANIFEST, JOURNAL) or not isinstance(data, bytes):
            raise ExportError(f"export file {describe(rel)}: expected bytes under a name other than the manifest")
        targets[_check_rel(rel)] = data
    hashes = {rel: sha256(data) for rel, data in contents.items()}
    manifest_bytes = manifest(hashes).encode("utf-8")

    root_fd = _open_out_dir(out_dir)
    tree = _Folder(root_fd, out_dir)
    try:
        _lock(root_fd, out_dir)
        try:
            writes, stale, accepted = _plan(tree, out_dir, targets, hashes, force)
        except OSError as exc:
            where = f" {exc.filename}" if exc.filename else ""
            raise ExportError(f"{OUT}: cannot read{where} in {out_dir}: {_reason(exc)}") from exc

        # Every check passed: journal, files, stale removals, manifest, journal removal.
        current = ()
        try:
            current = (JOURNAL,)
            # The journal also keeps what was accepted before, for files not rewritten yet if this export
            # is interrupted in its turn.
            earlier = {rel: sorted(d for d in digests if d is not None) for rel, digests in accepted.items()}
            journal = json.dumps({"generator": "flatdesign", "pending": True, "files": hashes,
                                  "previous": earlier}, indent=2) + "\n"
            tree.write(current, journal.encode("utf-8"))
            for parts, data in writes:
                current = parts
                tree.write(parts, data)
            for parts in stale:
                current = parts
                tree.remove(parts)
            current = (MANIFEST,)
            tree.write(current, manifest_bytes)
            current = (JOURNAL,)
            tree.remove(current)
        except OSError as exc:
            raise ExportError(f"{OUT}: cannot write {tree.path(current)}: {_reason(exc)}") from exc
    finally:
        tree.close()
        os.close(root_fd)  # releases the lock
    return [out_dir.joinpath(*parts) for parts in targets] + [out_dir / MANIFEST]
