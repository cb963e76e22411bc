"""Copy an evaluation run's report into docs/: docs/results.md (intro + table) and the curves
and per-episode summaries into docs/results/. Usage: python scripts/publish_results.py RUN_DIR"""

import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(run_dir: str) -> None:
    run = Path(run_dir)
    out = ROOT / "docs" / "results"
    out.mkdir(parents=True, exist_ok=True)
    for png in run.glob("curves_*.png"):
        shutil.copy(png, out / png.name)
    # the top-down trajectories of the first scene of each split (all of them stay in RUN_DIR)
    traj = out / "trajectories"
    shutil.rmtree(traj, ignore_errors=True)
    traj.mkdir()
    for png in sorted((run / "trajectories").glob("*_100000_*.png")):
        shutil.copy(png, traj / png.name)
    summaries = []
    for f in sorted((run / "episodes").glob("*.json")):
        e = json.loads(f.read_text())
        keys = ("episode", "method", "scene", "termination", "detail", "final", "auc",
                "auc_budget", "stats", "wall_s", "sim_s")  # fmt: skip
        summaries.append({k: e[k] for k in keys if k in e})
    (out / "episodes.json").write_text(json.dumps(summaries, indent=1) + "\n")
    intro = (ROOT / "docs" / "results_intro.md").read_text()
    report = (run / "results.md").read_text().split("\n", 1)[1]  # drop its title
    report = report.replace("`curves_", "`results/curves_")
    curves = "\n".join(f"![{p.stem}](results/{p.name})" for p in sorted(out.glob("curves_*.png")))
    trajs = sorted(traj.glob("*.png"))
    if trajs:
        curves += (
            "\n\nTop-down trajectories (ground truth blue, estimate red dashed) of scene 100000 of each split: "
            + ", ".join(f"[{p.stem}](results/trajectories/{p.name})" for p in trajs)
            + ".\n"
        )
    (ROOT / "docs" / "results.md").write_text(
        intro.rstrip() + "\n" + report + "\n" + curves + "\n"
    )


if __name__ == "__main__":
    main(sys.argv[1])
