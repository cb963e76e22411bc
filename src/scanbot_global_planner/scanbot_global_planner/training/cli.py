"""``scanbot train global …``: view tables and the learned global policy's training.

scanbot train global tables --splits small --seeds 0-39 [--cache runs/view_tables]
scanbot train global run --out runs/train_global [...]   (DAgger imitation; see --help)
scanbot train global ppo --out runs/ppo_global [...]     (PPO fine-tuning; see --help)
"""

from __future__ import annotations

import argparse
import sys
import time

DEFAULT_CACHE = "runs/view_tables"


def _tables(argv) -> int:
    from scanbot_common.core.seeds import parse_seeds
    from scanbot_global_planner.core.view_table import cached_table

    p = argparse.ArgumentParser(prog="scanbot train global tables",
                                description="build (or check) the view tables of scenes")  # fmt: skip
    p.add_argument("--splits", default="small")
    p.add_argument("--seeds", required=True, help="training or validation seeds, e.g. 0-39")
    p.add_argument("--cache", default=DEFAULT_CACHE)
    a = p.parse_args(argv)
    try:
        seeds = parse_seeds(a.seeds)
        for s in seeds:
            from scanbot_common.core.seeds import seed_role

            if seed_role(s) == "eval":
                raise ValueError(f"seed {s} is an evaluation seed: never trained on")
    except ValueError as exc:
        p.error(str(exc))
    for split in [s.strip() for s in a.splits.split(",") if s.strip()]:
        for seed in seeds:
            t0 = time.perf_counter()
            t = cached_table(split, seed, a.cache)
            print(f"{split}/{seed}: {t.num_nodes} nodes, {t.nbytes / 1e6:.0f} MB, "
                  f"{time.perf_counter() - t0:.1f} s", flush=True)  # fmt: skip
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    cmds = {"tables": _tables}
    try:
        from scanbot_global_planner.training.ppo import main as ppo_main
        from scanbot_global_planner.training.train import main as train_main

        cmds["run"] = train_main
        cmds["ppo"] = ppo_main
    except ImportError as exc:  # torch missing: tables still work
        cmds["run"] = lambda _argv, exc=exc: sys.exit(f"scanbot train global run: {exc}")
        cmds["ppo"] = lambda _argv, exc=exc: sys.exit(f"scanbot train global ppo: {exc}")
    if not argv or argv[0] not in cmds:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    return cmds[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main())
