"""Run every ``bench_*.py`` in this folder, one process each."""

import subprocess
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
status = 0
for script in sorted(here.glob("bench_*.py")):
    status |= subprocess.call([sys.executable, str(script)])
sys.exit(status)
