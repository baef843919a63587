"""How long ``flatdesign derive`` takes for each built-in plant, against starting Python with its imports.

Target: the whole command (derivation, three proofs on every chart, the
plant's article checks if any, the CasADi-vs-SymPy check) under 10 s for each
built-in plant on the 2-core machine, under 60 s for the two plants of the
flatness literature with chained prolongations (:data:`OWN_TARGETS`: a car towing
a trailer, its speed prolonged twice and its actuators reading the hitch angle, and
the planar VTOL, its thrust prolonged twice). The baseline is a process that only imports the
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
#: Plants with a target of their own (CPU s): the two of the literature built in with their chains (issue 24).
OWN_TARGETS = {"car_trailer": 60.0, "planar_vtol": 60.0}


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
    commands = {name: ["--plant", name] for name in BUILTIN_PLANTS}
    targets = {name: OWN_TARGETS.get(name, TARGET_S) for name in commands}
    samples = {name: [] for name in commands}
    baseline = []
    for _ in range(RUNS):  # interleaved: plants and baseline share the machine's state
        for name, args in commands.items():
            samples[name].append(timed([sys.executable, "-m", "flatdesign", "derive", *args, "--json"]))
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
        figures[f"{name}_meets_target"] = cpu < targets[name]
    figures["target_s"] = TARGET_S
    figures["own_targets_s"] = OWN_TARGETS
    report("derive", figures)


if __name__ == "__main__":
    main()
