"""The SLAM filter's wheel-slip recovery (``PoseConfig.model_reject_inflation``), on and off,
scene by scene, on training houses (never evaluation ones: this chose the default).

In-process frontier episodes with estimated poses (``slam_model``), the realistic sensor plus
the degraded table's wheel-slip bursts (``scanbot degraded``'s ``wheel_slip``: a 1 s burst every
20 s on average, the base moving 30 % of what the wheels report), each house in two arms:
``old`` (a rejected registration changes nothing) and ``inflate`` (1.0, the default until
2026-12-21); optional
``skip`` (inflation + ``model_skip_gated_frames``), ``yaw`` (inflation + the yaw search,
``model_yaw_search_steps`` 4 × 0.15 rad) and ``doubt`` (inflation + the doubt state,
``model_doubt_search_steps`` 6: frames kept out while the pose is in doubt, relocalised by a
±0.9 rad search; ``doubt_confirm``, the default since 2026-12-21, with
``model_doubt_confirm``). One JSON line per episode in
``--out``/episodes.jsonl (resumable), the paired table in ``--out``/table.md.

    python scripts/ablate_slip_recovery.py --seeds 0-7 --budget-m 30 --out docs/results/slam_slip
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _ablation import run_cells

#: arm → PoseConfig changes from the defaults, each arm spelled out in full so its meaning
#: does not move with them (the default since 2026-12-21 is ``doubt_confirm``; ``inflate``
#: was the default before)
_NO_DOUBT = {"model_doubt_search_steps": 0}
ARMS = {"old": {"model_reject_inflation": 0.0, **_NO_DOUBT}, "inflate": dict(_NO_DOUBT),
        "skip": {"model_skip_gated_frames": True, **_NO_DOUBT},
        "yaw": {"model_yaw_search_steps": 4, **_NO_DOUBT},
        "doubt": {"model_doubt_search_steps": 6, "model_doubt_confirm": False},
        "doubt_confirm": {"model_doubt_search_steps": 6, "model_doubt_confirm": True}}  # fmt: skip
#: Arms recorded in episodes.jsonl by earlier code (kept; not rerunnable): ``inflate_v1``, the
#: inflation on every gated registration (before two agreeing ones were required).
RECORDED_ARMS = ("inflate_v1",)


def run_one(split: str, seed: int, arm: str, budget_m: float, condition: str) -> dict:
    from scanbot_bringup.core.episode import Episode
    from scanbot_bringup.degraded import episode_config

    ep = Episode(episode_config(split, seed, condition, "slam_model", budget_m))
    pipe = ep.fusion.pipeline
    pipe.set_pose_config(replace(pipe.pose_cfg, **ARMS[arm]))
    t0 = time.perf_counter()
    res = ep.run()
    gt = np.asarray(res.trajectory_gt, float).reshape(-1, 3)
    est = np.asarray(res.trajectory_est, float).reshape(-1, 3)
    n = min(len(gt), len(est))
    err = np.hypot(*(gt[:n, :2] - est[:n, :2]).T) if n else np.zeros(1)
    return {
        "split": split, "seed": seed, "arm": arm, "condition": condition,
        "termination": res.termination, "detail": res.detail,
        "sc": res.final["sc"]["0.05"], "distance_m": res.final["distance_m"],
        "position_rmse_m": float(np.sqrt(np.mean(err**2))), "position_max_m": float(err.max()),
        "frames": res.stats["frames"], "degraded_frames": res.stats["degraded_frames"],
        "slip_bursts": res.stats.get("slip_bursts", 0),
        "doubts": pipe.estimator.doubts, "relocalisations": pipe.estimator.relocalisations,
        "doubt_timeouts": pipe.estimator.doubt_timeouts,
        "wall_s": round(time.perf_counter() - t0, 1),
    }  # fmt: skip


def summary(rows: list[dict], base: str = "old") -> str:
    by = {(r["condition"], r["seed"], r["arm"]): r for r in rows}
    out = [f"| condition | arm | houses | SC@5 {base} → arm | Δ SC@5 mean [min, max] | houses "
           f"better | distance m {base} → arm | position RMSE m {base} → arm | degraded frames "
           f"{base} → arm |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for cond in sorted({r["condition"] for r in rows}):
        for arm in [a for a in (*ARMS, *RECORDED_ARMS) if a != base]:
            pairs = [(by[(cond, s, base)], by[(cond, s, arm)]) for (c, s, a) in by
                     if c == cond and a == arm and (cond, s, base) in by]  # fmt: skip
            if not pairs:
                continue
            b = np.array([p[0]["sc"] for p in pairs])
            a = np.array([p[1]["sc"] for p in pairs])
            d = a - b

            def m(key, i, pairs=pairs):
                return np.mean([p[i][key] for p in pairs])

            def share(i, pairs=pairs):
                return (sum(p[i]["degraded_frames"] for p in pairs)
                        / max(1, sum(p[i]["frames"] for p in pairs)))  # fmt: skip

            out.append(f"| {cond} | {arm} | {len(pairs)} | {b.mean():.3f} → {a.mean():.3f} | "
                       f"{d.mean():+.3f} [{d.min():+.3f}, {d.max():+.3f}] | "
                       f"{int((d > 0).sum())}/{len(d)} | {m('distance_m', 0):.1f} → "
                       f"{m('distance_m', 1):.1f} | {m('position_rmse_m', 0):.3f} → "
                       f"{m('position_rmse_m', 1):.3f} | {share(0):.1%} → {share(1):.1%} |")  # fmt: skip
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    from scanbot_common.core.seeds import parse_seeds, seed_role

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", default="small")
    ap.add_argument("--seeds", default="0-7", help="training seeds, e.g. 0-7")
    ap.add_argument("--arms", default="old,inflate")
    ap.add_argument("--conditions", default="wheel_slip")
    ap.add_argument("--budget-m", type=float, default=30.0)
    ap.add_argument("--out", default="runs/ablate_slip_recovery")
    a = ap.parse_args(argv)
    seeds = parse_seeds(a.seeds)
    if any(seed_role(s) == "eval" for s in seeds):
        raise SystemExit("--seeds: training or validation seeds only (this chooses a default)")
    arms = a.arms.split(",")
    for arm in arms:
        if arm not in ARMS:
            raise SystemExit(f"--arms: one of {', '.join(ARMS)}, got {arm!r}")
    out = Path(a.out)
    rows = run_cells(out, ("condition", "seed", "arm"), (a.conditions.split(","), seeds, arms),
                     lambda cond, seed, arm: run_one(a.split, seed, arm, a.budget_m, cond))  # fmt: skip
    text = (
        summary(rows)
        + "\nAgainst `inflate` (the filter without the doubt state):\n\n"
        + summary(rows, "inflate")
    )
    (out / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
