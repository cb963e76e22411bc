"""The local feasibility predictor on one fixed set of labelled states (issue #14's precision /
recall ≥ 0.9), so that models are compared on the same candidates. Validation seeds only.

The states are those of the privileged teacher's episodes on the validation houses (the same
rooms every time: ``LocalEnv.reset`` seeds 0 … n−1, the training run's validation protocol),
every candidate labelled by the simulator (reachable for the footprint, its object visible);
they are recorded once, with candidate patches, into ``--cache`` (a network without patches
ignores them). For each model: precision and recall at its threshold and at others, the
average precision, and both split by the map check each candidate fails.

    python scripts/study_local_feasibility.py --models models/local_policy,runs/train_local_patch/best \
        --out runs/local_feas_study.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from scanbot_common.core.seeds import parse_scenes
from scanbot_local_planner.core.learned_nbv import (
    LearnedNbvConfig,
    LearnedNbvPolicy,
    LocalNet,
    LocalNetConfig,
    load_model,
)
from scanbot_local_planner.core.local_tensors import MAP_CHECKS, TensorConfig
from scanbot_local_planner.training.local_env import LocalEnv, LocalEnvConfig
from scanbot_local_planner.training.train_local import expand, load_data, run_episode, save_data

CHECK_NAMES = ("passes", "outside", "not known free", "not connected", "taken", "line of sight")


def record_states(scenes: str, episodes: int, prior: str, radius: float,
                  cache: Path) -> list[dict]:  # fmt: skip
    if cache.exists():
        return load_data(cache)
    lo, hi = (int(v) for v in prior.split("-"))
    env = LocalEnv(LocalEnvConfig(scenes=tuple(parse_scenes(scenes, "validation")),
                                  prior_views=(lo, hi), prior_radius_m=radius))  # fmt: skip
    cfg = LearnedNbvConfig(
        net=LocalNetConfig(patch_cells=24), tensors=TensorConfig(patch_cells=24)
    )
    pol = LearnedNbvPolicy(LocalNet(cfg.net), cfg)  # builds the tensors; the teacher chooses
    steps: list[dict] = []
    for s in range(episodes):
        run_episode(env, s, "teacher", pol, record=steps)
    env.close()
    cache.parent.mkdir(parents=True, exist_ok=True)
    save_data(cache, steps)
    return steps


def predict(model_dir: str, steps: list[dict], batch: int = 32) -> tuple[np.ndarray, float]:
    net, cfg, _ = load_model(model_dir)
    keys = ["objects", "region", "cand", "cand_uv"] + (["patch"] if net.cfg.patch_cells else [])
    out = []
    with torch.no_grad():
        for b0 in range(0, len(steps), batch):
            big = [expand(s) for s in steps[b0 : b0 + batch]]
            inp = {k: torch.from_numpy(np.stack([b[k] for b in big])) for k in keys}
            out.append(torch.sigmoid(net(**inp)[1]).numpy())
    return np.concatenate(out), cfg.feasible_threshold


def pr(p: np.ndarray, t: np.ndarray, thr: float) -> tuple[float, float]:
    k = p >= thr
    tp = float(np.sum(k & t))
    return tp / max(int(k.sum()), 1), tp / max(int(t.sum()), 1)


def average_precision(p: np.ndarray, t: np.ndarray) -> float:
    order = np.argsort(-p, kind="stable")
    tp = np.cumsum(t[order])
    prec = tp / np.arange(1, len(t) + 1)
    return float(np.sum(prec * t[order]) / max(int(t.sum()), 1))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", required=True, help="comma-separated model directories")
    ap.add_argument("--scenes", default="small:90000-90009;medium:90000-90004")
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--prior-views", default="0-3",
                    help="prior frames (the training default; 6-16 with --prior-radius-m 4 is "
                    "the evaluation's dense condition)")  # fmt: skip
    ap.add_argument("--prior-radius-m", type=float, default=3.0)
    ap.add_argument("--cache", default="runs/local_feas_states.npz")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    steps = record_states(a.scenes, a.episodes, a.prior_views, a.prior_radius_m,
                          Path(a.cache))  # fmt: skip
    valid = np.stack([s["valid"] for s in steps]).astype(bool)
    truth = np.stack([s["reachable"] & s["visible"] for s in steps]).astype(bool)[valid]
    check = np.stack([s["cand"][:, 8 : 8 + len(MAP_CHECKS)].argmax(-1) for s in steps])[valid]
    report = {"states": len(steps), "candidates": int(valid.sum()),
              "feasible_share": float(truth.mean()), "models": {}}  # fmt: skip
    for m in a.models.split(","):
        p, thr = predict(m, steps)
        p = p[valid]
        row = {"threshold": thr, "precision_recall": pr(p, truth, thr),
               "average_precision": average_precision(p, truth),
               "by_threshold": {f"{x:.2f}": pr(p, truth, x) for x in np.arange(0.2, 0.85, 0.05)},
               "by_check": {}}  # fmt: skip
        for i, name in enumerate(CHECK_NAMES):
            sel = check == i
            if sel.any():
                row["by_check"][name] = {"candidates": int(sel.sum()),
                                         "feasible_share": float(truth[sel].mean()),
                                         "precision_recall": pr(p[sel], truth[sel], thr)}  # fmt: skip
        report["models"][m] = row
        pp, rr = row["precision_recall"]
        print(f"{m}: precision {pp:.3f} recall {rr:.3f} AP {row['average_precision']:.3f}",
              flush=True)  # fmt: skip
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
