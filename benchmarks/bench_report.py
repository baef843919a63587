"""How long ``make report`` takes: ``python -m flatdesign.report`` with and without the notebooks.

Target: the whole ``make report`` from a fresh clone, set-up included, under
5 minutes on the 2-core machine. The candidate is the full command (derive,
certify, simulate, export and build C, execute and render the five notebooks);
the baseline, side by side, is the same command with ``--skip-notebooks``, so
the difference is what executing the notebooks costs.

``--with-setup`` also times the set-up ``make`` does on a fresh clone
(``python3 -m venv`` + ``pip install -e '.[notebooks,dev]'``, into a
temporary directory that is removed afterwards; needs the package index).

The script prints the figures, stores them in ``results/report.json`` and
updates its own section of ``benchmarks/README.md`` (between the
``bench_report`` markers; appended the first time).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _harness import report

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
README = HERE / "README.md"
START, END = "<!-- bench_report:start -->", "<!-- bench_report:end -->"
TARGET_S = 300.0


def wall(cmd, **kwargs) -> float:
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, **kwargs)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed:\n{proc.stdout[-2000:]}{proc.stderr[-4000:]}")
    return time.perf_counter() - start


def time_report(runs: int) -> tuple[float, float]:
    full, skip = [], []
    with tempfile.TemporaryDirectory(prefix="flatdesign-bench-report-") as tmp:
        def env(tag):
            # cold compiled-code caches, as on a fresh clone (c_runtime and fast_kernel caches)
            cache = f"{tmp}/cache-{tag}"
            return dict(os.environ, FLATDESIGN_HEADLESS="1", FLATDESIGN_CACHE_DIR=cache)
        for i in range(runs):  # interleaved, each into a fresh directory
            full.append(wall([sys.executable, "-m", "flatdesign.report", "--out", f"{tmp}/full{i}"],
                             env=env(f"full{i}"), cwd=ROOT))
            skip.append(wall([sys.executable, "-m", "flatdesign.report", "--out", f"{tmp}/skip{i}",
                              "--skip-notebooks"], env=env(f"skip{i}"), cwd=ROOT))
    return statistics.median(full), statistics.median(skip)


def time_setup() -> float:
    with tempfile.TemporaryDirectory(prefix="flatdesign-bench-venv-") as tmp:
        venv = Path(tmp) / "v"
        py = venv / "bin" / "python"
        start = time.perf_counter()
        wall(["python3", "-m", "venv", str(venv)])
        wall([str(py), "-m", "pip", "install", "--quiet", "--upgrade", "pip"])
        wall([str(py), "-m", "pip", "install", "--quiet", "-e", f"{ROOT}[notebooks,dev]"])
        return time.perf_counter() - start


def _previous_setup() -> str | None:
    text = README.read_text() if README.exists() else ""
    m = re.search(r"\| set-up: .*? \| ([0-9.]+) \|", text)
    return m.group(1) if m else None


def update_readme(figures: dict) -> None:
    setup = figures.get("setup_s")
    setup_text = f"{setup:.1f}" if setup is not None else _previous_setup()
    total = figures["report_full_median_s"] + (float(setup_text) if setup_text else 0.0)
    lines = [
        START,
        "## report — `make report` end to end (`bench_report.py`)",
        "",
        "Target: `make report` from a fresh clone, set-up included, in < 5 minutes on the 2-core machine.",
        "Candidate: `python -m flatdesign.report --out <tmp>` (derive and prove, certify and simulate both",
        "built-in designs, export and build the C controller with `-Werror`, execute and render the five",
        "notebooks); baseline side by side: the same with `--skip-notebooks`. Compiled-code caches are",
        "cold in every run (fresh `FLATDESIGN_CACHE_DIR`), as on a fresh clone. "
        f"Medians of {figures['runs']} interleaved run(s), CPython {sys.version.split()[0]}, {os.cpu_count()} cores:",
        "",
        "| step | wall time (s) |",
        "|---|---|",
        f"| `python -m flatdesign.report` (full) | {figures['report_full_median_s']:.1f} |",
        f"| `python -m flatdesign.report --skip-notebooks` (baseline) | {figures['report_skip_notebooks_median_s']:.1f} |",
        f"| notebooks alone (difference) | {figures['notebooks_cost_s']:.1f} |",
    ]
    if setup_text:
        lines.append(f"| set-up: `python3 -m venv` + `pip install -e '.[notebooks,dev]'` | {setup_text} |")
        lines += ["", f"Fresh clone estimate (set-up + full report): {total:.0f} s "
                  f"({'meets' if total < TARGET_S else 'MISSES'} the {TARGET_S:.0f} s target). "
                  "Set-up depends on the network and pip's cache; measure it with `--with-setup`."]
    else:
        lines += ["", "Set-up not measured (run with `--with-setup`)."]
    lines.append(END)
    section = "\n".join(lines) + "\n"
    text = README.read_text() if README.exists() else "# Benchmarks\n"
    if START in text and END in text:
        text = re.sub(re.escape(START) + r".*?" + re.escape(END) + r"\n?", lambda _m: section, text, flags=re.S)
    else:
        text = text.rstrip("\n") + "\n\n" + section
    README.write_text(text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2, help="interleaved runs of each command (default 2)")
    parser.add_argument("--with-setup", action="store_true", help="also time venv creation + pip install")
    parser.add_argument("--no-readme", action="store_true", help="do not update benchmarks/README.md")
    args = parser.parse_args(argv)
    full, skip = time_report(args.runs)
    figures = {"runs": args.runs, "report_full_median_s": round(full, 2),
               "report_skip_notebooks_median_s": round(skip, 2), "notebooks_cost_s": round(full - skip, 2),
               "ratio_full_to_skip_notebooks": round(full / skip, 2), "target_s": TARGET_S}
    if args.with_setup and shutil.which("python3"):
        figures["setup_s"] = round(time_setup(), 1)
        figures["fresh_clone_estimate_s"] = round(figures["setup_s"] + full, 1)
        figures["meets_target"] = figures["fresh_clone_estimate_s"] < TARGET_S
    report("report", figures)
    if not args.no_readme:
        update_readme(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
