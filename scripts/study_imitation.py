"""Offline imitation study: how well does the global policy's network fit the teacher's labels
of a DAgger run's aggregated states, on held-out episodes, by data size, capacity and epochs?

    python scripts/study_imitation.py --data runs/train_global_v4/data.npz \
        --variant base --fractions 0.33,0.67,1 --epochs 8 --out runs/imitation_study/base.json

The episodes are split once (seeded) into training and held-out ones (``--holdout`` of them);
each variant trains on the first ``fraction`` of the training episodes and after every epoch
reports, on both sets, the soft cross-entropy, the top-1 agreement with the teacher's best
candidate and the **value ratio**: the teacher's value of the learner's choice over the best
value, recovered from the soft target (``teacher_target``: v_k / v_best = 1 + T·ln(p_k / p_best),
floored at 0). Training states only: the data are of training houses (DAgger labels).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from scanbot_global_planner.core.learned import (
    NetConfig,
    RankNet,
    find_model_dir,
    load_model,
)
from scanbot_global_planner.training.train import (
    Step,
    TrainConfig,
    load_data,
    train_epoch,
    unroll,
)

VARIANTS = {
    # name: (NetConfig overrides, start from the shipped weights)
    "base": ({}, True),
    "scratch": ({}, False),
    "wide": ({"scorer_hidden": 256, "scorer_layers": 2}, False),
}


def soften(step: Step, t_label: float, t_new: float) -> Step:
    """The step with its soft target at temperature ``t_new`` instead of ``t_label``: the
    target is softmax((v − v_best) / (v_best · T)), so p^(T/T′) renormalised is the same
    softmax at T′."""
    p = step.target.astype(np.float64) ** (t_label / t_new)
    return Step(step.inp, (p / p.sum()).astype(np.float32))


@torch.no_grad()
def evaluate(net: RankNet, episodes, temperature: float, batch_episodes: int = 16) -> dict:
    net.eval()
    ce, agree, ratio, n = 0.0, 0, 0.0, 0
    for b0 in range(0, len(episodes), batch_episodes):
        batch = episodes[b0 : b0 + batch_episodes]
        steps = unroll(net, [len(ep) for ep in batch], lambda i, t, b=batch: b[i][t].inp)
        for t, live, inp, logits, _ in steps:
            logp = torch.log_softmax(logits, 1).masked_fill(~inp["mask"], 0.0)
            for j, i in enumerate(live):
                target = batch[i][t].target
                ce -= float((torch.from_numpy(target) * logp[j]).sum())
                k = int(torch.argmax(logits[j]))
                best = int(np.argmax(target))
                agree += int(k == best)
                pk = max(float(target[k]), 1e-30)
                ratio += max(0.0, 1.0 + temperature * np.log(pk / float(target[best])))
                n += 1
    return {"ce": ce / n, "agreement": agree / n, "value_ratio": ratio / n, "decisions": n}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--variant", choices=sorted(VARIANTS), default="base")
    ap.add_argument("--fractions", default="1")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--holdout", type=float, default=0.2)
    ap.add_argument("--temperature", type=float, default=0.1, help="the teacher's (labels)")
    ap.add_argument("--train-temperature", type=float, default=0.0,
                    help="train on the labels softened to this temperature (0 = as they are); "
                         "evaluation keeps the labels' own")  # fmt: skip
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    episodes = load_data(Path(a.data))
    if not episodes:
        raise SystemExit(f"{a.data}: no episodes")
    rng = np.random.default_rng(a.seed)
    order = rng.permutation(len(episodes))
    n_hold = max(1, int(round(a.holdout * len(episodes))))
    hold = [episodes[i] for i in order[:n_hold]]
    pool = [episodes[i] for i in order[n_hold:]]
    over, warm = VARIANTS[a.variant]
    results = {"data": a.data, "variant": a.variant, "net": over, "init_shipped": warm,
               "lr": a.lr, "train_temperature": a.train_temperature, "held_out_episodes": len(hold), "runs": []}  # fmt: skip
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for frac in (float(f) for f in a.fractions.split(",")):
        torch.manual_seed(a.seed)
        train = pool[: max(1, int(round(frac * len(pool))))]
        if a.train_temperature > 0:
            train = [[soften(s, a.temperature, a.train_temperature) for s in ep] for ep in train]
        if warm:
            net, _, _ = load_model(find_model_dir(""))
        else:
            net = RankNet(NetConfig(**over))
        opt = torch.optim.Adam(net.parameters(), lr=a.lr, weight_decay=1e-5)
        cfg = TrainConfig(lr=a.lr)
        run = {"fraction": frac, "train_episodes": len(train), "epochs": []}
        row = {"epoch": 0, "train": evaluate(net, train, a.temperature),
               "held_out": evaluate(net, hold, a.temperature)}  # fmt: skip
        run["epochs"].append(row)
        print(json.dumps({"fraction": frac, **row}), flush=True)
        for e in range(1, a.epochs + 1):
            t0 = time.perf_counter()
            loss = train_epoch(net, opt, train, cfg, rng)
            row = {"epoch": e, "loss": loss, "s": round(time.perf_counter() - t0, 1),
                   "train": evaluate(net, train, a.temperature),
                   "held_out": evaluate(net, hold, a.temperature)}  # fmt: skip
            run["epochs"].append(row)
            print(json.dumps({"fraction": frac, **row}), flush=True)
        results["runs"].append(run)
        out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
