"""Estimated-pose episodes against the ground-truth-pose episodes of the same method and
scenes: per-scene ratios of final SC@5 and OC (issue #15's ≥ 0.9× bar), with 95 % bootstrap
CIs of the mean ratio. ``--breakdown`` adds, per scene, what the loss is made of: the ratio
at equal distance (the estimated-pose SC against the ground-truth episode's SC at the distance
the estimated one ended at — an episode that stops early loses what it did not drive), and
the position error split into its slow part (a 41-frame, ≈ 10 s moving average: drift, a
warped map) and the rest (frame-to-frame jitter). Usage:

    python scripts/pose_mode_ratio.py --est runs/slam_model_eval --gt runs/baselines \
        [--method frontier] [--pose slam_model] [--sensor realistic] [--breakdown]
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
        gd = [c["distance_m"] for c in g["curve"]]
        gs = [c["sc"]["0.05"] for c in g["curve"]]
        out.setdefault(split, []).append({
            "seed": seed, "sc": a["sc"]["0.05"], "sc_gt": b["sc"]["0.05"],
            "oc": a["oc"], "oc_gt": b["oc"], "distance_m": a["distance_m"],
            "distance_gt_m": b["distance_m"], "termination": e["termination"],
            "sc_gt_at_distance": float(np.interp(a["distance_m"], gd, gs)),
            **pose_error(e),
        })  # fmt: skip
    return out


def pose_error(e: dict, window: int = 41) -> dict:
    """Position RMSE of an episode's estimated trajectory, and of its slow and fast parts."""
    from scipy.ndimage import uniform_filter1d

    est, gt = np.asarray(e["trajectory_est"]), np.asarray(e["trajectory_gt"])
    err = est[:, :2] - gt[:, :2]
    slow = uniform_filter1d(err, window, axis=0, mode="nearest")
    rms = lambda x: float(np.sqrt((x**2).sum(axis=1).mean()))  # noqa: E731
    return {"rmse_m": rms(err), "rmse_slow_m": rms(slow), "rmse_fast_m": rms(err - slow)}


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
    ap.add_argument("--breakdown", action="store_true", help="per scene: what the loss is")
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
    if a.breakdown:
        print("\n| split | seed | SC ratio | at equal distance | distance m (gt) | ended | "
              "position RMSE m | slow part | fast part |")  # fmt: skip
        print("|---|---|---|---|---|---|---|---|---|")
        for split, rows in res.items():
            for r in rows:
                print(f"| {split} | {r['seed']} | {r['sc'] / r['sc_gt']:.2f} | "
                      f"{r['sc'] / r['sc_gt_at_distance']:.2f} | {r['distance_m']:.1f} "
                      f"({r['distance_gt_m']:.1f}) | {r['termination']} | {r['rmse_m']:.3f} | "
                      f"{r['rmse_slow_m']:.3f} | {r['rmse_fast_m']:.3f} |")  # fmt: skip
            eq = np.mean([r["sc"] / r["sc_gt_at_distance"] for r in rows])
            print(f"| {split} | mean | {np.mean([r['sc'] / r['sc_gt'] for r in rows]):.2f} | "
                  f"{eq:.2f} | | | {np.mean([r['rmse_m'] for r in rows]):.3f} | "
                  f"{np.mean([r['rmse_slow_m'] for r in rows]):.3f} | "
                  f"{np.mean([r['rmse_fast_m'] for r in rows]):.3f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
