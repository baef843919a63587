"""The rendered reports in headless Chromium with the network cut off (:mod:`flatdesign.report.browser_check`).

``test_full_report_reads_offline`` runs ``python -m flatdesign.report`` once, whole (notebooks and
its own browser check included, ~1 min), and checks what the browser saw on every page. The
other tests feed the checker small pages that are broken on purpose, so each problem it must
catch is shown to be caught: a CDN MathJax offline, a missing or corrupt image, a script error.
"""

from __future__ import annotations

import json
import os
import re

import nbformat
import pytest

from flatdesign.report import browser_check
from flatdesign.report import build as report

REASON = browser_check.unavailable_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=f"browser check: {REASON}")

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MIN_SCREENSHOT_BYTES = 10_000  # a blank page is ~5 kB
CDN_MATHJAX = "https://cdnjs.cloudflare.com/ajax/libs/mathjax/2.7.7/latest.js?config=TeX-AMS_CHTML-full,Safe"
TINY_PNG = ("iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8BQDwAEhQGAhKmMIQAAAABJRU5ErkJggg==")


def _has_math(nb_path) -> bool:
    nb = nbformat.read(nb_path, as_version=4)
    return any(c.cell_type == "markdown" and re.search(r"\$[^$]+\$", c.source) for c in nb.cells)


# The whole report (derivations, sweeps, C builds, five notebooks, the browser) in one test: on a
# loaded machine it legitimately outlasts the default limit; a stall fails sooner, in one line.
@pytest.mark.timeout(900)
def test_full_report_reads_offline(tmp_path_factory):
    out = tmp_path_factory.mktemp("full-report") / "reports"
    assert report.main(["--out", str(out)]) == 0  # raises SystemExit on any browser-check problem

    doc = json.loads((out / "browser_check.json").read_text())
    pages = {p["page"]: p for p in doc["pages"]}
    notebook_pages = {nb.stem + ".html": nb for nb in report.notebooks()}
    assert set(pages) == set(notebook_pages) | {"index.html"}
    assert doc["ok"], [p["problems"] for p in doc["pages"]]
    for name, page in pages.items():
        assert page["ok"] and not page["console_errors"] and not page["blocked_requests"], name
        assert not page["failed_requests"] and not page["raw_tex"] and not page["broken_images"], name
        shot = out / page["screenshot"]  # relative: the directory can move
        assert shot.read_bytes()[:8] == PNG_MAGIC and shot.stat().st_size > MIN_SCREENSHOT_BYTES, name
    for name, nb in notebook_pages.items():
        assert pages[name]["loads_mathjax"], name
        if _has_math(nb):
            assert pages[name]["math_elements"] > 0, name
    # notebook 02 shows its static view at the default gains: verdicts and the three figures
    assert pages["02_outer_loop_design.html"]["images"] >= 3
    page02 = (out / "02_outer_loop_design.html").read_text()
    assert "Static view at PD, kp = 4, kd = 3" in page02 and "Criterion 2</b> ✔ holds" in page02
    assert pages["index.html"]["images"] == sum(len(d["figures"]) for d in
                                                json.loads((out / "designs.json").read_text()).values())

    # self-contained: MathJax beside the pages, through a relative URL, and no script from elsewhere
    for name in notebook_pages:
        text = (out / name).read_text()
        assert f'src="{report.MATHJAX_URL}"' in text
        assert not re.search(r'<script[^>]+src="(?!mathjax/)', text), name
    assert (out / "mathjax" / "MathJax.js").is_file() and (out / "mathjax" / "LICENSE").is_file()
    assert not (out / "mathjax" / "jax" / "output" / "SVG").exists()

    # the README says what every file is, and is the committed one
    readme = (out / "README.md").read_text()
    for entry in os.listdir(out):
        shown = f"`{entry}/" if (out / entry).is_dir() else f"`{entry}`"
        assert shown in readme, f"reports/README.md does not describe {entry}"


@pytest.fixture(scope="module")
def broken_pages(tmp_path_factory):
    """Small pages, each with one fault (and one without), checked in one browser session."""
    d = tmp_path_factory.mktemp("pages")
    report.copy_mathjax(d)
    # laid out as nbconvert's lab template does: Markdown inside .jp-InputArea, code in its editor
    math = (r'<div class="jp-InputArea"><p>$$\begin{aligned} x &= 1 \end{aligned}$$ and $a = \ddot p_d$</p></div>'
            r'<div class="jp-InputArea-editor"><pre>print("\begin{code} in code is fine")</pre></div>')
    pages = {
        "good": f'<script src="{report.MATHJAX_URL}"></script>{math}<img src="data:image/png;base64,{TINY_PNG}">',
        "cdn_mathjax": f'<script src="{CDN_MATHJAX}"></script>{math}',
        "missing_image": '<p>figure:</p><img src="figures/none.png">',
        "corrupt_image": '<img src="data:image/png;base64,iVBORw0KGgoAAAAN">',
        "script_error": "<script>undefined_function_for_the_test()</script><p>text</p>",
    }
    for name, body in pages.items():
        (d / f"{name}.html").write_text(f'<!doctype html><html><head><meta charset="utf-8"></head>'
                                        f"<body>{body}</body></html>")
    checks = browser_check.check_pages([d / f"{n}.html" for n in pages], d / "shots")
    return {c.page.removesuffix(".html"): c for c in checks}


def test_a_sound_page_passes(broken_pages):
    good = broken_pages["good"]
    assert good.ok, good.problems
    assert good.math_elements == 2 and good.images == 1 and good.raw_tex == ()
    assert good.screenshot and os.path.getsize(good.screenshot) > 0


def test_a_cdn_mathjax_offline_is_caught(broken_pages):
    c = broken_pages["cdn_mathjax"]
    assert c.blocked_requests == (CDN_MATHJAX,)
    assert c.mathjax_error == "MathJax did not load" and c.math_elements == 0
    assert any("\\begin{aligned}" in s for s in c.raw_tex) and any("\\ddot p_d" in s for s in c.raw_tex)
    assert any("ERR_BLOCKED_BY_CLIENT" in e for e in c.console_errors)
    assert not c.ok


@pytest.mark.parametrize("name", ["missing_image", "corrupt_image"])
def test_an_image_not_shown_is_caught(broken_pages, name):
    c = broken_pages[name]
    assert c.images == 1 and len(c.broken_images) == 1 and not c.ok


def test_a_missing_file_is_a_failed_request(broken_pages):
    assert broken_pages["missing_image"].failed_requests[0].endswith("figures/none.png")


def test_a_script_error_is_caught(broken_pages):
    c = broken_pages["script_error"]
    assert any("undefined_function_for_the_test" in e for e in c.console_errors) and not c.ok


def test_results_json_is_relative_and_complete(broken_pages, tmp_path):
    checks = list(broken_pages.values())
    path = browser_check.write_results(checks, tmp_path / "browser_check.json")
    doc = json.loads(path.read_text())
    assert doc["ok"] is False and [p["ok"] for p in doc["pages"]] == [c.ok for c in checks]
    assert all(p["problems"] == list(c.problems) for p, c in zip(doc["pages"], checks))


def test_missing_pages_are_refused(tmp_path):
    from flatdesign.errors import OutputPathError

    with pytest.raises(OutputPathError, match="pages: expected existing HTML files"):
        browser_check.check_pages([tmp_path / "nothing.html"])
    with pytest.raises(OutputPathError, match="report_dir: expected a directory holding"):
        browser_check.check_reports(tmp_path)
