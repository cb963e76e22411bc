"""``scanbot train local …``: the learned local policy's training and its room-level evaluation.

scanbot train local run --out runs/train_local [...]          (see --help)
scanbot train local evaluate --model models/local_policy [...] (see --help)
"""

from __future__ import annotations

import sys


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    cmds = {}
    try:
        from scanbot_local_planner.training.evaluate_local import main as eval_main
        from scanbot_local_planner.training.train_local import main as train_main

        cmds = {"run": train_main, "evaluate": eval_main}
    except ImportError as exc:  # torch missing
        return sys.exit(f"scanbot train local: {exc}")
    if not argv or argv[0] not in cmds:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    return cmds[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main())
