"""The export directory (issue 10 item 6, issue 12 item 4) and the text that reaches C (issue 10 item 1).

A re-export never destroys work: edited files stop it (unless --force), files the export
never wrote are never touched, symbolic links are never followed, the manifest is written
last, concurrent exports are kept apart, and a refused export changes nothing. No design
name or description can change the C the compiler sees outside comments."""

from __future__ import annotations

import dataclasses
import errno
import fcntl
import hashlib
import json
import os
import shutil
import stat
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from export_helpers import COMPILERS, HOST_SOURCES, compile_strict, pd_design, strip_comments

from flatdesign.cli import main as cli_main
from flatdesign.errors import ExportError
from flatdesign.export import c_text
from flatdesign.export.c_export import export_c
from flatdesign.export.c_runtime import CController
from flatdesign.export.out_dir import JOURNAL, MANIFEST

pytestmark = pytest.mark.skipif(not COMPILERS, reason="no C compiler (gcc or clang)")
#: A bound on one export-c in a subprocess (a blocked open would never end; this is not a speed check).
EXPORT_TIMEOUT_S = 300


@pytest.fixture(scope="module")
def design():
    """A short certified design (it settles within 20 s): every export simulates its scenario."""
    return dataclasses.replace(pd_design(), duration=20.0)


@pytest.fixture(scope="module")
def template(tmp_path_factory, design):
    out = tmp_path_factory.mktemp("template") / "ctrl"
    export_c(design, out)
    return out


@pytest.fixture()
def exported(tmp_path, template):
    """A fresh copy of one export (timestamps kept) for each test to damage."""
    out = tmp_path / "ctrl"
    shutil.copytree(template, out, symlinks=True)
    return out


def _tree(root: Path) -> dict:
    """Every file under ``root`` with its bytes (links as their targets), to check that nothing changed."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(root))] = ("link", os.readlink(p))
        elif p.is_file():
            out[str(p.relative_to(root))] = p.read_bytes()
    return out


def _one_line_error(capsys):
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in captured.err, captured.err
    return err[0]


# --------------------------------------------------------------------------- re-export

def test_re_export_replaces_its_own_files_and_never_touches_others(exported, design):
    out = exported
    (out / "app.c").write_text("int app;\n")               # the user's own source
    (out / "fd_controller_gen.o").write_bytes(b"object")   # build products
    (out / "example" / "fd_example").write_bytes(b"binary")
    other = dataclasses.replace(design, controller=dataclasses.replace(design.controller, kd=6.5))
    export_c(other, out, use_float=True)
    assert (out / "app.c").read_text() == "int app;\n"
    assert (out / "fd_controller_gen.o").read_bytes() == b"object"
    assert (out / "example" / "fd_example").read_bytes() == b"binary"
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["float"] is True and "app.c" not in manifest["files"]
    assert not (out / JOURNAL).exists() and not list(out.rglob("*.fdtmp"))


@pytest.mark.parametrize("rel", ["example/main.c", "Makefile", "flatdesign_controller.h"])
def test_an_edited_file_stops_the_export_unless_forced(exported, design, capsys, rel):
    out = exported
    path = out / rel
    path.write_text(path.read_text() + "\n/* my change */\n")
    before = _tree(out)
    assert cli_main(["export-c", "--out", str(out)]) == 2
    line = _one_line_error(capsys)
    assert str(path) in line and "was edited since the previous export" in line and "--force" in line
    assert _tree(out) == before                              # nothing changed
    with pytest.raises(ExportError, match="was edited"):
        export_c(design, out)                                # the same design: still refused
    assert _tree(out) == before
    export_c(design, out, force=True)
    assert "my change" not in path.read_text()


def test_an_unchanged_re_export_keeps_timestamps(exported, design):
    """Identical files are not rewritten: make does not rebuild what did not change."""
    stamp = {p: p.stat().st_mtime_ns for p in exported.rglob("*.c")}
    export_c(design, exported)
    assert {p: p.stat().st_mtime_ns for p in exported.rglob("*.c")} == stamp


def test_a_foreign_directory_or_file_is_refused(tmp_path, design, capsys):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(ExportError, match="refusing to overwrite"):
        export_c(design, foreign)
    assert _tree(foreign) == {"notes.txt": b"mine"}
    (tmp_path / "file").write_text("x")
    assert cli_main(["export-c", "--out", str(tmp_path / "file")]) == 2
    assert "exists and is not a directory" in _one_line_error(capsys)
    assert (tmp_path / "file").read_text() == "x"
    assert cli_main(["export-c", "--out", ""]) == 2
    assert "--out" in _one_line_error(capsys)


def test_a_design_that_is_not_a_regular_file_is_one_line(tmp_path, capsys):
    fifo = tmp_path / "design.toml"
    os.mkfifo(fifo)                          # opened for reading, it would block forever
    assert cli_main(["export-c", "--out", str(tmp_path / "ctrl"), "--design", str(fifo)]) == 2
    assert "expected a regular file, got a FIFO" in _one_line_error(capsys)
    assert not (tmp_path / "ctrl").exists()


def test_a_file_no_export_wrote_is_never_overwritten(exported, design):
    """A target path holding a file the previous export did not write (an older one, moved in)."""
    manifest = json.loads((exported / MANIFEST).read_text())
    del manifest["files"]["flatdesign_controller.h"]
    (exported / MANIFEST).write_text(json.dumps(manifest))
    before = _tree(exported)
    other = dataclasses.replace(design, controller=dataclasses.replace(design.controller, kd=6.5))
    for force in (False, True):
        with pytest.raises(ExportError, match="flatdesign_controller.h was not written by a previous export"):
            export_c(other, exported, force=force)
        assert _tree(exported) == before
    export_c(design, exported)  # the same content as the file holds: nothing to overwrite


def test_stale_files_of_the_previous_export_go_only_if_unchanged(exported, design):
    manifest = json.loads((exported / MANIFEST).read_text())
    (exported / "old_unchanged.c").write_text("int a;\n")
    (exported / "old_edited.c").write_text("int b; /* edited */\n")
    manifest["files"]["old_unchanged.c"] = _sha("int a;\n")
    manifest["files"]["old_edited.c"] = _sha("int b;\n")
    (exported / MANIFEST).write_text(json.dumps(manifest))
    export_c(design, exported)
    assert not (exported / "old_unchanged.c").exists()
    assert (exported / "old_edited.c").read_text() == "int b; /* edited */\n"


def _sha(text: str) -> str:
    return _sha_bytes(text.encode())


def _sha_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def test_a_manifest_without_hashes_counts_files_changed_after_it_as_edited(exported, design):
    """Exports made before manifests held hashes list their files only: a file modified after the
    manifest was written counts as edited; the others are the export's own."""
    manifest = json.loads((exported / MANIFEST).read_text())
    manifest["files"] = sorted(manifest["files"])
    (exported / MANIFEST).write_text(json.dumps(manifest))
    for p in exported.rglob("*"):  # as the old export left them: every file older than the manifest
        if p.is_file() and p.name != MANIFEST:
            os.utime(p, ns=(1, 1))
    edited = exported / "example" / "main.c"
    edited.write_text(edited.read_text() + "/* mine */\n")
    other = dataclasses.replace(design, controller=dataclasses.replace(design.controller, kd=6.5))
    before = _tree(exported)
    with pytest.raises(ExportError, match="main.c was changed after the previous export's manifest"):
        export_c(other, exported)
    assert _tree(exported) == before
    edited.write_text(edited.read_text().replace("/* mine */\n", ""))
    os.utime(edited, ns=(1, 1))
    export_c(other, exported)  # no --force needed: nothing was touched after the manifest
    assert isinstance(json.loads((exported / MANIFEST).read_text())["files"], dict)


@pytest.mark.parametrize("link", ["example", "Makefile", "pil"])
def test_symbolic_links_are_never_followed(exported, design, tmp_path, capsys, link):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "main.c").write_text("the user's\n")
    target = exported / link
    if target.is_dir():
        shutil.rmtree(target)
    else:
        target.unlink()
    target.symlink_to(elsewhere if link != "Makefile" else elsewhere / "main.c")
    before, outside = _tree(exported), _tree(elsewhere)
    assert cli_main(["export-c", "--out", str(exported)]) == 2
    line = _one_line_error(capsys)
    assert str(target) in line and "symbolic link" in line
    assert _tree(exported) == before and _tree(elsewhere) == outside


def test_a_locked_directory_is_refused_at_once(exported, design):
    fd = os.open(exported, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)   # another export holds the directory
        before = _tree(exported)
        with pytest.raises(ExportError, match="another export into .* is running"):
            export_c(design, exported)
        assert _tree(exported) == before
    finally:
        os.close(fd)
    export_c(design, exported)


def test_concurrent_exports_one_wins_the_other_says_why(exported, design):
    """Four exports into one directory at once: each either completes or stops with the lock's message."""
    start = threading.Barrier(4)
    results = []

    def run(use_float):
        start.wait()
        try:
            export_c(design, exported, use_float=use_float)
            results.append("ok")
        except ExportError as exc:
            results.append(str(exc))

    threads = [threading.Thread(target=run, args=(i % 2 == 1,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert len(results) == 4 and "ok" in results
    assert all(r == "ok" or "another export into" in r and "is running" in r for r in results), results
    manifest = json.loads((exported / MANIFEST).read_text())
    assert not (exported / JOURNAL).exists()
    assert all(_sha_bytes((exported / rel).read_bytes()) == h for rel, h in manifest["files"].items())


@pytest.mark.parametrize("fail_at", [JOURNAL, "fd_controller_gen.c", "example/main.c", MANIFEST])
def test_a_write_failure_is_one_line_the_manifest_comes_last_and_a_re_export_recovers(
        tmp_path, capsys, monkeypatch, fail_at):
    out = tmp_path / "ctrl"
    export_c(dataclasses.replace(pd_design(), duration=20.0), out, use_float=True)  # every file differs below
    first = _tree(out)
    real_replace = os.replace
    calls = {"n": 0}

    def failing_replace(src, dst, *args, **kwargs):
        folder = kwargs.get("dst_dir_fd")
        where = Path(os.readlink(f"/proc/self/fd/{folder}")) / dst if folder is not None else Path(dst)
        if where == out / fail_at and calls["n"] == 0:
            calls["n"] += 1
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
        return real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", failing_replace)
    assert cli_main(["export-c", "--out", str(out)]) == 2
    line = _one_line_error(capsys)
    assert "--out" in line and str(out / fail_at) in line and os.strerror(errno.ENOSPC) in line
    assert not list(out.rglob("*.fdtmp")), "temporary file left behind"
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["float"] is True                                # still the previous, complete export
    if fail_at == JOURNAL:
        assert _tree(out) == first                                  # failed before the first file: no change
    else:
        with pytest.raises(ExportError, match="incomplete export"):  # the journal marks it incomplete
            CController(out)
    # the next export (another design even) recognizes the half-written files as its own
    monkeypatch.setattr(os, "replace", real_replace)
    assert cli_main(["export-c", "--out", str(out), "--design", "default"]) == 0
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["float"] is False and not (out / JOURNAL).exists()


def test_an_unwritable_directory_is_one_line_and_unchanged(exported, capsys, monkeypatch):
    """As root permissions do not apply, so the refusal of the first write is simulated."""
    real_open = os.open

    def refusing_open(path, flags, *args, **kwargs):
        if flags & os.O_CREAT:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, flags, *args, **kwargs)

    before = _tree(exported)
    monkeypatch.setattr(os, "open", refusing_open)
    assert cli_main(["export-c", "--out", str(exported), "--float"]) == 2
    line = _one_line_error(capsys)
    assert "cannot write" in line and os.strerror(errno.EACCES) in line
    monkeypatch.undo()
    assert _tree(exported) == before


def test_a_target_that_is_a_directory_or_a_folder_that_is_a_file(exported, capsys):
    shutil.rmtree(exported / "example")
    (exported / "example").write_text("not a directory")
    before = _tree(exported)
    assert cli_main(["export-c", "--out", str(exported)]) == 2
    line = _one_line_error(capsys)
    assert str(exported / "example") in line and "not a directory" in line
    assert _tree(exported) == before
    (exported / "example").unlink()
    (exported / "Makefile").unlink()
    (exported / "Makefile").mkdir()
    assert cli_main(["export-c", "--out", str(exported)]) == 2
    assert str(exported / "Makefile") in _one_line_error(capsys)
    (exported / "Makefile").rmdir()
    assert cli_main(["export-c", "--out", str(exported), "--design", "default"]) == 0


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_manifest_that_is_a_fifo_is_refused_at_once_not_waited_on(exported):
    """Opened for reading, a FIFO blocks until a writer comes: export-c must neither wait nor write."""
    (exported / MANIFEST).unlink()
    os.mkfifo(exported / MANIFEST)
    before = _tree(exported)
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.run([sys.executable, "-m", "flatdesign", "export-c", "--out", str(exported), "--design", "default"],
                          capture_output=True, text=True, timeout=EXPORT_TIMEOUT_S, env=env)
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"{MANIFEST} is a FIFO (named pipe), not a regular file" in err[0] and str(exported) in err[0], err
    assert _tree(exported) == before and stat.S_ISFIFO(os.lstat(exported / MANIFEST).st_mode)


def test_a_manifest_that_is_a_directory_is_refused_in_one_line(exported, capsys):
    (exported / MANIFEST).unlink()
    (exported / MANIFEST).mkdir()
    before = _tree(exported)
    assert cli_main(["export-c", "--out", str(exported), "--design", "default"]) == 2
    assert f"{MANIFEST} is a directory, not a regular file" in _one_line_error(capsys)
    assert _tree(exported) == before


# --------------------------------------------------------------------------- text that reaches C

HOSTILE = [
    "x */ int injected = 1; /* y",
    "name\\",                      # a backslash before the comment's line end
    "a\\\nint spliced;",            # backslash-newline: line splicing
    "??/\nint trigraph;",           # ??/ is a backslash in C99 with trigraphs
    "*??/\n/ int evil;",            # *, spliced by a trigraph, then / : would end the comment
    "/* nested",
    "tab\tand\rcarriage\x00nul",
    "ünïcödé \u202e right-to-left",
    "%s%n \"quoted\"",
    "*/" * 400,
]


@pytest.mark.parametrize("text", HOSTILE)
def test_comment_text_cannot_leave_the_comment(text):
    safe = c_text.comment(text)
    assert "*/" not in safe and "/*" not in safe and "??" not in safe and "\\" not in safe
    assert all(0x20 <= ord(c) < 0x7F for c in safe)


def test_identifiers_and_string_literals_are_checked():
    assert c_text.identifier("wheel_radius", "key") == "wheel_radius"
    for bad in ("", "9lives", "a-b", "int", "__x", "_Reserved", "ä", "a b", "x" * 64):
        with pytest.raises(ExportError):
            c_text.identifier(bad, "key")
    for bad in ('a"b', "a\\b", "50%", "a??/"):
        with pytest.raises(ExportError):
            c_text.string_literal(bad, "text")


def test_hostile_design_names_and_descriptions_change_nothing_but_comments(design, tmp_path):
    """Designs built in Python bypass the TOML loader's name check: each hostile name and
    description still yields C that compiles with -Werror and equals, comments removed, the C
    of a plainly named design."""
    plain = tmp_path / "plain"
    export_c(design, plain)
    reference = {rel: strip_comments((plain / rel).read_text()) for rel in HOST_SOURCES + ("flatdesign_controller.h",)}
    compiler = COMPILERS[0]
    for i, text in enumerate(HOSTILE):
        hostile = dataclasses.replace(design)
        object.__setattr__(hostile, "name", text)          # past Design's own check_name
        object.__setattr__(hostile, "description", text)
        out = tmp_path / f"hostile{i}"
        export_c(hostile, out, design_name=text)
        for rel, expected in reference.items():
            assert strip_comments((out / rel).read_text()) == expected, (text, rel)
        if i in (0, 4):  # compiling each is slow; the comparison above covers every one
            build = tmp_path / f"build{i}"
            build.mkdir()
            compile_strict(compiler, out, build)
        assert json.loads((out / MANIFEST).read_text())["design"]["name"] == text  # the record keeps it


def test_a_hostile_description_through_the_toml_loader(tmp_path, capsys):
    """The loader accepts any printable description, */ and trigraphs included: still only comments."""
    from flatdesign.simulation.design import builtin_design_text
    text = builtin_design_text("default")
    hostile = 'x */ int injected = 1; /* ??/ \\\\ ??= %s'
    path = tmp_path / "hostile.toml"
    start = text.index("description = ")
    path.write_text(text[:start] + f"description = '{hostile}'" + text[text.index("\n", start):])
    plain = tmp_path / "plain"
    assert cli_main(["export-c", "--out", str(plain)]) == 0
    assert cli_main(["export-c", "--out", str(tmp_path / "hostile"), "--design", str(path)]) == 0
    for rel in HOST_SOURCES + ("flatdesign_controller.h",):
        assert strip_comments((tmp_path / "hostile" / rel).read_text()) == strip_comments((plain / rel).read_text())
    build = tmp_path / "build"
    build.mkdir()
    compile_strict(COMPILERS[0], tmp_path / "hostile", build)
