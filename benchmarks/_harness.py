"""Shared helpers for benchmarks: medians of repeated timings, side by side.

Machines are noisy, so every benchmark times the candidate and its baseline in
the same process, interleaved, and reports medians and their ratio.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def median_time(func, repeat: int = 7, number: int = 1) -> float:
    """Median wall time of ``number`` calls of ``func`` in seconds per call."""
    samples = []
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            func()
        samples.append((time.perf_counter() - start) / number)
    return statistics.median(samples)


def compare(candidate, baseline, repeat: int = 7, number: int = 1):
    """Interleave candidate and baseline timings; return their medians (s)."""
    cand, base = [], []
    for _ in range(repeat):
        for func, sink in ((candidate, cand), (baseline, base)):
            start = time.perf_counter()
            for _ in range(number):
                func()
            sink.append((time.perf_counter() - start) / number)
    return statistics.median(cand), statistics.median(base)


def report(name: str, figures: dict) -> None:
    """Print one benchmark's figures and store them as JSON for the README."""
    RESULTS_DIR.mkdir(exist_ok=True)
    width = max(len(k) for k in figures)
    print(f"== {name}")
    for key, value in figures.items():
        print(f"  {key:<{width}}  {value}")
    (RESULTS_DIR / f"{name}.json").write_text(json.dumps(figures, indent=2) + "\n")


README = Path(__file__).resolve().parent / "README.md"


def write_section(name: str, text: str) -> None:
    """Replace (or append) the README section between ``<!-- name:start -->`` and ``<!-- name:end -->``."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    block = f"{start}\n{text.rstrip()}\n{end}"
    readme = README.read_text() if README.exists() else "# Benchmarks\n"
    if start in readme and end in readme:
        head, rest = readme.split(start, 1)
        readme = head + block + rest.split(end, 1)[1]
    else:
        readme = readme.rstrip() + "\n\n" + block + "\n"
    README.write_text(readme)
