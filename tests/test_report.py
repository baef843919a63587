"""``python -m flatdesign.report``: the non-notebook steps end to end, and loud notebook failures.

The notebooks themselves are executed by ``make test`` through nbmake
(``pytest notebooks --nbmake``), so here they are only linked, not run; the
failure path is checked on tiny throw-away notebooks. The whole command, notebooks and
browser check included, runs once in ``tests/test_report_browser.py``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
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


def test_designs_json_has_verdicts_and_metrics(skip_notebooks_report):
    designs = json.loads((skip_notebooks_report / "designs.json").read_text())
    assert set(designs) == set(BUILTIN_DESIGNS)
    for name, info in designs.items():
        for key in ("criterion1", "criterion2", "criterion2_min", "criterion1_reason", "criterion2_reason"):
            assert key in info["certificate"], (name, key)
        for key in ("max_error_m", "settling_time_s", "steady_state_mean_error_m", "max_actuator_fraction"):
            assert isinstance(info["metrics"][key], float), (name, key)
        assert info["figures"] == ["fig15_trajectory.png", "fig16_rates.png", "fig17_errors.png"]
        for fig in info["figures"]:
            assert (skip_notebooks_report / "figures" / name / fig).stat().st_size > 1000
    # the article's reported transient is reproduced by `paper`, which fails Criterion 2
    assert designs["paper"]["certificate"]["criterion1"] and not designs["paper"]["certificate"]["criterion2"]
    assert designs["default"]["certificate"]["criterion2"]
    assert designs["default"]["metrics"]["actuator_limit_respected"]


def test_c_export_is_built_with_strict_flags(skip_notebooks_report):
    export = skip_notebooks_report / "c_export"
    assert (export / "libflatdesign_controller.a").is_file()
    assert (export / "example" / "fd_example").is_file()
    log = (export / "build.log").read_text()
    assert "-Werror" in log and "-pedantic" in log and "-std=c99" in log
    assert "warning" not in log


def test_index_summarizes_designs_and_links_notebooks(skip_notebooks_report):
    index = (skip_notebooks_report / "index.html").read_text()
    for name in BUILTIN_DESIGNS:
        assert f"<td>{name}</td>" in index
    assert "criterion 2" in index and "article (reported)" in index
    # symbolic proofs and numeric checks are labelled as what they are
    assert "condition1: proved symbolically" in index
    assert "casadi_matches_sympy: checked numerically" in index
    # with notebooks: the index links every notebook's page
    summary = json.loads((skip_notebooks_report / "derivation.json").read_text())
    designs = json.loads((skip_notebooks_report / "designs.json").read_text())
    pages = [skip_notebooks_report / (nb.stem + ".html") for nb in report.notebooks()]
    assert len(pages) >= 5
    index = report._index(skip_notebooks_report, summary, designs, pages).read_text()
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
    from flatdesign.export.c_export import export_c
    from flatdesign.errors import ExportError
    from flatdesign.report.sil_figures import build_export

    export_c("default", tmp_path / "c")
    src = tmp_path / "c" / "flatdesign_controller.c"
    src.write_text(src.read_text() + "\nstatic int fd_unused_for_test(void) { int x; return 0; }\n")
    with pytest.raises(ExportError, match="C build failed"):
        build_export(tmp_path / "c", example=False)
