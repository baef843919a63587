"""``python -m flatdesign.report.build``: derive, certify, simulate, export C and render the reports.

This is what ``make report`` runs. Every step fails loudly: a cell error in a
notebook, a failed proof or a C compiler warning stops the command.

Outputs in ``reports/`` (kept out of git):

* ``derivation.json`` / ``derivation.txt``: the derivation and its proofs;
* ``designs.json``: the criteria verdicts and tracking metrics of each built-in design;
* ``figures/<design>/``: the article's Figs. 15-17 for each design;
* ``c_export/``: the exported C controller of the ``default`` design, built;
* ``NN_name.html``: each notebook executed headless, figures embedded;
* ``index.html``: links and the key figures.
"""

from __future__ import annotations

import argparse
import html
import json
import os
import sys
import time
from pathlib import Path

NOTEBOOK_DIR = Path(__file__).resolve().parents[2] / "notebooks"
KERNEL = "python3"
CELL_TIMEOUT_S = 600


def notebooks() -> list[Path]:
    """The notebooks ``make report`` renders, in order (``NN_name.ipynb``)."""
    return sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb"))


def render_notebook(path: Path, out_dir: Path) -> Path:
    """Execute ``path`` headless with an explicit kernel and timeout; write self-contained HTML."""
    import nbformat
    from nbclient import NotebookClient
    from nbconvert import HTMLExporter

    nb = nbformat.read(path, as_version=4)
    os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    client = NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name=KERNEL,
                            resources={"metadata": {"path": str(path.parent)}})
    client.execute()  # raises CellExecutionError on any cell error
    exporter = HTMLExporter(template_name="lab")
    exporter.embed_images = True
    body, _ = exporter.from_notebook_node(nb)
    target = out_dir / (path.stem + ".html")
    target.write_text(body, encoding="utf-8")
    return target


def _derivation(out_dir: Path) -> dict:
    from flatdesign.symbolic.summary import derivation_summary, derivation_text

    summary = derivation_summary()
    (out_dir / "derivation.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out_dir / "derivation.txt").write_text(derivation_text(summary) + "\n")
    if not all(summary["verified"].values()):
        raise SystemExit(f"derivation: a proof failed: {summary['verified']}")
    return summary


def _designs(out_dir: Path) -> dict:
    """Certify and simulate each built-in design; write ``designs.json`` and Figs. 15-17 per design."""
    from flatdesign.report.tables import run_builtin_designs
    from flatdesign.report.simulation_figures import write_figures

    designs = {}
    for name, run in run_builtin_designs().items():
        paths = write_figures(run.result, run.design, out_dir / "figures" / name)
        designs[name] = dict(run.summary(), figures=[p.name for p in paths])
        c, m = run.certificate, run.metrics
        print(f"      {name}: criterion 1 {'holds' if c.criterion1 else 'FAILS'}, criterion 2 "
              f"{'holds' if c.criterion2 else 'FAILS'} (min {c.criterion2_min:.4g}); max |e| "
              f"{m['max_error_m']:.3f} m, settling {m['settling_time_s']:.2f} s", flush=True)
    (out_dir / "designs.json").write_text(json.dumps(designs, indent=2, allow_nan=False) + "\n")
    return designs


def _export_c(out_dir: Path) -> Path:
    """Export the ``default`` design's controller to ``c_export/`` and build it with strict flags."""
    from flatdesign.export.c_export import export_c
    from flatdesign.simulation.design import load_design
    from flatdesign.report.sil_figures import build_export

    target = out_dir / "c_export"
    design = load_design("default")
    export_c(design, target, design_name=design.name)
    log = build_export(target)
    (target / "build.log").write_text(log)
    print("      " + log.strip().splitlines()[-1], flush=True)
    return target


def _fmt(value, spec):
    return "n/a" if value is None else format(value, spec)


def _index(out_dir: Path, summary: dict, designs: dict, pages: list[Path]) -> Path:
    rows = []
    for name, info in designs.items():
        m, c = info["metrics"], info["certificate"]
        rows.append(
            f"<tr><td>{html.escape(name)}</td><td>{'yes' if c['criterion1'] else 'no'}</td>"
            f"<td>{'yes' if c['criterion2'] else 'no'} (min {_fmt(c['criterion2_min'], '.3f')})</td>"
            f"<td>{_fmt(m['max_error_m'], '.3f')}</td><td>{_fmt(m['settling_time_s'], '.2f')}"
            f"{'' if m['settled'] else ' (not settled)'}</td>"
            f"<td>{_fmt(m['steady_state_mean_error_m'], '.2e')}</td>"
            f"<td>{_fmt(m['max_actuator_fraction'], '.3f')}</td></tr>")
    rows.append("<tr><td><i>article (reported)</i></td><td></td><td></td><td>0.28</td><td>~120</td>"
                "<td>&lt; 0.01</td><td></td></tr>")
    reasons = "".join(
        f"<li><b>{html.escape(n)}</b>: {html.escape(i['certificate']['criterion1_reason'])}; "
        f"{html.escape(i['certificate']['criterion2_reason'])}</li>" for n, i in designs.items())
    # Only the entries of summary["proofs"] are symbolic proofs; the rest are numeric checks.
    symbolic = set(summary["proofs"])
    proofs = "".join(
        f"<li>{html.escape(k)}: "
        f"{('proved symbolically' if v else 'NOT proved') if k in symbolic else ('checked numerically' if v else 'check FAILED')}"
        f"</li>" for k, v in summary["verified"].items())
    links = "".join(f'<li><a href="{p.name}">{html.escape(p.stem)}</a></li>' for p in pages)
    figures = "".join(
        f'<figure><img src="figures/{html.escape(n)}/{f}" width="420"><figcaption>{html.escape(n)}: {f}</figcaption></figure>'
        for n, info in designs.items() for f in info["figures"])
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>flatdesign design report</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #999;padding:4px 8px}}figure{{display:inline-block;margin:4px}}</style></head><body>
<h1>flatdesign design report</h1><p>Generated {time.strftime('%Y-%m-%d %H:%M:%S')}.</p>
<h2>Proofs and checks</h2><ul>{proofs}</ul>
<h2>Designs</h2><table><tr><th>design</th><th>criterion 1</th><th>criterion 2</th><th>max |e| (m)</th>
<th>settling (s)</th><th>steady-state mean |e| (m)</th><th>peak actuator / limit</th></tr>
{''.join(rows)}</table><ul>{reasons}</ul>
<h2>Notebooks</h2><ul>{links or '<li>(not rendered: --skip-notebooks)</li>'}</ul><h2>Key figures</h2>{figures}
<p>Details: <a href="derivation.txt">derivation.txt</a>, <a href="designs.json">designs.json</a>,
<a href="c_export/">c_export/</a>.</p></body></html>"""
    target = out_dir / "index.html"
    target.write_text(page, encoding="utf-8")
    return target


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="reports", help="output directory (default: reports)")
    parser.add_argument("--skip-notebooks", action="store_true", help="only derive, certify, simulate, export")
    args = parser.parse_args(argv)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()

    print("[1/5] deriving and proving ...", flush=True)
    summary = _derivation(out_dir)
    print("[2/5] certifying and simulating the built-in designs ...", flush=True)
    designs = _designs(out_dir)
    print("[3/5] exporting and building the C controller ...", flush=True)
    _export_c(out_dir)
    pages = []
    if not args.skip_notebooks:
        print("[4/5] executing notebooks ...", flush=True)
        for nb in notebooks():
            t0 = time.perf_counter()
            try:
                pages.append(render_notebook(nb, out_dir))
            except Exception:
                print(f"report: notebook {nb.name} failed", file=sys.stderr, flush=True)
                raise
            print(f"      {nb.name} ({time.perf_counter() - t0:.1f} s)", flush=True)
    print("[5/5] writing index.html ...", flush=True)
    index = _index(out_dir, summary, designs, pages)
    print(f"report: {index} ({time.perf_counter() - start:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
