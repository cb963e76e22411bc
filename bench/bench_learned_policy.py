"""Cost of one learned global decision on one core: the network's forward pass, and the whole
``LearnedPolicy.select`` (candidate search + inputs + forward), on states of a small validation
house (fast environment, frontier-driven), the shipped model.

Run: ``source install/setup.bash && python bench/bench_learned_policy.py``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _report import write  # noqa: E402

from scanbot_global_planner.core.candidates import find_candidates  # noqa: E402
from scanbot_global_planner.core.decision_env import DecisionEnvConfig, FastDecisionEnv  # noqa: E402
from scanbot_global_planner.core.frontier import FrontierPolicy  # noqa: E402
from scanbot_global_planner.core.learned import (  # noqa: E402
    LearnedPolicy,
    batch_inputs,
    decision_input,
    find_model_dir,
    load_model,
)
from scanbot_global_planner.core.view_table import cached_table  # noqa: E402


def main() -> None:
    torch.set_num_threads(1)
    net, cfg, _ = load_model(find_model_dir())
    env = FastDecisionEnv(cached_table("small", 90001, "runs/view_tables"),
                          DecisionEnvConfig(max_distance_m=60.0))  # fmt: skip
    obs = env.reset()
    fr = FrontierPolicy()
    states = [obs]
    while len(states) < 15:
        g = fr.select(obs)
        if g is None:
            break
        out = env.step(g.xy_m)
        obs = out.obs
        states.append(obs)
        if out.truncated:
            break
    fwd, sel, cand = [], [], []
    h = net.initial_state()
    for o in states:
        t0 = time.perf_counter()
        c = find_candidates(o, cfg.candidates)
        t1 = time.perf_counter()
        di = decision_input(o, c, cfg.net, None)
        inp = batch_inputs([di])
        t2 = time.perf_counter()
        with torch.no_grad():
            net(**inp, h=h)
        t3 = time.perf_counter()
        cand.append((t1 - t0) * 1e3)
        fwd.append((t3 - t2) * 1e3)
        pol = LearnedPolicy(net, cfg)
        t4 = time.perf_counter()
        pol.select(o)
        sel.append((time.perf_counter() - t4) * 1e3)
    f = {k: float(np.median(v)) for k, v in (("forward_ms", fwd), ("candidates_ms", cand),
                                              ("select_ms", sel))}  # fmt: skip
    f.update({k.replace("_ms", "_p95_ms"): float(np.percentile(v, 95))
              for k, v in (("forward_ms", fwd), ("select_ms", sel))})  # fmt: skip
    md = f"""## Learned global policy: cost of one decision (one core)

`bench/bench_learned_policy.py`, the shipped `models/global_policy`, {len(states)} states of
small house 90001 (36 m map, 80 × 80 × 42 observation, 16 candidates), `torch.set_num_threads(1)`.

| | median | p95 |
|---|---|---|
| network forward pass (target ≤ 20 ms) | {f["forward_ms"]:.1f} ms | {f["forward_p95_ms"]:.1f} ms |
| candidate search (frontiers, quality and coverage viewpoints) | {f["candidates_ms"]:.1f} ms | – |
| whole `LearnedPolicy.select` | {f["select_ms"]:.1f} ms | {f["select_p95_ms"]:.1f} ms |
"""
    write("learned_policy", f, md, "python bench/bench_learned_policy.py")


if __name__ == "__main__":
    main()
