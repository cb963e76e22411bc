"""What the ablation scripts share: a resumable JSON-lines file of episodes, one per cell."""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable, Iterable
from pathlib import Path


def run_cells(out: Path, names: tuple[str, ...], axes: Iterable[Iterable], run: Callable) -> list:
    """Every cell of the product of ``axes`` (values of the fields ``names``, in that order)
    not yet in ``out``/episodes.jsonl: ``run(*cell)`` → a dict holding those fields, appended
    as one line (a rerun resumes); returns every row, old and new."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "episodes.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
    done = {tuple(r[n] for n in names) for r in rows}
    for cell in itertools.product(*axes):
        if tuple(cell) in done:
            continue
        r = run(*cell)
        rows.append(r)
        with path.open("a") as f:
            f.write(json.dumps(r) + "\n")
        print(json.dumps(r), flush=True)
    return rows
