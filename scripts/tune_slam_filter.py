"""Frame-to-model tracking with PoseConfig overrides on *validation* houses (never evaluation
ones): frontier episodes, realistic sensor, one JSON line per house (SC@5, OC, distance,
position RMSE, yaw RMSE and mean error, degraded frames). What chose the filter's turn-scale
state and yaw noise, and measured loop closure (docs/perception.md; logs in
docs/results/slam_breakdown/filter_tuning_s15/).

    python scripts/tune_slam_filter.py '{"odom_yaw_sigma_per_rad": 0.15}' --houses 90001,90003 \\
        --budget-m 40
    python scripts/tune_slam_filter.py '{}' --houses 90009 --budget-m 60 --pose-mode slam_loop
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("overrides", help="PoseConfig fields as a JSON object")
    ap.add_argument("--houses", default="90001,90003")
    ap.add_argument("--split", default="small")
    ap.add_argument("--budget-m", type=float, default=40.0)
    ap.add_argument("--pose-mode", default="slam_model", choices=["slam_model", "slam_loop"])
    a = ap.parse_args()
    over = json.loads(a.overrides)
    houses = [int(h) for h in a.houses.split(",")]
    if max(houses) >= 100_000:
        raise SystemExit("evaluation seeds (≥ 100000) are for judging, not for tuning")

    import scanbot_perception.core.fusion as fusion
    from scanbot_bringup.core.episode import Episode, EpisodeConfig
    from scanbot_perception.config import PoseConfig

    # the episode's Fusion builds its PoseConfig from the pose mode: add the overrides there
    fusion.PoseConfig = lambda **kw: PoseConfig(**{**kw, **over})
    for h in houses:
        cfg = EpisodeConfig(split=a.split, seed=h, pose_mode=a.pose_mode, sensor="realistic",
                            global_policy="frontier", local_policy="none",
                            max_distance_m=a.budget_m)  # fmt: skip
        ep = Episode(cfg)
        r = ep.run()
        gt, est = np.asarray(r.trajectory_gt), np.asarray(r.trajectory_est)
        err = np.hypot(*(est[:, :2] - gt[:, :2]).T)
        yaw = np.degrees((est[:, 2] - gt[:, 2] + np.pi) % (2 * np.pi) - np.pi)
        print(json.dumps({
            "mode": a.pose_mode, "loops": ep.fusion.loop_closures, "over": over, "house": h,
            "sc": round(r.final["sc"]["0.05"], 3), "oc": round(r.final["oc"], 3),
            "dist": round(r.final["distance_m"], 1),
            "rmse": round(float(np.sqrt((err**2).mean())), 3),
            "yaw_rms": round(float(np.sqrt((yaw**2).mean())), 2),
            "yaw_mean": round(float(yaw.mean()), 2),
            "degraded": ep.fusion.degraded_frames, "frames": ep.fusion.frames,
        }), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
