"""CPU cost of the feasibility check that `simulate`, `sweep` and `export-c` run before anything else.

Per built-in design: `feasibility_data` (the sample times, the finer grid where the reference is
faster than them, the zoom at the peaks, the motion's length) against the same feedforward on the
sample times alone (`reference_feasibility` without a sample time: what the samples see), interleaved
in one process, CPU seconds (`time.process_time`), medians of 9. Writes the section of
benchmarks/README.md.
"""

from __future__ import annotations

import statistics
import time

from _harness import write_section

from flatdesign.simulation.design import BUILTIN_DESIGNS, load_design
from flatdesign.simulation.feasibility import _sample_times, feasibility_data, reference_feasibility

REPEATS = 9


def cpu(func) -> float:
    start = time.process_time()
    func()
    return time.process_time() - start


def main():
    rows = []
    for name in BUILTIN_DESIGNS:
        d = load_design(name)
        t = _sample_times(d)

        def full(d=d):
            return feasibility_data(d)

        def samples_only(d=d, t=t):
            return reference_feasibility(d.reference, d.model, d.plant.vector, t, d.direction,
                                         d.controller.guard_floor)

        report = full()
        samples_only()
        cand, base = [], []
        for _ in range(REPEATS):
            cand.append(cpu(full))
            base.append(cpu(samples_only))
        c, b = statistics.median(cand), statistics.median(base)
        zoom = report.zoom[0].size if report.zoom else 0
        rows.append(f"| `{name}` | {t.size} | {report.t.size - t.size} | {zoom} | {1e3 * b:.1f} | {1e3 * c:.1f} | "
                    f"{c / b:.2f} |")
    text = "\n".join([
        "## feasibility — the check before a run (`bench_feasibility.py`)",
        "",
        "`feasibility_data` per built-in design against the feedforward on the sample times alone; CPU",
        f"milliseconds, medians of {REPEATS}, interleaved. Extra points: the finer grid (and the breaks) where",
        "the reference is faster than the samples; zoom: the points of the final check around the peaks.",
        "",
        "| design | samples | extra points | zoom points | samples only, ms | full check, ms | ratio |",
        "|---|---|---|---|---|---|---|", *rows,
    ])
    write_section("feasibility", text)


if __name__ == "__main__":
    main()
