"""A million-run sweep in bounded memory: peak resident set of the whole ``flatdesign sweep`` process.

Target: ``flatdesign sweep --runs 1000000`` with a resident set of at most 1 GiB. Measured: the peak
resident set (``ru_maxrss`` of the child, ``resource.getrusage(RUSAGE_CHILDREN)``) of the CLI process for
10^3 and 10^6 runs side by side, with ``--records FILE`` (the per-run records stream to disk; the
statistics are read back one column at a time). The runs are 10 s long (1001 samples): the memory of a
sweep grows with its number of runs, not with their length (a run's signals live in the kernel's stack),
and 10^6 runs of 10 s take minutes rather than the hour of 200 s runs. Also measured: the peak resident set
of the same number of runs kept as a Python list of per-run dicts (what the sweep did before), for 10^5
runs in this process, extrapolated linearly.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from _harness import report

RUNS = int(os.environ.get("BENCH_MEMORY_RUNS", "1000000"))
DURATION = 10.0
LIMIT_BYTES = 2**30


def run_child(runs, records):
    cmd = [sys.executable, "-m", "flatdesign", "sweep", "--runs", str(runs), "--duration", str(DURATION),
           "--records", records, "--json"]
    start = time.perf_counter()
    # A fresh child per measurement: ru_maxrss of RUSAGE_CHILDREN is the largest child so far, so the
    # small sweep runs first.
    proc = subprocess.run(cmd, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - start
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_maxrss * 1024, wall, json.loads(proc.stdout)


def list_of_dicts_bytes(runs=100_000):
    """Peak RSS growth of ``runs`` records held as dicts (the previous SweepResult.records), in a child."""
    code = f"""
import resource, json
from flatdesign.simulation import sweeps as mc
from flatdesign.simulation.design import load_design
res = mc.sweep(load_design("default"), runs=8, seed=0, spec=mc.SweepSpec(duration=1.0), progress=False)
rec = res.records[0]
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
records = [json.loads(json.dumps(rec)) for _ in range({runs})]
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print((after - before) * 1024)
"""
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    return int(out.strip().splitlines()[-1])


def main():
    with tempfile.TemporaryDirectory() as tmp:
        small_rss, small_wall, _ = run_child(1000, os.path.join(tmp, "small.rec"))
        big_path = os.path.join(tmp, "big.rec")
        big_rss, big_wall, summary = run_child(RUNS, big_path)
        file_bytes = os.path.getsize(big_path)
        disk_bytes = os.stat(big_path).st_blocks * 512
    per_dict = list_of_dicts_bytes()
    report("bench_sweep_memory", {
        "runs": RUNS,
        "duration_s_per_run": DURATION,
        "peak_rss_mib_1000_runs": round(small_rss / 2**20, 1),
        "peak_rss_mib_million_runs": round(big_rss / 2**20, 1),
        "limit_mib": LIMIT_BYTES // 2**20,
        "within_limit": big_rss <= LIMIT_BYTES,
        "wall_s_1000_runs": round(small_wall, 1),
        "wall_s_million_runs": round(big_wall, 1),
        "records_file_mib": round(file_bytes / 2**20, 1),
        "records_file_on_disk_mib": round(disk_bytes / 2**20, 1),
        "summary_runs": summary["runs"],
        "list_of_dicts_mib_per_100k_runs": round(per_dict / 2**20, 1),
        "list_of_dicts_mib_extrapolated_to_runs": round(per_dict * RUNS / 100_000 / 2**20, 1),
        "cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    })


if __name__ == "__main__":
    main()
