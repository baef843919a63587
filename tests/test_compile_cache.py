"""The compile cache loads only code the user alone could have written, and rebuilds damaged entries."""

import ctypes
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from flatdesign import compile_cache as cc
from flatdesign.errors import CompilerError

OTHER_UID = 54321  # a uid nobody on the test machine has
pytestmark = pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX ownership checks only")


def _source(value):
    # A fresh function name per call: the dynamic loader never hands back an earlier handle.
    return f"int fd_value_{uuid.uuid4().hex}(void) {{ return {value}; }}\n"


def _call(path, source):
    name = source.split()[1].split("(")[0]
    return getattr(ctypes.CDLL(str(path)), name)()


def _as_other_user(monkeypatch):
    """Pretend to be another user: everything on disk now belongs to someone else."""
    monkeypatch.setattr(cc.os, "getuid", lambda: OTHER_UID)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv(cc.CACHE_ENV, str(d))
    return d


def test_new_cache_directory_is_private_and_entries_have_checksums(cache):
    src = _source(5)
    lib = cc.build_shared_from_source(src, "t")
    assert _call(lib, src) == 5
    assert lib.parent == cache and oct(cache.stat().st_mode & 0o777) == "0o700"
    assert (lib.parent / (lib.name + ".sha256")).read_text().split()[1] == lib.name
    assert cc.verify_entry(lib) is None


@pytest.mark.parametrize("damage, reason", [
    (lambda lib: lib.write_bytes(lib.read_bytes()[: len(lib.read_bytes()) // 2]), "SHA-256 mismatch"),
    (lambda lib: lib.with_name(lib.name + ".sha256").write_text("garbage\n"), "checksum file is corrupt"),
    (lambda lib: lib.with_name(lib.name + ".sha256").write_text("0" * 64 + "  x\n"), "SHA-256 mismatch"),
    (lambda lib: os.chmod(lib, 0o777), "writable by group or others"),
])
def test_damaged_entry_is_rebuilt_with_a_one_line_note(cache, damage, reason, capsys):
    """A truncated library crashed the process with SIGBUS (exit 135) on every later run before."""
    src = _source(6)
    lib = cc.build_shared_from_source(src, "t")
    damage(lib)
    assert reason in cc.verify_entry(lib)
    capsys.readouterr()
    again = cc.build_shared_from_source(src, "t")
    err = capsys.readouterr().err.strip().splitlines()
    assert again == lib and cc.verify_entry(lib) is None
    assert len(err) == 1 and "rebuilding" in err[0] and reason in err[0]
    assert _call(lib, src) == 6


def test_entry_without_checksum_is_rebuilt_quietly(cache, capsys):
    src = _source(7)
    lib = cc.build_shared_from_source(src, "t")
    lib.with_name(lib.name + ".sha256").unlink()  # as an older flatdesign left it
    capsys.readouterr()
    assert cc.build_shared_from_source(src, "t") == lib and cc.verify_entry(lib) is None
    assert capsys.readouterr().err == ""


def test_symlinked_entry_is_not_loaded(cache, tmp_path):
    src = _source(8)
    lib = cc.build_shared_from_source(src, "t")
    planted_src = tmp_path / "planted.c"
    planted_src.write_text(src.replace("return 8", "return 666"))
    planted = tmp_path / "planted.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-o", str(planted), str(planted_src)], check=True)
    side = lib.with_name(lib.name + ".sha256")
    lib.unlink()
    lib.symlink_to(planted)
    import hashlib
    side.write_text(hashlib.sha256(planted.read_bytes()).hexdigest() + "  x\n")  # even a matching checksum
    assert "symbolic link" in cc.verify_entry(lib)
    assert _call(cc.build_shared_from_source(src, "t"), src) == 8


@pytest.mark.parametrize("setup, reason", [
    (lambda d: os.chmod(d, 0o777), "writable by group or others"),
    (lambda d: os.chmod(d, 0o775), "writable by group or others"),
])
def test_unsafe_env_directory_is_an_error_naming_it(tmp_path, monkeypatch, setup, reason):
    d = tmp_path / "shared"
    d.mkdir()
    setup(d)
    monkeypatch.setenv(cc.CACHE_ENV, str(d))
    with pytest.raises(CompilerError, match=f"^{cc.CACHE_ENV}: .*{d}.*{reason}"):
        cc.cache_dir()


def test_foreign_env_directory_is_refused(tmp_path, monkeypatch):
    d = tmp_path / "theirs"
    d.mkdir(mode=0o700)
    monkeypatch.setenv(cc.CACHE_ENV, str(d))
    real_uid = os.getuid()
    _as_other_user(monkeypatch)  # d now belongs to "someone else"
    with pytest.raises(CompilerError, match=f"owned by uid {real_uid}, not by you"):
        cc.cache_dir()


def test_symlinked_env_directory_is_judged_by_its_target(tmp_path, monkeypatch):
    target = tmp_path / "world-writable"
    target.mkdir()
    os.chmod(target, 0o777)
    link = tmp_path / "cache-link"
    link.symlink_to(target)
    monkeypatch.setenv(cc.CACHE_ENV, str(link))
    with pytest.raises(CompilerError, match="writable by group or others"):
        cc.cache_dir()
    os.chmod(target, 0o700)
    assert cc.cache_dir() == target  # a link to a private directory is fine: the target is what is used


def test_env_directory_under_an_unsafe_parent_is_refused(tmp_path, monkeypatch):
    parent = tmp_path / "open"
    parent.mkdir()
    os.chmod(parent, 0o777)  # anyone could rename our directory away and plant their own
    monkeypatch.setenv(cc.CACHE_ENV, str(parent / "mine"))
    with pytest.raises(CompilerError, match="parent .* writable by group or others and not sticky"):
        cc.cache_dir()
    os.chmod(parent, 0o1777)  # sticky, like /tmp: others cannot rename our entries
    assert cc.cache_dir() == parent / "mine"


def test_planted_fallback_is_never_used(tmp_path, monkeypatch, capsys):
    """The issue's attack: ~/.cache unusable, /tmp/flatdesign-<uid> created by another user."""
    monkeypatch.delenv(cc.CACHE_ENV, raising=False)
    monkeypatch.setattr(cc.Path, "home", classmethod(lambda cls: tmp_path / "no-home" / "file"))
    (tmp_path / "no-home").write_text("")  # ~/.cache cannot be created under a file
    monkeypatch.setattr(cc.tempfile, "gettempdir", lambda: str(tmp_path))
    monkeypatch.setattr(cc, "_private_fallbacks", {})
    squatted = tmp_path / f"flatdesign-{os.getuid()}"
    squatted.mkdir(mode=0o777)
    os.chmod(squatted, 0o777)
    used = cc.cache_dir()
    assert used != squatted and used.parent == tmp_path and oct(used.stat().st_mode & 0o777) == "0o700"
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(squatted) in err[0] and "its mode is 0777, expected 0700" in err[0]
    assert cc.cache_dir() == used and capsys.readouterr().err == ""  # one note per process
    src = _source(9)
    assert _call(cc.build_shared_from_source(src, "t"), src) == 9


def test_fallback_owned_by_someone_else_is_never_used(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv(cc.CACHE_ENV, raising=False)
    monkeypatch.setattr(cc.Path, "home", classmethod(lambda cls: tmp_path / "no-home" / "file"))
    (tmp_path / "no-home").write_text("")
    monkeypatch.setattr(cc.tempfile, "gettempdir", lambda: str(tmp_path))
    monkeypatch.setattr(cc, "_private_fallbacks", {})
    planted = tmp_path / f"flatdesign-{OTHER_UID}"
    planted.mkdir(mode=0o700)  # mode 0700, but it is not ours
    _as_other_user(monkeypatch)
    used = cc.cache_dir()
    assert used != planted and "owned by uid" in capsys.readouterr().err


def test_private_fallback_is_created_with_mode_0700(tmp_path, monkeypatch):
    monkeypatch.delenv(cc.CACHE_ENV, raising=False)
    monkeypatch.setattr(cc.Path, "home", classmethod(lambda cls: tmp_path / "no-home" / "file"))
    (tmp_path / "no-home").write_text("")
    monkeypatch.setattr(cc.tempfile, "gettempdir", lambda: str(tmp_path))
    used = cc.cache_dir()
    assert used == tmp_path / f"flatdesign-{os.getuid()}" and oct(used.stat().st_mode & 0o777) == "0o700"


def _owned_by_someone_else(monkeypatch, path):
    """``path`` as another user's file: ``chown`` as root; else its ``fstat`` says so (the same inode only)."""
    if os.getuid() == 0:
        os.chown(path, OTHER_UID, -1)
        return
    st = os.stat(path)
    real = os.fstat

    def fstat(fd):
        got = real(fd)
        if (got.st_dev, got.st_ino) != (st.st_dev, st.st_ino):
            return got
        fields = list(got[:10])
        fields[4] = OTHER_UID  # st_uid
        return os.stat_result(fields)
    monkeypatch.setattr(cc.os, "fstat", fstat)


def test_foreign_entry_in_own_directory_is_rebuilt(cache, capsys, monkeypatch):
    src = _source(10)
    lib = cc.build_shared_from_source(src, "t")
    _owned_by_someone_else(monkeypatch, lib)
    assert "owned by uid" in cc.verify_entry(lib)
    assert _call(cc.build_shared_from_source(src, "t"), src) == 10
    assert "rebuilding" in capsys.readouterr().err


def _entry_paths(cache, src, name):
    """The cached source, library and lock file that ``build_shared_from_source(src, name)`` uses."""
    lib = cc.build_shared_from_source(src, name)
    source = next(cache.glob(f"{name}-*.c"))
    return {"source": source, "library": lib, "lock": cache / f".{lib.name}.lock"}


@pytest.mark.parametrize("where", ["source", "library", "lock"])
def test_a_directory_where_the_cache_writes_a_file_is_one_line_not_a_traceback(cache, capsys, where):
    """Never replaced or followed: one line naming it (the CLI prints it, exit 2), every run; a library is
    then built once the directory is gone."""
    src = _source(12)
    paths = _entry_paths(cache, src, "d")
    for p in paths.values():
        if p.name.endswith(".so"):
            p.with_name(p.name + ".sha256").unlink()  # the library must be built again
        p.unlink()
    paths[where].mkdir()
    (paths[where] / "keep").write_text("the user's")
    capsys.readouterr()
    for _ in range(2):
        with pytest.raises(CompilerError) as info:
            cc.build_shared_from_source(src, "d")
        text = str(info.value)
        assert "\n" not in text and text.startswith(cc.CACHE_ENV) and str(paths[where]) in text, text
        assert "a directory there (remove it)" in text, text
    assert (paths[where] / "keep").read_text() == "the user's" and capsys.readouterr().err == ""
    shutil.rmtree(paths[where])
    assert _call(cc.build_shared_from_source(src, "d"), src) == 12


def _read_only(monkeypatch, directory):
    """``directory`` made read-only; as root (who writes anyway) its refusals are those a user would meet."""
    directory.chmod(0o500)
    monkeypatch.setattr(cc.os, "access", lambda p, mode, _real=os.access: not (mode & os.W_OK) and _real(p, mode))
    if os.getuid() == 0:
        real = cc.tempfile.mkstemp

        def mkstemp(*args, dir=None, **kwargs):
            if dir is not None and Path(dir) == directory:
                raise PermissionError(13, "Permission denied")
            return real(*args, dir=dir, **kwargs)
        monkeypatch.setattr(cc.tempfile, "mkstemp", mkstemp)
        real_open = cc.os.open

        def open_(path, flags, *args, **kwargs):
            if flags & os.O_CREAT and Path(path).parent == directory and not os.path.lexists(path):
                raise PermissionError(13, "Permission denied")
            return real_open(path, flags, *args, **kwargs)
        monkeypatch.setattr(cc.os, "open", open_)


def _listing(directory):
    return sorted((p.name, p.stat().st_mtime_ns, p.stat().st_size) for p in directory.iterdir())


def test_a_read_only_cache_that_holds_every_library_is_used(cache, monkeypatch, capsys):
    """Loading a trusted, complete entry needs no write; building a missing one is one line naming the directory."""
    src = _source(13)
    lib = cc.build_shared_from_source(src, "r")
    (cache / f".{lib.name}.lock").unlink()  # copied in without its lock file: none can be made now
    before = _listing(cache)
    _read_only(monkeypatch, cache)
    try:
        assert cc.cache_dir() == cache
        assert cc.build_shared_from_source(src, "r") == lib and _call(lib, src) == 13
        assert _listing(cache) == before and capsys.readouterr().err == ""
        other = _source(14)
        with pytest.raises(CompilerError, match=f"^{cc.CACHE_ENV}: cannot write .* in the compile cache: "
                                                "Permission denied$"):
            cc.build_shared_from_source(other, "r")  # its source cannot even be kept
    finally:
        cache.chmod(0o700)


def test_a_read_only_cache_without_the_library_says_it_cannot_build_it(cache, monkeypatch):
    src = _source(15)
    lib = cc.build_shared_from_source(src, "q")
    lib.with_name(lib.name + ".sha256").unlink()
    lib.unlink()
    _read_only(monkeypatch, cache)
    try:
        with pytest.raises(CompilerError, match=f"^{cc.CACHE_ENV}: cannot build {lib.name} in {cache} "
                                                r"\(Permission denied\)$"):
            cc.build_shared_from_source(src, "q")
    finally:
        cache.chmod(0o700)


def test_unusable_env_directory_is_one_line_exit_2_in_the_cli(tmp_path):
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("")
    env = dict(os.environ, **{cc.CACHE_ENV: str(not_a_dir / "cache")})
    proc = subprocess.run([sys.executable, "-m", "flatdesign", "sweep", "--runs", "1", "--duration", "0.1"],
                          capture_output=True, text=True, env=env, timeout=300)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert cc.CACHE_ENV in lines[0] and str(not_a_dir) in lines[0]


def test_truncated_library_is_rebuilt_in_a_fresh_process(tmp_path):
    """The issue's repro: a truncated cached library gave SIGBUS (exit 135) on this and every later run."""
    src = _source(11)
    code = ("import ctypes, sys; from flatdesign import compile_cache as cc; "
            f"lib = cc.build_shared_from_source({src!r}, 't'); "
            f"print(getattr(ctypes.CDLL(str(lib)), {src.split()[1].split('(')[0]!r})())")
    env = dict(os.environ, **{cc.CACHE_ENV: str(tmp_path)})
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert first.returncode == 0 and first.stdout == "11\n"
    (lib,) = tmp_path.glob("t-*.so")
    lib.write_bytes(lib.read_bytes()[:4096])
    run = [sys.executable, "-c", code]
    second = subprocess.run(run, capture_output=True, text=True, env=env, timeout=120)
    notes = second.stderr.strip().splitlines()
    assert second.returncode == 0 and second.stdout == "11\n", second.stderr
    assert len(notes) == 1 and "rebuilding" in notes[0] and lib.name in notes[0]
    third = subprocess.run(run, capture_output=True, text=True, env=env, timeout=120)
    assert third.returncode == 0 and third.stdout == "11\n" and third.stderr == ""  # rebuilt once, trusted again


# --------------------------------------------------------------------------- cached results (pickles)

def _entry(cache, name):
    (entry,) = cache.glob(f"{name}-*.pickle")
    return entry


def test_a_cached_result_is_computed_once_and_kept_private(cache):
    calls = []
    compute = lambda: calls.append(1) or {"value": 42}  # noqa: E731
    assert cc.cached_result("answer", b"key", compute, dict) == {"value": 42}
    assert cc.cached_result("answer", b"key", compute, dict) == {"value": 42}
    assert len(calls) == 1
    assert (_entry(cache, "answer").stat().st_mode & 0o777) == 0o600
    assert cc.cached_result("answer", b"other key", compute, dict) == {"value": 42} and len(calls) == 2


@pytest.mark.parametrize("damage", ["flip", "truncate", "writable", "foreign", "wrong type"])
def test_a_damaged_or_foreign_cached_result_is_recomputed_not_loaded(cache, monkeypatch, damage):
    import pickle
    cc.cached_result("answer", b"key", lambda: {"value": 1}, dict)
    entry = _entry(cache, "answer")
    data = entry.read_bytes()
    if damage == "flip":  # the payload no longer matches its SHA-256
        entry.write_bytes(data[:-3] + bytes([data[-3] ^ 1]) + data[-2:])
    elif damage == "truncate":
        entry.write_bytes(data[:40])
    elif damage == "writable":
        entry.chmod(0o666)
    elif damage == "foreign":
        _as_other_user(monkeypatch)
        monkeypatch.setenv(cc.CACHE_ENV, "")  # the env directory is now someone else's: use a private fallback
    else:  # a well-formed entry of another type
        payload = pickle.dumps(["not", "a", "dict"])
        import hashlib
        entry.write_bytes(hashlib.sha256(payload).digest() + payload)
    assert cc.cached_result("answer", b"key", lambda: {"value": 2}, dict) == {"value": 2}


def test_an_unpicklable_result_is_returned_not_kept(cache):
    value = cc.cached_result("answer", b"key", lambda: (lambda: 3), object)
    assert value() == 3 and not list(cache.glob("answer-*.pickle"))


def test_a_derivation_comes_from_the_cache_in_a_fresh_process(cache, monkeypatch):
    """The second derivation of a plant (another process: the in-process table is empty) is not recomputed."""
    from flatdesign.plants import ddwmr
    from flatdesign.symbolic import derivation
    first = derivation._derive_cached(ddwmr.MODEL.plant, ddwmr.MODEL.command_names)
    monkeypatch.setattr(derivation, "derive", lambda *a, **k: pytest.fail("derived again"))
    again = derivation._derive_cached(ddwmr.MODEL.plant, ddwmr.MODEL.command_names)
    assert again.feedback == first.feedback and again is not first


def test_an_unusable_cache_directory_only_leaves_a_result_uncached(tmp_path, monkeypatch, capsys):
    """A derivation needs no compiler: a $FLATDESIGN_CACHE_DIR it cannot use must not stop `derive`."""
    from flatdesign.cli import main
    shared = tmp_path / "shared"
    shared.mkdir(mode=0o777)
    shared.chmod(0o777)  # writable by others: refused for code
    monkeypatch.setenv(cc.CACHE_ENV, str(shared))
    with pytest.raises(CompilerError):
        cc.cache_dir()
    calls = []
    monkeypatch.setattr(cc, "_noted_unusable", set())
    capsys.readouterr()
    assert cc.cached_result("answer", b"key", lambda: calls.append(1) or 42, int) == 42
    assert cc.cached_result("answer", b"key", lambda: calls.append(1) or 42, int) == 42
    assert len(calls) == 2 and not list(shared.iterdir())
    assert main(["derive", "--plant", "ddwmr"]) == 0
    # reported, once per process: the setting is not silently ignored
    notes = [line for line in capsys.readouterr().err.splitlines() if cc.CACHE_ENV in line]
    assert len(notes) == 1 and notes[0].startswith("flatdesign: note: ") and str(shared) in notes[0], notes
    assert "writable by group or others" in notes[0] and "computed without it" in notes[0], notes


def test_a_plant_with_a_class_of_the_users_is_derived_every_time(cache, monkeypatch):
    """A pickle names a class but not its code: a plant holding a user's SymPy class is never cached."""
    import sympy as sp

    from flatdesign.plants import ddwmr
    from flatdesign.symbolic import derivation

    class Gain(sp.Function):  # behaviour of the user's, which the cache key could not see change
        pass

    plant = ddwmr.MODEL.plant
    assert derivation._only_known_code(plant)
    assert not derivation._only_known_code({"k": (plant, 2 * Gain(sp.Symbol("x")))})
    calls = []
    monkeypatch.setattr(derivation, "_only_known_code", lambda value: False)
    monkeypatch.setattr(derivation, "derive", lambda *args: calls.append(1) or "derived")
    assert [derivation._derive_cached(plant, None) for _ in range(2)] == ["derived", "derived"] and len(calls) == 2
    assert not list(cache.glob("derivation-*.pickle"))
