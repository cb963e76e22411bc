"""Estimated-pose episodes against the ground-truth-pose episodes of the same method and
scenes: per-scene ratios of final SC@5 and OC (issue #15's ≥ 0.9× bar), with 95 % bootstrap
CIs of the mean ratio. Usage:

    python scripts/pose_mode_ratio.py --est runs/slam_model_eval --gt runs/baselines \
        [--method frontier] [--pose slam_model] [--sensor realistic]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def ratios(est_dir: Path, gt_dir: Path, method: str, pose: str, sensor: str) -> dict:
    out: dict[str, list] = {}
    for f in sorted((est_dir / "episodes").glob(f"*_{method}_{pose}_{sensor}.json")):
        e = json.loads(f.read_text())
        split, seed = e["scene"]["split"], e["scene"]["seed"]
        g_path = gt_dir / "episodes" / f"{split}_{seed}_{method}_gt_{sensor}.json"
        if not g_path.is_file():
            continue
        g = json.loads(g_path.read_text())
        a, b = e["final"], g["final"]
        out.setdefault(split, []).append({
            "seed": seed, "sc": a["sc"]["0.05"], "sc_gt": b["sc"]["0.05"],
            "oc": a["oc"], "oc_gt": b["oc"],
        })  # fmt: skip
    return out


def boot_ci(x: np.ndarray, n: int = 10000, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    means = rng.choice(x, (n, len(x)), replace=True).mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--est", type=Path, required=True)
    ap.add_argument("--gt", type=Path, required=True)
    ap.add_argument("--method", default="frontier")
    ap.add_argument("--pose", default="slam_model")
    ap.add_argument("--sensor", default="realistic")
    a = ap.parse_args(argv)
    res = ratios(a.est, a.gt, a.method, a.pose, a.sensor)
    if not res:
        raise SystemExit("no pair of episodes found")
    print(
        f"| split | n | SC@5 {a.pose} / gt | mean ratio [95 % CI] | ≥ 0.9× | OC {a.pose} / gt "
        "| mean ratio [95 % CI] | ≥ 0.9× |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for split, rows in res.items():
        sc = np.array([r["sc"] / r["sc_gt"] for r in rows])
        oc = np.array([r["oc"] / r["oc_gt"] for r in rows])
        s_lo, s_hi = boot_ci(sc)
        o_lo, o_hi = boot_ci(oc)
        m_sc = np.mean([r["sc"] for r in rows]), np.mean([r["sc_gt"] for r in rows])
        m_oc = np.mean([r["oc"] for r in rows]), np.mean([r["oc_gt"] for r in rows])
        print(
            f"| {split} | {len(rows)} | {m_sc[0]:.3f} / {m_sc[1]:.3f} | {sc.mean():.2f} "
            f"[{s_lo:.2f}, {s_hi:.2f}] | {int((sc >= 0.9).sum())}/{len(rows)} | "
            f"{m_oc[0]:.3f} / {m_oc[1]:.3f} | {oc.mean():.2f} [{o_lo:.2f}, {o_hi:.2f}] | "
            f"{int((oc >= 0.9).sum())}/{len(rows)} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
