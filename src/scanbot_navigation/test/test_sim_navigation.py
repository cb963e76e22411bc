"""A few goals driven in the simulator in-process (the full 200-goal run is a bench).

Uses bench/bench_navigation_sim.py's loop so the test and the bench measure the same thing.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("scanbot_sim_bridge.core.world")

BENCH = Path(__file__).resolve().parents[3] / "bench" / "bench_navigation_sim.py"


def load_bench():
    spec = importlib.util.spec_from_file_location("bench_navigation_sim", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("split, map_mode", [("small", "known"), ("medium", "reveal")])
def test_reaches_goals_without_collision_and_reports_unreachable(split, map_mode):
    bench = load_bench()
    rows = bench.evaluate(split, [1], 4, 1, np.random.default_rng(5), map_mode)
    reachable = [r for r in rows if r["reachable"]]
    unreachable = [r for r in rows if not r["reachable"]]
    assert len(reachable) == 4 and len(unreachable) == 1
    for r in reachable:
        assert r["status"] == "succeeded", r
        assert r["sim_collisions"] == 0, r
        assert r["distance_m"] > 0
    assert unreachable[0]["status"] == "unreachable", unreachable[0]
    assert unreachable[0]["nearest_reachable_xy"] is not None
    if map_mode == "reveal":  # furniture appeared on the way: the paths were repaired
        assert sum(r["replans"] for r in reachable) > 0
