"""CPU cost of `flatdesign --help` and `flatdesign --version` (issue 16: at most 0.3 CPU-seconds).

Each command runs in a fresh process, interleaved with the baseline a user pays anyway, a bare
`python -c pass` in the same interpreter; CPU time (user + system) of the child from
`resource.getrusage(RUSAGE_CHILDREN)`, medians of 15. Writes the section of benchmarks/README.md.
"""

from __future__ import annotations

import resource
import statistics
import subprocess
import sys

from _harness import write_section

COMMANDS = {"flatdesign --help": [sys.executable, "-m", "flatdesign", "--help"],
            "flatdesign --version": [sys.executable, "-m", "flatdesign", "--version"],
            "python -c pass (baseline)": [sys.executable, "-c", "pass"]}
REPEATS = 15
TARGET_S = 0.3


def cpu_seconds(cmd) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main():
    samples = {name: [] for name in COMMANDS}
    for _ in range(REPEATS):
        for name, cmd in COMMANDS.items():  # interleaved: load changes hit every command alike
            samples[name].append(cpu_seconds(cmd))
    medians = {name: statistics.median(v) for name, v in samples.items()}
    rows = [f"| `{name}` | {medians[name]:.3f} |" for name in COMMANDS]
    worst = max(medians["flatdesign --help"], medians["flatdesign --version"])
    text = "\n".join([
        "## cli_startup — `flatdesign --help` and `--version` (`bench_cli_startup.py`)",
        "",
        f"Target: at most {TARGET_S} CPU-seconds each (issue 16). Fresh process per call, interleaved with the",
        f"baseline every Python command pays; CPU seconds (user + system) of the child, medians of {REPEATS}.",
        "Command modules import SymPy, CasADi, python-control and matplotlib only inside `run`, never",
        "at import or in `add_arguments` (`tests/test_cli_startup.py` checks that no such module is loaded).",
        "",
        "| command | CPU s |", "|---|---|", *rows, "",
        f"Worst of the two: {worst:.3f} CPU-s: the target is {'met' if worst <= TARGET_S else 'MISSED'}.",
    ])
    write_section("cli_startup", text)
    print(text)


if __name__ == "__main__":
    main()
