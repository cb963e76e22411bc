"""How far off is one frame-to-model registration, and is the error biased? On a *validation*
house (never an evaluation one), a frontier episode with ground-truth poses and the realistic
depth sensor builds the TSDF exactly; before each frame is fused, the tracker
(:class:`~scanbot_perception.core.model_tracking.FrameToModelTracker`, the configuration
``slam_model`` runs with) registers it against the model built so far from priors at the
ground-truth camera pose and at that pose turned / shifted by known amounts. The model and the
prior being exact, whatever error is left is the registration's own: its mean (the bias) and
spread, by how much of the frame the model already holds (fitness at the true pose) and by
the robot's motion. One JSON line per registration in ``--out``/frames.jsonl, a summary in
``--out``/summary.json (docs/perception.md, "What limits estimated-pose scans").

    python scripts/diag_registration_bias.py --split small --seeds 90000-90002 \\
        --out docs/results/slam_breakdown/registration_bias
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

#: name → the prior's offset from the true camera pose: (dx m, dy m, dyaw rad), base frame
PRIORS = {
    "exact": (0.0, 0.0, 0.0),
    "yaw+2": (0.0, 0.0, math.radians(2.0)),
    "yaw-2": (0.0, 0.0, math.radians(-2.0)),
    "fwd+5cm": (0.05, 0.0, 0.0),
    "left+5cm": (0.0, 0.05, 0.0),
}


def se2(T: np.ndarray) -> np.ndarray:
    return np.array([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])])


def run_house(split: str, seed: int, budget_m: float, pose_kw: dict, rows: list) -> None:
    from scanbot_bringup.core.episode import Episode, EpisodeConfig
    from scanbot_common.core import transforms
    from scanbot_perception.config import PoseConfig
    from scanbot_perception.core.cloud import depth_normals
    from scanbot_perception.core.model_tracking import FrameToModelTracker

    cfg = EpisodeConfig(split=split, seed=seed, pose_mode="gt", sensor="realistic",
                        global_policy="frontier", local_policy="none", max_distance_m=budget_m)  # fmt: skip
    ep = Episode(cfg)
    pipe = ep.fusion.pipeline
    tracker = FrameToModelTracker(replace(PoseConfig(mode="odometry_model"), **pose_kw))
    Tbc = pipe.T_base_camera
    original = pipe.process
    state = {"prev": None, "frame": 0}

    def process(depth_m, intr, T_pose, instance_ids=None):
        T_gt = np.asarray(T_pose, float)  # 'external' mode: the ground-truth map→base
        x_gt = se2(T_gt)
        prev = state["prev"]
        dyaw = 0.0 if prev is None else transforms.wrap_angle(x_gt[2] - prev[2])
        dxy = 0.0 if prev is None else float(np.hypot(*(x_gt[:2] - prev[:2])))
        state["prev"], state["frame"] = x_gt, state["frame"] + 1
        if pipe.tsdf.frames >= 5:
            normals = depth_normals(depth_m, intr)
            for name, (dx, dy, dth) in PRIORS.items():
                T_prior = T_gt @ transforms.se2_to_matrix(dx, dy, dth)
                reg = tracker.register(pipe.tsdf, depth_m, intr, T_prior @ Tbc, normals)
                row = {"split": split, "seed": seed, "frame": state["frame"], "prior": name,
                       "dyaw_frame_deg": math.degrees(dyaw), "dxy_frame_m": dxy,
                       "ok": reg.T_map_camera is not None, "reason": reg.reason,
                       "fitness": reg.fitness, "model_share": reg.model_share}  # fmt: skip
                if reg.T_map_camera is not None:
                    T_base = reg.T_map_camera @ transforms.invert(Tbc)
                    # the error in the robot's frame at the true pose: (forward, left, yaw)
                    E = transforms.invert(T_gt) @ T_base
                    e = se2(E)
                    row.update(err_fwd_m=float(e[0]), err_left_m=float(e[1]),
                               err_yaw_deg=math.degrees(e[2]))  # fmt: skip
                rows.append(row)
        return original(depth_m, intr, T_pose, instance_ids)

    pipe.process = process
    ep.run()


def summarise(rows: list) -> dict:
    out = {}
    for prior in PRIORS:
        r = [x for x in rows if x["prior"] == prior and x["ok"] and x["fitness"] >= 0.3]
        if not r:
            continue
        yaw = np.array([x["err_yaw_deg"] for x in r])
        fwd = np.array([x["err_fwd_m"] for x in r])
        left = np.array([x["err_left_m"] for x in r])
        fit = np.array([x["fitness"] for x in r])
        turn = np.array([x["dyaw_frame_deg"] for x in r])
        groups = {
            "all": np.ones(len(r), bool),
            "fitness<0.6": fit < 0.6,
            "fitness 0.6-0.85": (fit >= 0.6) & (fit < 0.85),
            "fitness>=0.85": fit >= 0.85,
            "turning left": turn > 0.5,
            "turning right": turn < -0.5,
            "not turning": np.abs(turn) <= 0.5,
        }
        out[prior] = {
            g: {"n": int(m.sum()),
                "yaw_mean_deg": float(yaw[m].mean()) if m.any() else None,
                "yaw_rms_deg": float(np.sqrt((yaw[m] ** 2).mean())) if m.any() else None,
                "fwd_mean_m": float(fwd[m].mean()) if m.any() else None,
                "left_mean_m": float(left[m].mean()) if m.any() else None,
                "xy_rms_m": float(np.sqrt((fwd[m] ** 2 + left[m] ** 2).mean())) if m.any() else None}
            for g, m in groups.items()
        }  # fmt: skip
        out[prior]["failed"] = sum(1 for x in rows if x["prior"] == prior and not x["ok"])
        out[prior]["low_fitness"] = sum(
            1 for x in rows if x["prior"] == prior and x["ok"] and x["fitness"] < 0.3
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", default="small")
    ap.add_argument("--seeds", default="90000-90002")
    ap.add_argument("--budget-m", type=float, default=30.0)
    ap.add_argument("--pose", default="{}", help="PoseConfig overrides as JSON")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    lo, _, hi = a.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    if max(seeds) >= 100_000:
        raise SystemExit("evaluation seeds (≥ 100000) are for judging, not for diagnosis")
    pose_kw = json.loads(a.pose)
    a.out.mkdir(parents=True, exist_ok=True)
    rows: list = []
    for s in seeds:
        n0 = len(rows)
        run_house(a.split, s, a.budget_m, pose_kw, rows)
        print(f"{a.split}/{s}: {len(rows) - n0} registrations", flush=True)
    with (a.out / "frames.jsonl").open("w") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
    summary = {"split": a.split, "seeds": seeds, "budget_m": a.budget_m, "pose": pose_kw,
               "priors": summarise(rows)}  # fmt: skip
    (a.out / "summary.json").write_text(json.dumps(summary, indent=1))
    for prior, s in summary["priors"].items():
        g = s["all"]
        print(f"{prior:9s} n={g['n']:5d} yaw mean {g['yaw_mean_deg']:+.3f}° rms {g['yaw_rms_deg']:.3f}°"
              f"  fwd {g['fwd_mean_m']:+.4f} left {g['left_mean_m']:+.4f} xy rms {g['xy_rms_m']:.4f}"
              f"  failed {s['failed']} low-fit {s['low_fitness']}")  # fmt: skip


if __name__ == "__main__":
    main()
