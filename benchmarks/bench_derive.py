"""How long ``flatdesign derive`` takes, against the bare cost of starting Python with its imports.

Target: the whole command (derivation, three proofs, article checks, CasADi
consistency) under 10 s on the 2-core machine. The baseline is a process that
only imports the same modules, so the ratio shows what the derivation itself costs.
"""

import statistics
import subprocess
import sys
import time

from _harness import report

RUNS = 3
TARGET_S = 10.0


def wall(cmd):
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - start


def main():
    derive = [sys.executable, "-m", "flatdesign", "derive", "--json"]
    imports = [sys.executable, "-c", "import flatdesign.symbolic.summary, flatdesign.cli"]
    d_times, i_times = [], []
    for _ in range(RUNS):
        d_times.append(wall(derive))
        i_times.append(wall(imports))
    d, i = statistics.median(d_times), statistics.median(i_times)
    report("derive", {
        "derive_median_s": round(d, 3),
        "import_only_baseline_median_s": round(i, 3),
        "derivation_cost_s": round(d - i, 3),
        "ratio_to_import_baseline": round(d / i, 2),
        "target_s": TARGET_S,
        "meets_target": d < TARGET_S,
    })


if __name__ == "__main__":
    main()
