"""Occupancy clearing and the navigator's narrow-passage retry, on and off, scene by scene.

In-process frontier episodes (realistic sensor, 60 m budget) on validation houses, each in
four arms: ``old`` (neither: every cell ever hit stays an obstacle; an unreachable goal is
given up at once), ``clear`` (occupancy clearing only), ``narrow`` (the retry only), ``both``
(the defaults). One JSON line per episode in ``--out``/episodes.jsonl (resumable: episodes
already there are skipped), then a table of the paired differences in ``--out``/table.md.

    python scripts/ablate_map_recovery.py --seeds 90000-90007 --poses gt,slam_model \
        --arms old,both,narrow --out docs/results/recovery
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _ablation import run_cells

ARMS = {
    "old": (False, False),
    "clear": (True, False),
    "narrow": (False, True),
    "both": (True, True),
}


def run_one(split: str, seed: int, pose: str, arm: str, budget_m: float) -> dict:
    from scanbot_bringup.core.episode import Episode, EpisodeConfig

    clearing, narrow = ARMS[arm]
    cfg = EpisodeConfig(split=split, seed=seed, pose_mode=pose, sensor="realistic",
                        global_policy="frontier", local_policy="none", max_distance_m=budget_m)  # fmt: skip
    nav = cfg.navigator
    cfg = replace(cfg, navigator=replace(
        nav, recovery=replace(nav.recovery, narrow_passage_retry=narrow)))  # fmt: skip
    ep = Episode(cfg)
    if not clearing:  # the same map without clearing evidence used
        ep.qmap.cfg = replace(ep.qmap.cfg, clear_min_frames=0)
    t0 = time.perf_counter()
    res = ep.run()
    nav_results = ep.nav_results
    return {
        "split": split, "seed": seed, "pose": pose, "arm": arm,
        "termination": res.termination, "detail": res.detail,
        "sc": res.final["sc"]["0.05"], "mc": res.final["mc"], "oc": res.final["oc"],
        "auc_sc": res.auc["sc_distance"], "distance_m": res.final["distance_m"],
        "failed_goals": res.stats["failed_goals"], "collisions": res.stats["collisions"],
        "narrow_goals": sum(bool(r.get("narrow_passage")) for r in nav_results),
        "narrow_succeeded": sum(bool(r.get("narrow_passage")) and r["status"] == "succeeded"
                                for r in nav_results),
        "wall_s": round(time.perf_counter() - t0, 1),
    }  # fmt: skip


def summary(rows: list[dict], base: str = "old", budget_m: float = 60.0) -> str:
    by = {(r["pose"], r["seed"], r["arm"]): r for r in rows}
    poses = sorted({r["pose"] for r in rows})
    arms = [a for a in ARMS if a != base and any(r["arm"] == a for r in rows)]
    out = ["| pose | arm | houses | SC@5 base → arm | Δ SC@5 mean [min, max] | AUC SC Δ mean | "
           "distance m base → arm | ended < ½ budget (base / arm) | collisions base / arm "
           "| narrow retries (reached) |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for pose in poses:
        for arm in arms:
            pairs = [(by[k[:2] + (base,)], by[k]) for k in by
                     if k[0] == pose and k[2] == arm and k[:2] + (base,) in by]  # fmt: skip
            if not pairs:
                continue
            b = np.array([p[0]["sc"] for p in pairs])
            a = np.array([p[1]["sc"] for p in pairs])
            d = a - b
            dauc = np.mean([p[1]["auc_sc"] - p[0]["auc_sc"] for p in pairs])
            db = np.mean([p[0]["distance_m"] for p in pairs])
            da = np.mean([p[1]["distance_m"] for p in pairs])
            short_b = sum(p[0]["distance_m"] < 0.5 * budget_m for p in pairs)
            short_a = sum(p[1]["distance_m"] < 0.5 * budget_m for p in pairs)
            cb = sum(p[0]["collisions"] for p in pairs)
            ca = sum(p[1]["collisions"] for p in pairs)
            nr = sum(p[1]["narrow_goals"] for p in pairs)
            ns = sum(p[1]["narrow_succeeded"] for p in pairs)
            out.append(f"| {pose} | {arm} | {len(pairs)} | {b.mean():.3f} → {a.mean():.3f} | "
                       f"{d.mean():+.3f} [{d.min():+.3f}, {d.max():+.3f}] | {dauc:+.3f} | "
                       f"{db:.1f} → {da:.1f} | {short_b} / {short_a} | {cb} / {ca} | {nr} ({ns}) |")  # fmt: skip
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", default="small")
    ap.add_argument("--seeds", default="90000-90007", help="a-b (inclusive) or a,b,c")
    ap.add_argument("--poses", default="gt,slam_model")
    ap.add_argument("--arms", default="old,both")
    ap.add_argument("--budget-m", type=float, default=60.0)
    ap.add_argument("--out", default="runs/ablate_map_recovery")
    a = ap.parse_args(argv)
    if "-" in a.seeds:
        lo, hi = (int(v) for v in a.seeds.split("-"))
        seeds = list(range(lo, hi + 1))
    else:
        seeds = [int(v) for v in a.seeds.split(",")]
    arms = a.arms.split(",")
    for arm in arms:
        if arm not in ARMS:
            raise SystemExit(f"--arms: one of {', '.join(ARMS)}, got {arm!r}")
    out = Path(a.out)
    rows = run_cells(out, ("pose", "seed", "arm"), (a.poses.split(","), seeds, arms),
                     lambda pose, seed, arm: run_one(a.split, seed, pose, arm, a.budget_m))  # fmt: skip
    text = summary(rows, budget_m=a.budget_m)
    (out / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
