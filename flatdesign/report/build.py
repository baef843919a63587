"""``python -m flatdesign.report.build``: derive, certify, simulate, export C and render the reports.

This is what ``make report`` runs. Every step fails loudly: a cell error in a
notebook, a failed proof or a C compiler warning stops the command.

Outputs in ``reports/`` (kept out of git):

* ``derivation.json`` / ``derivation.txt``: each built-in plant's derivation and proofs;
* ``designs.json``: per built-in design, the criteria verdicts (exact and sampled), the tracking
  metrics and the summary of a Monte Carlo sweep;
* ``figures/<design>/``: the figures of each design (certificate, trajectory, errors, actuators
  against their limits, sweep summary);
* ``c_export/``: the exported C controller of the ``default`` design, built;
* ``NN_name.html``: each notebook executed headless, figures embedded;
* ``mathjax/``: the MathJax those pages load through a relative URL, so ``reports/`` reads offline;
* ``index.html``: one section per plant and per design, links to the notebook pages;
* ``screenshots/`` and ``browser_check.json``: every page as headless Chromium showed it offline
  (skipped, with one line, where Chromium or Playwright is missing);
* ``README.md``: what each of these files is.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from flatdesign import registry
from flatdesign.control.certification import threshold_text
from flatdesign.errors import FlatdesignError, NotebookStallError
from flatdesign.export.c_export import export_c
from flatdesign.export.sil import build_export
from flatdesign.files import prepare_directory
from flatdesign.jsonio import json_ready
from flatdesign.report import browser_check
from flatdesign.report.browser_check import CHROMIUM
from flatdesign.report.derivation import derivation_summary, derivation_text
from flatdesign.report.index_page import FIGURES, figure_description, index_html
from flatdesign.report.notebook_kernel import execute_notebook
from flatdesign.report.outer_loop_figures import criterion2_data, criterion2_plot
from flatdesign.report.robustness_figures import error_envelope_plot
from flatdesign.report.simulation_figures import write_figures
from flatdesign.report.sweep_figures import settling_histogram_data, settling_histogram_plot
from flatdesign.report.tables import SWEEP_RUNS, design_sweep, run_builtin_designs
from flatdesign.simulation.design import load_design
from flatdesign.simulation.robustness import error_envelope_data

NOTEBOOK_DIR = Path(__file__).resolve().parents[2] / "notebooks"
KERNEL = "python3"
CELL_TIMEOUT_S = 600

# MathJax 2.7 (the version nbconvert's lab template configures) from the jupyter-server-mathjax
# package, copied beside the pages and loaded through a relative URL: reports/ reads offline and
# can be moved. That package ships the HTML-CSS output with STIX-Web fonts only (no CommonHTML, no
# TeX fonts), hence the local configuration file below; the SVG output is left out and the menu
# entry that would switch to it is hidden.
MATHJAX_DIR = "mathjax"
MATHJAX_LOCAL_CONFIG = "config/local/flatdesign.js"
MATHJAX_URL = f"{MATHJAX_DIR}/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full,Safe,local/flatdesign"
MATHJAX_SKIPPED = ("jax/output/SVG",)
# Inline $...$ as nbconvert's template configures it, so a page without that template's block
# typesets alike. MathJax's blank fallback face points at url('about:blank'), which never loads as
# a font and, from a file:// page, logs a CORS error; local() of a font nobody has fails the same
# way, silently.
MATHJAX_LOCAL_JS = """\
MathJax.Hub.Config({
  "HTML-CSS": {
    availableFonts: [], preferredFont: null, webFont: "STIX-Web", imageFont: null,
    styles: {"@font-face": {"font-family": "MathJax_Blank", src: "local('MathJax_Blank')"}}
  },
  tex2jax: {inlineMath: [["$", "$"], ["\\\\(", "\\\\)"]], processEscapes: true},
  MathMenu: {showRenderer: false}
});
MathJax.Ajax.loadComplete("[MathJax]/config/local/flatdesign.js");
"""
# The lab template without require.js, which it loads from a CDN for widget and legacy JS outputs;
# the reports have neither (widget state is dropped: a page has no kernel to drive widgets).
OFFLINE_TEMPLATE = "flatdesign_offline.html.j2"
OFFLINE_TEMPLATE_SOURCE = """\
{%- extends 'index.html.j2' -%}
{%- block html_head_js_requirejs -%}{%- endblock html_head_js_requirejs -%}
"""


def _write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (a new file beside it, then rename), mode 0666 less the umask."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def mathjax_source() -> Path:
    """The MathJax 2 tree shipped by ``jupyter-server-mathjax`` (a dependency of the notebooks extra)."""
    try:
        from jupyter_server_mathjax.app import STATIC_ASSETS_PATH  # optional: the notebooks extra
    except ImportError as exc:
        raise SystemExit("report: jupyter-server-mathjax is not installed (pip install -e '.[notebooks]'): "
                         "the pages need its MathJax to show equations offline") from exc
    return Path(STATIC_ASSETS_PATH)


def copy_mathjax(out_dir: Path) -> Path:
    """Copy MathJax into ``out_dir/mathjax`` (replacing an older copy) with the local configuration."""
    source = mathjax_source()
    target = out_dir / MATHJAX_DIR
    staging = Path(tempfile.mkdtemp(prefix=".mathjax.", dir=out_dir))
    try:
        skipped = {source / s for s in MATHJAX_SKIPPED}
        shutil.copytree(source, staging / MATHJAX_DIR,
                        ignore=lambda d, names: [n for n in names if Path(d) / n in skipped])
        config = staging / MATHJAX_DIR / MATHJAX_LOCAL_CONFIG
        config.parent.mkdir(parents=True, exist_ok=True)
        config.write_text(MATHJAX_LOCAL_JS, encoding="utf-8")
        if target.exists():
            shutil.rmtree(target)
        (staging / MATHJAX_DIR).rename(target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target


def html_exporter():
    """nbconvert's lab-template exporter, pointed at the local MathJax and free of CDN scripts."""
    from jinja2 import DictLoader  # optional: the notebooks extra (nbconvert's jinja2)
    from nbconvert import HTMLExporter  # optional: the notebooks extra

    exporter = HTMLExporter(template_name="lab", mathjax_url=MATHJAX_URL,
                            extra_loaders=[DictLoader({OFFLINE_TEMPLATE: OFFLINE_TEMPLATE_SOURCE})])
    exporter.template_file = OFFLINE_TEMPLATE
    exporter.embed_images = True
    return exporter


def notebooks() -> list[Path]:
    """The notebooks ``make report`` renders, in order (``NN_name.ipynb``)."""
    return sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb"))


def render_notebook(path: Path, out_dir: Path) -> Path:
    """Execute ``path`` headless (:func:`~flatdesign.report.notebook_kernel.execute_notebook`); write self-contained HTML.

    The page loads MathJax from ``mathjax/`` beside it (see :func:`copy_mathjax`) and nothing from
    the network. Widget state is dropped before the export: a page has no kernel to drive widgets,
    so each shows its static fallback (text/html) instead.
    """

    nb = execute_notebook(path, CELL_TIMEOUT_S, KERNEL)
    # (nbclient's store_widget_state=False breaks on Output widgets, so the state is removed here.)
    nb.metadata.pop("widgets", None)
    body, _ = html_exporter().from_notebook_node(nb)
    return _write_text(out_dir / (path.stem + ".html"), body)


def _derivation(out_dir: Path) -> dict:
    """Derive and prove every built-in plant; write ``derivation.json`` (plant -> summary) and ``derivation.txt``."""

    summaries = {name: derivation_summary(name) for name in registry.BUILTIN_PLANTS}
    _write_text(out_dir / "derivation.json", json.dumps(summaries, indent=2) + "\n")
    _write_text(out_dir / "derivation.txt", "\n\n".join(derivation_text(s) for s in summaries.values()) + "\n")
    failed = {name: [k for k, v in s["verified"].items() if not v] for name, s in summaries.items()}
    failed = {name: keys for name, keys in failed.items() if keys}
    if failed:
        raise SystemExit(f"derivation: a proof or check failed: {failed}")
    for name, s in summaries.items():
        print(f"      {name}: relative degrees {tuple(s['relative_degrees'])}, "
              f"{len(s['verified'])} proofs and checks hold", flush=True)
    return summaries


def _design_figures(run, fig_dir: Path, sweep) -> list:
    """Every figure of one design's section into ``fig_dir``; their file names in the index's order."""

    name, c = run.name, run.design.controller
    written = [p.name for p in write_figures(run.result, run.design, fig_dir)]
    criterion2_plot(criterion2_data(c.transfer_function, order=c.order), fig_dir / "criterion2.png", design=name)
    error_envelope_plot(error_envelope_data(run.design, result=sweep), design=name,
                        path=fig_dir / "sweep_envelope.png")
    settling_histogram_plot(settling_histogram_data(sweep), fig_dir / "sweep_settling.png", design=name)
    written += ["criterion2.png", "sweep_envelope.png", "sweep_settling.png"]
    return [f for f in FIGURES if f in written]


def _designs(out_dir: Path) -> dict:
    """Certify, simulate and sweep each built-in design; write ``designs.json`` and its figures."""

    designs = {}
    for name, run in run_builtin_designs().items():
        sweep = design_sweep(run)
        hist = settling_histogram_data(sweep)
        stats = sweep.summary()
        figures = _design_figures(run, out_dir / "figures" / name, sweep)
        designs[name] = dict(run.summary(), sweep=json_ready({
            "runs": stats["runs"], "seed": stats["seed"], "duration_s": float(sweep.trace_t[-1]),
            "failed_to_settle": stats["failed_to_settle"], "diverged": stats["diverged"],
            "actuator_limit_violations": stats["actuator_limit_violations"], "metrics": stats["metrics"],
            "settling_histogram": {"edges_s": hist.edges.tolist(), "counts": hist.counts.tolist(),
                                   "not_settled": hist.not_settled}}), figures=figures)

        c, s, m = run.certificate, run.sampled_certificate, run.metrics
        print(f"      {name}: criterion 1 {'holds' if c.criterion1 else 'FAILS'}, criterion 2 "
              f"{'holds' if c.criterion2 else 'FAILS'} (min {threshold_text(c.criterion2_min, c.criterion2_margin, 4)}), sampled "
              f"{'hold' if s.ok else 'FAIL'}; max |e| {m['max_error_m']:.3f} m, settling "
              f"{m['settling_time_s']:.2f} s; sweep of {stats['runs']} runs: {stats['failed_to_settle']} not "
              f"settled ({sweep.wall_time_s:.1f} s)", flush=True)
    _write_text(out_dir / "designs.json", json.dumps(designs, indent=2, allow_nan=False) + "\n")
    return designs


def _export_c(out_dir: Path) -> Path:
    """Export the ``default`` design's controller to ``c_export/`` and build it with strict flags."""

    target = out_dir / "c_export"
    design = load_design("default")
    export_c(design, target, design_name=design.name)
    log = build_export(target)
    (target / "build.log").write_text(log)
    print("      " + log.strip().splitlines()[-1], flush=True)
    return target


def _index(out_dir: Path, plants: dict, designs: dict, pages: list[Path]) -> Path:
    """Write ``index.html`` (:func:`flatdesign.report.index_page.index_html`)."""

    return _write_text(out_dir / "index.html", index_html(plants, designs, pages, time.strftime("%Y-%m-%d %H:%M:%S")))


def _notebook_title(path: Path) -> str:
    """The first Markdown heading of a notebook, without its number (``01 — Derivation: ...`` -> ``Derivation: ...``)."""
    import nbformat  # optional: the notebooks extra

    for cell in nbformat.read(path, as_version=4).cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("#"):
                    title = line.lstrip("#").strip()
                    number, _, rest = title.partition(" — ")
                    return rest if number.isdigit() and rest else title
    return path.stem


def _md_cell(text: str) -> str:
    """``text`` for a Markdown table cell (a bare ``|`` would end the cell)."""
    return text.replace("|", "\\|")


def readme_text(designs: dict, notebook_paths=None, plant_names=None) -> str:
    """``reports/README.md``: what each file of the report is.

    It depends only on the notebooks and the designs, never on the run (no times, no
    ``--skip-notebooks``), so the committed ``reports/README.md`` is exactly what ``make report``
    writes; ``tests/test_report.py`` checks that.
    """

    notebook_paths = notebooks() if notebook_paths is None else list(notebook_paths)
    plant_names = registry.BUILTIN_PLANTS if plant_names is None else tuple(plant_names)

    rows = [("`index.html`", "start page: an overview of the designs; a section per built-in plant (actuators "
             "and limits, relative degrees, the verdict of every proof and numeric check); a section per "
             "built-in design (verdict table with the exact and the sampled criteria, tracking metrics, the "
             "certificate, trajectory, error and actuator figures, and the summary of a Monte Carlo sweep); "
             "links to the notebook pages")]
    rows += [(f"`{nb.stem}.html`", f"notebook `notebooks/{nb.name}` executed headless, figures embedded: "
              f"{_notebook_title(nb)}") for nb in notebook_paths]
    rows += [
        (f"`{MATHJAX_DIR}/`", "MathJax 2.7 from the `jupyter-server-mathjax` package (Apache-2.0, "
         f"`{MATHJAX_DIR}/LICENSE`), which the notebook pages load through a relative URL; "
         f"`{MATHJAX_DIR}/{MATHJAX_LOCAL_CONFIG}` is flatdesign's configuration of it"),
        ("`derivation.json`, `derivation.txt`", "per built-in plant (" + ", ".join(f"`{p}`" for p in plant_names)
         + "): the symbolic derivation (plant model, flat maps, linearizing feedback, relative degrees, "
         "actuators and their limits) and the verdict of every proof and numeric check"),
        ("`designs.json`", "per built-in design: the Criterion 1 and 2 verdicts with their reasons, exact and "
         "sampled, the tracking metrics of its closed-loop simulation and the summary of its Monte Carlo sweep "
         "(runs, duration, counts, median and 95th percentile of each metric, histogram of settling times)"),
    ]
    by_figure = {}
    for name, info in designs.items():
        for fig in info["figures"]:
            by_figure.setdefault(fig, []).append(name)
    for fig, names in by_figure.items():
        rows.append((f"`figures/<design>/{fig}`", f"{figure_description(fig)}; for the designs "
                     + ", ".join(f"`{n}`" for n in names)))
    rows += [
        ("`c_export/`", "the `default` design's controller exported to C and built by its Makefile with "
         "`-std=c99 -O2 -Wall -Wextra -Werror -pedantic`, example included; `c_export/build.log` is the "
         "build and example-run log"),
        ("`screenshots/<page>.png`", "each page above as headless Chromium showed it with the network cut "
         "off"),
        ("`browser_check.json`", "that check per page: console errors, requests that tried to leave the "
         "machine, equations typeset, raw TeX left visible, images not shown"),
        ("`README.md`", "this file"),
    ]
    table = "\n".join(f"| {f} | {_md_cell(d)} |" for f, d in rows)
    return f"""# reports

Generated by `make report` (`python -m flatdesign.report --out reports`), this file included. Only this
file is in git (`.gitignore`); `make report` rewrites it with the same text, and
`tests/test_report.py` checks that the committed copy is what the command writes.

Open `index.html`. The pages load nothing from the network (MathJax is in `{MATHJAX_DIR}/`, figures are
embedded or in `figures/`, links are relative): the directory reads offline and can be moved or
archived as a whole.

| file | what it is |
|---|---|
{table}

How it is made:

1. derive the inner loop of each built-in plant and prove the equivalence conditions;
2. certify each built-in design's outer loop (exactly, and sampled at its sample time), simulate it,
   sweep it ({SWEEP_RUNS} Monte Carlo runs, `flatdesign.report.tables.design_sweep`) and draw its figures;
3. export the `default` design's controller to C and build it with strict flags;
4. copy MathJax, execute every notebook in `notebooks/` headless with nbclient (kernel `python3`, inline
   matplotlib backend, {CELL_TIMEOUT_S} s cell timeout) and render it with nbconvert's lab template;
5. write `index.html` and this file;
6. open every page in headless Chromium (`/usr/bin/chromium`, driven by Playwright) with every
   non-file request aborted, check it and save its screenshot; where Chromium or Playwright is
   missing this step is skipped with one line, and `screenshots/` and `browser_check.json` are not
   written.

Any cell error, failed proof, compiler warning or browser-check problem fails the command (nonzero
exit status). `--skip-notebooks` leaves out step 4 and the notebook pages; `--no-browser-check`
leaves out step 6.
"""


def _browser_check(out_dir: Path, executable) -> list | None:
    """Step 6: every page in headless Chromium, offline; ``None`` (one line printed) if unavailable."""

    reason = browser_check.unavailable_reason(executable)
    if reason is not None:
        print(f"      browser check skipped: {reason}", flush=True)
        return None
    shots = out_dir / "screenshots"
    if shots.exists():
        shutil.rmtree(shots)  # no screenshot of a page this run did not write
    checks = browser_check.check_reports(out_dir, shots, executable)
    browser_check.write_results(checks, out_dir / "browser_check.json")
    for c in checks:
        print(f"      {c.page}: {'ok' if c.ok else 'PROBLEMS'} ({c.math_elements} equations, {c.images} images)",
              flush=True)
    bad = [f"{c.page}: {p}" for c in checks for p in c.problems]
    if bad:
        raise SystemExit("report: the browser check found problems:\n  " + "\n  ".join(bad))
    return checks


class _OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line (no usage text), exit 2."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"report: error: {' '.join(str(message).split())} (see --help)\n")


def main(argv=None) -> int:

    parser = _OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="reports", help="output directory (default: reports)")
    parser.add_argument("--skip-notebooks", action="store_true", help="only derive, certify, simulate, export")
    parser.add_argument("--no-browser-check", action="store_true",
                        help="do not open the pages in headless Chromium")
    parser.add_argument("--chromium", default=str(CHROMIUM), help=f"Chromium binary (default: {CHROMIUM})")
    args = parser.parse_args(argv)
    try:  # bad input is one line and exit 2, before any work
        out_dir = prepare_directory(args.out, "out")
    except FlatdesignError as exc:
        print(f"report: error: {exc}", file=sys.stderr)
        return 2
    start = time.perf_counter()

    print("[1/6] deriving and proving every built-in plant ...", flush=True)
    summary = _derivation(out_dir)
    print("[2/6] certifying, simulating and sweeping the built-in designs ...", flush=True)
    designs = _designs(out_dir)
    print("[3/6] exporting and building the C controller ...", flush=True)
    _export_c(out_dir)
    pages = []
    if not args.skip_notebooks:
        print("[4/6] copying MathJax, executing notebooks ...", flush=True)
        copy_mathjax(out_dir)
        for nb in notebooks():
            t0 = time.perf_counter()
            try:
                pages.append(render_notebook(nb, out_dir))
            except NotebookStallError as exc:  # one line, not the stack of an idle wait
                print(f"report: error: {exc}", file=sys.stderr, flush=True)
                return 1
            except Exception:
                print(f"report: notebook {nb.name} failed", file=sys.stderr, flush=True)
                raise
            print(f"      {nb.name} ({time.perf_counter() - t0:.1f} s)", flush=True)
    print("[5/6] writing index.html and README.md ...", flush=True)
    index = _index(out_dir, summary, designs, pages)
    _write_text(out_dir / "README.md", readme_text(designs))
    if not args.no_browser_check:
        print("[6/6] checking every page in headless Chromium, offline ...", flush=True)
        _browser_check(out_dir, args.chromium)
    print(f"report: {index} ({time.perf_counter() - start:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
