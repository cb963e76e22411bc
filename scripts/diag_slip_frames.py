"""Per-frame trace of the SLAM (``slam_model``) under wheel slip, for judging its degraded flag
against the truth: every frame's GT and estimated pose, the estimate's reason / accepted /
degraded flag, the filter's σ, and whether a slip burst was on since the previous frame.
Training / validation houses only (this chooses a rule). One JSON file per episode in --out.

    python scripts/diag_slip_frames.py --seeds 0-5 --conditions wheel_slip,realistic \
        --budget-m 30 --out runs/diag_slip_frames
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from scanbot_common.core.seeds import EVAL_SEED_BASE, parse_seeds


def run_one(split: str, seed: int, condition: str, budget_m: float,
            pose_overrides: dict | None = None) -> dict:  # fmt: skip
    from scanbot_bringup.core.episode import Episode
    from scanbot_bringup.degraded import episode_config
    from scanbot_common.core.transforms import matrix_to_se2

    ep = Episode(episode_config(split, seed, condition, "slam_model", budget_m))
    if pose_overrides:
        from dataclasses import replace

        pipe = ep.fusion.pipeline
        pipe.set_pose_config(replace(pipe.pose_cfg, **pose_overrides))
    frames: list[dict] = []
    world, fusion = ep.world, ep.fusion
    add = fusion.add_frame
    state = {"slip_end": -1.0, "prev_t": None}

    def traced(*a, **k):
        t = world.time_s
        prev = state["prev_t"]
        # a burst overlapping (prev_t, t]: the odometry increment of this frame slipped
        slipped = (
            prev is not None
            and world.slip_until_s > prev
            and world.slip_until_s - world.config.noise.slip_duration_s < t
        )
        state["prev_t"] = t
        est = add(*a, **k)
        f = fusion.pipeline.estimator.filter
        s_xy, s_yaw = f.sigmas() if f is not None else (0.0, 0.0)
        frames.append({"t": t, "gt": [float(v) for v in matrix_to_se2(world.T_map_base)],
                       "est": [float(v) for v in matrix_to_se2(est.T_map_base)],
                       "reason": est.reason, "doubt": bool(getattr(est, "in_doubt", False)), "accepted": bool(est.icp_used),
                       "degraded": bool(est.degraded), "s_xy": s_xy, "s_yaw": s_yaw,
                       "slipped": bool(slipped), "slips": world.slips,
                       "corr_m": est.correction_m, "corr_rad": est.correction_rad})  # fmt: skip
        return est

    fusion.add_frame = traced
    t0 = time.perf_counter()
    res = ep.run()
    return {"split": split, "seed": seed, "condition": condition, "sc": res.final["sc"]["0.05"],
            "distance_m": res.final["distance_m"], "termination": res.termination,
            "wall_s": round(time.perf_counter() - t0, 1), "frames": frames}  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", default="small")
    ap.add_argument("--seeds", default="0-5")
    ap.add_argument("--conditions", default="wheel_slip,realistic")
    ap.add_argument("--budget-m", type=float, default=30.0)
    ap.add_argument(
        "--pose",
        default="{}",
        help="PoseConfig changes, JSON: '{\"model_doubt_search_steps\": 6}'",
    )
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    seeds = parse_seeds(a.seeds)
    if any(s >= EVAL_SEED_BASE for s in seeds):
        raise SystemExit(f"--seeds: training / validation houses only (< {EVAL_SEED_BASE})")
    a.out.mkdir(parents=True, exist_ok=True)
    for cond in a.conditions.split(","):
        for seed in seeds:
            p = a.out / f"{a.split}_{seed}_{cond}.json"
            if p.exists():
                continue
            r = run_one(a.split, seed, cond, a.budget_m, json.loads(a.pose))
            p.write_text(json.dumps(r))
            err = [np.hypot(f["gt"][0] - f["est"][0], f["gt"][1] - f["est"][1])
                   for f in r["frames"]]  # fmt: skip
            print(f"{p.name}: SC {r['sc']:.3f} {r['distance_m']:.1f} m, {len(err)} frames, "
                  f"max err {max(err):.2f} m, {r['wall_s']} s", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
