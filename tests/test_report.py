"""``python -m flatdesign.report``: the non-notebook steps end to end, and loud notebook failures.

The notebooks themselves are executed by ``make test`` through nbmake
(``pytest notebooks --nbmake``), so here they are only linked, not run; the
failure path is checked on tiny throw-away notebooks. The whole command, notebooks and
browser check included, runs once in ``tests/test_report_browser.py``.
"""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

import nbformat
import pytest
from nbclient.exceptions import CellExecutionError
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

from flatdesign.report import build as report
from flatdesign.simulation.design import BUILTIN_DESIGNS

COMMITTED_README = Path(__file__).resolve().parent.parent / "reports" / "README.md"


def _notebook(path, *sources):
    nb = new_notebook(cells=[new_markdown_cell("# test")] + [new_code_cell(s) for s in sources],
                      metadata={"kernelspec": {"display_name": "Python 3", "language": "python",
                                               "name": "python3"}})
    nbformat.write(nb, path)
    return path


@pytest.fixture(scope="module")
def skip_notebooks_report(tmp_path_factory):
    # A relative --out, as `make report` passes it: every step must cope with that.
    base = tmp_path_factory.mktemp("report")
    cwd = os.getcwd()
    os.chdir(base)
    try:
        # the browser check is tested with the whole report in tests/test_report_browser.py
        assert report.main(["--out", "reports", "--skip-notebooks", "--no-browser-check"]) == 0
    finally:
        os.chdir(cwd)
    return base / "reports"


def test_designs_json_has_verdicts_metrics_sweep_and_figures(skip_notebooks_report):
    from flatdesign.report.index_page import FIGURES
    from flatdesign.report.tables import SWEEP_RUNS

    designs = json.loads((skip_notebooks_report / "designs.json").read_text())
    assert set(designs) == set(BUILTIN_DESIGNS)
    for name, info in designs.items():
        for key in ("criterion1", "criterion2", "criterion2_min", "criterion1_reason", "criterion2_reason"):
            assert key in info["certificate"], (name, key)
            assert key in info["sampled_certificate"], (name, key)
        for key in ("max_error_m", "settling_time_s", "steady_state_mean_error_m", "max_actuator_fraction"):
            assert isinstance(info["metrics"][key], float), (name, key)
        # every figure of a design section, in the index's order, each a real PNG
        assert info["figures"] == list(FIGURES), name
        for fig in info["figures"]:
            data = (skip_notebooks_report / "figures" / name / fig).read_bytes()
            assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, (name, fig)
        sweep = info["sweep"]
        assert sweep["runs"] == SWEEP_RUNS >= 200
        hist = sweep["settling_histogram"]
        assert sum(hist["counts"]) + hist["not_settled"] == sweep["runs"]
        assert hist["not_settled"] == sweep["failed_to_settle"]
    # the article's reported transient is reproduced by `paper`, which fails Criterion 2, sampled too
    assert designs["paper"]["certificate"]["criterion1"] and not designs["paper"]["certificate"]["criterion2"]
    assert not designs["paper"]["sampled_certificate"]["criterion2"]
    for name in ("default", "dynamic", "car"):
        assert designs[name]["certificate"]["criterion2"] and designs[name]["sampled_certificate"]["criterion2"]
        assert designs[name]["metrics"]["actuator_limit_respected"] and designs[name]["metrics"]["settled"]
        assert designs[name]["sweep"]["failed_to_settle"] == 0, name
    assert designs["dynamic"]["certificate"]["order"] == 3


def test_designs_json_matches_a_fresh_certification_and_sweep(skip_notebooks_report):
    """The numbers the index shows are the package's: certify_sampled and a sweep recomputed here agree."""
    from flatdesign.control.certification import certify_sampled
    from flatdesign.report.tables import design_sweep, run_design

    designs = json.loads((skip_notebooks_report / "designs.json").read_text())
    run = run_design("car")
    c = run.design.controller
    sampled = certify_sampled(c.transfer_function, c.sample_time, c.discretization, order=c.order)
    info = designs["car"]
    assert info["sampled_certificate"]["spectral_radius"] == sampled.spectral_radius
    assert info["sampled_certificate"]["criterion2_min"] == sampled.criterion2_min
    sweep = design_sweep(run).summary()
    assert info["sweep"]["metrics"] == json.loads(json.dumps(sweep["metrics"]))
    assert info["metrics"]["settling_time_s"] == run.metrics["settling_time_s"]


def test_c_export_is_built_with_strict_flags(skip_notebooks_report):
    export = skip_notebooks_report / "c_export"
    assert (export / "libflatdesign_controller.a").is_file()
    assert (export / "example" / "fd_example").is_file()
    log = (export / "build.log").read_text()
    assert "-Werror" in log and "-pedantic" in log and "-std=c99" in log
    assert "warning" not in log


def _text(fragment: str) -> str:
    """The text of an HTML fragment (tags dropped, entities decoded, blanks collapsed)."""
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", fragment)).split())


def _section(index: str, anchor: str) -> str:
    match = re.search(rf'<section id="{re.escape(anchor)}">(.*?)</section>', index, re.S)
    assert match, anchor
    return match.group(1)


def test_index_has_a_section_per_design(skip_notebooks_report):
    index = (skip_notebooks_report / "index.html").read_text()
    designs = json.loads((skip_notebooks_report / "designs.json").read_text())
    for name, info in designs.items():
        assert f"<td>{name}</td>" in index  # the overview row
        section = _section(index, f"design-{name}")
        text = _text(section)
        # the verdict table says what designs.json says, criteria exact and sampled
        c, s = info["certificate"], info["sampled_certificate"]
        verdict = {True: "holds", False: "FAILS"}
        assert f"(exact) {verdict[c['criterion1']]}" in text, name
        assert f"> 1 (exact) {verdict[c['criterion2']]} (min {c['criterion2_min']:.4g})" in text, name
        ts = f"at Ts = {s['sample_time']:g} s"
        assert f"sampled Criterion 1 {ts} ({s['method']}) {verdict[s['criterion1']]}" in text, name
        assert f"sampled Criterion 2 {ts} {verdict[s['criterion2']]} (min {s['criterion2_min']:.4g})" in text, name
        assert f"settling time (|e| <= 0.01 m) {info['metrics']['settling_time_s']:.3f}" in text, name
        # every figure of the design is shown in its section, from its own directory
        shown = re.findall(r'<img src="([^"]+)"', section)
        assert shown == [f"figures/{name}/{f}" for f in info["figures"]], name
        sweep = info["sweep"]
        assert (f"{sweep['runs']} runs of {sweep['duration_s']:g} s" in text
                and f"{sweep['failed_to_settle']} not settled" in text), name
        assert f"plant {info['plant']}" in text and info["loop"] in text, name
    # the overview and the article's row
    assert "criterion 2" in index and "article (reported)" in index


def test_index_has_a_section_per_plant(skip_notebooks_report):
    from flatdesign import registry

    index = (skip_notebooks_report / "index.html").read_text()
    summaries = json.loads((skip_notebooks_report / "derivation.json").read_text())
    assert list(summaries) == list(registry.BUILTIN_PLANTS)
    for name, summary in summaries.items():
        text = _text(_section(index, f"plant-{name}"))
        degrees = ", ".join(map(str, summary["relative_degrees"]))
        assert f"relative degrees (per flat-output channel) {degrees}" in text, name
        # symbolic proofs and numeric checks are labelled as what they are
        for key in summary["proofs"]:
            assert f"{key}: proved symbolically" in text, (name, key)
        assert "casadi_matches_sympy: checked numerically" in text, name
        for act, limit in summary["actuator_limits"].items():
            want = f"{limit[0]} ≤ {act} ≤ {limit[1]}" if isinstance(limit, list) else f"|{act}| ≤ {limit}"
            assert want in text, (name, act)  # a push-only thrust's range as a range
    assert "relative degrees (per flat-output channel) 3, 3" in _text(_section(index, "plant-ddwmr_dynamic"))


def test_index_labels_failed_proofs_and_sampled_criteria_and_links_notebooks(skip_notebooks_report):
    summaries = json.loads((skip_notebooks_report / "derivation.json").read_text())
    designs = json.loads((skip_notebooks_report / "designs.json").read_text())
    broken = json.loads(json.dumps(summaries))
    broken["car"]["verified"]["condition1"] = False
    broken["car"]["proofs"]["condition1"]["status"] = "refuted"
    # a loop certified in continuous time whose sampled version fails (too slow a sample rate)
    designs = json.loads(json.dumps(designs))
    designs["car"]["sampled_certificate"].update(criterion1=False, criterion2=False)
    pages = [skip_notebooks_report / (nb.stem + ".html") for nb in report.notebooks()]
    assert len(pages) >= 5
    index = report._index(skip_notebooks_report, broken, designs, pages).read_text()
    car = _text(_section(index, "design-car"))
    assert "G stable (exact) holds" in car and "sampled Criterion 1 at Ts = 0.01 s (zoh) FAILS" in car
    assert "> 1 (exact) holds" in car and "sampled Criterion 2 at Ts = 0.01 s FAILS" in car
    assert "condition1: REFUTED (a counterexample was found)" in _text(_section(index, "plant-car"))
    assert "condition1: proved symbolically" in _text(_section(index, "plant-ddwmr"))
    for page in pages:
        assert f'href="{page.name}"' in index


def test_render_notebook_embeds_figures_and_loads_nothing_from_the_network(tmp_path):
    nb = _notebook(tmp_path / "ok.ipynb",
                   "import matplotlib.pyplot as plt\nplt.plot([0, 1], [1, 0])\nplt.show()")
    page = report.render_notebook(nb, tmp_path)
    assert page.name == "ok.html"
    text = page.read_text()
    assert "data:image/png;base64" in text
    # MathJax through a relative URL, beside the page; no other script (nbconvert's default is a CDN)
    assert report.MATHJAX_URL.startswith("mathjax/MathJax.js?")
    assert re.findall(r'<script[^>]*\ssrc="([^"]*)"', text) == [report.MATHJAX_URL]
    assert "https://" not in "".join(re.findall(r"<(?:script|link)[^>]*>", text))


@pytest.mark.parametrize("deep", [False, True], ids=["short-tmpdir", "tmpdir-too-deep-for-a-socket"])
def test_render_notebook_talks_to_its_kernel_over_a_private_unix_socket(tmp_path, capfd, monkeypatch, deep):
    # Over localhost TCP any local user can reach the kernel (ipykernel warns so on every notebook).
    short = Path(tempfile.mkdtemp(prefix="fdk-", dir="/tmp"))
    monkeypatch.setattr(report.tempfile, "tempdir", str(tmp_path / ("d" * 120) if deep else short))
    (tmp_path / ("d" * 120)).mkdir()
    nb = _notebook(tmp_path / "where.ipynb",
                   "import os\nfrom ipykernel.kernelapp import IPKernelApp\napp = IPKernelApp.instance()\n"
                   "print('transport', app.transport, oct(os.stat(os.path.dirname(app.ip)).st_mode & 0o777))")
    page = report.render_notebook(nb, tmp_path)
    assert "transport ipc 0o700" in page.read_text()
    assert "without encryption" not in capfd.readouterr().err
    assert list(short.iterdir()) == [] and list((tmp_path / ("d" * 120)).iterdir()) == []  # the sockets are gone
    monkeypatch.undo()  # capfd's teardown makes a temporary file too
    short.rmdir()


def test_copy_mathjax_replaces_an_older_copy(tmp_path):
    stale = tmp_path / "mathjax" / "stale.js"
    stale.parent.mkdir()
    stale.write_text("old")
    target = report.copy_mathjax(tmp_path)
    assert not stale.exists()
    assert (target / "MathJax.js").is_file() and (target / "config" / "TeX-AMS-MML_HTMLorMML-full.js").is_file()
    assert "STIX-Web" in (target / report.MATHJAX_LOCAL_CONFIG).read_text()
    assert not (target / "jax" / "output" / "SVG").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mathjax"]  # no staging directory left


def test_committed_readme_is_what_the_report_writes(skip_notebooks_report):
    written = (skip_notebooks_report / "README.md").read_text()
    assert written == COMMITTED_README.read_text(), (
        "reports/README.md differs from what `make report` writes: run `make report` and commit it")
    for name in ("index.html", "derivation.json", "derivation.txt", "designs.json", "c_export/", "mathjax/",
                 "screenshots/<page>.png", "browser_check.json", "README.md"):
        assert f"`{name}" in written, name
    for nb in report.notebooks():
        assert f"`{nb.stem}.html`" in written
    # every file this run wrote is described
    for entry in skip_notebooks_report.iterdir():
        assert f"`{entry.name}{'/' if entry.is_dir() else '`'}" in written, entry.name


def test_main_says_in_one_line_that_it_skipped_the_browser_check(tmp_path, monkeypatch, capsys,
                                                                   skip_notebooks_report):
    summary = json.loads((skip_notebooks_report / "derivation.json").read_text())
    designs = json.loads((skip_notebooks_report / "designs.json").read_text())
    monkeypatch.setattr(report, "_derivation", lambda out: summary)
    monkeypatch.setattr(report, "_designs", lambda out: designs)
    monkeypatch.setattr(report, "_export_c", lambda out: out)
    missing = tmp_path / "no-chromium"
    assert report.main(["--out", str(tmp_path / "out"), "--skip-notebooks", "--chromium", str(missing)]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if "browser check" in line]
    assert lines == [f"      browser check skipped: no Chromium at {missing}"]
    assert not (tmp_path / "out" / "screenshots").exists()


def test_bad_out_or_flag_is_one_line_exit_2_before_any_work(tmp_path, monkeypatch, capsys):
    def boom(out):
        raise AssertionError("started the report although --out is unusable")
    monkeypatch.setattr(report, "_derivation", boom)
    (tmp_path / "f").write_text("keep")
    for out, needle in ((tmp_path / "f", "expected a directory, got a regular file"),
                        (tmp_path / "f" / "r", "cannot create it"),
                        ("", "expected a directory path, got an empty string")):  # not the current directory
        assert report.main(["--out", str(out), "--skip-notebooks", "--no-browser-check"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("report: error: out: ") and needle in err, err
    with pytest.raises(SystemExit) as info:
        report.main(["--bogus"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1 and "unrecognized arguments: --bogus" in err, err


def test_render_notebook_raises_on_a_failing_cell(tmp_path):
    nb = _notebook(tmp_path / "bad.ipynb", "x = 1", "raise ValueError('boom from a cell')", "y = 2")
    with pytest.raises(CellExecutionError, match="boom from a cell"):
        report.render_notebook(nb, tmp_path)
    assert not (tmp_path / "bad.html").exists()


def test_main_fails_when_a_notebook_fails(tmp_path, monkeypatch, skip_notebooks_report):
    nb_dir = tmp_path / "notebooks"
    nb_dir.mkdir()
    _notebook(nb_dir / "01_fine.ipynb", "1 + 1")
    _notebook(nb_dir / "02_broken.ipynb", "1 / 0")
    monkeypatch.setattr(report, "NOTEBOOK_DIR", nb_dir)
    # the slow steps are checked above; reuse their outputs
    summary = json.loads((skip_notebooks_report / "derivation.json").read_text())
    designs = json.loads((skip_notebooks_report / "designs.json").read_text())
    monkeypatch.setattr(report, "_derivation", lambda out: summary)
    monkeypatch.setattr(report, "_designs", lambda out: designs)
    monkeypatch.setattr(report, "_export_c", lambda out: out)
    out = tmp_path / "out"
    with pytest.raises(CellExecutionError, match="ZeroDivisionError"):
        report.main(["--out", str(out)])
    assert (out / "01_fine.html").is_file()
    assert not (out / "index.html").exists()


@pytest.mark.skipif(not shutil.which("cc"), reason="no C compiler")
def test_strict_build_fails_on_a_warning(tmp_path):
    from flatdesign.errors import ExportError
    from flatdesign.export.c_export import export_c
    from flatdesign.export.sil import build_export

    export_c("default", tmp_path / "c")
    src = tmp_path / "c" / "flatdesign_controller.c"
    src.write_text(src.read_text() + "\nstatic int fd_unused_for_test(void) { int x; return 0; }\n")
    with pytest.raises(ExportError, match="C build failed"):
        build_export(tmp_path / "c", example=False)
