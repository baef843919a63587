"""How long ``make report`` takes, from a fresh clone and in the working tree.

Target: the whole ``make report`` from a fresh clone, set-up included, under
5 minutes on the 2-core machine. The headline figure is exactly that: ``git
clone`` of the committed HEAD into a temporary directory, then ``make report``
there (venv, pip install, derive and prove every plant, certify, simulate and
sweep every design, export and build C, execute and render the notebooks,
check every page offline in headless Chromium where it is installed), with cold compiled-code caches.
Side by side, in this working tree's venv: the report command alone, the same
with ``--no-browser-check``, and with ``--skip-notebooks`` (the baseline), so the
differences show what set-up, notebook execution and the browser check cost.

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


def time_report(runs: int) -> tuple[float, float, float]:
    full, nocheck, skip = [], [], []
    with tempfile.TemporaryDirectory(prefix="flatdesign-bench-report-") as tmp:
        def env(tag):
            # cold compiled-code caches, as on a fresh clone (c_runtime and fast_kernel caches)
            cache = f"{tmp}/cache-{tag}"
            return dict(os.environ, FLATDESIGN_HEADLESS="1", FLATDESIGN_CACHE_DIR=cache)
        for i in range(runs):  # interleaved, each into a fresh directory
            full.append(wall([sys.executable, "-m", "flatdesign.report", "--out", f"{tmp}/full{i}"],
                             env=env(f"full{i}"), cwd=ROOT))
            nocheck.append(wall([sys.executable, "-m", "flatdesign.report", "--out", f"{tmp}/nocheck{i}",
                                 "--no-browser-check"], env=env(f"nocheck{i}"), cwd=ROOT))
            skip.append(wall([sys.executable, "-m", "flatdesign.report", "--out", f"{tmp}/skip{i}",
                              "--skip-notebooks", "--no-browser-check"], env=env(f"skip{i}"), cwd=ROOT))
    return statistics.median(full), statistics.median(nocheck), statistics.median(skip)


def time_fresh_clone() -> float:
    """``git clone`` of HEAD plus ``make report`` in it, as a new user would run it."""
    with tempfile.TemporaryDirectory(prefix="flatdesign-bench-clone-") as tmp:
        clone = Path(tmp) / "clone"
        env = dict(os.environ, FLATDESIGN_CACHE_DIR=f"{tmp}/cache")
        env.pop("VIRTUAL_ENV", None)
        start = time.perf_counter()
        wall(["git", "clone", "--quiet", str(ROOT), str(clone)])
        wall(["make", "report"], cwd=clone, env=env)
        elapsed = time.perf_counter() - start
        if not (clone / "reports" / "index.html").is_file():
            raise SystemExit("make report in the fresh clone wrote no reports/index.html")
        if shutil.which("chromium") and not (clone / "reports" / "screenshots").is_dir():
            raise SystemExit("make report in the fresh clone left no reports/screenshots/")
        return elapsed


def update_readme(figures: dict) -> None:
    lines = [
        START,
        "## report — `make report` end to end (`bench_report.py`)",
        "",
        "Target: `make report` from a fresh clone, set-up included, in < 5 minutes on the 2-core machine.",
        "Headline: `git clone` of HEAD into a temporary directory and `make report` there (venv, pip",
        "install from the package index or pip's cache, derive and prove every built-in plant, certify,",
        "simulate and sweep (200 Monte Carlo runs) every built-in design and draw its figures, export and",
        "build the C controller with `-Werror`, copy MathJax, execute and render the notebooks, check",
        "every page offline in headless Chromium and save its screenshot), cold",
        "compiled-code caches. Side by side in the working tree's venv: the report command alone, with",
        "`--no-browser-check`, and, as the baseline, with `--skip-notebooks --no-browser-check`. "
        f"Medians of {figures['runs']} interleaved run(s), CPython {sys.version.split()[0]}, {os.cpu_count()} cores, "
        f"1-minute load average {figures['load_average_1min'][0]} before and {figures['load_average_1min'][1]} after "
        "(wall times grow with it):",
        "",
        "| step | wall time (s) |",
        "|---|---|",
    ]
    if "fresh_clone_make_report_s" in figures:
        lines.append(f"| **fresh clone + `make report`** (set-up included) | **{figures['fresh_clone_make_report_s']:.1f}** |")
    lines += [
        f"| `python -m flatdesign.report` (full, existing venv) | {figures['report_full_median_s']:.1f} |",
        f"| `python -m flatdesign.report --no-browser-check` | {figures['report_no_browser_check_median_s']:.1f} |",
        "| `python -m flatdesign.report --skip-notebooks --no-browser-check` (baseline) | "
        f"{figures['report_skip_notebooks_median_s']:.1f} |",
        f"| notebooks alone (difference) | {figures['notebooks_cost_s']:.1f} |",
        f"| browser check alone (difference) | {figures['browser_check_cost_s']:.1f} |",
    ]
    if "fresh_clone_make_report_s" in figures:
        total = figures["fresh_clone_make_report_s"]
        lines += ["", f"The fresh-clone run {'meets' if total < TARGET_S else 'MISSES'} the {TARGET_S:.0f} s "
                  "target. Set-up time depends on the network and pip's cache."]
    else:
        lines += ["", "Fresh clone not measured (`--no-clone`)."]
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
    parser.add_argument("--no-clone", action="store_true", help="skip the fresh-clone `make report` run")
    parser.add_argument("--no-readme", action="store_true", help="do not update benchmarks/README.md")
    args = parser.parse_args(argv)
    load_before = os.getloadavg()[0]
    full, nocheck, skip = time_report(args.runs)
    figures = {"runs": args.runs, "report_full_median_s": round(full, 2),
               "report_no_browser_check_median_s": round(nocheck, 2),
               "report_skip_notebooks_median_s": round(skip, 2), "notebooks_cost_s": round(nocheck - skip, 2),
               "browser_check_cost_s": round(full - nocheck, 2),
               "ratio_full_to_skip_notebooks": round(full / skip, 2), "target_s": TARGET_S}
    if not args.no_clone and shutil.which("git") and shutil.which("make"):
        figures["fresh_clone_make_report_s"] = round(time_fresh_clone(), 1)
        figures["meets_target"] = figures["fresh_clone_make_report_s"] < TARGET_S
    figures["load_average_1min"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
    report("report", figures)
    if not args.no_readme:
        update_readme(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
