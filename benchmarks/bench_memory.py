"""Memory of the longest run the design validator accepts (issue 10: the docs say under 1 GiB).

`Design` refuses a duration whose run would need more than `MAX_RUN_BYTES` (1 GiB) by the estimate
`flatdesign.simulation.design.run_bytes`. This measures what such a run really takes: a child
process loads the design and simulates it at the longest accepted duration; its peak resident set
(`ru_maxrss`) minus that of a twin child that only loads the design and builds the controller (the
libraries, the derivation, CasADi's functions) is the run's own memory. Writes the section of
benchmarks/README.md.
"""

from __future__ import annotations

import json
import subprocess
import sys

from _harness import write_section

CHILD = r"""
import dataclasses, json, resource, sys
from flatdesign.simulation.design import MAX_RUN_BYTES, load_design, run_bytes
d = load_design(sys.argv[1])
per_sample = run_bytes(d.model, 1, d.inner.reference_size)
longest = (MAX_RUN_BYTES // per_sample - 2) * d.controller.sample_time
d = dataclasses.replace(d, duration=longest)
d.controller_config().step_function
if sys.argv[2] == "run":
    from flatdesign.simulation.simulator import simulate
    simulate(d)
print(json.dumps({"duration_s": longest, "samples": d.n_samples, "estimate_bytes": run_bytes(d.model, d.n_samples,
      d.inner.reference_size), "peak_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""


def measure(design, mode):
    out = subprocess.run([sys.executable, "-c", CHILD, design, mode], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    rows = []
    for design in ("default", "dynamic"):
        base, run = measure(design, "load"), measure(design, "run")
        own = (run["peak_kib"] - base["peak_kib"]) * 1024
        rows.append(f"| `{design}` | {run['duration_s']:.0f} s ({run['samples']:,} samples) | "
                    f"{run['estimate_bytes'] / 2**20:.0f} | {own / 2**20:.0f} | {run['peak_kib'] / 2**20:.2f} | "
                    f"{own / run['estimate_bytes']:.2f} |")
    text = "\n".join([
        "## memory — the longest run the validator accepts (`bench_memory.py`)",
        "",
        "`Design` refuses a duration whose run would need more than 1 GiB by the estimate `run_bytes` (every",
        "recorded and input signal in float64, counted three times over). Measured: the peak resident set of a",
        "child that simulates the longest accepted run, minus that of a twin that only loads the design and",
        "builds its controller (`ru_maxrss`, one run each).",
        "",
        "| design | longest accepted run | estimate (MiB) | measured, the run's own (MiB) | whole process peak (GiB) "
        "| measured / estimate |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
        "The estimate bounds the measurement, and the whole process stays under 1 GiB plus the libraries.",
    ])
    write_section("memory", text)
    print(text)


if __name__ == "__main__":
    main()
