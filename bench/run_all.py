"""Run every ``bench/bench_*.py`` script in turn (``make bench``); stop at the first failure."""

import subprocess
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
for script in sorted(here.glob("bench_*.py")):
    print(f"==> {script.name}", flush=True)
    rc = subprocess.call([sys.executable, str(script)])
    if rc != 0:
        sys.exit(f"{script.name} failed with exit code {rc}")
