"""Summarise scripts/tune_frontier.sh: one row per configuration, best mean AUC SC@5 first."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np


def main(root: str, out: str = "docs/results/frontier_tuning.md") -> int:
    rows = []
    for d in sorted(Path(root).iterdir()):
        eps = [json.loads(f.read_text()) for f in sorted((d / "episodes").glob("*.json"))]
        if not eps:
            continue
        auc = [e["auc"]["sc_distance"] for e in eps]
        ttt = [e["stats"]["distance_to_threshold_m"] for e in eps]
        reached = [x for x in ttt if x is not None and not math.isnan(x)]
        budget = eps[0]["config"]["max_distance_m"]
        cens = [x if x is not None and not math.isnan(x) else budget for x in ttt]
        overrides = json.loads((d / "run.json").read_text())["commands"][0]
        rows.append((float(np.mean(auc)), d.name, len(eps), float(np.mean(cens)), len(reached),
                     float(np.mean([e["final"]["sc"]["0.05"] for e in eps])),
                     float(np.mean([e["final"]["distance_m"] for e in eps])),
                     eps[0]["config"]["frontier"], overrides))  # fmt: skip
    rows.sort(key=lambda r: -r[0])
    lines = ["# Frontier tuning (validation seeds only)", "",
             "Objective: mean normalised AUC of SC@5 cm against distance (60 m budget). Small "
             "houses, realistic sensor, GT poses. Distance to SC ≥ 0.7 & MC ≥ 0.6 counts the "
             "budget when never reached.", "",
             "| config | n | AUC SC@5 (dist) | to threshold (m) | reached | final SC@5 "
             "| distance (m) | FrontierConfig |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for auc, name, n, ttt, nr, sc, dist, fcfg, _ in rows:
        lines.append(f"| {name} | {n} | {auc:.4f} | {ttt:.1f} | {nr}/{n} | {sc:.3f} | {dist:.1f} "
                     f"| `{json.dumps(fcfg)}` |")  # fmt: skip
    lines += ["", "Commands: `scripts/tune_frontier.sh` (each row one `scanbot evaluate` run)."]
    note = Path(root) / "NOTE.md"
    if note.exists():  # what the run directory says about itself (code version, caveats)
        lines += ["", note.read_text().strip()]
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
