"""Write benchmark figures: a JSON file under bench/results/ and a section of docs/benchmarks.md.

Each benchmark owns one section, delimited by ``<!-- bench:<name> -->`` markers, so several
benchmarks can update the page independently (a file lock serialises concurrent writers).
"""

from __future__ import annotations

import fcntl
import json
import os
import platform
import subprocess
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
PAGE = ROOT / "docs" / "benchmarks.md"
HEADER = (
    "# Benchmarks\n\n"
    "Every figure below was measured by the named `bench/` script on the machine it names; "
    "raw numbers are in `bench/results/`. Rerun all with `make bench`.\n"
)


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gb = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 1e9
    return (
        f"{os.cpu_count()} cores ({cpu}), {mem_gb:.0f} GB RAM, Python {platform.python_version()}"
    )


def git_rev() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
    except OSError:
        return "unknown"


def write(name: str, data: dict, markdown: str, command: str) -> None:
    """Save ``data`` to bench/results/<name>.json and replace the page section ``name``."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    meta = {"machine": machine(), "command": command, "date": stamp, "git": git_rev()}
    (RESULTS / f"{name}.json").write_text(json.dumps({**meta, **data}, indent=2) + "\n")
    section = (
        f"<!-- bench:{name} -->\n{markdown.strip()}\n\n"
        f"*Measured {stamp} on {meta['machine']}, commit {meta['git']}, by `{command}`.*\n"
        f"<!-- /bench:{name} -->\n"
    )
    PAGE.parent.mkdir(parents=True, exist_ok=True)
    with open(PAGE.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        text = PAGE.read_text() if PAGE.exists() else HEADER
        start, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
        if start in text and end in text:
            a, b = text.index(start), text.index(end) + len(end) + 1
            text = text[:a] + section + text[b:]
        else:
            text = text.rstrip("\n") + "\n\n" + section
        PAGE.write_text(text)
