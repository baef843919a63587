"""flatdesign.files: safe reads of user files (type, size, encoding, nesting) and atomic writes."""

import errno
import os
import re
import socket
import stat

import pytest

from flatdesign import files
from flatdesign.errors import DesignFileError, OutputPathError, ParameterError

CAP = 1000  # bytes: a small cap keeps the size tests cheap


def _read(path, cap=CAP):
    return files.read_text(path, "design", cap)


def test_reads_utf8_and_drops_a_bom(tmp_path):
    p = tmp_path / "d.toml"
    p.write_bytes(b"\xef\xbb\xbfname = \"\xc3\xa9\"\n")
    assert _read(p) == 'name = "\u00e9"\n'
    p.write_bytes(b"x = 1\n")
    assert _read(p) == "x = 1\n"


@pytest.mark.parametrize("make, kind", [
    (lambda p: os.mkfifo(p), "a FIFO (named pipe)"),
    (lambda p: os.mkdir(p), "a directory"),
    (lambda p: socket.socket(socket.AF_UNIX).bind(str(p)), "a socket"),
])
def test_special_files_are_named_not_opened(tmp_path, make, kind):
    p = tmp_path / "special"
    make(p)
    with pytest.raises(ParameterError, match=re.escape(f"design: {p}: expected a regular file, got {kind}") + "$"):
        _read(p)  # a FIFO would block forever if it were opened for reading


def test_devices_are_refused_without_reading():
    with pytest.raises(ParameterError, match="got a character device"):
        _read("/dev/zero")  # read would never end


def test_size_cap_holds_even_when_the_size_lies(tmp_path, monkeypatch):
    p = tmp_path / "big.toml"
    p.write_bytes(b"#" * (CAP + 1))
    with pytest.raises(ParameterError, match="expected a file of at most 1000 bytes, got a larger one"):
        _read(p)
    p.write_bytes(b"#" * CAP)
    assert len(_read(p)) == CAP  # exactly the cap is fine
    p.write_bytes(b"#" * (3 * CAP))
    real_fstat = os.fstat

    class Shrunk:  # what fstat said before the file grew
        def __init__(self, st):
            self.st_mode, self.st_size = st.st_mode, 10

    monkeypatch.setattr(files.os, "fstat", lambda fd: Shrunk(real_fstat(fd)))
    with pytest.raises(ParameterError, match="larger one"):
        _read(p)


def test_encoding_and_os_errors_are_one_error(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes(b"name = \"\xe9\"\n")
    with pytest.raises(ParameterError, match="expected UTF-8 text, got the byte 0xe9 at offset 8"):
        _read(p)
    with pytest.raises(ParameterError, match="no such file"):
        _read(tmp_path / "missing.toml")
    with pytest.raises(ParameterError, match=r"File name too long"):
        _read(tmp_path / ("a" * 300))
    with pytest.raises(ParameterError, match="empty string"):
        _read("")
    with pytest.raises(ParameterError, match="NUL"):
        _read("a\0b")
    with pytest.raises(DesignFileError):  # the caller chooses the error type
        files.read_text("", "design", CAP, DesignFileError)


def test_parse_toml_caps_nesting():
    deep_ok = "x = " + "[" * 31 + "]" * 31
    assert files.nesting_depth(files.parse_toml(deep_ok, "d")) == 32  # the root table counts as one level
    with pytest.raises(ParameterError, match="nested at most 32 deep"):
        files.parse_toml("x = " + "[" * 32 + "]" * 32, "d")
    with pytest.raises(ParameterError, match="nested at most 32 deep"):
        files.parse_toml("x = " + "[" * 5000 + "]" * 5000, "d")  # RecursionError before the fix
    with pytest.raises(ParameterError, match="nested at most 32 deep"):
        files.parse_toml("x = " + "{a = " * 40 + "1" + "}" * 40, "d")


@pytest.mark.parametrize("text", [
    ".".join(["a"] * 100_000) + " = 1",              # > 4 GB in tomllib before the fix
    "[" + ".".join(["t"] * 40) + "]",                 # a table header
    '"a"' + ' . "b"' * 40 + " = 1",                   # quoted parts
    "x = {" + ".".join(["k"] * 40) + " = 1}",         # inside an inline table
])
def test_long_dotted_keys_are_refused_before_parsing(text):
    with pytest.raises(ParameterError, match="dotted keys of at most 32 parts"):
        files.parse_toml(text, "d")


def test_dotted_keys_up_to_the_cap_and_ordinary_values_parse():
    assert files.nesting_depth(files.parse_toml(".".join(["a"] * 32) + " = 1", "d")) == 32
    data = files.parse_toml('pose = [1.5, -0.2, 1.5707963]\nname = "a.b"\nt = 1979-05-27\n', "d")
    assert data["pose"] == [1.5, -0.2, 1.5707963] and data["name"] == "a.b"


def test_parse_toml_errors_are_one_error():
    with pytest.raises(ParameterError, match="invalid TOML"):
        files.parse_toml("robot = [", "d")
    with pytest.raises(ParameterError, match=r"invalid TOML value: Exceeds the limit \(4300 digits\)"):
        files.parse_toml("x = " + "1" * 5001, "d")  # ValueError, not TOMLDecodeError, before the fix


def test_write_is_atomic_and_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    p = tmp_path / "out.json"
    files.write_text_atomic(p, "old\n")
    assert p.read_text() == "old\n"
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~files._umask()

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(files.os, "fsync", full)
    with pytest.raises(OutputPathError, match="No space left on device"):
        files.write_text_atomic(p, "new\n")
    assert p.read_text() == "old\n"  # never half-written
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out.json"]  # no temporary file left


def test_write_never_follows_a_link_or_replaces_a_special_file(tmp_path):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    target = outside / "victim.txt"
    target.write_text("keep")
    work = tmp_path / "work"
    work.mkdir()
    (work / "out.json").symlink_to(target)
    with pytest.raises(OutputPathError, match="got a symbolic link"):
        files.write_text_atomic(work / "out.json", "x")
    assert target.read_text() == "keep"
    os.mkfifo(work / "fifo")
    with pytest.raises(OutputPathError, match="got a FIFO"):
        files.write_text_atomic(work / "fifo", "x")
    with pytest.raises(OutputPathError, match="got a directory"):
        files.write_text_atomic(work, "x")
    with pytest.raises(OutputPathError, match="no such directory"):
        files.write_text_atomic(work / "missing" / "out.json", "x")
    with pytest.raises(OutputPathError, match="empty string"):
        files.write_text_atomic("", "x")


@pytest.mark.parametrize("write, data", [(files.write_bytes_atomic, b"\x00new"), (files.write_text_atomic, "new")])
def test_a_link_made_during_the_write_is_not_replaced(tmp_path, monkeypatch, write, data):
    # the target is checked again just before the rename, for bytes and text alike (one writer)
    target = tmp_path / "victim.txt"
    target.write_text("keep")
    out = tmp_path / "out.bin"
    fsync = os.fsync

    def swap_in_a_link(fd):
        out.symlink_to(target)
        fsync(fd)

    monkeypatch.setattr(files.os, "fsync", swap_in_a_link)
    with pytest.raises(OutputPathError, match="out.bin: expected a regular file, got a symbolic link"):
        write(out, data, "records")
    assert out.is_symlink() and target.read_text() == "keep"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out.bin", "victim.txt"]  # no temporary file left


def test_bytes_and_text_writes_give_the_same_file(tmp_path):
    files.write_bytes_atomic(tmp_path / "b", "é\n".encode())
    files.write_text_atomic(tmp_path / "t", "é\n")
    assert (tmp_path / "b").read_bytes() == (tmp_path / "t").read_bytes() == b"\xc3\xa9\n"
    assert stat.S_IMODE((tmp_path / "b").stat().st_mode) == 0o666 & ~files._umask()


def test_check_writable_probes_and_leaves_nothing(tmp_path):
    assert files.check_writable(tmp_path / "new.json") == tmp_path / "new.json"
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(OutputPathError, match="got a character device"):
        files.check_writable("/dev/null")  # os.replace would swap the device for a file when root
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputPathError, match="expected a directory"):
        files.check_writable(tmp_path / "f" / "x.json")


def test_prepare_directory_creates_probes_and_names_what_is_in_the_way(tmp_path):
    assert files.prepare_directory(tmp_path / "a" / "b", "out") == tmp_path / "a" / "b"
    assert (tmp_path / "a" / "b").is_dir() and list((tmp_path / "a" / "b").iterdir()) == []
    (tmp_path / "f").write_text("keep")
    for bad, needle in ((tmp_path / "f", "expected a directory, got a regular file"),
                        ("/dev/null", "expected a directory, got a character device"),
                        (tmp_path / "f" / "x", "cannot create it (Not a directory)"),
                        ("", "expected a directory path, got an empty string")):
        with pytest.raises(OutputPathError, match=re.escape(needle)):
            files.prepare_directory(bad, "out")
    assert (tmp_path / "f").read_text() == "keep"


def test_a_file_path_ending_in_a_slash_is_refused_before_path_drops_it(tmp_path):
    for call in (lambda p: files.check_writable(p, "records"), lambda p: files.write_text_atomic(p, "x", "records")):
        with pytest.raises(OutputPathError, match=r"records: expected a file path, got .*out/', which ends in '/'"):
            call(f"{tmp_path}/out/")
    assert list(tmp_path.iterdir()) == []
    assert files.check_path("plot", "figs/", noun="directory path").name == "figs"
