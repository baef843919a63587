"""How long ``flatdesign derive --plant NAME`` takes for each built-in plant, against starting Python with its imports.

Target: the whole command (derivation, three proofs on every chart, the
plant's article checks if any, the CasADi-vs-SymPy check) under 10 s for each
plant on the 2-core machine. The baseline is a process that only imports the
same modules, so the difference is what the derivation and proofs cost.
CPU seconds (user + system of the child) are reported beside wall time: on a
busy machine they are the stable figure. Every run starts from an empty
compile cache (``FLATDESIGN_CACHE_DIR``, where a derivation and its proofs are
kept once computed), so the figures are the derivation's own cost.
"""

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from _harness import report

from flatdesign.registry import BUILTIN_PLANTS

RUNS = 3
TARGET_S = 10.0


def timed(cmd):
    """(wall s, CPU s) of one child process, with an empty compile cache of its own."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, FLATDESIGN_CACHE_DIR=cache)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env=env)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main():
    imports = [sys.executable, "-c", "import flatdesign.report.derivation, flatdesign.cli, flatdesign.registry"]
    samples = {name: [] for name in BUILTIN_PLANTS}
    baseline = []
    for _ in range(RUNS):  # interleaved: plants and baseline share the machine's state
        for name in BUILTIN_PLANTS:
            samples[name].append(timed([sys.executable, "-m", "flatdesign", "derive", "--plant", name, "--json"]))
        baseline.append(timed(imports))
    base_wall = statistics.median(w for w, _ in baseline)
    base_cpu = statistics.median(c for _, c in baseline)
    figures = {"import_only_baseline_wall_s": round(base_wall, 3), "import_only_baseline_cpu_s": round(base_cpu, 3)}
    for name, runs in samples.items():
        wall = statistics.median(w for w, _ in runs)
        cpu = statistics.median(c for _, c in runs)
        figures[f"{name}_wall_s"] = round(wall, 3)
        figures[f"{name}_cpu_s"] = round(cpu, 3)
        figures[f"{name}_derivation_cpu_s"] = round(cpu - base_cpu, 3)
        figures[f"{name}_meets_target"] = cpu < TARGET_S
    figures["target_s"] = TARGET_S
    report("derive", figures)


if __name__ == "__main__":
    main()
