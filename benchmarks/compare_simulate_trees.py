"""bench_simulate's timings for two source trees side by side, in CPU seconds: has a change slowed the simulator?

``python benchmarks/compare_simulate_trees.py BASELINE_TREE [CANDIDATE_TREE] [--rounds N]`` runs, for each
tree in turn (interleaved, ``N`` rounds, a fresh child process each), the calls that
``bench_simulate.py`` times: ``simulate`` of the ``default`` design for 20 s and for its 300 s (warm:
the median of several calls), the first ``simulate`` of a process (cold: it builds the CasADi
functions and the reference's jet), and the reference's jet at every sample time. The candidate
defaults to this checkout. Each figure is the median over rounds of the child's
``time.process_time()``; the ratio is candidate over baseline (below 1: faster).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

FIGURES = ("first_simulate_300s", "simulate_20s", "simulate_300s", "reference_jet_30001")


def _cpu(func, repeat):
    samples = []
    for _ in range(repeat):
        start = time.process_time()
        func()
        samples.append(time.process_time() - start)
    return statistics.median(samples)


def child():
    import dataclasses

    import flatdesign
    from flatdesign.simulation.design import load_design
    from flatdesign.simulation.simulator import simulate
    d = load_design("default")
    short = dataclasses.replace(d, duration=20.0)
    start = time.process_time()
    simulate(d)
    first = time.process_time() - start
    t = d.sample_times()
    print(json.dumps({"package": flatdesign.__file__, "first_simulate_300s": first,
                      "simulate_20s": _cpu(lambda: simulate(short), 7), "simulate_300s": _cpu(lambda: simulate(d), 5),
                      "reference_jet_30001": _cpu(lambda: d.reference.vector(t, d.order), 7)}))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("baseline", type=Path)
    parser.add_argument("candidate", type=Path, nargs="?", default=Path(__file__).resolve().parents[1])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    trees = {"baseline": args.baseline.resolve(), "candidate": args.candidate.resolve()}
    runs = {name: [] for name in trees}
    for k in range(args.rounds):
        for name in (list(trees) if k % 2 == 0 else list(trees)[::-1]):
            env = dict(os.environ, PYTHONPATH=str(trees[name]), FLATDESIGN_HEADLESS="1")
            out = subprocess.run([sys.executable, __file__, "--child"], env=env, cwd="/", capture_output=True,
                                 text=True, check=True)
            figures = json.loads(out.stdout.strip().splitlines()[-1])
            if not Path(figures["package"]).is_relative_to(trees[name]):
                sys.exit(f"{name}: imported {figures['package']}, not the tree's own flatdesign")
            runs[name].append(figures)
    print(f"CPU seconds, median of {args.rounds} rounds; baseline {trees['baseline']}, candidate "
          f"{trees['candidate']}")
    for key in FIGURES:
        base, cand = (statistics.median(r[key] for r in runs[name]) for name in trees)
        print(f"  {key:<22} baseline {base:8.4f}  candidate {cand:8.4f}  ratio {cand / base:5.2f}")


if __name__ == "__main__":
    if sys.argv[1:] == ["--child"]:
        child()
    else:
        main()
